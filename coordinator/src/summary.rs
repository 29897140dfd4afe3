//! `summary.json`, typed: [`Summary`], the metrics of a run's records ([`Recorder::summary`]),
//! and the parts that the run that made them adds: message counts, the pacing of a lockstep run
//! ([`Pacing`]), the real-time part ([`RealtimeSummary`]) and the comparison with the lockstep
//! reference ([`Comparison`]). Also what a person reads of it ([`Summary::human`]), and the file
//! read back ([`Summary::read`]): every number as written (JSON has no NaN or infinity: those
//! are written as null, and read back as NaN).
//!
//! Above [`crate::record`] only: the machines and the reference fill these types in; this module
//! knows none of them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Deserializer, Serialize};

use nash_agent::scenario::Scenario;
use nash_msgs::AgeHistogram;

use crate::record::{grid_time, Recorder};

/// `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub scenario_file: Option<String>,
    pub scenario_hash: String,
    pub mode: String,
    pub strategy: String,
    /// The gains that ran, in one line: the players' own (after their parameter overrides).
    pub gains: String,
    /// Each player's observer gains and θ_ij as it ran them.
    #[serde(default)]
    pub player_gains: Vec<PlayerGains>,
    pub players: usize,
    pub dim: usize,
    pub integrator: String,
    #[serde(deserialize_with = "number")]
    pub dt: f64,
    #[serde(deserialize_with = "number")]
    pub horizon: f64,
    pub steps: u64,
    pub steps_completed: u64,
    pub self_estimate: String,
    #[serde(deserialize_with = "numbers")]
    pub nash_equilibrium: Vec<f64>,
    #[serde(deserialize_with = "number")]
    pub nash_residual: f64,
    #[serde(deserialize_with = "number")]
    pub monotonicity: f64,
    pub strongly_monotone: bool,
    #[serde(deserialize_with = "numbers")]
    pub final_action: Vec<f64>,
    #[serde(deserialize_with = "number")]
    pub ne_error_final: f64,
    #[serde(deserialize_with = "number")]
    pub ne_error_max_last_10pct: f64,
    /// The largest ||x - x*|| over the last period of the disturbances (`integration.period`);
    /// null without a period, or for a run shorter than one period.
    pub ne_error_max_last_period: Option<f64>,
    pub period: Option<f64>,
    /// The first time after which ||x - x*|| stays below 0.05 until T, on the step grid (a
    /// multiple of dt, written with dt's decimals); null if it ends above.
    pub time_to_0_05: Option<f64>,
    pub time_to_0_01: Option<f64>,
    #[serde(deserialize_with = "number")]
    pub observer_error_final: f64,
    #[serde(deserialize_with = "number")]
    pub observer_error_max_last_10pct: f64,
    #[serde(deserialize_with = "number")]
    pub consensus_error_final: f64,
    #[serde(deserialize_with = "number")]
    pub wall_seconds: f64,
    #[serde(deserialize_with = "number")]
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
    pub pacing: Option<Pacing>,
    /// DDS Security of the coordinator's participant (distributed runs; null: not secured).
    #[serde(default)]
    pub security: Option<Secured>,
    /// The robots, when they are the plant (`plant.external`): how each player's action maps
    /// to its robot; the state is what the players measured (`sim/robots.rs`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots: Option<nash_agent::robot::ExternalPlant>,
    /// A real-time run (`--mode realtime`): message ages, stale ticks, timer overruns, silences.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime: Option<RealtimeSummary>,
    /// A real-time run: its lockstep reference and how the run compares (`run/reference.rs`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<Comparison>,
    /// Why a run ended early.
    pub failure: Option<String>,
}

/// `summary.json`'s `player_gains[]`: one player's gains as it ran them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlayerGains {
    /// 1-based.
    pub player: usize,
    pub observer: String,
    /// By name: σ, k1, k2 (eq9); ks, c, β (eq12); none for the gradient.
    pub gains: BTreeMap<String, f64>,
    /// θ_ij for every j (eq9/eq12).
    pub theta: Vec<f64>,
    /// They differ from the scenario file's (a parameter override).
    pub overridden: bool,
}

