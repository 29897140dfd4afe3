//! `nash_coordinator`: runs a scenario, in process (`--in-process`, every player in this
//! process) or distributed (one `nash_agent` process per player, over ROS 2 / DDS), and writes
//! `summary.json`, `trajectory.csv` and the figures into `--out`.

mod bag;
mod node;
mod outputs;
mod params;
mod progress;
mod realtime;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use nash_ros::Usage;

use nash_agent::scenario::Scenario;
use nash_agent::{Game, NashEquilibrium};
use nash_coordinator::proto::{lockstep, Progress, Rate};
use nash_coordinator::run::reference::Reference;
use nash_coordinator::run::summarise;
use nash_coordinator::sim::in_process;
use nash_ros::timer::Clock;

use outputs::Outputs;
use realtime::ReferenceRun;

#[derive(Debug, Parser)]
#[command(name = "nash_coordinator", version, about = "Simulates the plant and drives a distributed robust Nash equilibrium seeking run", after_help = nash_ros::HELP_ROS_AND_ENVIRONMENT)]
struct Cli {
    /// The scenario file (YAML), or the name of a shipped one (example1_rise, example2_pi_loss, ...).
    #[arg(long)]
    scenario: PathBuf,
    /// Run every player in this process (no middleware).
    #[arg(long)]
    in_process: bool,
    /// Output directory for summary.json, trajectory.csv and the figures.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Do not draw figures.
    #[arg(long)]
    no_plots: bool,
    /// Print only the summary line.
    #[arg(long, short)]
    quiet: bool,
    /// Draw the progress line on stdout when it is a terminal (by default: on stderr, when it is).
    #[arg(long)]
    progress: bool,
    /// DDS domain id (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// The run id every message carries (default: a fresh one).
    #[arg(long)]
    run_id: Option<String>,
    /// End the run if a round stays unanswered this long [s].
    #[arg(long, default_value_t = 5.0)]
    timeout: f64,
    /// End the run if the players have not all joined within this time [s].
    #[arg(long, default_value_t = 60.0)]
    startup_timeout: f64,
    /// Retransmit a round unanswered for this long [ms] (lost messages at start-up).
    #[arg(long, default_value_t = 50)]
    retransmit_ms: u64,
    /// Pace simulated time at R times the wall clock (default: as fast as possible).
    #[arg(long)]
    real_time_factor: Option<f64>,
    /// Network interfaces DDS may use: `loopback` (default) or a comma-separated address list.
    #[arg(long, default_value = "loopback")]
    dds_network: String,
    /// Record every topic of a distributed run to this MCAP file (rosbag2's format).
    #[arg(long)]
    record: Option<PathBuf>,
    /// A distributed run in `lockstep` (default: every stage a round, bit-equal to the
    /// in-process run) or in `realtime` (the plant on the wall clock, every player on its own
    /// timer: `nash_agent --mode realtime`; docs/realtime.md).
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// A real-time run's lockstep reference, drawn beside it in its figures and compared in its
    /// summary: an earlier lockstep run of the same scenario, its output directory (default:
    /// the scenario run in lockstep, in process, after the real-time run).
    #[arg(long, value_name = "DIR", conflicts_with = "no_reference")]
    reference: Option<PathBuf>,
    /// A real-time run without its lockstep reference.
    #[arg(long)]
    no_reference: bool,
}

/// How a distributed run advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Mode {
    Lockstep,
    Realtime,
}

fn main() -> ExitCode {
    let (args, ros) = match nash_ros::command_line("nash_coordinator") {
        Ok(x) => x,
        Err(code) => return code,
    };
    let cli = Cli::parse_from(args);
    nash_ros::exit_code("nash_coordinator", run(&cli, &ros))
}

