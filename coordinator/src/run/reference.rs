//! The lockstep reference of a real-time run: the same scenario in lockstep, run in process after
//! the real-time run (in_process.rs) or read from an earlier lockstep run's outputs
//! (`--reference DIR`: its `trajectory.csv`, and its `summary.json`, whose scenario hash must be
//! this scenario's). It is drawn beside the run in the run's figures and compared in its summary.

use std::path::Path;

use nash_agent::scenario::Scenario;
use nash_agent::NashEquilibrium;

use crate::record::{read_csv, Sample};
use crate::summary::{Comparison, Summary};

/// The source of a reference computed in process.
pub const IN_PROCESS: &str = "in-process lockstep";

/// A lockstep run of the scenario, as a real-time run is compared with it.
#[derive(Debug, Clone)]
pub struct Reference {
    /// [`IN_PROCESS`], or the directory it was read from.
    pub source: String,
    /// Its trajectory at the output samples.
    pub samples: Vec<Sample>,
    /// Its metrics, as its own summary has them (measured at every step).
    pub ne_error_final: f64,
    pub ne_error_max_last_10pct: f64,
    pub time_to_0_05: Option<f64>,
    /// The gains it ran with (`summary.json`'s `gains`).
    pub gains: String,
    /// Why the reference run ended early.
    pub failure: Option<String>,
}

/// Why `--reference DIR` cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("--reference {file}: {message}")]
pub struct ReferenceError {
    pub file: String,
    pub message: String,
}

impl Reference {
    /// Runs the scenario in lockstep, in process (x* as the real-time run has it).
    pub fn in_process(s: &Scenario, nash: &NashEquilibrium) -> Reference {
        let done = crate::sim::in_process::run(s, nash.x.clone(), |_, _| {});
        let summary = done.summary(s, nash);
        Reference {
            source: IN_PROCESS.to_string(),
            samples: done.lockstep.recorder.samples,
            ne_error_final: summary.ne_error_final,
            ne_error_max_last_10pct: summary.ne_error_max_last_10pct,
            time_to_0_05: summary.time_to_0_05,
            gains: summary.gains,
            failure: done.failure.map(|e| e.to_string()),
        }
    }

    /// Reads an earlier lockstep run of `s` from its output directory `dir`.
    pub fn load(s: &Scenario, dir: &Path) -> Result<Reference, ReferenceError> {
        let sp = dir.join("summary.json");
        let err = |p: &Path, message: String| ReferenceError { file: p.display().to_string(), message };
        let summary = Summary::read(&sp).map_err(|e| err(&e.path, e.problem.to_string()))?;
        if summary.scenario_hash != s.hash {
            return Err(err(
                &sp,
                format!(
                    "a run of another scenario (`{}`, scenario_hash {}); this one is `{}` ({})",
                    summary.scenario, summary.scenario_hash, s.name, s.hash
                ),
            ));
        }
        if !matches!(summary.mode.as_str(), "in_process" | "distributed") {
            return Err(err(
                &sp,
                format!("mode `{}`: a reference is a lockstep run (in_process or distributed)", summary.mode),
            ));
        }
        let tp = dir.join("trajectory.csv");
        let csv = std::fs::read_to_string(&tp).map_err(|e| err(&tp, format!("cannot read it: {e}")))?;
        let samples = read_csv(s, &csv).map_err(|e| err(&tp, e))?;
        Ok(Reference {
            source: dir.display().to_string(),
            samples,
            ne_error_final: summary.ne_error_final,
            ne_error_max_last_10pct: summary.ne_error_max_last_10pct,
            time_to_0_05: summary.time_to_0_05,
            gains: summary.gains,
            failure: summary.failure,
        })
    }

    /// The reference beside the run's summary. The band ratio is NaN (null, and not printed)
    /// where it means nothing: when the run's plant is robots (the reference is the game on ideal
    /// robots, another plant), or when the reference's band is at round-off (or not a number),
    /// so that any real band would be "10^13 times" it.
    pub fn compare(&self, run: &Summary) -> Comparison {
        let scale = run.nash_equilibrium.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
        let band = self.ne_error_max_last_10pct;
        let at_round_off = band.is_nan() || band <= ROUND_OFF_BANDS * f64::EPSILON * scale;
        let band_ratio = if run.robots.is_some() || at_round_off {
            f64::NAN
        } else {
            run.ne_error_max_last_10pct / self.ne_error_max_last_10pct
        };
        Comparison {
            source: self.source.clone(),
            ne_error_final: self.ne_error_final,
            ne_error_max_last_10pct: self.ne_error_max_last_10pct,
            time_to_0_05: self.time_to_0_05,
            band_ratio,
            gains: self.gains.clone(),
            failure: self.failure.clone(),
        }
    }
}

