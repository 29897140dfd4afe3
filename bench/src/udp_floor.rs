//! The kernel's floor under a datagram: a ping-pong of two plain UDP sockets on loopback, this
//! process and a child `nash_bench udp-echo`, blocking `send`/`recv`, datagrams of a round's
//! size. What it costs in CPU per datagram (both sides, from `getrusage`) and its round trip: the
//! reference beside which `distributed` and `scale` quote the middleware's cost per datagram.
//!
//! Where the two processes run decides the figure, so both are pinned: on one core (a wake-up is
//! a switch on the same CPU) or on two (the wake-up of a blocked receiver crosses CPUs, as it
//! does between the processes of a run spread over the machine's cores; on this VM a cross-core
//! wake-up of an idle CPU costs several times a same-core one). Left free, the scheduler picks
//! either from one measurement to the next, and the figure jumps between them.

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// How long either side waits for a datagram before it gives up (no hang on a lost peer).
const PATIENCE: Duration = Duration::from_secs(5);

/// Round trips of warm-up, not measured.
const WARM: usize = 200;

/// What the floor measured.
#[derive(Debug, Clone, Copy)]
pub struct Floor {
    /// CPU time of both processes per datagram [µs]: each datagram sent once and received once,
    /// with the wake-up of the blocked receiver (user + system, from `getrusage`).
    pub cpu_per_datagram_us: f64,
    /// Median round trip [µs].
    pub rtt_us: f64,
    /// Context switches of both processes per datagram.
    pub switches_per_datagram: f64,
}

/// CPU time [s] and context switches of this thread (`RUSAGE_THREAD`).
fn thread_usage() -> (f64, u64) {
    // SAFETY: getrusage writes only into `ru`, which lives on this stack frame.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    (secs(ru.ru_utime) + secs(ru.ru_stime), (ru.ru_nvcsw + ru.ru_nivcsw) as u64)
}

/// The floor on one core and, when this process may use two, on two.
#[derive(Debug, Clone, Copy)]
pub struct Floors {
    pub one_core: Floor,
    pub two_cores: Option<Floor>,
}

impl Floors {
    /// The reference for runs spread over the cores: the two-core floor (one core if only one).
    pub fn spread(&self) -> Floor {
        self.two_cores.unwrap_or(self.one_core)
    }
}

/// The CPUs this thread may run on.
fn allowed_cpus() -> Vec<usize> {
    // SAFETY: sched_getaffinity writes only into `set`, which lives on this stack frame.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
        return vec![];
    }
    (0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect()
}

/// Pins the calling thread to `cpus`.
fn pin(cpus: &[usize]) -> anyhow::Result<()> {
    // SAFETY: plain libc calls on a zeroed cpu_set_t of this stack frame.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    let r = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    anyhow::ensure!(r == 0, "sched_setaffinity({cpus:?}): {}", std::io::Error::last_os_error());
    Ok(())
}

/// Both floors, `count` round trips each; this thread's CPU affinity is restored afterwards (the
/// runs measured next inherit it).
pub fn measure_both(count: usize, bytes: usize) -> anyhow::Result<Floors> {
    let cpus = allowed_cpus();
    anyhow::ensure!(!cpus.is_empty(), "udp floor: sched_getaffinity failed");
    let r = (|| {
        let one_core = measure(count, bytes, cpus[0], cpus[0])?;
        let two_cores = if cpus.len() > 1 { Some(measure(count, bytes, cpus[0], cpus[1])?) } else { None };
        Ok(Floors { one_core, two_cores })
    })();
    pin(&cpus)?;
    r
}

/// `count` round trips of `bytes`-byte datagrams to a `udp-echo` child on 127.0.0.1; this thread
/// pinned to CPU `ping`, the echo to CPU `echo`.
fn measure(count: usize, bytes: usize, ping_cpu: usize, echo_cpu: usize) -> anyhow::Result<Floor> {
    anyhow::ensure!(count > 0 && (1..=65_000).contains(&bytes), "udp floor: count > 0 and 1-65000 bytes");
    pin(&[ping_cpu])?;
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.set_read_timeout(Some(PATIENCE))?;
    let port = sock.local_addr()?.port();
    let mut child = Command::new(std::env::current_exe()?)
        .args(["udp-echo", "--port", &port.to_string(), "--cpu", &echo_cpu.to_string()])
        .stdout(Stdio::piped())
        .spawn()?;
    let r = ping(&sock, count, bytes);
    // The echo ends on the empty datagram, or by itself after PATIENCE without one.
    let mut out = String::new();
    if let Some(peer) = r.as_ref().ok().map(|x| x.0) {
        let _ = sock.send_to(&[], peer);
        let _ = BufReader::new(child.stdout.take().expect("piped")).read_line(&mut out);
    }
    let status = child.wait()?;
    let (_, rtt, cpu, switches) = r?;
    anyhow::ensure!(status.success(), "udp-echo failed ({status})");
    let mut f = out.split_whitespace().map(|v| v.parse::<f64>());
    let (Some(Ok(echo_cpu)), Some(Ok(echo_switches))) = (f.next(), f.next()) else {
        anyhow::bail!("udp-echo printed `{}`, not its CPU seconds and context switches", out.trim());
    };
    let datagrams = 2.0 * count as f64;
    Ok(Floor {
        cpu_per_datagram_us: (cpu + echo_cpu) * 1e6 / datagrams,
        rtt_us: rtt,
        switches_per_datagram: (switches as f64 + echo_switches) / datagrams,
    })
}