impl PlayerGains {
    /// Each player's gains in `ran` (the scenario as the players ran it), marked where they
    /// differ from `file`'s.
    pub fn of(file: &Scenario, ran: &Scenario) -> Vec<PlayerGains> {
        (0..ran.players)
            .map(|i| {
                let theta = ran.theta_of(i);
                PlayerGains {
                    player: i + 1,
                    observer: ran.gains[i].observer().to_string(),
                    gains: ran.gains[i].named().into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
                    overridden: ran.gains[i] != file.gains[i] || theta != file.theta_of(i),
                    theta,
                }
            })
            .collect()
    }
}

/// Why a `summary.json` could not be read: the file, and what is wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", path.display())]
pub struct SummaryError {
    pub path: PathBuf,
    pub problem: SummaryProblem,
}

/// What is wrong with a `summary.json`.
#[derive(Debug, thiserror::Error)]
pub enum SummaryProblem {
    #[error("cannot read it: {0}")]
    Read(std::io::Error),
    #[error("not a run's summary (JSON): {0}")]
    Json(serde_json::Error),
}

/// A number that may have been written as null (NaN or an infinity), as NaN.
fn number<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Numbers, each of which may have been written as null, with NaN for those.
fn numbers<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}

impl Summary {
    /// Reads a `summary.json` that a run wrote (any kind: in process, distributed, real time, failed).
    pub fn read(path: &Path) -> Result<Summary, SummaryError> {
        let err = |problem| SummaryError { path: path.to_path_buf(), problem };
        let text = std::fs::read_to_string(path).map_err(|e| err(SummaryProblem::Read(e)))?;
        serde_json::from_str(&text).map_err(|e| err(SummaryProblem::Json(e)))
    }

    /// A few lines a person can read.
    pub fn human(&self) -> String {
        let fmt_t = |t: Option<f64>| t.map_or("never".to_string(), |t| format!("{t:.3} s"));
        let fmt_v = |v: &[f64]| v.iter().map(|x| format!("{x:.4}")).collect::<Vec<_>>().join(", ");
        let mut s = String::new();
        // A failed run says so first, before any number that could pass for a result.
        if let Some(f) = &self.failure {
            s += &format!("FAILED: {f}\n");
        }
        s += &format!(
            "scenario {} ({}, {} players, n = {}, {} dt = {} s, T = {} s, {})\n",
            self.scenario, self.strategy, self.players, self.dim, self.integrator, self.dt, self.horizon, self.mode
        );
        s += &format!("  gains         {}\n", self.gains);
        let overridden: Vec<String> =
            self.player_gains.iter().filter(|g| g.overridden).map(|g| g.player.to_string()).collect();
        if !overridden.is_empty() {
            s += &format!(
                "                (as the players ran them: players {} overrode the scenario file's)\n",
                overridden.join(", ")
            );
        }
        s += &format!(
            "  x*            [{}]{}\n",
            fmt_v(&self.nash_equilibrium),
            if self.strongly_monotone { "" } else { "  (WARNING: not strongly monotone here)" }
        );
        if self.steps_completed == 0 && self.ne_error_final.is_nan() {
            s += &format!(
                "  no step integrated: no x(T), no error, no settling time, no figure (0 of {} steps)",
                self.steps
            );
            return self.human_tail(s);
        }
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
        self.human_tail(s)
    }

    /// The lines after the metrics of the records: rounds, pace, security, robots, messages,
    /// the reference and the failure.
    fn human_tail(&self, mut s: String) -> String {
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
        if let Some(sec) = &self.security {
            s += &format!("\n  DDS Security: enclave {} ({})", sec.enclave, sec.strategy);
        }
        if let Some(r) = &self.robots {
            s += &format!(
                "\n  robots: the plant; x_i is robot i's position along {:?} ({:?}); z = dx/dt - u is estimated from the poses, and the reference is this game on ideal robots (dx/dt = u)",
                r.axes, r.source
            );
        }
        if let Some(m) = &self.messages {
            s += &format!("\n  messages: {} sent, {} received, {} refused{}", m.sent, m.received, m.refused, m.kinds());
        }
        if let Some(r) = &self.reference {
            s += &format!("\n  {}", r.human_beside(&self.gains));
        }
        if let Some(f) = &self.failure {
            s += &format!("\n  FAILED: {f}");
        }
        s
    }
}

