//! The run's outputs in `--out`: the directory checked before the run, then `trajectory.csv`, the
//! figures and `summary.json` (last: until it is there the outputs are not complete), each
//! written whole or not at all; the summary printed; and the exit code of how the run ended.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};

use nash_agent::scenario::Scenario;
use nash_coordinator::output::plot;
use nash_coordinator::run::reference::Reference;
use nash_coordinator::{Recorder, Summary};

/// Where the outputs go and what is printed (`--out`, `--no-plots`, `--quiet`).
pub struct Outputs {
    pub dir: PathBuf,
    pub plots: bool,
    pub quiet: bool,
}

impl Outputs {
    /// Checks, before a run, that the directory is (or can be made) one we can write in, so that
    /// a run is never lost at its end for want of a place to put it.
    pub fn check_dir(&self) -> Result<()> {
        let out = &self.dir;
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

    /// Writes `trajectory.csv`, the figures (with a real-time run's lockstep `reference` beside
    /// it) and `summary.json`, last; prints the summary.
    pub fn write(
        &self,
        scenario: &Scenario,
        rec: &Recorder,
        reference: Option<&Reference>,
        summary: &Summary,
    ) -> Result<()> {
        let out: &Path = &self.dir;
        std::fs::create_dir_all(out).with_context(|| format!("creating the output directory {}", out.display()))?;
        let sp = out.join("summary.json");
        // The summary is written last: until it is there, the outputs are not complete. A stale
        // one from an earlier run goes first.
        if sp.exists() {
            std::fs::remove_file(&sp).with_context(|| format!("removing the earlier {}", sp.display()))?;
        }
        let tp = out.join("trajectory.csv");
        write_atomically(&tp, |p| rec.write_csv(scenario, p))?;
        let figures = if self.plots {
            plot::write_figures(scenario, rec, reference.map(|r| r.samples.as_slice()), out)?
        } else {
            Vec::new()
        };
        write_atomically(&sp, |p| {
            std::fs::write(p, serde_json::to_string_pretty(summary).map_err(std::io::Error::other)? + "\n")
        })?;
        if self.quiet {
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

/// The exit code of a run whose outputs are written: 0 if it ran to its end, 130 if it was
/// interrupted (Ctrl-C), 1 if it failed; saying why on stderr.
pub fn exit_code(failure: Option<&str>, interrupted: bool) -> ExitCode {
    match (failure, interrupted) {
        (None, _) => ExitCode::SUCCESS,
        (Some(f), true) => {
            eprintln!("nash_coordinator: {f}; wrote what the run had");
            ExitCode::from(130)
        }
        (Some(f), false) => {
            eprintln!("nash_coordinator: error: {f}; wrote what the run had");
            ExitCode::FAILURE
        }
    }
}

/// What `summary.json` says of the participant's DDS Security (None: not secured).
pub fn secured(security: &nash_ros::security::Security) -> Option<nash_coordinator::summary::Secured> {
    security
        .enclave()
        .map(|e| nash_coordinator::summary::Secured { enclave: e.name.clone(), strategy: format!("{:?}", e.strategy) })
}
