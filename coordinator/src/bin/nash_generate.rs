//! `nash_generate`: writes a scenario of the generated game family (`nash_coordinator::sim::generated`):
//! N players on a ring, a seeded random connected graph or a grid, with a chosen action dimension,
//! cost family and observer. The file is loaded back through the scenario loader before it is put
//! in place, so what it writes is a valid scenario; without `--out` the YAML goes to stdout.
//!
//!   nash_generate --players 50 --graph random --seed 7 --out ring50.yaml

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{CommandFactory, Parser, ValueEnum};

use nash_agent::scenario::Scenario;
use nash_coordinator::sim::generated::{CostFamily, GameSpec, ObserverKind, Topology};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Graph {
    Ring,
    Random,
    Grid,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Cost {
    /// eq16, quadratic (as Example 1)
    Connectivity,
    /// eq16 + exp(x_i1 / 2), as a formula (non-quadratic)
    Exponential,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Observer {
    Pi,
    Rise,
}

#[derive(Debug, Parser)]
#[command(
    name = "nash_generate",
    about = "Writes a generated scenario: N players on a ring, a random connected graph or a grid"
)]
struct Cli {
    /// N, the number of players.
    #[arg(long)]
    players: usize,
    #[arg(long, value_enum, default_value = "ring")]
    graph: Graph,
    /// n, the dimension of each player's action.
    #[arg(long, default_value_t = 2)]
    dim: usize,
    #[arg(long, value_enum, default_value = "connectivity")]
    cost: Cost,
    #[arg(long, value_enum, default_value = "rise")]
    observer: Observer,
    /// T [s] (RK4 at 1 ms).
    #[arg(long, default_value_t = 10.0)]
    horizon: f64,
    /// random: the seed of the graph (the same seed gives the same graph everywhere).
    #[arg(long)]
    seed: Option<u64>,
    /// random: the number of edges (default 2N, i.e. mean degree 4, at most N(N-1)/2).
    #[arg(long)]
    edges: Option<usize>,
    /// grid: players per row (default ceil(sqrt(N))).
    #[arg(long)]
    width: Option<usize>,
    /// Where to write the scenario (default: stdout).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The game the arguments describe; a misplaced option is refused rather than ignored.
fn spec(cli: &Cli) -> Result<GameSpec, String> {
    let n = cli.players;
    let only = |name: &str, set: bool, kind: &str| {
        if set {
            Err(format!("--{name} applies to --graph {kind} only"))
        } else {
            Ok(())
        }
    };
    let topology = match cli.graph {
        Graph::Ring => {
            only("seed", cli.seed.is_some(), "random")?;
            only("edges", cli.edges.is_some(), "random")?;
            only("width", cli.width.is_some(), "grid")?;
            Topology::Ring
        }
        Graph::Random => {
            only("width", cli.width.is_some(), "grid")?;
            let seed = cli.seed.ok_or("--graph random needs --seed S (so that the graph can be generated again)")?;
            Topology::Random { edges: cli.edges.unwrap_or_else(|| (2 * n).min(n * n.saturating_sub(1) / 2)), seed }
        }
        Graph::Grid => {
            only("seed", cli.seed.is_some(), "random")?;
            only("edges", cli.edges.is_some(), "random")?;
            Topology::Grid { width: cli.width.unwrap_or_else(|| (n as f64).sqrt().ceil() as usize) }
        }
    };
    let cost = match cli.cost {
        Cost::Connectivity => CostFamily::Connectivity,
        Cost::Exponential => CostFamily::Exponential,
    };
    let observer = match cli.observer {
        Observer::Pi => ObserverKind::Pi,
        Observer::Rise => ObserverKind::Rise,
    };
    let spec = GameSpec { players: n, dim: cli.dim, topology, cost, observer, horizon: cli.horizon };
    spec.edges().map_err(|e| format!("--{e}"))?;
    Ok(spec)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let spec = match spec(&cli) {
        Ok(s) => s,
        Err(e) => Cli::command().error(clap::error::ErrorKind::ValueValidation, e).exit(),
    };
    match write(&cli, &spec) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("nash_generate: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn write(cli: &Cli, spec: &GameSpec) -> Result<()> {
    let yaml = spec.scenario_yaml()?;
    let edges = spec.edges()?.len();
    let what = format!(
        "{}: {} players, {edges} edges (mean degree {:.1}), dim {}",
        spec.name(),
        spec.players,
        2.0 * edges as f64 / spec.players as f64,
        spec.dim
    );
    match &cli.out {
        None => {
            Scenario::from_yaml(&yaml, &spec.name()).context("the generated scenario does not load")?;
            std::io::stdout().write_all(yaml.as_bytes())?;
        }
        Some(out) => {
            write_checked(out, &yaml)?;
            eprintln!("wrote {}: {what}", out.display());
        }
    }
    Ok(())
}

/// Writes `yaml` next to `out`, loads that file through the scenario loader, and only then
/// renames it to `out`: no file that would not load is ever left at `out`.
fn write_checked(out: &Path, yaml: &str) -> Result<()> {
    let tmp = out.with_extension("partial.yaml");
    let r = std::fs::write(&tmp, yaml).with_context(|| format!("writing {}", tmp.display())).and_then(|_| {
        Scenario::load(&tmp).context("the generated scenario does not load")?;
        std::fs::rename(&tmp, out).with_context(|| format!("renaming {} to {}", tmp.display(), out.display()))
    });
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}