fn run(cli: &Cli, ros: &nash_ros::RosArgs) -> Result<ExitCode> {
    let node_args = ros.for_node(nash_msgs::DEFAULT_NAMESPACE, nash_msgs::Names::COORDINATOR_NODE);
    let rosout = nash_ros::init_logging(ros, &[nash_ros::rosout::logger_name(&node_args.fqn())]);
    let scenario = nash_agent::scenario::load_named(&cli.scenario)?;
    let nash = solve(cli, &scenario)?;
    if scenario.plant.external.is_some() && (cli.in_process || cli.mode != Mode::Realtime) {
        anyhow::bail!(
            "{}: the robots are the plant (plant.external): run with --mode realtime, distributed (robots do not wait for lockstep rounds, and this process has no plant of theirs to simulate)",
            cli.scenario.display()
        );
    }
    if (cli.reference.is_some() || cli.no_reference) && (cli.mode != Mode::Realtime || cli.in_process) {
        anyhow::bail!("--reference and --no-reference are for --mode realtime (a lockstep run is its own reference)");
    }
    // Read before the run: a reference that cannot be used ends it before it starts.
    let reference = cli.reference.as_ref().map(|dir| Reference::load(&scenario, dir)).transpose()?;
    let out = Outputs { dir: cli.out.clone(), plots: !cli.no_plots, quiet: cli.quiet };
    out.check_dir()?;
    if cli.in_process {
        return run_in_process(cli, &scenario, &nash, &out);
    }
    check_distributed_options(cli)?;
    let cfg = node_config(cli, ros, &scenario, node_args, rosout)?;
    if cli.mode == Mode::Realtime {
        if cli.real_time_factor.is_some() || cli.record.is_some() {
            anyhow::bail!("--mode realtime runs on the wall clock and records no MCAP file: --real-time-factor and --record are for lockstep runs");
        }
        let reference = match reference {
            Some(r) => ReferenceRun::Read(r),
            None if cli.no_reference => ReferenceRun::None,
            None => ReferenceRun::InProcessAfter,
        };
        return realtime::run(&out, &scenario, &nash, cfg, reference);
    }
    run_lockstep(&out, &scenario, &nash, cfg)
}

/// x* of the scenario's game, with a warning when Assumption 2 does not hold.
fn solve(cli: &Cli, scenario: &Scenario) -> Result<NashEquilibrium> {
    let game = Game { players: scenario.players, dim: scenario.dim, costs: &scenario.costs };
    let nash = game
        .solve_nash(&scenario.initial_action)
        .with_context(|| format!("{}: computing the Nash equilibrium", cli.scenario.display()))?;
    if !nash.strongly_monotone {
        tracing::warn!(
            "{}: the pseudo-gradient is not strongly monotone between x(0) and x* (smallest eigenvalue of its symmetric Jacobian {:.3e}): Assumption 2 does not hold, convergence is not guaranteed",
            cli.scenario.display(),
            nash.monotonicity
        );
    }
    Ok(nash)
}

/// `--in-process`: every player in this process, in lockstep.
fn run_in_process(cli: &Cli, scenario: &Scenario, nash: &NashEquilibrium, out: &Outputs) -> Result<ExitCode> {
    if cli.mode == Mode::Realtime {
        anyhow::bail!("--mode realtime is a distributed run; --in-process runs in lockstep");
    }
    if cli.record.is_some() {
        anyhow::bail!("--record records the topics of a distributed run; an --in-process run has none");
    }
    let progress = progress::Progress::new(cli.quiet, cli.progress);
    let start = std::time::Instant::now();
    let finished = in_process::run(scenario, nash.x.clone(), |t, e| {
        let rounds = t / scenario.integration.dt * nash_agent::Stepper::stages(scenario.integration.method) as f64;
        let rate = Rate::RoundsPerSecond(rounds / start.elapsed().as_secs_f64().max(1e-9));
        let p = Progress { t, horizon: scenario.integration.horizon, ne_error: e, rate };
        progress.update(&p, scenario.players);
    });
    progress.finish();
    let summary = finished.summary(scenario, nash);
    out.write(scenario, &finished.lockstep.recorder, None, &summary)?;
    Ok(outputs::exit_code(finished.failure.map(|f| f.to_string()).as_deref(), false))
}

/// The options of a distributed run, within their ranges.
fn check_distributed_options(cli: &Cli) -> Result<()> {
    for (name, v) in [("--timeout", cli.timeout), ("--startup-timeout", cli.startup_timeout)] {
        // At most a year: beyond, instants overflow.
        if !(v > 0.0 && v <= 3.2e7) {
            anyhow::bail!("{name}: must be a positive number of seconds, at most 3.2e7 (a year), got {v}");
        }
    }
    if let Some(r) = cli.real_time_factor {
        if !(1e-6..=1e6).contains(&r) {
            anyhow::bail!("--real-time-factor: must be between 1e-6 and 1e6, got {r}");
        }
    }
    if cli.retransmit_ms > 3_600_000 {
        anyhow::bail!("--retransmit-ms: at most 3600000 (an hour), got {}", cli.retransmit_ms);
    }
    Ok(())
}

