//! `nash_netem`: delay and jitter for the packets of one NFQUEUE, for kernels without `netem`
//! (this one). Every packet the queue receives is held for a delay drawn uniformly from
//! [delay - jitter, delay + jitter] (clipped at 0; netem's default jitter is uniform in the same
//! way), then accepted; packets whose delays cross are reordered, as with netem. Loss stays with
//! iptables (`-m statistic --mode random --probability P -j DROP`).
//!
//! Used inside a network namespace of our own, for example on its loopback:
//!
//! ```sh
//! nash_netem --delay-ms 5 --jitter-ms 2 --ready /tmp/q0 &
//! while [ ! -e /tmp/q0 ]; do sleep 0.01; done
//! iptables -A INPUT -i lo -j NFQUEUE --queue-num 0
//! ```
//!
//! The packet's verdict is what is delayed: the kernel keeps the packet meanwhile (up to
//! `--max-held` of them; more are accepted at once and counted). It ends on SIGTERM or SIGINT,
//! or when its parent process ends (PR_SET_PDEATHSIG), and prints what it did on stderr; held
//! packets are released first. Needs CAP_NET_ADMIN (root in its namespace).

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::os::fd::RawFd;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nash_tests::Rng;
use nfq::{Queue, Verdict};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

struct Options {
    queue: u16,
    delay: f64,
    jitter: f64,
    seed: u64,
    max_held: usize,
    ready: Option<String>,
}

const USAGE: &str =
    "usage: nash_netem --delay-ms D [--jitter-ms J] [--queue N] [--seed S] [--max-held K] [--ready FILE]
  holds every packet of NFQUEUE N (default 0) for a delay uniform in [D - J, D + J] ms (at least 0),
  then accepts it; FILE is created once the queue is bound (add the iptables rule after that)";

fn parse(args: &[String]) -> Result<Options, String> {
    let mut o = Options { queue: 0, delay: f64::NAN, jitter: 0.0, seed: 1, max_held: 4096, ready: None };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |what: &str| it.next().cloned().ok_or_else(|| format!("{a} needs {what}"));
        let ms = |v: String, name: &str| -> Result<f64, String> {
            match v.parse::<f64>() {
                Ok(x) if x.is_finite() && (0.0..=10_000.0).contains(&x) => Ok(x * 1e-3),
                _ => Err(format!("{name}: `{v}` is not a number of milliseconds in 0..=10000")),
            }
        };
        match a.as_str() {
            "--delay-ms" => o.delay = ms(value("a number of milliseconds")?, "--delay-ms")?,
            "--jitter-ms" => o.jitter = ms(value("a number of milliseconds")?, "--jitter-ms")?,
            "--queue" => {
                let v = value("a queue number")?;
                o.queue = v.parse().map_err(|_| format!("--queue: `{v}` is not a queue number (0-65535)"))?
            }
            "--seed" => {
                let v = value("an integer")?;
                o.seed = v.parse().map_err(|_| format!("--seed: `{v}` is not an unsigned integer"))?
            }
            "--max-held" => {
                let v = value("a count")?;
                o.max_held = v
                    .parse()
                    .ok()
                    .filter(|&k: &usize| k > 0)
                    .ok_or_else(|| format!("--max-held: `{v}` is not a positive count"))?
            }
            "--ready" => o.ready = Some(value("a file name")?),
            "-h" | "--help" => return Err(String::new()),
            other => return Err(format!("unknown argument `{other}`")),
        }
    }
    if o.delay.is_nan() {
        return Err("--delay-ms is required".into());
    }
    Ok(o)
}

/// The sockets this process has open now.
fn open_sockets() -> Vec<RawFd> {
    let fds: Vec<RawFd> = std::fs::read_dir("/proc/self/fd")
        .map(|d| d.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok()).collect())
        .unwrap_or_default();
    fds.into_iter()
        .filter(|f| {
            std::fs::read_link(format!("/proc/self/fd/{f}")).is_ok_and(|l| l.to_string_lossy().starts_with("socket:"))
        })
        .collect()
}

/// Counters printed at the end.
#[derive(Default)]
struct Stats {
    packets: u64,
    released_late_max: f64,
    held_max: usize,
    overflow: u64,
    delay_sum: f64,
}

