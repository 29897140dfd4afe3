//! The run's bookkeeping: samples of the trajectory, the error metrics, the summary (JSON) and
//! the trajectory (CSV).

use std::io::Write;
use std::path::Path;

use serde::Serialize;

use nash_agent::scenario::Scenario;

/// One output sample.
#[derive(Debug, Clone)]
pub struct Sample {
    pub t: f64,
    pub x: Vec<f64>,
    pub ne_error: f64,
    pub z_hat: Vec<f64>,
    pub z: Vec<f64>,
    pub consensus_error: f64,
}

/// Collects the run as it goes.
#[derive(Debug, Clone)]
pub struct Recorder {
    pub x_star: Vec<f64>,
    pub dt: f64,
    pub stride: u64,
    pub samples: Vec<Sample>,
    /// ||x - x*|| at the start of every step (and at T).
    pub ne_errors: Vec<f64>,
    /// ||z - ẑ|| at the start of every step (and at T).
    pub observer_errors: Vec<f64>,
    pub final_action: Vec<f64>,
    /// Samples allocated before the run and filled as it goes, so that recording allocates
    /// nothing in the step loop.
    spare: Vec<Sample>,
}

/// The number of decimals that write the step `dt` exactly (0.001 → 3, 0.0005 → 4, 0.25 → 2;
/// at most 12).
pub fn step_decimals(dt: f64) -> i32 {
    (0..12)
        .find(|&d| {
            let scaled = dt * 10f64.powi(d);
            (scaled - scaled.round()).abs() <= 1e-9 * scaled.abs().max(1.0)
        })
        .unwrap_or(12)
}

/// The time of step `k` on the grid of step `dt`: k·dt rounded to the decimals of dt, so that
/// it prints as the step writes it (0.35, not 0.35000000000000003).
pub fn grid_time(k: u64, dt: f64) -> f64 {
    let scale = 10f64.powi(step_decimals(dt));
    (k as f64 * dt * scale).round() / scale
}

/// The Euclidean distance ||a - b||.
pub fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt()
}

impl Recorder {
    pub fn new(s: &Scenario, x_star: Vec<f64>) -> Recorder {
        let cap = s.integration.steps as usize + 1;
        // A sample at every stride, and one at T.
        let samples = (s.integration.steps / s.integration.output_stride) as usize + 2;
        let nd = s.players * s.dim;
        let blank = Sample {
            t: 0.0,
            x: vec![0.0; nd],
            ne_error: 0.0,
            z_hat: vec![0.0; nd],
            z: vec![0.0; nd],
            consensus_error: 0.0,
        };
        Recorder {
            x_star,
            dt: s.integration.dt,
            stride: s.integration.output_stride,
            samples: Vec::with_capacity(samples),
            spare: vec![blank; samples],
            ne_errors: Vec::with_capacity(cap),
            observer_errors: Vec::with_capacity(cap),
            final_action: s.initial_action.clone(),
        }
    }

    /// Records the state at the start of step `step` (stage 0). `estimates` are the players'
    /// published y_i, concatenated.
    pub fn record<E: AsRef<[f64]>>(
        &mut self,
        step: u64,
        last: bool,
        x: &[f64],
        z_hat: &[f64],
        z: &[f64],
        estimates: &[E],
    ) {
        let e = distance(x, &self.x_star);
        self.ne_errors.push(e);
        self.observer_errors.push(distance(z, z_hat));
        self.final_action.copy_from_slice(x);
        if step.is_multiple_of(self.stride) || last {
            let consensus_error = estimates.iter().map(|y| distance(y.as_ref(), x).powi(2)).sum::<f64>().sqrt();
            let mut smp = self.spare.pop().unwrap_or_else(|| Sample {
                t: 0.0,
                x: vec![0.0; x.len()],
                ne_error: 0.0,
                z_hat: vec![0.0; z_hat.len()],
                z: vec![0.0; z.len()],
                consensus_error: 0.0,
            });
            smp.t = grid_time(step, self.dt);
            smp.x.copy_from_slice(x);
            smp.z_hat.copy_from_slice(z_hat);
            smp.z.copy_from_slice(z);
            (smp.ne_error, smp.consensus_error) = (e, consensus_error);
            self.samples.push(smp);
        }
    }