/// A reference band below this many machine epsilons of the equilibrium's scale is round-off:
/// a ratio against it has no meaning.
const ROUND_OFF_BANDS: f64 = 1e3;

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(horizon: f64) -> Scenario {
        crate::fixtures::example1_rise(horizon)
    }

    /// A lockstep run's outputs, as `nash_coordinator` writes them, in a fresh directory.
    fn lockstep_dir(s: &Scenario, tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("nash-reference-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (summary, done) = crate::sim::in_process::run_scenario(s).unwrap();
        done.lockstep.recorder.write_csv(s, &dir.join("trajectory.csv")).unwrap();
        std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary).unwrap()).unwrap();
        dir
    }

    #[test]
    fn a_band_ratio_without_meaning_is_null_and_not_printed() {
        let s = scenario(0.5);
        let nash = crate::fixtures::nash(&s);
        let (summary, _) = crate::sim::in_process::run_scenario(&s).unwrap();
        let mut r = Reference::in_process(&s, &nash);
        assert!(r.compare(&summary).band_ratio == 1.0, "the same run: ratio 1");
        // A reference at round-off: any band is "10^13 times" it.
        r.ne_error_max_last_10pct = 1e-16;
        let c = r.compare(&summary);
        assert!(c.band_ratio.is_nan() && !c.human().contains("times the reference"), "{}", c.human());
        // Robots: the reference is another plant.
        let r = Reference::in_process(&s, &nash);
        let robots = Scenario::from_yaml(
            include_str!("../../../launch_scripts/scenarios/example1_pi_mujoco.yaml"),
            "example1_pi_mujoco (test)",
        )
        .unwrap();
        let mut on_robots = summary.clone();
        on_robots.robots = robots.plant.external.clone();
        assert!(r.compare(&on_robots).band_ratio.is_nan());
    }

    #[test]
    fn a_reference_read_back_is_the_one_run_in_process() {
        let s = scenario(2.0);
        let (summary, done) = crate::sim::in_process::run_scenario(&s).unwrap();
        let nash =
            nash_agent::Game { players: s.players, dim: s.dim, costs: &s.costs }.solve_nash(&s.initial_action).unwrap();
        let r = Reference::in_process(&s, &nash);
        assert_eq!(r.source, IN_PROCESS);
        assert_eq!(r.ne_error_max_last_10pct, summary.ne_error_max_last_10pct);
        assert_eq!(r.time_to_0_05, summary.time_to_0_05);
        assert_eq!(r.samples.len(), done.lockstep.recorder.samples.len());
        let c = r.compare(&summary);
        assert_eq!(c.band_ratio, 1.0);
        let json = serde_json::to_value(&c).unwrap();
        for key in ["source", "ne_error_final", "ne_error_max_last_10pct", "time_to_0_05", "band_ratio"] {
            assert!(!json[key].is_null(), "{key} in {json}");
        }

        let dir = lockstep_dir(&s, "read");
        let read = Reference::load(&s, &dir).unwrap();
        assert_eq!(read.source, dir.display().to_string());
        assert_eq!((read.ne_error_final, read.ne_error_max_last_10pct), (r.ne_error_final, r.ne_error_max_last_10pct));
        assert_eq!(read.time_to_0_05, r.time_to_0_05);
        // The trajectory is written exactly (shortest round-trip floats).
        assert_eq!(read.samples.len(), r.samples.len());
        for (a, b) in read.samples.iter().zip(&r.samples) {
            assert_eq!((a.t, &a.x, a.ne_error, &a.z_hat, &a.z), (b.t, &b.x, b.ne_error, &b.z_hat, &b.z));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_reference_of_another_scenario_or_a_bad_file_is_refused_naming_the_file() {
        let s = scenario(2.0);
        let other = lockstep_dir(&scenario(3.0), "other");
        let e = Reference::load(&s, &other).unwrap_err().to_string();
        let sp = other.join("summary.json").display().to_string();
        assert!(e.contains(&sp) && e.contains("another scenario"), "{e}");
        let _ = std::fs::remove_dir_all(&other);

        // This scenario, but a real-time run.
        let dir = lockstep_dir(&s, "mode");
        let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
        std::fs::write(dir.join("summary.json"), text.replace("\"in_process\"", "\"realtime\"")).unwrap();
        let e = Reference::load(&s, &dir).unwrap_err().to_string();
        assert!(e.contains(&dir.join("summary.json").display().to_string()) && e.contains("mode `realtime`"), "{e}");
        std::fs::write(dir.join("summary.json"), text).unwrap();

        // A damaged trajectory: the file and the line.
        let tp = dir.join("trajectory.csv");
        let csv = std::fs::read_to_string(&tp).unwrap();
        let mut lines: Vec<&str> = csv.lines().collect();
        lines[5] = "0.04,1,2";
        std::fs::write(&tp, lines.join("\n")).unwrap();
        let e = Reference::load(&s, &dir).unwrap_err().to_string();
        assert!(e.contains(&tp.display().to_string()) && e.contains("line 6"), "{e}");
        std::fs::remove_file(&tp).unwrap();
        let e = Reference::load(&s, &dir).unwrap_err().to_string();
        assert!(e.contains(&tp.display().to_string()) && e.contains("cannot read"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
