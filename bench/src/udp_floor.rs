//! The kernel's floor under a datagram: a ping-pong of two plain UDP sockets on loopback, this
//! process and a child `nash_bench udp-echo`, blocking `send`/`recv`, datagrams of a round's
//! size. What it costs in CPU per datagram (both sides, from `getrusage`) and its round trip: the
//! reference beside which `distributed` and `scale` quote the middleware's cost per datagram.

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

/// `count` round trips of `bytes`-byte datagrams to a `udp-echo` child on 127.0.0.1.
pub fn measure(count: usize, bytes: usize) -> anyhow::Result<Floor> {
    anyhow::ensure!(count > 0 && (1..=65_000).contains(&bytes), "udp floor: count > 0 and 1-65000 bytes");
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.set_read_timeout(Some(PATIENCE))?;
    let port = sock.local_addr()?.port();
    let mut child = Command::new(std::env::current_exe()?)
        .args(["udp-echo", "--port", &port.to_string()])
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

/// The echo side: says hello to 127.0.0.1:`port`, sends back every datagram until an empty one,
/// and prints the CPU seconds and context switches of its echoing after the warm-up.
pub fn echo(port: u16) -> anyhow::Result<()> {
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
