//! The paper report: the eight numerical cases of Section VI run in process, with their figures,
//! a table of the error metrics, and x* against the values the paper prints.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nash_agent::scenario::Scenario;

use crate::output::{plot, sweep};
use crate::sim::in_process;

/// x* as the paper prints it (Section VI), to 4 digits.
pub const PAPER_EXAMPLE1: [f64; 10] = [-0.5; 10];
pub const PAPER_EXAMPLE2: [f64; 10] = [-1.2304, -0.5, -0.5, -0.5, -0.5, -0.5, -0.5203, -0.5, -0.6217, -0.5];

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{0}")]
    Scenario(#[from] nash_agent::ScenarioError),
    #[error("{dir}: {message}")]
    Dir { dir: String, message: String },
    #[error("{case}: {message}")]
    Run { case: String, message: String },
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
    #[error("writing {file}: {source}")]
    Write { file: String, source: std::io::Error },
}

/// One case of the report.
pub struct Case {
    pub summary: crate::summary::Summary,
    pub figures: Vec<PathBuf>,
}

fn paper_value(name: &str) -> Option<&'static [f64; 10]> {
    if name.starts_with("example1") {
        Some(&PAPER_EXAMPLE1)
    } else if name.starts_with("example2") {
        Some(&PAPER_EXAMPLE2)
    } else {
        None
    }
}

/// Runs every `*.yaml` of `scenarios` in process (in parallel) and writes `out/report.md` and
/// each case's figures under `out/<case>/`.
pub fn write(scenarios: &Path, out: &Path, threads: usize) -> Result<(PathBuf, Vec<Case>), ReportError> {
    let dir_err = |m: String| ReportError::Dir { dir: scenarios.display().to_string(), message: m };
    let mut files: Vec<PathBuf> = std::fs::read_dir(scenarios)
        .map_err(|e| dir_err(e.to_string()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(dir_err("no scenario files (*.yaml)".into()));
    }
    let loaded: Vec<Scenario> = files.iter().map(|f| Scenario::load(f)).collect::<Result<_, _>>()?;
    // Robot scenarios (`plant.external`) have no plant to simulate in process.
    let loaded: Vec<Scenario> = loaded.into_iter().filter(|s| s.plant.external.is_none()).collect();
    let write_err = |f: &Path, source| ReportError::Write { file: f.display().to_string(), source };
    std::fs::create_dir_all(out).map_err(|e| write_err(out, e))?;
    let runs = sweep::parallel_map(&loaded, threads, |_, s| {
        let (summary, done) = in_process::run_scenario(s)
            .map_err(|e| ReportError::Run { case: s.name.clone(), message: e.to_string() })?;
        let d = out.join(&s.name);
        std::fs::create_dir_all(&d).map_err(|e| write_err(&d, e))?;
        let figures = plot::write_figures(s, &done.lockstep.recorder, None, &d)?;
        std::fs::write(d.join("summary.json"), serde_json::to_string_pretty(&summary).unwrap_or_default())
            .map_err(|e| write_err(&d, e))?;
        Ok(Case { summary, figures })
    });
    let cases: Vec<Case> = runs.into_iter().collect::<Result<_, ReportError>>()?;

    let mut md = String::new();
    let _ = writeln!(md, "# Reproducing the paper's numerical examples\n");
    let _ = writeln!(md, "Ye, *Distributed Robust Seeking of Nash Equilibrium for Networked Games: An Extended State Observer based Approach*, Section VI: five players in the plane, x(0) = [-10, 2, -3, -8, -5, 6, 0, -8, -1, 10], the ring graph 1-2-3-4-5-1, RK4 at 1 ms over the whole closed loop, T = 20 s. PI cases: disturbances d_i = i sin(i t) only; RISE cases: unmodeled terms and disturbances; loss cases: every link down for 0.01 < t < 2. Written by `nash_report` from the scenario files in `{}`; every number below comes from the runs made for this report.\n", scenarios.display());
    let _ = writeln!(md, "| case | strategy | gains | ‖x(T) − x*‖ | max ‖x − x*‖ over the last period | time to 0.05 | time to 0.01 | ‖z − ẑ‖ at T | max ‖z − ẑ‖, last 10% |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    let t = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.3} s"));
    for c in &cases {
        let s = &c.summary;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.3e} | {} | {} | {} | {:.3e} | {:.3e} |",
            s.scenario,
            s.strategy,
            s.gains,
            s.ne_error_final,
            s.ne_error_max_last_period.map_or("–".into(), |v| format!("{v:.3e}")),
            t(s.time_to_0_05),
            t(s.time_to_0_01),
            s.observer_error_final,
            s.observer_error_max_last_10pct
        );
    }
    let _ = writeln!(md, "\nThe PI cases settle into a periodic band whose size shrinks as σ grows (Theorem 1; see `nash_sweep --param strategy.sigma=...`); the RISE cases converge to x* up to a residual set by the step size (Theorem 2 is about exact solutions; the signum term chatters at the step).\n");
    let _ = writeln!(md, "## The Nash equilibrium: ours against the paper's printed values\n");
    let _ = writeln!(md, "| case | x* (Newton on the pseudo-gradient, exact Jacobian) | paper | max abs difference |");
    let _ = writeln!(md, "|---|---|---|---|");
    for c in &cases {
        let s = &c.summary;
        let ours = s.nash_equilibrium.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(", ");
        match paper_value(&s.scenario) {
            Some(p) if p.len() == s.nash_equilibrium.len() => {
                let d = p.iter().zip(&s.nash_equilibrium).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                let paper = p.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(", ");
                let _ = writeln!(md, "| {} | [{ours}] | [{paper}] | {d:.1e} |", s.scenario);
            }
            _ => {
                let _ = writeln!(md, "| {} | [{ours}] | – | – |", s.scenario);
            }
        }
    }
    let _ = writeln!(md, "\n## Figures\n");
    for c in &cases {
        let _ = writeln!(md, "### {}\n", c.summary.scenario);
        for f in c.figures.iter().filter(|f| f.extension().is_some_and(|e| e == "png")) {
            let rel = f.strip_prefix(out).unwrap_or(f);
            let _ = writeln!(md, "![{}]({})\n", rel.display(), rel.display());
        }
    }
    let path = out.join("report.md");
    std::fs::write(&path, md).map_err(|e| write_err(&path, e))?;
    Ok((path, cases))
}
