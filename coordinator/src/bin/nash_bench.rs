//! `nash_bench`: prints how fast runs go. Numbers, not assertions; use a release build.
//!
//! `nash_bench in-process`: RK4 steps per second of the in-process simulator for the paper's
//! eight cases and for generated ring games of N = 5, 10, 20, 50 players (median of repeats).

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

/// Median steps per second over `repeats` runs.
fn measure(s: &Scenario, repeats: usize) -> anyhow::Result<f64> {
    let game = Game { players: s.players, dim: s.dim, costs: &s.costs };
    let ne = game.solve_nash(&s.initial_action)?;
    let mut rates = Vec::new();
    for _ in 0..repeats {
        let done = in_process::run(s, ne.x.clone(), |_, _| {})?;
        rates.push(s.integration.steps as f64 / done.wall_seconds);
    }
    Ok(median(rates))
}

/// A ring game of N players in the plane: the connectivity cost of eq16 with r_ii = 1 + (i mod
/// 5), coupled to both ring neighbours, RISE observer, disturbances i sin(t) + unmodeled x_i+1.
pub fn ring_game(n: usize, horizon: f64) -> String {
    let mut y = format!("name: ring{n}\nplayers: {n}\ndim: 2\ninitial_action: [");
    y += &(0..2 * n).map(|c| format!("{}", (c % 7) as f64 - 3.0)).collect::<Vec<_>>().join(", ");
    y += "]\ncosts:\n";
    for i in 1..=n {
        let r = 1 + i % 5;
        let (a, b) = (if i == 1 { n } else { i - 1 }, if i == n { 1 } else { i + 1 });
        y += &format!("  - connectivity: {{r_ii: {r}, r_i: [1, 1], b_i: 0, coupling: [{{player: {a}, c: 1}}, {{player: {b}, c: 1}}]}}\n");
    }
    y += "graph:\n  edges: [";
    y += &(1..=n).map(|i| format!("[{i}, {}]", if i == n { 1 } else { i + 1 })).collect::<Vec<_>>().join(", ");
    y += "]\nplant:\n  unmodeled: [";
    y += &(1..=n).flat_map(|i| [format!("\"0.1*x{}_1\"", i % n + 1), format!("\"0.1*x{}_2\"", i % n + 1)]).collect::<Vec<_>>().join(", ");
    y += "]\n  disturbance: [";
    y += &(1..=n).flat_map(|i| { let d = format!("\"sin({} * t)\"", 1 + i % 5); [d.clone(), d] }).collect::<Vec<_>>().join(", ");
    y += &format!("]\nstrategy: {{observer: rise, theta: 20, ks: 50, c: 50, beta: 30}}\nintegration: {{method: rk4, dt: 0.001, horizon: {horizon}, output_every: 0.01}}\n");
    y
}

fn in_process_bench(dir: &std::path::Path, repeats: usize) -> anyhow::Result<()> {
    println!("in-process RK4 steps per second (one core, median of {repeats})");
    println!("{:<22} {:>8} {:>10} {:>14}", "case", "players", "steps", "steps/s");
    let mut names: Vec<_> = std::fs::read_dir(dir)?.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "yaml")).collect();
    names.sort();
    for p in names {
        let s = Scenario::load(&p)?;
        let rate = measure(&s, repeats)?;
        println!("{:<22} {:>8} {:>10} {:>14.0}", s.name, s.players, s.integration.steps, rate);
    }
    let mut base = None;
    for n in [5, 10, 20, 50] {
        let s = Scenario::from_yaml(&ring_game(n, 2.0), &format!("ring{n}"))?;
        let rate = measure(&s, repeats)?;
        let b = *base.get_or_insert(rate);
        println!("{:<22} {:>8} {:>10} {:>14.0}   cost per step × {:.1} vs N = 5", s.name, n, s.integration.steps, rate, b / rate);
    }
    Ok(())
}
