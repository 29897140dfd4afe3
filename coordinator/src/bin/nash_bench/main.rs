//! `nash_bench`: prints how fast runs go. Numbers, not assertions; use a release build.
//!
//! `nash_bench in-process`: RK4 steps per second of the in-process simulator for the paper's
//! eight cases and for generated ring games of N = 5, 10, 20, 50 players (median of repeats).
//!
//! `nash_bench distributed`: lockstep rounds per second of distributed runs of the five-player
//! cases (coordinator + five `nash_agent` processes, shortened to `--horizon`), beside the median
//! round trip of a ping-pong between two of our nodes measured in the same run, and their ratio;
//! the peak RSS of every process; and, per round, the CPU time of all processes, their context
//! switches (from `wait4`) and the UDP datagrams sent (from /proc). `--qos both` compares the round traffic
//! best effort (what runs use) and reliable, case by case.
//!
//! `nash_bench scale`: the same for the generated ring game of N = 5, 10, 20, 50 players, one
//! `nash_agent` process per player and ten per process: rounds per second and their ratio to
//! N = 5, start-up until every player joined, peak RSS per process and in all, CPU per round of
//! the coordinator and of the players, UDP datagrams per round, the in-process µs per round (the
//! arithmetic alone), and whether each run equals the in-process run bit for bit. Run it under
//! `unshare -n` (a namespace with only loopback, no multicast flag) for clean UDP counts.
//!
//! `nash_bench realtime`: real-time runs of real processes at player rates, under packet loss
//! and delay with jitter, and through a kill and restart (module `realtime`).

