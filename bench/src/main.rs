//! `nash_bench`: prints how fast runs go. Numbers, not assertions; use a release build.
//!
//! `nash_bench in-process`: RK4 steps per second of the in-process simulator for the paper's
//! eight cases and for generated ring games of N = 5, 10, 20, 50 players (median of repeats).
//!
//! `nash_bench distributed`: lockstep rounds per second of distributed runs of the five-player
//! cases (coordinator + five `nash_agent` processes, shortened to `--horizon`), beside the median
//! round trip of a ping-pong between two of our nodes measured in the same run, and their ratio;
//! the peak RSS of every process; and, per round, the CPU time of all processes, their context
//! switches (from `wait4`) and the UDP datagrams sent (from /proc); the CPU per datagram beside
//! the raw UDP floor (two plain sockets, `udp_floor`) measured before and after the cases. `--qos both` compares the round traffic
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
//!
//! The processes are started as the integration tests start them (`nash_harness`); what is
//! measured of them is here: `measured` (one distributed run: `wait4`, /proc), `ping_pong`.

mod distributed;
mod in_process;
mod inputs;
mod measured;
mod ping_pong;
mod realtime;
mod scale;
mod udp_floor;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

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
        /// Also run each case secured (DDS Security, a keystore made by launch_scripts/keystore.sh),
        /// alternating with the unsecured run, and print the ratios.
        #[arg(long)]
        secure: bool,
        /// Round trips of the raw UDP floor (two plain sockets), measured before and after the cases.
        #[arg(long, default_value_t = udp_floor::PINGS)]
        udp_pings: usize,
        /// Bytes of the floor's datagrams: a round's are 164 (control), 196 (measurement) and
        /// 220 (estimates) on the wire.
        #[arg(long, default_value_t = udp_floor::BYTES)]
        udp_bytes: usize,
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
    /// The echo side of the raw UDP floor (started by `distributed` and `scale`).
    #[command(hide = true)]
    UdpEcho {
        #[arg(long)]
        port: u16,
        #[arg(long)]
        cpu: usize,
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

/// Counts heap allocations, to show that the step loop makes none.
#[global_allocator]
static GLOBAL: nash_harness::allocations::CountingAllocator = nash_harness::allocations::CountingAllocator;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.what {
        What::InProcess { scenarios, repeats } => in_process::bench(&scenarios, repeats.max(1)),
        What::Distributed { scenarios, horizon, domain_id, pings, qos, secure, udp_pings, udp_bytes } => {
            let floor = distributed::FloorArgs { pings: udp_pings, bytes: udp_bytes };
            distributed::bench(&scenarios, horizon, domain_id, pings, &qos, secure, floor)
        }
        What::Scale { players, per_process, round_budget, domain_id } => {
            if players.is_empty() || players.iter().any(|&n| n < 3) {
                refuse("--players: the ring game needs at least 3 players");
            }
            if per_process.is_empty() || per_process.contains(&0) {
                refuse("--per-process: at least 1 player per process");
            }
            scale::bench(&players, &per_process, round_budget, domain_id)
        }
        What::Realtime { scenarios, cases, rates, horizon, fault_case, losses, delays, parts, figures } => {
            realtime_study(scenarios, cases, rates, horizon, fault_case, losses, delays, parts, figures)
        }
        What::Pong { domain_id } => ping_pong::pong(domain_id),
        What::UdpEcho { port, cpu } => udp_floor::echo(port, cpu),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("nash_bench: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Refuses a command line as clap refuses one (usage, exit code 2).
fn refuse(message: &str) -> ! {
    use clap::CommandFactory;
    Cli::command().error(clap::error::ErrorKind::ValueValidation, message).exit()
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
    if rates.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
        refuse("--rates: player rates are positive numbers of Hz");
    }
    if !(horizon.is_finite() && horizon >= 1.0) {
        refuse("--horizon: at least 1 s");
    }
    if losses.iter().any(|p| !(0.0..1.0).contains(p)) {
        refuse("--losses: probabilities in [0, 1)");
    }
    if let Some(p) = parts.iter().find(|p| !["rates", "faults", "restart", "all"].contains(&p.as_str())) {
        refuse(&format!("--parts: `{p}` is not one of rates, faults, restart, all"));
    }
    let mut pairs = Vec::new();
    for d in &delays {
        let parsed = d.split_once(':').and_then(|(a, b)| Some((a.parse::<f64>().ok()?, b.parse::<f64>().ok()?)));
        match parsed {
            Some((a, b)) if a >= 0.0 && b >= 0.0 && a <= 10_000.0 && b <= 10_000.0 => pairs.push((a, b)),
            _ => refuse(&format!("--delays: `{d}` is not DELAY:JITTER in ms (for example 5:2.5)")),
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