/// The node's configuration: its parameters (declared from the command line, with the ROS
/// arguments' overrides), the machine's settings read from them, and DDS's.
fn node_config(
    cli: &Cli,
    ros: &nash_ros::RosArgs,
    scenario: &Scenario,
    node_args: nash_ros::NodeArgs,
    rosout: nash_ros::Rosout,
) -> Result<node::Config> {
    let fqn = node_args.fqn();
    let run_id = cli.run_id.clone().unwrap_or_else(fresh_run_id);
    let start = params::Start {
        scenario: &cli.scenario.display().to_string(),
        run_id: &run_id,
        timeout: cli.timeout,
        startup_timeout: cli.startup_timeout,
        retransmit_ms: cli.retransmit_ms.max(1),
        real_time_factor: cli.real_time_factor,
    };
    let mut table = params::declare(scenario, &start);
    // The real-time parameters exist in real-time runs only; an override of one in lockstep says so.
    let elsewhere: &[(&str, &str)] = match cli.mode {
        Mode::Realtime => {
            params::declare_realtime(&mut table, &scenario.realtime);
            &[]
        }
        Mode::Lockstep => &[nash_agent::scenario::REALTIME_PARAMETERS],
    };
    let unused = table.apply_overrides(&fqn, &ros.overrides).map_err(|e| Usage(e.to_string()))?;
    nash_ros::warn_unused(&fqn, &unused, elsewhere);
    let mut protocol = lockstep::Config::new(table.string("run_id").to_string());
    protocol.common.agent_command = agent_command(cli, scenario);
    protocol.common.timeout = table.double("timeout");
    protocol.common.startup_timeout = table.double("startup_timeout");
    protocol.retransmit = table.integer("retransmit_ms") as f64 * 1e-3;
    protocol.real_time_factor = params::real_time_factor(&table).map_err(|e| Usage(format!("node {fqn}: {e}")))?;
    Ok(node::Config {
        domain: nash_ros::dds::domain_id(cli.domain_id).map_err(anyhow::Error::msg)?,
        network: nash_ros::dds::Network::parse(&cli.dds_network).map_err(|e| anyhow::anyhow!("--dds-network: {e}"))?,
        security: nash_ros::security::Security::from_process_env(ros.enclave.as_deref())?,
        names: nash_msgs::Names::new(&node_args.namespace).map_err(|e| anyhow::anyhow!("--ros-args __ns: {e}"))?,
        args: node_args,
        table,
        rosout,
        protocol,
        progress: progress::Progress::new(cli.quiet, cli.progress),
        record: cli.record.clone(),
    })
}

/// The command line that starts a player of this run (without `--player`): the `nash_agent`
/// beside this binary, this run's scenario file, domain, namespace and, in real time, the mode.
fn agent_command(cli: &Cli, scenario: &Scenario) -> String {
    let exe = std::env::current_exe().ok().and_then(|e| Some(e.parent()?.join("nash_agent")));
    let agent = exe.filter(|p| p.exists()).map_or("nash_agent".to_string(), |p| p.display().to_string());
    let file = scenario.file.as_ref().map_or(cli.scenario.display().to_string(), |f| {
        std::fs::canonicalize(f).unwrap_or_else(|_| f.clone()).display().to_string()
    });
    let domain = nash_ros::dds::domain_id(cli.domain_id).unwrap_or(0);
    let mut cmd = format!("{agent} --scenario {file} --domain-id {domain}");
    if cli.mode == Mode::Realtime {
        cmd += " --mode realtime";
    }
    cmd
}

/// A distributed lockstep run: the node, its outputs and its exit code.
fn run_lockstep(out: &Outputs, scenario: &Scenario, nash: &NashEquilibrium, mut cfg: node::Config) -> Result<ExitCode> {
    let rt =
        tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let pcfg = cfg.protocol.clone();
    let make = |now| lockstep::Coordinator::new(scenario, nash.x.clone(), pcfg, now);
    let (m, recording) = rt.block_on(node::run(&mut cfg, Clock::Monotonic, false, make))?;
    let run = &m.finish(Clock::Monotonic.now());
    let mut summary = summarise::distributed(scenario, nash, run);
    summary.security = outputs::secured(&cfg.security);
    // The figures' titles say the gains the players ran with (their overrides), as the summary.
    out.write(&run.as_ran(scenario), &run.lockstep.recorder, None, &summary)?;
    if let Some((path, n)) = &recording {
        println!("  recorded {n} messages to {}", path.display());
    }
    Ok(outputs::exit_code(run.failure.as_deref(), run.interrupted))
}

/// A run id that differs between runs: the time and the process id.
fn fresh_run_id() -> String {
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_micros()).unwrap_or(0);
    format!("run-{:x}-{:x}", t, std::process::id())
}