/// Message counts of a distributed run.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct MessageCounts {
    pub sent: u64,
    pub received: u64,
    pub refused: u64,
    /// The refused messages by kind (`nash_agent::proto::Refusal`); they add up to `refused`.
    /// (Absent from the summaries of older builds.)
    #[serde(default)]
    pub refused_by_kind: BTreeMap<String, u64>,
}

impl MessageCounts {
    /// The refused messages by kind as the summary's lines say them: ` (kind: n; ...)`, or
    /// nothing.
    fn kinds(&self) -> String {
        if self.refused_by_kind.is_empty() {
            return String::new();
        }
        let kinds: Vec<String> = self.refused_by_kind.iter().map(|(k, n)| format!("{k}: {n}")).collect();
        format!(" ({})", kinds.join("; "))
    }

    /// Counts a refused message of `kind`.
    pub fn refuse(&mut self, kind: &str) {
        self.refused += 1;
        match self.refused_by_kind.get_mut(kind) {
            Some(n) => *n += 1,
            None => {
                self.refused_by_kind.insert(kind.to_string(), 1);
            }
        }
    }
}

/// A secured run: the coordinator's enclave and the strategy it was secured under.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Secured {
    pub enclave: String,
    /// `Enforce` or `Permissive`.
    pub strategy: String,
}

/// Pacing against the wall clock (`--real-time-factor`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Pacing {
    #[serde(deserialize_with = "number")]
    pub requested: f64,
    /// Steps that began later than one step's wall time after their due time.
    pub overruns: u64,
    /// The largest delay of a step behind its due time [s].
    #[serde(deserialize_with = "number")]
    pub max_lag_seconds: f64,
    /// The machine's own: has it warned that it cannot keep the pace (not in `summary.json`).
    #[serde(skip)]
    pub(crate) warned: bool,
}

/// A player's silence longer than the hold time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Silence {
    pub player: usize,
    /// Plant time when its control input was set to zero [s].
    #[serde(deserialize_with = "number")]
    pub zeroed_at: f64,
    /// Plant time when it was heard again [s] (None: not before the end).
    pub back_at: Option<f64>,
}

/// A stretch in which this (the plant's) process did not run: stopped (SIGSTOP, a debugger) or
/// starved. Nobody is blamed for it; the plant ran on with the inputs held, as an actuator does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Suspension {
    /// Plant time when the process stopped running [s].
    #[serde(deserialize_with = "number")]
    pub at: f64,
    #[serde(deserialize_with = "number")]
    pub seconds: f64,
}

/// p50, p99 and max of the ages of one topic class [s].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgeStats {
    pub count: u64,
    pub p50: Option<f64>,
    pub p99: Option<f64>,
    #[serde(deserialize_with = "number")]
    pub max: f64,
}

impl AgeStats {
    pub fn of(h: &AgeHistogram) -> AgeStats {
        AgeStats { count: h.count(), p50: h.quantile(0.5), p99: h.quantile(0.99), max: h.max }
    }
}

/// One player's counters, summed over its processes (a restarted player is two).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlayerStats {
    pub player: usize,
    /// The timer rate [Hz] and staleness limit [s] of its latest report (they can be set while
    /// it runs; the scenario's before any report).
    #[serde(deserialize_with = "number")]
    pub rate: f64,
    #[serde(deserialize_with = "number")]
    pub staleness: f64,
    pub ticks: u64,
    pub timer_overruns: u64,
    pub stale_neighbour_ticks: u64,
    pub processes: usize,
}

/// The `realtime` part of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealtimeSummary {
    #[serde(deserialize_with = "number")]
    pub measurement_rate: f64,
    /// The scenario's staleness limit [s] (each player's own, which it may override, is in `players`).
    #[serde(deserialize_with = "number")]
    pub staleness: f64,
    /// The hold time at the end [s] (it can be set while the run goes).
    #[serde(deserialize_with = "number")]
    pub hold: f64,
    /// Message ages (receiver's clock minus sender's stamp) per topic class: measurements and
    /// neighbours' estimates as the players used them at their ticks, control inputs as the
    /// plant received them.
    pub age_measurement: AgeStats,
    pub age_estimates: AgeStats,
    pub age_control: AgeStats,
    pub players: Vec<PlayerStats>,
    pub silences: Vec<Silence>,
    /// Stretches in which the plant's own process did not run (longer than 1 s).
    pub suspensions: Vec<Suspension>,
    pub measurements_sent: u64,
    pub controls_applied: u64,
}