    /// The first time after which `series` stays below `v` until the end; None if it ends at or
    /// above v.
    fn settle_time(&self, series: &[f64], v: f64) -> Option<f64> {
        match series.iter().rposition(|&e| e >= v) {
            None => Some(0.0),
            Some(k) if k + 1 == series.len() => None,
            Some(k) => Some(grid_time(k as u64 + 1, self.dt)),
        }
    }

    /// The largest value of `series` (one per step) from step `first` on.
    fn max_from(series: &[f64], first: u64) -> f64 {
        series.iter().skip(first as usize).copied().fold(0.0, f64::max)
    }

    /// The first step at or after time t0 (on the grid: t0 = 18 s with dt = 1 ms is step 18000).
    fn first_step_at(&self, t0: f64) -> u64 {
        (t0 / self.dt - 1e-9).ceil().max(0.0) as u64
    }

    /// The largest ||x - x*|| over the last period of the disturbances, from T - period to T;
    /// None for a run shorter than one period (its "last period" would be the start-up).
    fn max_last_period(&self, horizon: f64, period: f64) -> Option<f64> {
        (horizon >= period).then(|| Self::max_from(&self.ne_errors, self.first_step_at(horizon - period)))
    }

    /// The run's summary.
    pub fn summary(&self, s: &Scenario, mode: &str, wall_seconds: f64, nash: &nash_agent::NashEquilibrium) -> Summary {
        let horizon = s.integration.horizon;
        let steps = s.integration.steps;
        // Steps actually integrated (fewer than `steps` when a run ended early).
        let steps_completed = (self.ne_errors.len() as u64).saturating_sub(1).min(steps);
        Summary {
            scenario: s.name.clone(),
            scenario_file: s.file.as_ref().map(|p| p.display().to_string()),
            scenario_hash: s.hash.clone(),
            mode: mode.to_string(),
            strategy: s.observer.name().to_string(),
            gains: s.gains_label(),
            players: s.players,
            dim: s.dim,
            integrator: s.integration.method.name().to_string(),
            dt: s.integration.dt,
            horizon,
            steps,
            steps_completed,
            self_estimate: format!("{:?}", s.self_estimate).to_lowercase(),
            nash_equilibrium: self.x_star.clone(),
            nash_residual: nash.residual,
            monotonicity: nash.monotonicity,
            strongly_monotone: nash.strongly_monotone,
            final_action: self.final_action.clone(),
            ne_error_final: *self.ne_errors.last().unwrap_or(&f64::NAN),
            ne_error_max_last_10pct: Self::max_from(&self.ne_errors, self.first_step_at(0.9 * horizon)),
            ne_error_max_last_period: s.integration.period.and_then(|p| self.max_last_period(horizon, p)),
            period: s.integration.period,
            time_to_0_05: self.settle_time(&self.ne_errors, 0.05),
            time_to_0_01: self.settle_time(&self.ne_errors, 0.01),
            observer_error_final: *self.observer_errors.last().unwrap_or(&f64::NAN),
            observer_error_max_last_10pct: Self::max_from(&self.observer_errors, self.first_step_at(0.9 * horizon)),
            consensus_error_final: self.samples.last().map_or(f64::NAN, |s| s.consensus_error),
            wall_seconds,
            steps_per_second: steps_completed as f64 / wall_seconds.max(1e-9),
            messages: None,
            rounds: None,
            rounds_per_second: None,
            retransmissions: None,
            real_time_factor_achieved: None,
            pacing: None,
            realtime: None,
            reference: None,
            failure: None,
        }
    }

