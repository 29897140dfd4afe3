//! `nash_sweep`: runs a scenario over a grid of one or two parameters, in process, in parallel on
//! all cores, and writes `sweep.csv` and a figure of a chosen metric against the parameter.
//!
//!   nash_sweep --scenario FILE --param strategy.sigma=50,100,200,400 --metric ne_error_max_last_period --out DIR

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;

use nash_coordinator::output::sweep::{self, Param, SweepError};

#[derive(Debug, Parser)]
#[command(name = "nash_sweep", about = "Sweeps scenario parameters in process, in parallel")]
struct Cli {
    #[arg(long)]
    scenario: PathBuf,
    /// PATH=V1,V2,... (a dotted path into the scenario: strategy.sigma, strategy.beta, integration.dt, strategy.k1[2]); once or twice.
    #[arg(long = "param", required = true)]
    params: Vec<String>,
    /// The summary field to plot.
    #[arg(long, default_value = "ne_error_max_last_period")]
    metric: String,
    #[arg(long, default_value = "out/sweep")]
    out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("nash_sweep: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let params: Vec<Param> = cli.params.iter().map(|p| Param::parse(p)).collect::<Result<_, _>>()?;
    let text = std::fs::read_to_string(&cli.scenario)
        .with_context(|| format!("{}: cannot read the scenario", cli.scenario.display()))?;
    // Check the metric against a summary's fields before running the grid.
    let base = nash_agent::Scenario::from_yaml(&text, &cli.scenario.display().to_string())?;
    let probe = nash_coordinator::Recorder::new(&base, base.initial_action.clone());
    let dummy_ne = nash_agent::NashEquilibrium {
        x: base.initial_action.clone(),
        residual: 0.0,
        iterations: 0,
        monotonicity: 0.0,
        strongly_monotone: false,
    };
    let known = sweep::numeric_metrics(&probe.summary(&base, "probe", 1.0, &dummy_ne));
    if !known.contains(&cli.metric) {
        return Err(SweepError::Metric { name: cli.metric.clone(), known: known.join(", ") }.into());
    }
    let threads = cli.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let points: usize = params.iter().map(|p| p.values.len()).product();
    println!(
        "sweeping {} over {points} points on {threads} threads",
        params.iter().map(|p| p.path.as_str()).collect::<Vec<_>>().join(" × ")
    );
    let start = std::time::Instant::now();
    let rows = sweep::run(&text, &cli.scenario.display().to_string(), &params, threads)?;
    std::fs::create_dir_all(&cli.out).with_context(|| format!("creating {}", cli.out.display()))?;
    let csv = cli.out.join("sweep.csv");
    sweep::write_csv(&csv, &params, &rows, &cli.metric).with_context(|| format!("writing {}", csv.display()))?;
    let title = format!(
        "{}: {} against {}",
        base.name,
        nash_coordinator::output::plot::metric_label(&cli.metric),
        nash_coordinator::output::plot::parameter_label(&params[0].path)
    );
    let figs = nash_coordinator::output::plot::write_sweep_figure(&params, &rows, &cli.metric, &title, &cli.out)?;
    for r in &rows {
        let pt: Vec<String> = params.iter().zip(&r.point).map(|(p, v)| format!("{} = {v}", p.path)).collect();
        match &r.summary.failure {
            None => println!("  {:<40} {} = {:.4e}", pt.join(", "), cli.metric, sweep::metric(&r.summary, &cli.metric)),
            Some(f) => println!("  {:<40} FAILED: {f}", pt.join(", ")),
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let failed = rows.iter().filter(|r| r.summary.failure.is_some()).count();
    println!(
        "{points} runs in {secs:.1} s ({:.1} cases/s); {failed} failed; wrote {} and {}",
        points as f64 / secs.max(1e-9),
        csv.display(),
        figs[0].display()
    );
    Ok(())
}