impl RealtimeSummary {
    /// The lines a person reads after a real-time run's summary: message ages, timer overruns,
    /// stale ticks, suspensions of the plant and silences of the players.
    pub fn human(&self) -> String {
        let age = |a: &AgeStats| {
            format!(
                "p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
                a.p50.unwrap_or(0.0) * 1e3,
                a.p99.unwrap_or(0.0) * 1e3,
                a.max * 1e3
            )
        };
        let mut lines = vec![format!(
            "  ages: measurement {}; estimates {}; control {}",
            age(&self.age_measurement),
            age(&self.age_estimates),
            age(&self.age_control)
        )];
        let overruns: Vec<u64> = self.players.iter().map(|p| p.timer_overruns).collect();
        let stale: Vec<u64> = self.players.iter().map(|p| p.stale_neighbour_ticks).collect();
        lines.push(format!("  timer overruns per player {overruns:?}; stale neighbour ticks {stale:?}"));
        for x in &self.suspensions {
            lines.push(format!(
                "  this process (the plant) was suspended for {:.3} s from t = {:.3} s: no player blamed",
                x.seconds, x.at
            ));
        }
        for x in &self.silences {
            lines.push(format!(
                "  player {} silent: control input zero from t = {:.3} s{}",
                x.player,
                x.zeroed_at,
                x.back_at.map_or(" to the end".to_string(), |b| format!(", back at t = {b:.3} s"))
            ));
        }
        lines.join("\n")
    }
}

/// `summary.json`'s `reference`: the reference's metrics beside the run's.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Comparison {
    pub source: String,
    #[serde(deserialize_with = "number")]
    pub ne_error_final: f64,
    #[serde(deserialize_with = "number")]
    pub ne_error_max_last_10pct: f64,
    pub time_to_0_05: Option<f64>,
    /// The real-time band over the reference band: the run's `ne_error_max_last_10pct` over the
    /// reference's.
    #[serde(deserialize_with = "number")]
    pub band_ratio: f64,
    /// The gains the reference ran with (the run's own when it was run in process after it).
    #[serde(default)]
    pub gains: String,
    pub failure: Option<String>,
}

impl Comparison {
    /// One line of the console summary.
    pub fn human(&self) -> String {
        let t = self.time_to_0_05.map_or("never".to_string(), |t| format!("{t:.3} s"));
        let failed = self.failure.as_ref().map_or(String::new(), |f| format!(" (FAILED: {f})"));
        // NaN where a ratio has no meaning (`Reference::compare`): not printed.
        let ratio = if self.band_ratio.is_nan() {
            String::new()
        } else {
            format!("; real-time band {:.2} times the reference's", self.band_ratio)
        };
        format!(
            "lockstep reference ({}): ||x(T) - x*|| {:.3e}, max over last 10% {:.3e}, below 0.05 at {t}{ratio}{failed}",
            self.source, self.ne_error_final, self.ne_error_max_last_10pct
        )
    }

    /// The comparison's line, with a warning when the reference ran other gains than the run
    /// (`run_gains`).
    pub fn human_beside(&self, run_gains: &str) -> String {
        let line = self.human();
        if self.gains.is_empty() || self.gains == run_gains {
            return line;
        }
        format!("{line}\n  WARNING: the reference ran other gains ({}) than this run ({run_gains})", self.gains)
    }
}

/// The metrics of a run's records.
impl Recorder {
    /// The first time after which `series` stays below `v` until the end; None if it ends at or
    /// above v.
    fn settle_time(&self, series: &[f64], v: f64) -> Option<f64> {
        if series.is_empty() {
            // No record at all (a run that never started) settles nowhere.
            return None;
        }
        match series.iter().rposition(|&e| e >= v) {
            None => Some(0.0),
            Some(k) if k + 1 == series.len() => None,
            Some(k) => Some(grid_time(k as u64 + 1, self.dt)),
        }
    }