mod realtime;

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
    /// Distributed rounds per second of the generated ring game for N players, one process per
    /// player and several per process; start-up, memory, CPU split, datagrams, bit-equality.
    Scale {
        /// Player counts N.
        #[arg(long, value_delimiter = ',', default_value = "5,10,20,50")]
        players: Vec<usize>,
        /// Players per `nash_agent` process (1: one process each, the default of a run).
        #[arg(long, value_delimiter = ',', default_value = "1,10")]
        per_process: Vec<usize>,
        /// Rounds × N per run: each run has about this / N rounds (at least 400), so that every
        /// N takes a similar wall time.
        #[arg(long, default_value_t = 40000)]
        round_budget: usize,
        /// DDS domain for the benchmark processes.
        #[arg(long, default_value_t = 92)]
        domain_id: u16,
    },
    /// Real-time runs of real processes (`--mode realtime`), each in a network namespace of its
    /// own: player rates against lockstep, a map of packet loss × delay, a kill and restart.
    /// Needs root. Prints tables; `--figures DIR` also draws them.
    Realtime {
        #[arg(long, default_value = "launch_scripts/scenarios")]
        scenarios: PathBuf,
        /// Cases of the rate sweep.
        #[arg(long, value_delimiter = ',', default_value = "example1_rise,example1_pi,example2_rise,example2_pi")]
        cases: Vec<String>,
        /// Player rates [Hz].
        #[arg(long, value_delimiter = ',', default_value = "1000,500,200,100")]
        rates: Vec<f64>,
        /// Simulated (and wall) seconds per run; the restart runs at least 14 s.
        #[arg(long, default_value_t = 10.0)]
        horizon: f64,
        /// The case of the fault map and the restart.
        #[arg(long, default_value = "example1_rise")]
        fault_case: String,
        /// Packet loss probabilities of the fault map (each datagram).
        #[arg(long, value_delimiter = ',', default_value = "0,0.01,0.05,0.2")]
        losses: Vec<f64>,
        /// One-way delays of the fault map, DELAY:JITTER in ms (uniform in DELAY ± JITTER).
        #[arg(long, value_delimiter = ',', default_value = "0:0,1:0.5,5:2.5")]
        delays: Vec<String>,
        /// Which parts: rates, faults, restart, all.
        #[arg(long, value_delimiter = ',', default_value = "all")]
        parts: Vec<String>,
        /// Where to draw the figures (PNG and SVG).
        #[arg(long)]
        figures: Option<PathBuf>,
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
        What::Distributed { scenarios, horizon, domain_id, pings, qos } => {
            distributed_bench(&scenarios, horizon, domain_id, pings, &qos)
        }
        What::Scale { players, per_process, round_budget, domain_id } => {
            scale_bench(&players, &per_process, round_budget, domain_id)
        }
        What::Realtime { scenarios, cases, rates, horizon, fault_case, losses, delays, parts, figures } => {
            realtime_study(scenarios, cases, rates, horizon, fault_case, losses, delays, parts, figures)
        }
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

#[allow(clippy::too_many_arguments)] // one per command-line option
fn realtime_study(
    scenarios: PathBuf,
    cases: Vec<String>,
    rates: Vec<f64>,
    horizon: f64,
    fault_case: String,
    losses: Vec<f64>,
    delays: Vec<String>,
    parts: Vec<String>,
    figures: Option<PathBuf>,
) -> anyhow::Result<()> {
    use clap::CommandFactory;
    let bad = |m: &str| Cli::command().error(clap::error::ErrorKind::ValueValidation, m).exit();
    if rates.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
        bad("--rates: player rates are positive numbers of Hz");
    }
    if !(horizon.is_finite() && horizon >= 1.0) {
        bad("--horizon: at least 1 s");
    }
    if losses.iter().any(|p| !(0.0..1.0).contains(p)) {
        bad("--losses: probabilities in [0, 1)");
    }
    if let Some(p) = parts.iter().find(|p| !["rates", "faults", "restart", "all"].contains(&p.as_str())) {
        bad(&format!("--parts: `{p}` is not one of rates, faults, restart, all"));
    }
    let mut pairs = Vec::new();
    for d in &delays {
        let parsed = d.split_once(':').and_then(|(a, b)| Some((a.parse::<f64>().ok()?, b.parse::<f64>().ok()?)));
        match parsed {
            Some((a, b)) if a >= 0.0 && b >= 0.0 && a <= 10_000.0 && b <= 10_000.0 => pairs.push((a, b)),
            _ => bad(&format!("--delays: `{d}` is not DELAY:JITTER in ms (for example 5:2.5)")),
        }
    }
    realtime::study(&realtime::Study {
        scenarios,
        cases,
        rates,
        horizon,
        fault_case,
        losses,
        delays: pairs,
        parts,
        figures,
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Counts heap allocations, to show that the step loop makes none.
#[global_allocator]
static GLOBAL: nash_coordinator::allocations::CountingAllocator = nash_coordinator::allocations::CountingAllocator;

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
    let game = Game { players: s.players, dim: s.dim, costs: &s.costs };
    let ne = game.solve_nash(&s.initial_action)?;
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    let mut allocations_per_step = None;
    for _ in 0..repeats {
        // (t, allocations so far) at the first and the last progress call.
        let mut marks: Vec<(f64, u64)> = Vec::with_capacity(2);
        let c0 = thread_cpu_seconds();
        let done = in_process::run(s, ne.x.clone(), |t, _| {
            let mark = (t, nash_coordinator::allocations::allocations());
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
    println!(
        "{:<22} {:>8} {:>10} {:>14} {:>14} {:>12}",
        "case", "players", "steps", "steps/s wall", "steps/s CPU", "allocs/step"
    );
    let row = |s: &Scenario, f: &InProcessFigures| {
        let cpu = f.cpu.map_or("-".to_string(), |c| format!("{c:.0}"));
        let allocations = f.allocations_per_step.map_or("-".to_string(), |a| format!("{a}"));
        format!(
            "{:<22} {:>8} {:>10} {:>14.0} {:>14} {:>12}",
            s.name, s.players, s.integration.steps, f.wall, cpu, allocations
        )
    };
    let mut names: Vec<_> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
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

/// CPU time (user + system) [s] of a live process, all its threads, from /proc (10 ms ticks).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let f: Vec<&str> = stat[stat.rfind(')')? + 2..].split_whitespace().collect();
    let ticks = 100.0; // USER_HZ on Linux
    Some((f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / ticks)
}

/// UDP datagrams sent in this network namespace so far (/proc/net/snmp, `Udp: OutDatagrams`).
fn udp_out_datagrams() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/net/snmp").ok()?;
    let mut lines = s.lines().filter(|l| l.starts_with("Udp:"));
    let (head, vals) = (lines.next()?, lines.next()?);
    let k = head.split_whitespace().position(|h| h == "OutDatagrams")?;
    vals.split_whitespace().nth(k)?.parse().ok()
}

/// Does this process share the network namespace of PID 1 (the host's, usually)? Then the UDP
/// counts include every other process of the host.
fn in_host_network_namespace() -> bool {
    let ns = |p: &str| std::fs::read_link(format!("/proc/{p}/ns/net")).ok();
    ns("self").is_some() && ns("self") == ns("1")
}

/// What one process used over its whole life, from `wait4` when it was reaped.
#[derive(Debug, Clone, Copy, Default)]
struct ProcessUsage {
    /// Peak resident memory [kB] (ru_maxrss).
    peak_rss_kb: u64,
    /// CPU time, user + system, all threads [s].
    cpu: f64,
    /// Context switches, voluntary + involuntary.
    switches: u64,
    /// CPU time [s] from the moment the coordinator said every player was present (/proc).
    cpu_running: f64,
}

/// Waits for child `pid` without blocking: its exit code and usage once it has exited.
fn reap(pid: u32) -> Option<(i32, ProcessUsage)> {
    let mut status = 0;
    // SAFETY: wait4 writes only into the two out-parameters, which live on this stack frame.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid as i32, &mut status, libc::WNOHANG, &mut ru) };
    if r != pid as i32 {
        return None;
    }
    let code = if libc::WIFEXITED(status) { libc::WEXITSTATUS(status) } else { 128 + libc::WTERMSIG(status) };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    let usage = ProcessUsage {
        peak_rss_kb: ru.ru_maxrss as u64,
        cpu: secs(ru.ru_utime) + secs(ru.ru_stime),
        switches: (ru.ru_nvcsw + ru.ru_nivcsw) as u64,
        cpu_running: 0.0,
    };
    Some((code, usage))
}

/// What one distributed run measured.
struct RunFigures {
    summary: serde_json::Value,
    /// Per process, the coordinator first, then each `nash_agent` process.
    usage: Vec<ProcessUsage>,
    /// UDP datagrams sent during the whole run, and from the moment every player was present.
    datagrams: u64,
    datagrams_running: u64,
    /// From the spawn of the processes to the coordinator's "waiting for N players" (it has
    /// solved for x* and built its node), and to its "all N players present" (every player
    /// discovered it and joined) [s].
    ready_seconds: f64,
    joined_seconds: f64,
}

impl RunFigures {
    fn cpu(&self) -> f64 {
        self.usage.iter().map(|u| u.cpu).sum()
    }

    fn switches(&self) -> u64 {
        self.usage.iter().map(|u| u.switches).sum()
    }
}

/// Kills (by pid) whatever child of one run is still alive when the run is abandoned; a child
/// leaves the list when it is reaped, so no pid that may have been reused is ever signalled.
struct Children(Vec<Option<u32>>);

impl Drop for Children {
    fn drop(&mut self) {
        for pid in self.0.iter().flatten() {
            // SAFETY: plain syscalls on our own children's pids (not yet reaped, so not reused).
            unsafe {
                libc::kill(*pid as i32, libc::SIGKILL);
                libc::waitpid(*pid as i32, std::ptr::null_mut(), 0);
            }
        }
    }
}

/// One distributed run of `scenario`: a coordinator and one `nash_agent` per entry of `agents`
/// (its `--player`: `3`, `1-10`), round QoS `qos`. The coordinator's log is read as it comes: the
/// instants of "waiting for" and "all players present" give the start-up, and at the second the
/// CPU of every process and the UDP count are read, so that the running phase can be told from
/// the start-up. Each process's peak RSS, CPU and context switches come from `wait4`.
fn distributed_run(
    scenario: &std::path::Path,
    agents: &[String],
    domain: u16,
    out: &std::path::Path,
    qos: nash_msgs::RoundReliability,
) -> anyhow::Result<RunFigures> {
    use std::io::BufRead;
    use std::process::{Command, Stdio};
    let env = [
        ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        ("NASH_ROUND_QOS", qos.env_value()),
        ("RUST_LOG", "info,rustdds=error,ros2_client=error"),
    ];
    let started = std::time::Instant::now();
    let udp0 = udp_out_datagrams().unwrap_or(0);
    let mut coord = Command::new(sibling("nash_coordinator")?)
        .args([
            "--scenario",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--domain-id",
            &domain.to_string(),
            "--quiet",
            "--no-plots",
        ])
        .envs(env)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let mut children = Children(vec![Some(coord.id())]);
    for p in agents {
        let a = Command::new(sibling("nash_agent")?)
            .args(["--scenario", scenario.to_str().unwrap(), "--player", p, "--domain-id", &domain.to_string()])
            .envs(env)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?;
        children.0.push(Some(a.id()));
    }
    let pids: Vec<u32> = children.0.iter().flatten().copied().collect();
    let log = coord.stderr.take().expect("piped");
    let watched = pids.clone();
    // (seconds to ready, seconds to joined, CPU of each process and UDP count at joined)
    let reader = std::thread::spawn(move || {
        let (mut ready, mut at_join) = (None, None);
        let mut tail = Vec::new();
        for line in std::io::BufReader::new(log).lines().map_while(Result::ok) {
            if ready.is_none() && line.contains("waiting for") {
                ready = Some(started.elapsed().as_secs_f64());
            }
            if at_join.is_none() && line.contains("players present; running") {
                let t = started.elapsed().as_secs_f64();
                let cpu: Vec<f64> = watched.iter().map(|&p| cpu_seconds(p).unwrap_or(0.0)).collect();
                at_join = Some((t, cpu, udp_out_datagrams().unwrap_or(0)));
            }
            tail.push(line);
            if tail.len() > 20 {
                tail.remove(0);
            }
        }
        (ready, at_join, tail)
    });
    let mut usage = vec![None; pids.len()];
    let mut coordinator_done: Option<std::time::Instant> = None;
    while usage.iter().any(|u| u.is_none()) {
        for (k, &pid) in pids.iter().enumerate() {
            if usage[k].is_none() {
                usage[k] = reap(pid);
                if usage[k].is_some() {
                    children.0[k] = None;
                }
            }
        }
        if usage[0].is_some() {
            let since = *coordinator_done.get_or_insert_with(std::time::Instant::now);
            anyhow::ensure!(
                since.elapsed() < std::time::Duration::from_secs(30),
                "players still running 30 s after the coordinator of {} ended",
                scenario.display()
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let datagrams_end = udp_out_datagrams().unwrap_or(0);
    let (ready, at_join, tail) = reader.join().expect("log reader");
    let (code, _) = usage[0].expect("reaped");
    anyhow::ensure!(
        code == 0,
        "the distributed run of {} failed (exit {code}); the coordinator's last lines:\n{}",
        scenario.display(),
        tail.join("\n")
    );
    let failed: Vec<_> =
        usage.iter().skip(1).zip(agents).filter(|(u, _)| u.is_some_and(|u| u.0 != 0)).map(|(_, a)| a.clone()).collect();
    anyhow::ensure!(
        failed.is_empty(),
        "the nash_agent of players {failed:?} failed in the run of {}",
        scenario.display()
    );
    let (joined, cpu_at_join, udp_at_join) =
        at_join.ok_or_else(|| anyhow::anyhow!("the coordinator never said that all players were present"))?;
    let usage = usage
        .iter()
        .zip(&cpu_at_join)
        .map(|(u, &c)| ProcessUsage { cpu_running: (u.unwrap().1.cpu - c).max(0.0), ..u.unwrap().1 })
        .collect();
    Ok(RunFigures {
        summary: serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?,
        usage,
        datagrams: datagrams_end.saturating_sub(udp0),
        datagrams_running: datagrams_end.saturating_sub(udp_at_join),
        ready_seconds: ready.unwrap_or(f64::NAN),
        joined_seconds: joined,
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
    println!(
        "distributed lockstep, 5 players, horizon {horizon} s; peak RSS of the coordinator and of the largest player"
    );
    println!("and, per round, the CPU time of all six processes, their context switches and the UDP datagrams sent (start-up included)");
    println!(
        "{:<20} {:>11} {:>7} {:>9} {:>8} {:>9} {:>7} {:>7} {:>9} {:>10} {:>9} {:>9} {:>9}",
        "case",
        "qos",
        "rounds",
        "rounds/s",
        "steps/s",
        "µs/round",
        "× RTT",
        "resent",
        "coord MB",
        "player MB",
        "CPU µs/r",
        "switch/r",
        "UDP/r"
    );
    let mut names: Vec<_> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    names.sort();
    let mut rates = vec![Vec::new(); kinds.len()];
    let mut rss_players = Vec::new();
    for p in names {
        let text = std::fs::read_to_string(&p)?;
        let short: String =
            text.lines()
                .map(|l| {
                    if l.trim_start().starts_with("horizon:") {
                        format!("  horizon: {horizon}")
                    } else {
                        l.to_string()
                    }
                })
                .collect::<Vec<_>>()
                .join("\n")
                + "\n";
        let s = Scenario::from_yaml(&short, &p.display().to_string())?;
        let file = tmp.join(p.file_name().unwrap());
        std::fs::write(&file, &short)?;
        for (q, &k) in kinds.iter().enumerate() {
            let agents: Vec<String> = (1..=s.players).map(|p| p.to_string()).collect();
            let f = distributed_run(&file, &agents, domain, &tmp.join(&s.name), k)?;
            let sum = &f.summary;
            let rps = sum["rounds_per_second"].as_f64().unwrap_or(f64::NAN);
            let sps = sum["steps_per_second"].as_f64().unwrap_or(f64::NAN);
            let us = 1e6 / rps;
            rates[q].push(rps);
            let player_mb = f.usage[1..].iter().map(|u| u.peak_rss_kb).max().unwrap_or(0) as f64 / 1024.0;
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
                f.usage[0].peak_rss_kb as f64 / 1024.0,
                player_mb,
                f.cpu() * 1e6 / rounds,
                f.switches() as f64 / rounds,
                f.datagrams as f64 / rounds
            );
        }
    }
    for (q, &k) in kinds.iter().enumerate() {
        let m = median(rates[q].clone());
        println!(
            "median over the cases, {}: {m:.0} rounds/s ({:.1} µs per round = {:.1} × the ping-pong RTT)",
            k.env_value(),
            1e6 / m,
            1e6 / m / rtt[q]
        );
    }
    println!(
        "peak RSS of a player: median {:.1} MB, max {:.1} MB",
        median(rss_players.clone()),
        rss_players.iter().copied().fold(0.0, f64::max)
    );
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(())
}

/// `--player` of each `nash_agent` process: N players, `k` to a process.
fn player_groups(n: usize, k: usize) -> Vec<String> {
    (1..=n).step_by(k).map(|a| if k == 1 { a.to_string() } else { format!("{a}-{}", (a + k - 1).min(n)) }).collect()
}

fn scale_bench(ns: &[usize], per_process: &[usize], budget: usize, domain: u16) -> anyhow::Result<()> {
    use clap::CommandFactory;
    let bad = |m: &str| Cli::command().error(clap::error::ErrorKind::ValueValidation, m).exit();
    if ns.is_empty() || ns.iter().any(|&n| n < 3) {
        bad("--players: the ring game needs at least 3 players");
    }
    if per_process.is_empty() || per_process.contains(&0) {
        bad("--per-process: at least 1 player per process");
    }
    let tmp = std::env::temp_dir().join(format!("nash-bench-scale-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    println!("distributed lockstep of the generated ring game (nash_coordinator::generated::ring_game: dim 2, eq16, RISE, RK4 at 1 ms), best effort");
    println!("start-up: from spawning the processes to every player joined (in brackets: to the coordinator waiting, x* solved and its node up)");
    println!("RSS: peak, the coordinator, the largest nash_agent process, all processes; CPU and UDP datagrams per round: from every player joined to the end");
    println!("in-proc: µs per round of the same game in one process, no middleware (the arithmetic: all players and the plant, one core)");
    if in_host_network_namespace() {
        println!("note: this runs in the host's network namespace, so the UDP counts include other processes; `unshare -n` gives a clean count");
    }
    println!(
        "{:>3} {:>4} {:>5} {:>6} {:>8} {:>9} {:>6} {:>12} {:>6} {:>8} {:>8} {:>8} {:>10} {:>11} {:>7} {:>7} {:>8} {:>6}",
        "N",
        "/pr",
        "procs",
        "rounds",
        "rounds/s",
        "µs/round",
        format!("×N={}", ns[0]),
        "start-up s",
        "resent",
        "coord MB",
        "proc MB",
        "total MB",
        "coord µs/r",
        "player µs/r",
        "UDP/r",
        "µs/UDP",
        "in-proc",
        "equal"
    );
    let mut base: Vec<Option<f64>> = vec![None; per_process.len()];
    let mut all_equal = true;
    // What the largest N cost, per hosting: (k, µs/round, coordinator and player CPU µs/round, UDP/round, start-up s, in-process µs/round).
    let mut last = Vec::new();
    for &n in ns {
        let rounds = (budget / n).max(400) / 4 * 4;
        let horizon = rounds as f64 / 4000.0;
        let file = tmp.join(format!("ring{n}.yaml"));
        std::fs::write(&file, nash_coordinator::generated::ring_game(n, horizon))?;
        // The reference, and the arithmetic alone.
        let local = tmp.join(format!("ring{n}_in_process"));
        let st = std::process::Command::new(sibling("nash_coordinator")?)
            .args([
                "--scenario",
                file.to_str().unwrap(),
                "--in-process",
                "--quiet",
                "--no-plots",
                "--out",
                local.to_str().unwrap(),
            ])
            .stdout(std::process::Stdio::null())
            .status()?;
        anyhow::ensure!(st.success(), "the in-process run of ring{n} failed");
        let reference = std::fs::read(local.join("trajectory.csv"))?;
        let inproc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(local.join("summary.json"))?)?;
        let inproc_us = inproc["wall_seconds"].as_f64().unwrap_or(f64::NAN) * 1e6
            / (4.0 * inproc["steps"].as_f64().unwrap_or(f64::NAN));
        last.clear();
        for (q, &k) in per_process.iter().enumerate() {
            let k = k.min(n);
            let groups = player_groups(n, k);
            let out = tmp.join(format!("ring{n}_by{k}"));
            let f = distributed_run(&file, &groups, domain, &out, nash_msgs::RoundReliability::BestEffort)?;
            let equal = std::fs::read(out.join("trajectory.csv"))? == reference;
            all_equal &= equal;
            let rps = f.summary["rounds_per_second"].as_f64().unwrap_or(f64::NAN);
            let r = f.summary["rounds"].as_f64().unwrap_or(f64::NAN);
            let us = 1e6 / rps;
            let b = *base[q].get_or_insert(us);
            let mb = |kb: u64| kb as f64 / 1024.0;
            let coord_cpu = f.usage[0].cpu_running * 1e6 / r;
            let player_cpu: f64 = f.usage[1..].iter().map(|u| u.cpu_running).sum::<f64>() * 1e6 / r;
            let udp = f.datagrams_running as f64 / r;
            println!(
                "{:>3} {:>4} {:>5} {:>6} {:>8.0} {:>9.0} {:>6.2} {:>5.2} ({:>4.2}) {:>6} {:>8.1} {:>8.1} {:>8.0} {:>10.0} {:>11.0} {:>7.1} {:>7.1} {:>8.1} {:>6}",
                n,
                k,
                groups.len() + 1,
                f.summary["rounds"],
                rps,
                us,
                us / b,
                f.joined_seconds,
                f.ready_seconds,
                f.summary["retransmissions"],
                mb(f.usage[0].peak_rss_kb),
                mb(f.usage[1..].iter().map(|u| u.peak_rss_kb).max().unwrap_or(0)),
                mb(f.usage.iter().map(|u| u.peak_rss_kb).sum()),
                coord_cpu,
                player_cpu,
                udp,
                (coord_cpu + player_cpu) / udp,
                inproc_us,
                if equal { "yes" } else { "NO" }
            );
            last.push((k, us, coord_cpu, player_cpu, udp, f.joined_seconds, inproc_us));
        }
    }
    let n = ns[ns.len() - 1];
    println!("where the cost goes at N = {n} (per round, from every player joined to the end):");
    for (k, us, coord, players, udp, startup, inproc) in last {
        let cpu = coord + players;
        println!(
            "  {k} per process: {us:.0} µs of wall time; {cpu:.0} µs of CPU = coordinator {coord:.0} ({:.0} %) + players {players:.0} ({:.0} %); {udp:.0} UDP datagrams, {:.1} µs of CPU each; the arithmetic alone (in process) {inproc:.0} µs ({:.1} % of the CPU); start-up {startup:.1} s",
            100.0 * coord / cpu,
            100.0 * players / cpu,
            cpu / udp,
            100.0 * inproc / cpu
        );
    }
    let _ = std::fs::remove_dir_all(&tmp);
    anyhow::ensure!(all_equal, "a distributed run differed from the in-process run (`NO` above)");
    Ok(())
}

fn bench_names(domain: u16) -> anyhow::Result<(nash_msgs::ros2_client::Context, nash_msgs::Names)> {
    let ctx = nash_ros::dds::context(domain, &nash_ros::dds::Network::Loopback).map_err(anyhow::Error::msg)?;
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
        let mut node = nash_ros::dds::new_node(&ctx, "/nash_bench", "ping").map_err(anyhow::Error::msg)?;
        let ping = nash_ros::dds::publisher::<Estimates>(
            &mut node,
            &names.estimates(1)?,
            Estimates::type_name(),
            nash_msgs::Traffic::Round,
        )
        .map_err(anyhow::Error::msg)?;
        let pong = nash_ros::dds::subscription::<Estimates>(
            &mut node,
            &names.estimates(2)?,
            Estimates::type_name(),
            nash_msgs::Traffic::Round,
        )
        .map_err(anyhow::Error::msg)?;
        let mut stream = pong.async_stream().boxed();
        // Ping k: the size of a five-player round's estimates.
        let ping_message = |step| Estimates {
            run_id: "bench".into(),
            player: 1,
            step,
            stage: 0,
            action: vec![0.5; 2],
            estimates: vec![0.25; 10],
            stamp: 0.0,
        };
        let warm = 200;
        let mut rtts = Vec::with_capacity(count);
        let mut k: u64 = 0;
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while rtts.len() < count {
            anyhow::ensure!(std::time::Instant::now() < deadline, "ping-pong did not finish within 60 s");
            let t0 = std::time::Instant::now();
            let _ = ping.publish(ping_message(k));
            // Wait for the echo of k (at start-up, until the endpoints match, resend every 20 ms).
            loop {
                match tokio::time::timeout(std::time::Duration::from_millis(20), stream.next()).await {
                    Ok(Some(Ok((m, _)))) if m.step == k => break,
                    Ok(Some(_)) => continue,
                    Ok(None) => anyhow::bail!("pong stream ended"),
                    Err(_) => {
                        let _ = ping.publish(ping_message(k));
                    }
                }
            }
            let dt = t0.elapsed().as_secs_f64() * 1e6;
            if k >= warm {
                rtts.push(dt);
            }
            k += 1;
        }
        let _ = ping.publish(Estimates {
            run_id: "bench".into(),
            player: 1,
            step: u64::MAX,
            stage: 0,
            action: vec![],
            estimates: vec![],
            stamp: 0.0,
        });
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
        let mut node = nash_ros::dds::new_node(&ctx, "/nash_bench", "pong").map_err(anyhow::Error::msg)?;
        let sub = nash_ros::dds::subscription::<Estimates>(
            &mut node,
            &names.estimates(1)?,
            Estimates::type_name(),
            nash_msgs::Traffic::Round,
        )
        .map_err(anyhow::Error::msg)?;
        let echo = nash_ros::dds::publisher::<Estimates>(
            &mut node,
            &names.estimates(2)?,
            Estimates::type_name(),
            nash_msgs::Traffic::Round,
        )
        .map_err(anyhow::Error::msg)?;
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