    /// Writes the trajectory: t, every x coordinate, ||x - x*||, every ẑ and z, consensus error.
    pub fn write_csv(&self, s: &Scenario, path: &Path) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "{}", csv_header(s).join(","))?;
        for smp in &self.samples {
            let mut row = vec![format!("{}", smp.t)];
            row.extend(smp.x.iter().map(|v| format!("{v:e}")));
            row.push(format!("{:e}", smp.ne_error));
            row.extend(smp.z_hat.iter().map(|v| format!("{v:e}")));
            row.extend(smp.z.iter().map(|v| format!("{v:e}")));
            row.push(format!("{:e}", smp.consensus_error));
            writeln!(w, "{}", row.join(","))?;
        }
        w.flush()
    }
}

/// The columns of `trajectory.csv`.
fn csv_header(s: &Scenario) -> Vec<String> {
    let names: Vec<String> = (0..s.players * s.dim).map(|c| s.coordinate_name(c)).collect();
    let mut header = vec!["t".to_string()];
    header.extend(names.iter().cloned());
    header.push("ne_error".into());
    header.extend(names.iter().map(|n| format!("zhat_{}", &n[1..])));
    header.extend(names.iter().map(|n| format!("z_{}", &n[1..])));
    header.push("consensus_error".into());
    header
}

/// Reads the samples of a `trajectory.csv` that [`Recorder::write_csv`] wrote for scenario `s`;
/// the error names the line (its columns must be this scenario's).
pub fn read_csv(s: &Scenario, text: &str) -> Result<Vec<Sample>, String> {
    let mut lines = text.lines();
    let want = csv_header(s).join(",");
    match lines.next() {
        Some(h) if h.trim_end() == want => {}
        Some(h) => return Err(format!("line 1: columns `{h}` are not this scenario's (`{want}`)")),
        None => return Err("empty".into()),
    }
    let nd = s.players * s.dim;
    let mut samples = Vec::new();
    for (k, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("line {}: {e}", k + 2))?;
        if v.len() != 3 * nd + 3 {
            return Err(format!("line {}: {} values, the header has {}", k + 2, v.len(), 3 * nd + 3));
        }
        samples.push(Sample {
            t: v[0],
            x: v[1..=nd].to_vec(),
            ne_error: v[nd + 1],
            z_hat: v[nd + 2..2 * nd + 2].to_vec(),
            z: v[2 * nd + 2..3 * nd + 2].to_vec(),
            consensus_error: v[3 * nd + 2],
        });
    }
    if samples.is_empty() {
        return Err("no samples after the header".into());
    }
    Ok(samples)
}

/// Message counts of a distributed run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MessageCounts {
    pub sent: u64,
    pub received: u64,
    pub refused: u64,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub scenario_file: Option<String>,
    pub scenario_hash: String,
    pub mode: String,
    pub strategy: String,
    pub gains: String,
    pub players: usize,
    pub dim: usize,
    pub integrator: String,
    pub dt: f64,
    pub horizon: f64,
    pub steps: u64,
    pub steps_completed: u64,
    pub self_estimate: String,
    pub nash_equilibrium: Vec<f64>,
    pub nash_residual: f64,
    pub monotonicity: f64,
    pub strongly_monotone: bool,
    pub final_action: Vec<f64>,
    pub ne_error_final: f64,
    pub ne_error_max_last_10pct: f64,
    /// The largest ||x - x*|| over the last period of the disturbances (`integration.period`);
    /// null without a period, or for a run shorter than one period.
    pub ne_error_max_last_period: Option<f64>,
    pub period: Option<f64>,
    /// The first time after which ||x - x*|| stays below 0.05 until T, on the step grid (a
    /// multiple of dt, written with dt's decimals); null if it ends above.
    pub time_to_0_05: Option<f64>,
    pub time_to_0_01: Option<f64>,
    pub observer_error_final: f64,
    pub observer_error_max_last_10pct: f64,
    pub consensus_error_final: f64,
    pub wall_seconds: f64,
    pub steps_per_second: f64,
    pub messages: Option<MessageCounts>,
    /// Lockstep rounds (distributed runs).
    pub rounds: Option<u64>,
    pub rounds_per_second: Option<f64>,
    /// Rounds sent again because an answer was late (distributed runs).
    pub retransmissions: Option<u64>,
    /// Simulated seconds per wall second (distributed runs).
    pub real_time_factor_achieved: Option<f64>,
    /// `--real-time-factor`: what was asked, how many steps began late, the largest lag.
    pub pacing: Option<crate::proto::lockstep::Pacing>,
    /// A real-time run (`--mode realtime`): message ages, stale ticks, timer overruns, silences.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime: Option<crate::proto::realtime::RealtimeSummary>,
    /// A real-time run: its lockstep reference and how the run compares (`reference.rs`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<crate::run::reference::Comparison>,
    /// Why a run ended early.
    pub failure: Option<String>,
}

