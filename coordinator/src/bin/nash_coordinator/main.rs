//! `nash_coordinator`: runs a scenario, in process (`--in-process`, every player in this
//! process) or distributed (one `nash_agent` process per player, over ROS 2 / DDS), and writes
//! `summary.json`, `trajectory.csv` and the figures into `--out`.

mod bag;
mod node;
mod params;
mod progress;
mod realtime_node;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;

use nash_agent::scenario::Scenario;
use nash_agent::Game;
use nash_coordinator::output::plot;
use nash_coordinator::run::reference::Reference;
use nash_coordinator::run::summarise;
use nash_coordinator::sim::in_process;
use nash_coordinator::{Recorder, Summary};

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
    /// timer: `nash_agent --mode realtime`; README, "Real time").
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
    match run(&cli, &ros) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("nash_coordinator: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A bad command line (options, ROS arguments, parameter overrides): exit code 2.
fn usage(message: String) -> Result<ExitCode> {
    eprintln!("nash_coordinator: error: {message}");
    Ok(ExitCode::from(2))
}

fn run(cli: &Cli, ros: &nash_ros::RosArgs) -> Result<ExitCode> {
    let node_args = ros.for_node(nash_msgs::DEFAULT_NAMESPACE, nash_msgs::Names::COORDINATOR_NODE);
    let rosout = nash_ros::init_logging(ros, &[nash_ros::rosout::logger_name(&node_args.fqn())]);
    let scenario = Scenario::load(&nash_agent::scenario::resolve_path(&cli.scenario))?;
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
    if (cli.reference.is_some() || cli.no_reference) && (cli.mode != Mode::Realtime || cli.in_process) {
        anyhow::bail!("--reference and --no-reference are for --mode realtime (a lockstep run is its own reference)");
    }
    // Read before the run: a reference that cannot be used ends it before it starts.
    let reference = cli.reference.as_ref().map(|dir| Reference::load(&scenario, dir)).transpose()?;
    check_out_dir(&cli.out)?;
    if cli.in_process {
        if cli.mode == Mode::Realtime {
            anyhow::bail!("--mode realtime is a distributed run; --in-process runs in lockstep");
        }
        if cli.record.is_some() {
            anyhow::bail!("--record records the topics of a distributed run; an --in-process run has none");
        }
        let progress = progress::Progress::new(cli.quiet, cli.progress);
        let start = std::time::Instant::now();
        let finished = in_process::run(&scenario, nash.x.clone(), |t, e| {
            let rounds = t / scenario.integration.dt * nash_agent::Stepper::stages(scenario.integration.method) as f64;
            progress.update(
                t,
                scenario.integration.horizon,
                progress::Rate::RoundsPerSecond(rounds / start.elapsed().as_secs_f64().max(1e-9)),
                e,
                scenario.players,
            );
        });
        progress.finish();
        let summary = finished.summary(&scenario, &nash);
        write_outputs(cli, &scenario, &finished.lockstep.recorder, None, &summary)?;
        if let Some(f) = &finished.failure {
            eprintln!("nash_coordinator: error: {f}; wrote what the run had");
            return Ok(ExitCode::FAILURE);
        }
        return Ok(ExitCode::SUCCESS);
    }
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
    let mut table = params::declare(&scenario, &start);
    // The real-time parameters exist in real-time runs only; an override of one in lockstep says so.
    let elsewhere: &[(&str, &str)] = match cli.mode {
        Mode::Realtime => {
            params::declare_realtime(&mut table, &scenario.realtime);
            &[]
        }
        Mode::Lockstep => &[nash_agent::scenario::REALTIME_PARAMETERS],
    };
    match table.apply_overrides(&fqn, &ros.overrides) {
        Err(e) => return usage(e.to_string()),
        Ok(unused) => nash_ros::warn_unused(&fqn, &unused, elsewhere),
    }
    let mut protocol = nash_coordinator::proto::lockstep::CoordinatorConfig::new(table.string("run_id").to_string());
    protocol.timeout = Duration::from_secs_f64(table.double("timeout"));
    protocol.startup_timeout = Duration::from_secs_f64(table.double("startup_timeout"));
    protocol.retransmit = Duration::from_millis(table.integer("retransmit_ms") as u64);
    protocol.real_time_factor = match params::real_time_factor(&table) {
        Ok(r) => r,
        Err(e) => return usage(format!("node {fqn}: {e}")),
    };
    let cfg = node::Config {
        domain: nash_msgs::domain_id(cli.domain_id).map_err(anyhow::Error::msg)?,
        network: nash_msgs::Network::parse(&cli.dds_network).map_err(|e| anyhow::anyhow!("--dds-network: {e}"))?,
        names: nash_msgs::Names::new(&node_args.namespace).map_err(|e| anyhow::anyhow!("--ros-args __ns: {e}"))?,
        args: node_args,
        table,
        rosout,
        protocol,
        progress: progress::Progress::new(cli.quiet, cli.progress),
        record: cli.record.clone(),
    };
    if cli.mode == Mode::Realtime {
        if cli.real_time_factor.is_some() || cli.record.is_some() {
            anyhow::bail!("--mode realtime runs on the wall clock and records no MCAP file: --real-time-factor and --record are for lockstep runs");
        }
        return realtime_node::run(cli, &scenario, &nash, cfg, reference);
    }
    let rt =
        tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let outcome = rt.block_on(node::run(&scenario, nash.x.clone(), cfg))?;
    let run = &outcome.run;
    let summary = summarise::distributed(&scenario, &nash, run);
    write_outputs(cli, &scenario, &run.lockstep.recorder, None, &summary)?;
    if let Some((path, n)) = &outcome.recording {
        println!("  recorded {n} messages to {}", path.display());
    }
    match (&run.failure, run.interrupted) {
        (None, _) => Ok(ExitCode::SUCCESS),
        (Some(f), true) => {
            eprintln!("nash_coordinator: {f}; wrote what the run had");
            Ok(ExitCode::from(130))
        }
        (Some(f), false) => {
            eprintln!("nash_coordinator: error: {f}; wrote what the run had");
            Ok(ExitCode::FAILURE)
        }
    }
}

/// A run id that differs between runs: the time and the process id.
fn fresh_run_id() -> String {
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_micros()).unwrap_or(0);
    format!("run-{:x}-{:x}", t, std::process::id())
}