/// The pinging side: the echo's address, the median round trip [µs], and this thread's CPU [s]
/// and context switches over the measured round trips.
fn ping(sock: &UdpSocket, count: usize, bytes: usize) -> anyhow::Result<(std::net::SocketAddr, f64, f64, u64)> {
    let mut buf = vec![0u8; bytes.max(64) + 64];
    // The echo says hello first, so we learn its address.
    let (_, peer) = sock.recv_from(&mut buf).map_err(|e| anyhow::anyhow!("udp-echo never said hello: {e}"))?;
    sock.connect(peer)?;
    let msg = vec![0x5au8; bytes];
    let mut rtts = Vec::with_capacity(count);
    let mut start = (0.0, 0);
    for k in 0..WARM + count {
        if k == WARM {
            start = thread_usage();
        }
        let t0 = Instant::now();
        sock.send(&msg)?;
        let n = sock.recv(&mut buf).map_err(|e| anyhow::anyhow!("udp-echo went silent at round trip {k}: {e}"))?;
        anyhow::ensure!(n == bytes, "udp-echo sent back {n} bytes for {bytes}");
        if k >= WARM {
            rtts.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    let end = thread_usage();
    rtts.sort_by(|a, b| a.total_cmp(b));
    Ok((peer, rtts[rtts.len() / 2], end.0 - start.0, end.1 - start.1))
}

/// The echo side, pinned to CPU `cpu`: says hello to 127.0.0.1:`port`, sends back every datagram
/// until an empty one, and prints the CPU seconds and context switches of its echoing after the
/// warm-up.
pub fn echo(port: u16, cpu: usize) -> anyhow::Result<()> {
    pin(&[cpu])?;
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.set_read_timeout(Some(PATIENCE))?;
    sock.connect(("127.0.0.1", port))?;
    sock.send(b"hello")?;
    let mut buf = vec![0u8; 65_536];
    let mut k = 0usize;
    let mut start = (0.0, 0);
    loop {
        let n = sock.recv(&mut buf).map_err(|e| anyhow::anyhow!("the pinging side went silent: {e}"))?;
        if n == 0 {
            break;
        }
        // The measured part starts where the pinging side's does: after the warm-up's echoes.
        if k == WARM {
            start = thread_usage();
        }
        sock.send(&buf[..n])?;
        k += 1;
    }
    let end = thread_usage();
    println!("{} {}", end.0 - start.0, end.1 - start.1);
    Ok(())
}

/// Round trips and datagram bytes of the floor by default: a round's datagrams are 164
/// (control), 196 (measurement) and 220 (estimates) bytes on the wire.
pub const PINGS: usize = 20_000;
pub const BYTES: usize = 200;

/// Both floors, measured and printed; `when` says which measurement.
pub fn measure_and_print(pings: usize, bytes: usize, when: &str) -> anyhow::Result<Floors> {
    let f = measure_both(pings, bytes)?;
    print(&f, when, pings, bytes);
    Ok(f)
}

/// Prints both floors, `when` saying which measurement.
fn print(f: &Floors, when: &str, pings: usize, bytes: usize) {
    let line = |name: &str, x: &Floor| {
        println!(
            "raw UDP floor {when}, {name} (two plain sockets, 127.0.0.1, {pings} round trips of {bytes} bytes): {:.1} µs of CPU per datagram, {:.2} context switches per datagram, median RTT {:.1} µs",
            x.cpu_per_datagram_us, x.switches_per_datagram, x.rtt_us
        )
    };
    line("one core", &f.one_core);
    match &f.two_cores {
        Some(t) => line("two cores", t),
        None => println!("raw UDP floor {when}, two cores: this process may use one CPU only"),
    }
}
