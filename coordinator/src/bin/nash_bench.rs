//! `nash_bench`: prints how fast runs go. Numbers, not assertions; use a release build.
//!
//! `nash_bench in-process`: RK4 steps per second of the in-process simulator for the paper's
//! eight cases and for generated ring games of N = 5, 10, 20, 50 players (median of repeats).
//!
//! `nash_bench distributed`: lockstep rounds per second of distributed runs of the five-player
//! cases (coordinator + five `nash_agent` processes, shortened to `--horizon`), beside the median
//! round trip of a ping-pong between two of our nodes measured in the same run, and their ratio;
//! the peak RSS of every process; and, per round, the CPU time of all processes, their context
//! switches and the UDP datagrams sent (from /proc). `--qos both` compares the round traffic
//! best effort (what runs use) and reliable, case by case.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use nash_agent::scenario::Scenario;
use nash_agent::Game;
use nash_coordinator::in_process;

#[derive(Debug, Parser)]
#[command(name = "nash_bench", about = "Benchmarks of the Nash equilibrium seeking runs")]
struct Cli {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, Subcommand)]
enum What {
    /// Distributed rounds per second, and a ping-pong round trip between two nodes.
    Distributed {
        #[arg(long, default_value = "launch_scripts/scenarios")]
        scenarios: PathBuf,
        /// Simulated seconds per case (4000 rounds per second of horizon with RK4 at 1 ms).
        #[arg(long, default_value_t = 2.0)]
        horizon: f64,
        /// DDS domain for the benchmark processes.
        #[arg(long, default_value_t = 90)]
        domain_id: u16,
        /// Ping-pong round trips to time (after 200 of warm-up).
        #[arg(long, default_value_t = 2000)]
        pings: usize,
        /// The round traffic's QoS: best-effort (what runs use), reliable, or both (each case
        /// with each, alternating, so that they are compared in the same minutes).
        #[arg(long, default_value = "best-effort", value_parser = ["best-effort", "reliable", "both"])]
        qos: String,
    },
    /// The echo side of the ping-pong (started by `distributed`).
    #[command(hide = true)]
    Pong {
        #[arg(long)]
        domain_id: u16,
    },
    /// In-process steps per second.
    InProcess {
        /// Directory of the paper's scenarios.
        #[arg(long, default_value = "launch_scripts/scenarios")]
        scenarios: PathBuf,
        /// Repeats per case (the median is printed).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.what {
        What::InProcess { scenarios, repeats } => in_process_bench(&scenarios, repeats.max(1)),
        What::Distributed { scenarios, horizon, domain_id, pings, qos } => distributed_bench(&scenarios, horizon, domain_id, pings, &qos),
        What::Pong { domain_id } => pong(domain_id),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("nash_bench: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Counts heap allocations, to show that the step loop makes none.
struct CountingAllocator;

static ALLOCATIONS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl std::alloc::GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        std::alloc::System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        std::alloc::System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        std::alloc::System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// CPU time of the calling thread [s] (CLOCK_THREAD_CPUTIME_ID, to the nanosecond): what a run
/// costs on one core, whatever else the machine runs.
fn thread_cpu_seconds() -> Option<f64> {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec into the pointer it is given.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    (rc == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
}

/// What [`measure`] found for one case.
struct InProcessFigures {
    /// Median steps per second of wall time, and of the thread's CPU time.
    wall: f64,
    cpu: Option<f64>,
    /// Heap allocations per step inside the step loop: counted between the loop's first and
    /// last progress call (one per simulated second), so set-up and the summary are left out.
    allocations_per_step: Option<f64>,
}

/// Medians over `repeats` runs, and the allocations per step of the loop.
fn measure(s: &Scenario, repeats: usize) -> anyhow::Result<InProcessFigures> {
    use std::sync::atomic::Ordering::Relaxed;
    let game = Game { players: s.players, dim: s.dim, costs: &s.costs };
    let ne = game.solve_nash(&s.initial_action)?;
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    let mut allocations_per_step = None;
    for _ in 0..repeats {
        // (t, allocations so far) at the first and the last progress call.
        let mut marks: Vec<(f64, u64)> = Vec::with_capacity(2);
        let c0 = thread_cpu_seconds();
        let done = in_process::run(s, ne.x.clone(), |t, _| {
            let mark = (t, ALLOCATIONS.load(Relaxed));
            if marks.len() < 2 {
                marks.push(mark);
            } else {
                marks[1] = mark;
            }
        });
        let c1 = thread_cpu_seconds();
        if let Some(f) = done.failure {
            anyhow::bail!("{}: {f}", s.name);
        }
        wall.push(s.integration.steps as f64 / done.wall_seconds);
        cpu.extend(c0.zip(c1).map(|(a, b)| s.integration.steps as f64 / (b - a).max(1e-9)));
        if let [(t0, a0), (t1, a1)] = marks[..] {
            allocations_per_step = Some((a1 - a0) as f64 / ((t1 - t0) / s.integration.dt).round());
        }
    }
    Ok(InProcessFigures { wall: median(wall), cpu: (!cpu.is_empty()).then(|| median(cpu)), allocations_per_step })
}

fn in_process_bench(dir: &std::path::Path, repeats: usize) -> anyhow::Result<()> {
    println!("in-process RK4 steps per second on one core (median of {repeats}; by wall time, and by the thread's CPU time, which other load disturbs less)");
    println!("{:<22} {:>8} {:>10} {:>14} {:>14} {:>12}", "case", "players", "steps", "steps/s wall", "steps/s CPU", "allocs/step");
    let row = |s: &Scenario, f: &InProcessFigures| {
        let cpu = f.cpu.map_or("-".to_string(), |c| format!("{c:.0}"));
        let allocations = f.allocations_per_step.map_or("-".to_string(), |a| format!("{a}"));
        format!("{:<22} {:>8} {:>10} {:>14.0} {:>14} {:>12}", s.name, s.players, s.integration.steps, f.wall, cpu, allocations)
    };
    let mut names: Vec<_> = std::fs::read_dir(dir)?.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "yaml")).collect();
    names.sort();
    for p in names {
        let s = Scenario::load(&p)?;
        println!("{}", row(&s, &measure(&s, repeats)?));
    }
    let mut base = None;
    for n in [5, 10, 20, 50] {
        let s = Scenario::from_yaml(&nash_coordinator::generated::ring_game(n, 2.0), &format!("ring{n}"))?;
        let f = measure(&s, repeats)?;
        let rate = f.cpu.unwrap_or(f.wall);
        let b = *base.get_or_insert(rate);
        println!("{}   cost per step × {:.1} vs N = 5", row(&s, &f), b / rate);
    }
    Ok(())
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let p = std::env::current_exe()?.with_file_name(name);
    anyhow::ensure!(p.exists(), "{} is not built (cargo build --release --bins)", p.display());
    Ok(p)
}

/// Peak resident memory (VmHWM) of a live process in kB, from /proc.
fn peak_rss_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()
}

/// CPU time (user + system) [s] and context switches (voluntary + involuntary) of a live
/// process, summed over its threads, from /proc.
fn cpu_and_switches(pid: u32) -> Option<(f64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = 100.0; // USER_HZ on Linux
    let cpu = (f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / ticks;
    let mut switches = 0;
    for t in std::fs::read_dir(format!("/proc/{pid}/task")).ok()? {
        let st = std::fs::read_to_string(t.ok()?.path().join("status")).unwrap_or_default();
        for l in st.lines().filter(|l| l.contains("ctxt_switches:")) {
            switches += l.split_whitespace().nth(1).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
        }
    }
    Some((cpu, switches))
}

/// UDP datagrams sent by this host so far (/proc/net/snmp, `Udp: OutDatagrams`).
fn udp_out_datagrams() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/net/snmp").ok()?;
    let mut lines = s.lines().filter(|l| l.starts_with("Udp:"));
    let (head, vals) = (lines.next()?, lines.next()?);
    let k = head.split_whitespace().position(|h| h == "OutDatagrams")?;
    vals.split_whitespace().nth(k)?.parse().ok()
}

/// What one distributed run measured.
struct RunFigures {
    summary: serde_json::Value,
    /// Peak RSS [kB]: the coordinator, then each player.
    rss: Vec<u64>,
    /// CPU seconds and context switches of all processes, and UDP datagrams sent, during the run
    /// (read every 20 ms until each exits, so up to 20 ms of each process's end is missed).
    cpu: f64,
    switches: u64,
    datagrams: u64,
}

/// One distributed run of `scenario` with the round QoS `qos`; returns its summary and the peak
/// RSS of every process (read from /proc every 20 ms while they run: VmHWM only grows).
fn distributed_run(scenario: &std::path::Path, players: usize, domain: u16, out: &std::path::Path, qos: nash_msgs::RoundReliability) -> anyhow::Result<RunFigures> {
    use std::process::{Command, Stdio};
    let mut coord = Command::new(sibling("nash_coordinator")?)
        .args(["--scenario", scenario.to_str().unwrap(), "--out", out.to_str().unwrap(), "--domain-id", &domain.to_string(), "--quiet", "--no-plots"])
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("NASH_ROUND_QOS", qos.env_value())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    let mut agents = Vec::new();
    for p in 1..=players {
        agents.push(
            Command::new(sibling("nash_agent")?)
                .args(["--scenario", scenario.to_str().unwrap(), "--player", &p.to_string(), "--domain-id", &domain.to_string()])
                .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
                .env("NASH_ROUND_QOS", qos.env_value())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()?,
        );
    }
    let pids: Vec<u32> = std::iter::once(coord.id()).chain(agents.iter().map(|a| a.id())).collect();
    let mut rss = vec![0u64; pids.len()];
    let mut usage = vec![(0.0, 0u64); pids.len()];
    let udp0 = udp_out_datagrams().unwrap_or(0);
    let st = loop {
        for (k, &pid) in pids.iter().enumerate() {
            if let Some(v) = peak_rss_kb(pid) {
                rss[k] = rss[k].max(v);
            }
            if let Some(u) = cpu_and_switches(pid) {
                usage[k] = u;
            }
        }
        if let Some(st) = coord.try_wait()? {
            break st;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    for mut a in agents {
        let _ = a.wait();
    }
    let datagrams = udp_out_datagrams().unwrap_or(0).saturating_sub(udp0);
    anyhow::ensure!(st.success(), "the distributed run of {} failed", scenario.display());
    Ok(RunFigures {
        summary: serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?,
        rss,
        cpu: usage.iter().map(|u| u.0).sum(),
        switches: usage.iter().map(|u| u.1).sum(),
        datagrams,
    })
}

fn distributed_bench(dir: &std::path::Path, horizon: f64, domain: u16, pings: usize, qos: &str) -> anyhow::Result<()> {
    use nash_msgs::RoundReliability::{BestEffort, Reliable};
    let tmp = std::env::temp_dir().join(format!("nash-bench-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let kinds = match qos {
        "reliable" => vec![Reliable],
        "both" => vec![BestEffort, Reliable],
        _ => vec![BestEffort],
    };
    // The floor under one round: a ping-pong between two of our nodes, in this same run, with
    // the same QoS as the rounds it is compared with.
    let mut rtt = Vec::new();
    for &k in &kinds {
        let r = ping_pong(domain, pings, k)?;
        println!("ping-pong between two nodes ({}, loopback, {pings} round trips): median {:.1} µs, p10 {:.1} µs, p90 {:.1} µs", k.env_value(), r.0, r.1, r.2);
        rtt.push(r.0);
    }
    println!("distributed lockstep, 5 players, horizon {horizon} s; peak RSS of the coordinator and of the largest player");
    println!("and, per round, the CPU time of all six processes, their context switches and the UDP datagrams sent (start-up included)");
    println!(
        "{:<20} {:>11} {:>7} {:>9} {:>8} {:>9} {:>7} {:>7} {:>9} {:>10} {:>9} {:>9} {:>9}",
        "case", "qos", "rounds", "rounds/s", "steps/s", "µs/round", "× RTT", "resent", "coord MB", "player MB", "CPU µs/r", "switch/r", "UDP/r"
    );
    let mut names: Vec<_> = std::fs::read_dir(dir)?.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "yaml")).collect();
    names.sort();
    let mut rates = vec![Vec::new(); kinds.len()];
    let mut rss_players = Vec::new();
    for p in names {
        let text = std::fs::read_to_string(&p)?;
        let short: String =
            text.lines().map(|l| if l.trim_start().starts_with("horizon:") { format!("  horizon: {horizon}") } else { l.to_string() }).collect::<Vec<_>>().join("\n") + "\n";
        let s = Scenario::from_yaml(&short, &p.display().to_string())?;
        let file = tmp.join(p.file_name().unwrap());
        std::fs::write(&file, &short)?;
        for (q, &k) in kinds.iter().enumerate() {
            let f = distributed_run(&file, s.players, domain, &tmp.join(&s.name), k)?;
            let sum = &f.summary;
            let rps = sum["rounds_per_second"].as_f64().unwrap_or(f64::NAN);
            let sps = sum["steps_per_second"].as_f64().unwrap_or(f64::NAN);
            let us = 1e6 / rps;
            rates[q].push(rps);
            let player_mb = f.rss[1..].iter().copied().max().unwrap_or(0) as f64 / 1024.0;
            rss_players.push(player_mb);
            let rounds = sum["rounds"].as_f64().unwrap_or(f64::NAN);
            println!(
                "{:<20} {:>11} {:>7} {:>9.0} {:>8.0} {:>9.1} {:>7.1} {:>7} {:>9.1} {:>10.1} {:>9.0} {:>9.1} {:>9.1}",
                s.name,
                k.env_value(),
                sum["rounds"],
                rps,
                sps,
                us,
                us / rtt[q],
                sum["retransmissions"],
                f.rss[0] as f64 / 1024.0,
                player_mb,
                f.cpu * 1e6 / rounds,
                f.switches as f64 / rounds,
                f.datagrams as f64 / rounds
            );
        }
    }
    for (q, &k) in kinds.iter().enumerate() {
        let m = median(rates[q].clone());
        println!("median over the cases, {}: {m:.0} rounds/s ({:.1} µs per round = {:.1} × the ping-pong RTT)", k.env_value(), 1e6 / m, 1e6 / m / rtt[q]);
    }
    println!("peak RSS of a player: median {:.1} MB, max {:.1} MB", median(rss_players.clone()), rss_players.iter().copied().fold(0.0, f64::max));
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(())
}

fn bench_names(domain: u16) -> anyhow::Result<(nash_msgs::ros2_client::Context, nash_msgs::Names)> {
    let ctx = nash_msgs::context(domain, &nash_msgs::Network::Loopback).map_err(anyhow::Error::msg)?;
    Ok((ctx, nash_msgs::Names::new("/nash_bench").map_err(anyhow::Error::msg)?))
}

/// Median, p10 and p90 round trip in µs of `count` pings (Estimates messages of the five-player
/// size) to a `pong` child process.
fn ping_pong(domain: u16, count: usize, qos: nash_msgs::RoundReliability) -> anyhow::Result<(f64, f64, f64)> {
    use futures::StreamExt;
    use nash_msgs::Estimates;
    nash_msgs::set_round_reliability(qos);
    let mut child = std::process::Command::new(std::env::current_exe()?)
        .args(["pong", "--domain-id", &domain.to_string()])
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("NASH_ROUND_QOS", qos.env_value())
        .spawn()?;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let r = rt.block_on(async {
        let (ctx, names) = bench_names(domain)?;
        let mut node = nash_msgs::new_node(&ctx, "/nash_bench", "ping").map_err(anyhow::Error::msg)?;
        let ping = nash_msgs::publisher::<Estimates>(&mut node, &names.estimates(1)?, Estimates::type_name(), nash_msgs::Traffic::Round).map_err(anyhow::Error::msg)?;
        let pong = nash_msgs::subscription::<Estimates>(&mut node, &names.estimates(2)?, Estimates::type_name(), nash_msgs::Traffic::Round).map_err(anyhow::Error::msg)?;
        let mut stream = pong.async_stream().boxed();
        let warm = 200;
        let mut rtts = Vec::with_capacity(count);
        let mut k: u64 = 0;
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while rtts.len() < count {
            anyhow::ensure!(std::time::Instant::now() < deadline, "ping-pong did not finish within 60 s");
            let msg = Estimates { run_id: "bench".into(), player: 1, step: k, stage: 0, action: vec![0.5; 2], estimates: vec![0.25; 10] };
            let t0 = std::time::Instant::now();
            let _ = ping.publish(msg);
            // Wait for the echo of k (at start-up, until the endpoints match, resend every 20 ms).
            loop {
                match tokio::time::timeout(std::time::Duration::from_millis(20), stream.next()).await {
                    Ok(Some(Ok((m, _)))) if m.step == k => break,
                    Ok(Some(_)) => continue,
                    Ok(None) => anyhow::bail!("pong stream ended"),
                    Err(_) => {
                        let _ = ping.publish(Estimates { run_id: "bench".into(), player: 1, step: k, stage: 0, action: vec![0.5; 2], estimates: vec![0.25; 10] });
                    }
                }
            }
            let dt = t0.elapsed().as_secs_f64() * 1e6;
            if k >= warm {
                rtts.push(dt);
            }
            k += 1;
        }
        let _ = ping.publish(Estimates { run_id: "bench".into(), player: 1, step: u64::MAX, stage: 0, action: vec![], estimates: vec![] });
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        rtts.sort_by(|a, b| a.total_cmp(b));
        let q = |f: f64| rtts[((rtts.len() - 1) as f64 * f) as usize];
        Ok((q(0.5), q(0.1), q(0.9)))
    });
    let _ = child.kill();
    let _ = child.wait();
    r
}

/// Echoes every ping back until the stop message (step = u64::MAX) or 120 s.
fn pong(domain: u16) -> anyhow::Result<()> {
    use futures::StreamExt;
    use nash_msgs::Estimates;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let (ctx, names) = bench_names(domain)?;
        let mut node = nash_msgs::new_node(&ctx, "/nash_bench", "pong").map_err(anyhow::Error::msg)?;
        let sub = nash_msgs::subscription::<Estimates>(&mut node, &names.estimates(1)?, Estimates::type_name(), nash_msgs::Traffic::Round).map_err(anyhow::Error::msg)?;
        let echo = nash_msgs::publisher::<Estimates>(&mut node, &names.estimates(2)?, Estimates::type_name(), nash_msgs::Traffic::Round).map_err(anyhow::Error::msg)?;
        let mut stream = sub.async_stream().boxed();
        let end = tokio::time::sleep(std::time::Duration::from_secs(120));
        tokio::pin!(end);
        loop {
            tokio::select! {
                _ = &mut end => break,
                m = stream.next() => match m {
                    Some(Ok((m, _))) if m.step == u64::MAX => break,
                    Some(Ok((mut m, _))) => { m.player = 2; let _ = echo.publish(m); }
                    Some(Err(_)) => continue,
                    None => break,
                }
            }
        }
        Ok(())
    })
}