impl Summary {
    /// A few lines a person can read.
    pub fn human(&self) -> String {
        let fmt_t = |t: Option<f64>| t.map_or("never".to_string(), |t| format!("{t:.3} s"));
        let fmt_v = |v: &[f64]| v.iter().map(|x| format!("{x:.4}")).collect::<Vec<_>>().join(", ");
        let mut s = String::new();
        s += &format!(
            "scenario {} ({}, {} players, n = {}, {} dt = {} s, T = {} s, {})\n",
            self.scenario, self.strategy, self.players, self.dim, self.integrator, self.dt, self.horizon, self.mode
        );
        s += &format!("  gains         {}\n", self.gains);
        s += &format!(
            "  x*            [{}]{}\n",
            fmt_v(&self.nash_equilibrium),
            if self.strongly_monotone { "" } else { "  (WARNING: not strongly monotone here)" }
        );
        s += &format!("  x(T)          [{}]\n", fmt_v(&self.final_action));
        s += &format!(
            "  ||x(T) - x*|| {:.3e}   max over last 10%: {:.3e}",
            self.ne_error_final, self.ne_error_max_last_10pct
        );
        match (self.ne_error_max_last_period, self.period) {
            (Some(m), _) => s += &format!("   max over last period: {m:.3e}"),
            (None, Some(p)) => s += &format!("   (no full period of {p:.3} s: the run is shorter)"),
            (None, None) => {}
        }
        s += "\n";
        s += &format!(
            "  settles below 0.05 at {}, below 0.01 at {}\n",
            fmt_t(self.time_to_0_05),
            fmt_t(self.time_to_0_01)
        );
        s += &format!(
            "  ||z - ẑ|| at T {:.3e} (max over last 10%: {:.3e})\n",
            self.observer_error_final, self.observer_error_max_last_10pct
        );
        s += &format!(
            "  {} of {} steps in {:.3} s wall ({:.0} steps/s)",
            self.steps_completed, self.steps, self.wall_seconds, self.steps_per_second
        );
        if let (Some(r), Some(rps)) = (self.rounds, self.rounds_per_second) {
            s += &format!(
                "\n  {r} lockstep rounds ({rps:.0} rounds/s, {} retransmitted)",
                self.retransmissions.unwrap_or(0)
            );
        }
        if let Some(f) = self.real_time_factor_achieved {
            s += &format!("\n  real-time factor achieved {f:.3}");
            if let Some(p) = &self.pacing {
                s += &format!(
                    " (asked {}; {} steps late, at most {:.3} s behind)",
                    p.requested, p.overruns, p.max_lag_seconds
                );
            }
        }
        if let Some(m) = &self.messages {
            s += &format!("\n  messages: {} sent, {} received, {} refused", m.sent, m.received, m.refused);
        }
        if let Some(r) = &self.reference {
            s += &format!("\n  {}", r.human());
        }
        if let Some(f) = &self.failure {
            s += &format!("\n  FAILED: {f}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_on_the_step_grid_print_as_the_step_writes_them() {
        assert_eq!(step_decimals(0.001), 3);
        assert_eq!(step_decimals(0.0005), 4);
        assert_eq!(step_decimals(0.25), 2);
        assert_eq!(step_decimals(1.0), 0);
        // 350 * 0.001 is 0.35000000000000003 in floating point, 2667 * 0.001 2.6670000000000003.
        assert_ne!(format!("{}", 350.0 * 0.001), "0.35");
        assert_eq!(format!("{}", grid_time(350, 0.001)), "0.35");
        assert_eq!(format!("{}", grid_time(2667, 0.001)), "2.667");
        assert_eq!(serde_json::to_string(&grid_time(2667, 0.001)).unwrap(), "2.667");
        assert_eq!(format!("{}", grid_time(7, 0.0005)), "0.0035");
        assert_eq!(grid_time(20_000, 0.001), 20.0);
    }

    fn scenario(horizon: f64) -> Scenario {
        let text = include_str!("../../launch_scripts/scenarios/example1_rise.yaml")
            .replace("  horizon: 20", &format!("  horizon: {horizon}"));
        Scenario::from_yaml(&text, "example1_rise (test)").unwrap()
    }

    #[test]
    fn a_run_shorter_than_one_period_has_no_last_period_maximum() {
        let s = scenario(4.0);
        let p = s.integration.period.expect("example 1 has a period");
        assert!(p > 4.0);
        let (summary, _) = crate::sim::in_process::run_scenario(&s).unwrap();
        assert_eq!(summary.ne_error_max_last_period, None);
        let json = serde_json::to_value(&summary).unwrap();
        assert!(json["ne_error_max_last_period"].is_null());
        assert!(summary.human().contains("no full period"), "{}", summary.human());
        // A run of one period and a bit has one.
        let s = scenario(7.0);
        let (summary, done) = crate::sim::in_process::run_scenario(&s).unwrap();
        let m = summary.ne_error_max_last_period.unwrap();
        let rec = &done.lockstep.recorder;
        let first = (7.0 - p) / s.integration.dt;
        let want =
            rec.ne_errors.iter().enumerate().filter(|(k, _)| *k as f64 >= first).map(|(_, &e)| e).fold(0.0, f64::max);
        assert_eq!(m, want);
        assert!(m < rec.ne_errors[0], "the start-up error is not in the last period");
    }

    #[test]
    fn the_summary_and_the_trajectory_have_no_float_noise_in_times() {
        let s = scenario(3.0);
        let (summary, done) = crate::sim::in_process::run_scenario(&s).unwrap();
        let json = serde_json::to_string(&summary).unwrap();
        for key in ["time_to_0_05", "time_to_0_01"] {
            let v = serde_json::to_value(&summary).unwrap()[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key} is reached in 3 s"));
            let text = format!("{v}");
            let decimals = text.split_once('.').map_or(0, |(_, d)| d.len());
            assert!(decimals <= 3, "{key} = {text} in {json}");
            let k = (v / s.integration.dt).round();
            assert_eq!(v, grid_time(k as u64, s.integration.dt), "{key} is on the grid");
        }
        let dir = std::env::temp_dir().join(format!("nash-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("trajectory.csv");
        done.lockstep.recorder.write_csv(&s, &csv).unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        let ts: Vec<&str> = text.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
        assert_eq!(ts.len(), 301);
        for (n, t) in ts.iter().enumerate() {
            let decimals = t.split_once('.').map_or(0, |(_, d)| d.len());
            assert!(decimals <= 2, "row {n}: t = {t}");
            assert_eq!(t.parse::<f64>().unwrap(), grid_time(n as u64 * 10, 0.001));
        }
        assert_eq!(ts[35], "0.35");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
