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
        let blank = Sample { t: 0.0, x: vec![0.0; nd], ne_error: 0.0, z_hat: vec![0.0; nd], z: vec![0.0; nd], consensus_error: 0.0 };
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
    pub fn record<E: AsRef<[f64]>>(&mut self, step: u64, last: bool, x: &[f64], z_hat: &[f64], z: &[f64], estimates: &[E]) {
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
            smp.t = step as f64 * self.dt;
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
            Some(k) => Some((k + 1) as f64 * self.dt),
        }
    }

    fn max_since(&self, series: &[f64], t0: f64) -> f64 {
        series.iter().enumerate().filter(|(k, _)| *k as f64 * self.dt >= t0 - 1e-12).map(|(_, &e)| e).fold(0.0, f64::max)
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
            ne_error_max_last_10pct: self.max_since(&self.ne_errors, 0.9 * horizon),
            ne_error_max_last_period: s.integration.period.map(|p| self.max_since(&self.ne_errors, horizon - p)),
            period: s.integration.period,
            time_to_0_05: self.settle_time(&self.ne_errors, 0.05),
            time_to_0_01: self.settle_time(&self.ne_errors, 0.01),
            observer_error_final: *self.observer_errors.last().unwrap_or(&f64::NAN),
            observer_error_max_last_10pct: self.max_since(&self.observer_errors, 0.9 * horizon),
            consensus_error_final: self.samples.last().map_or(f64::NAN, |s| s.consensus_error),
            wall_seconds,
            steps_per_second: steps_completed as f64 / wall_seconds.max(1e-9),
            messages: None,
            rounds: None,
            rounds_per_second: None,
            retransmissions: None,
            real_time_factor_achieved: None,
            pacing: None,
            failure: None,
        }
    }

    /// Writes the trajectory: t, every x coordinate, ||x - x*||, every ẑ and z, consensus error.
    pub fn write_csv(&self, s: &Scenario, path: &Path) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        let nd = s.players * s.dim;
        let names: Vec<String> = (0..nd).map(|c| s.coordinate_name(c)).collect();
        let mut header = vec!["t".to_string()];
        header.extend(names.iter().cloned());
        header.push("ne_error".into());
        header.extend(names.iter().map(|n| format!("zhat_{}", &n[1..])));
        header.extend(names.iter().map(|n| format!("z_{}", &n[1..])));
        header.push("consensus_error".into());
        writeln!(w, "{}", header.join(","))?;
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
    pub ne_error_max_last_period: Option<f64>,
    pub period: Option<f64>,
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
    pub pacing: Option<crate::protocol::Pacing>,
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
        s += &format!("  x*            [{}]{}\n", fmt_v(&self.nash_equilibrium), if self.strongly_monotone { "" } else { "  (WARNING: not strongly monotone here)" });
        s += &format!("  x(T)          [{}]\n", fmt_v(&self.final_action));
        s += &format!("  ||x(T) - x*|| {:.3e}   max over last 10%: {:.3e}", self.ne_error_final, self.ne_error_max_last_10pct);
        if let Some(p) = self.ne_error_max_last_period {
            s += &format!("   max over last period: {p:.3e}");
        }
        s += "\n";
        s += &format!("  settles below 0.05 at {}, below 0.01 at {}\n", fmt_t(self.time_to_0_05), fmt_t(self.time_to_0_01));
        s += &format!("  ||z - ẑ|| at T {:.3e} (max over last 10%: {:.3e})\n", self.observer_error_final, self.observer_error_max_last_10pct);
        s += &format!("  {} of {} steps in {:.3} s wall ({:.0} steps/s)", self.steps_completed, self.steps, self.wall_seconds, self.steps_per_second);
        if let (Some(r), Some(rps)) = (self.rounds, self.rounds_per_second) {
            s += &format!("\n  {r} lockstep rounds ({rps:.0} rounds/s, {} retransmitted)", self.retransmissions.unwrap_or(0));
        }
        if let Some(f) = self.real_time_factor_achieved {
            s += &format!("\n  real-time factor achieved {f:.3}");
            if let Some(p) = &self.pacing {
                s += &format!(" (asked {}; {} steps late, at most {:.3} s behind)", p.requested, p.overruns, p.max_lag_seconds);
            }
        }
        if let Some(m) = &self.messages {
            s += &format!("\n  messages: {} sent, {} received, {} refused", m.sent, m.received, m.refused);
        }
        if let Some(f) = &self.failure {
            s += &format!("\n  FAILED: {f}");
        }
        s
    }
}
