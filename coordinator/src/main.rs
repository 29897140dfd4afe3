//! `nash_coordinator`: runs a scenario, in process (`--in-process`, every player in this
//! process) or distributed (one `nash_agent` process per player, over ROS 2 / DDS), and writes
//! `summary.json`, `trajectory.csv` and the figures into `--out`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;

use nash_agent::scenario::Scenario;
use nash_agent::Game;
use nash_coordinator::{in_process, plot, record::Summary, Recorder};

#[derive(Debug, Parser)]
#[command(name = "nash_coordinator", version, about = "Simulates the plant and drives a distributed robust Nash equilibrium seeking run")]
struct Cli {
    /// The scenario file (YAML).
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
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("nash_coordinator: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: &Cli) -> Result<()> {
    let scenario = Scenario::load(&cli.scenario)?;
    let game = Game { players: scenario.players, dim: scenario.dim, costs: &scenario.costs };
    let nash = game.solve_nash(&scenario.initial_action).with_context(|| format!("{}: computing the Nash equilibrium", cli.scenario.display()))?;
    if !nash.strongly_monotone {
        tracing::warn!(
            "{}: the pseudo-gradient is not strongly monotone between x(0) and x* (smallest eigenvalue of its symmetric Jacobian {:.3e}): Assumption 2 does not hold, convergence is not guaranteed",
            cli.scenario.display(),
            nash.monotonicity
        );
    }
    if !cli.in_process {
        anyhow::bail!("the distributed mode is not available yet; use --in-process");
    }
    let finished = in_process::run(&scenario, nash.x.clone(), |t, e| tracing::debug!(t, ne_error = e, "progress"))?;
    let summary = finished.lockstep.recorder.summary(&scenario, "in_process", finished.wall_seconds, &nash);
    write_outputs(cli, &scenario, &finished.lockstep.recorder, &summary)
}

fn write_outputs(cli: &Cli, scenario: &Scenario, rec: &Recorder, summary: &Summary) -> Result<()> {
    let out: &Path = &cli.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating the output directory {}", out.display()))?;
    let sp = out.join("summary.json");
    std::fs::write(&sp, serde_json::to_string_pretty(summary)? + "\n").with_context(|| format!("writing {}", sp.display()))?;
    let tp = out.join("trajectory.csv");
    rec.write_csv(scenario, &tp).with_context(|| format!("writing {}", tp.display()))?;
    let figures = if cli.no_plots { Vec::new() } else { plot::write_figures(scenario, rec, out)? };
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