/// Checks, before a run, that `--out` is (or can be made) a directory we can write in, so that a
/// run is never lost at its end for want of a place to put it.
fn check_out_dir(out: &Path) -> Result<()> {
    if out.exists() && !out.is_dir() {
        anyhow::bail!("--out {}: exists and is not a directory", out.display());
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("--out {}: cannot create the output directory", out.display()))?;
    let probe = out.join(format!(".nash-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .with_context(|| format!("--out {}: cannot write in the output directory", out.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Writes `path` under a temporary name and renames it when complete: a reader sees the whole
/// file or none (a full disk fails here, naming the file, and leaves no partial file behind).
fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> std::io::Result<()>) -> Result<()> {
    let tmp = path.with_extension(format!("partial.{}", path.extension().and_then(|e| e.to_str()).unwrap_or("tmp")));
    let r = write(&tmp).and_then(|_| std::fs::File::open(&tmp)?.sync_all()).and_then(|_| std::fs::rename(&tmp, path));
    if let Err(e) = r {
        let _ = std::fs::remove_file(&tmp);
        return Err(anyhow::anyhow!("writing {}: {e}", path.display()));
    }
    Ok(())
}

/// Writes `trajectory.csv`, the figures (with a real-time run's lockstep `reference` beside it)
/// and `summary.json`, last; prints the summary.
fn write_outputs(
    cli: &Cli,
    scenario: &Scenario,
    rec: &Recorder,
    reference: Option<&Reference>,
    summary: &Summary,
) -> Result<()> {
    let out: &Path = &cli.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating the output directory {}", out.display()))?;
    let sp = out.join("summary.json");
    // The summary is written last: until it is there, the outputs are not complete. A stale one
    // from an earlier run goes first.
    if sp.exists() {
        std::fs::remove_file(&sp).with_context(|| format!("removing the earlier {}", sp.display()))?;
    }
    let tp = out.join("trajectory.csv");
    write_atomically(&tp, |p| rec.write_csv(scenario, p))?;
    let figures = if cli.no_plots {
        Vec::new()
    } else {
        plot::write_figures(scenario, rec, reference.map(|r| r.samples.as_slice()), out)?
    };
    write_atomically(&sp, |p| {
        std::fs::write(p, serde_json::to_string_pretty(summary).map_err(std::io::Error::other)? + "\n")
    })?;
    if cli.quiet {
        println!("{}: ||x(T) - x*|| = {:.3e}", summary.scenario, summary.ne_error_final);
    } else {
        println!("{}", summary.human());
        println!("  wrote {} and {}", sp.display(), tp.display());
        for f in figures.iter().filter(|f| f.extension().is_some_and(|e| e == "png")) {
            println!("  figure {}", f.display());
        }
    }
    Ok(())
}