    /// The largest value of `series` (one per step) from step `first` on; NaN (null in
    /// `summary.json`) when there is none, as for a run that ended before `first`.
    fn max_from(series: &[f64], first: u64) -> f64 {
        // f64::max ignores NaN, so the fold's start only shows when the range is empty.
        series.iter().skip(first as usize).copied().fold(f64::NAN, f64::max)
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
            player_gains: PlayerGains::of(s, s),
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
            security: None,
            robots: None,
            realtime: None,
            reference: None,
            failure: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_that_cannot_be_read_is_refused_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("nash-summary-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let sp = dir.join("summary.json");
        let e = Summary::read(&sp).unwrap_err();
        assert_eq!(e.path, sp);
        assert!(matches!(e.problem, SummaryProblem::Read(_)));
        assert!(e.to_string().starts_with(&format!("{}: cannot read it: ", sp.display())), "{e}");
        for (text, says) in [("{\"scenario\": ", "EOF"), ("{\"scenario\": \"x\"}", "missing field")] {
            std::fs::write(&sp, text).unwrap();
            let e = Summary::read(&sp).unwrap_err();
            assert!(matches!(e.problem, SummaryProblem::Json(_)));
            let m = e.to_string();
            assert!(
                m.starts_with(&format!("{}: not a run's summary (JSON): ", sp.display())) && m.contains(says),
                "{m}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn refused_messages_are_counted_by_kind_and_read_back_from_old_summaries_too() {
        let mut m = MessageCounts::default();
        for kind in ["control from an unpinned participant", "join of another run", "join of another run"] {
            m.refuse(kind);
        }
        assert_eq!(m.refused, 3);
        assert_eq!(m.refused_by_kind.values().sum::<u64>(), m.refused);
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(
            json,
            r#"{"sent":0,"received":0,"refused":3,"refused_by_kind":{"control from an unpinned participant":1,"join of another run":2}}"#
        );
        let back: MessageCounts = serde_json::from_str(&json).unwrap();
        assert_eq!(back.refused_by_kind, m.refused_by_kind);
        let old: MessageCounts = serde_json::from_str(r#"{"sent":5,"received":4,"refused":1}"#).unwrap();
        assert!(old.refused == 1 && old.refused_by_kind.is_empty());
    }

    #[test]
    fn a_real_time_runs_lines_say_its_ages_counters_suspensions_and_silences() {
        let ages =
            |ms: f64| AgeStats { count: 10, p50: Some(ms * 1e-3), p99: Some(2.0 * ms * 1e-3), max: 3.0 * ms * 1e-3 };
        let player = |p: usize, overruns: u64| PlayerStats {
            player: p,
            rate: 100.0,
            staleness: 0.05,
            ticks: 1000,
            timer_overruns: overruns,
            stale_neighbour_ticks: 2 * overruns,
            processes: 1,
        };
        let mut r = RealtimeSummary {
            measurement_rate: 100.0,
            staleness: 0.05,
            hold: 0.5,
            age_measurement: ages(1.0),
            age_estimates: ages(2.0),
            age_control: AgeStats { count: 0, p50: None, p99: None, max: 0.0 },
            players: vec![player(1, 0), player(2, 3)],
            silences: vec![],
            suspensions: vec![],
            measurements_sent: 2000,
            controls_applied: 1990,
        };
        assert_eq!(
            r.human(),
            "  ages: measurement p50 1.00 ms, p99 2.00 ms, max 3.00 ms; estimates p50 2.00 ms, p99 4.00 ms, max 6.00 ms; control p50 0.00 ms, p99 0.00 ms, max 0.00 ms\n  timer overruns per player [0, 3]; stale neighbour ticks [0, 6]"
        );
        r.suspensions.push(Suspension { at: 4.25, seconds: 1.5 });
        r.silences.push(Silence { player: 2, zeroed_at: 7.0, back_at: Some(9.5) });
        r.silences.push(Silence { player: 1, zeroed_at: 12.0, back_at: None });
        let lines: Vec<String> = r.human().lines().skip(2).map(String::from).collect();
        assert_eq!(
            lines,
            [
                "  this process (the plant) was suspended for 1.500 s from t = 4.250 s: no player blamed",
                "  player 2 silent: control input zero from t = 7.000 s, back at t = 9.500 s",
                "  player 1 silent: control input zero from t = 12.000 s to the end",
            ]
        );
    }
}