fn run(o: &Options) -> Result<Stats, String> {
    // nfq does not expose its netlink socket; the one descriptor `open` adds is it (we wait on
    // it with ppoll, so that a packet's release is not late by a poll interval).
    let before = open_sockets();
    let mut q = Queue::open().map_err(|e| format!("cannot open a netfilter queue socket (root?): {e}"))?;
    let new: Vec<RawFd> = open_sockets().into_iter().filter(|f| !before.contains(f)).collect();
    let &[fd] = new.as_slice() else {
        return Err(format!("cannot tell the netfilter queue's socket in /proc/self/fd (new sockets: {new:?})"));
    };
    q.bind(o.queue).map_err(|e| format!("cannot bind NFQUEUE {} (another program has it?): {e}", o.queue))?;
    // The verdict alone is needed: the kernel copies only the packet's metadata to us.
    q.set_copy_range(o.queue, 0).map_err(|e| format!("NFQUEUE {}: copy range: {e}", o.queue))?;
    q.set_queue_max_len(o.queue, (o.max_held as u32).saturating_mul(2))
        .map_err(|e| format!("NFQUEUE {}: queue length: {e}", o.queue))?;
    q.set_nonblocking(true);
    if let Some(r) = &o.ready {
        std::fs::write(r, format!("{}\n", std::process::id())).map_err(|e| format!("--ready {r}: {e}"))?;
    }
    let t0 = Instant::now();
    let mut rng = Rng::new(o.seed);
    let mut due: BinaryHeap<Reverse<(Duration, u64)>> = BinaryHeap::new();
    let mut held = HashMap::new();
    let mut seq = 0u64;
    let mut st = Stats::default();
    loop {
        // Everything the kernel has for us now.
        loop {
            match q.recv() {
                Ok(mut m) => {
                    st.packets += 1;
                    if held.len() >= o.max_held {
                        st.overflow += 1;
                        m.set_verdict(Verdict::Accept);
                        q.verdict(m).map_err(|e| format!("verdict: {e}"))?;
                        continue;
                    }
                    let d = (o.delay + o.jitter * (2.0 * rng.unit() - 1.0)).max(0.0);
                    st.delay_sum += d;
                    due.push(Reverse((t0.elapsed() + Duration::from_secs_f64(d), seq)));
                    held.insert(seq, m);
                    seq += 1;
                    st.held_max = st.held_max.max(held.len());
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => break,
                Err(e) => return Err(format!("receiving from NFQUEUE {}: {e}", o.queue)),
            }
        }
        let stopping = STOP.load(Ordering::Relaxed);
        // Every packet that is due (all of them when stopping).
        let now = t0.elapsed();
        while let Some(&Reverse((at, k))) = due.peek() {
            if at > now && !stopping {
                break;
            }
            due.pop();
            let mut m = held.remove(&k).expect("every scheduled packet is held");
            if at <= now {
                st.released_late_max = st.released_late_max.max((now - at).as_secs_f64());
            }
            m.set_verdict(Verdict::Accept);
            q.verdict(m).map_err(|e| format!("verdict: {e}"))?;
        }
        if stopping {
            return Ok(st);
        }
        let wait = due.peek().map_or(Duration::from_millis(200), |Reverse((at, _))| at.saturating_sub(now));
        let ts =
            libc::timespec { tv_sec: wait.as_secs() as libc::time_t, tv_nsec: wait.subsec_nanos() as libc::c_long };
        let mut p = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd and a valid timespec for the duration of the call.
        let r = unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(format!("waiting for packets: {e}"));
            }
        }
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let o = match parse(&args) {
        Ok(o) => o,
        Err(e) if e.is_empty() => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("nash_netem: error: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    // SAFETY: installing async-signal-safe handlers (one atomic store) and asking for SIGTERM
    // when the parent ends; no pointers outlive the calls.
    unsafe {
        let h = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::signal(libc::SIGTERM, h);
        libc::signal(libc::SIGINT, h);
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
    match run(&o) {
        Ok(st) => {
            eprintln!(
                "nash_netem: queue {}: {} packets, mean delay {:.3} ms (asked {:.3} ± {:.3}), released at most {:.3} ms late, at most {} held, {} over --max-held accepted at once",
                o.queue,
                st.packets,
                if st.packets > st.overflow { st.delay_sum / (st.packets - st.overflow) as f64 * 1e3 } else { 0.0 },
                o.delay * 1e3,
                o.jitter * 1e3,
                st.released_late_max * 1e3,
                st.held_max,
                st.overflow
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("nash_netem: error: {e}");
            ExitCode::FAILURE
        }
    }
}
