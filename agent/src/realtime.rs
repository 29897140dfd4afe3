//! The player's side of a real-time run (`--mode realtime`), as a deterministic state machine
//! with no I/O and no clock of its own: it takes received messages and timer ticks, each with
//! the time it happens at on the clock every node shares (seconds; CLOCK_REALTIME in the
//! shells, virtual time in the tests), and hands back what to publish
//! ([`RealtimePlayer::poll_transmit`]) and when it next needs a tick
//! ([`RealtimePlayer::poll_timeout`]).
//!
//! Nobody waits for anybody. At every tick of its timer (its own rate) the player takes the
//! latest measurement of its action x_i and the latest estimates y_k of each neighbour, holds
//! them over the interval since its last tick, and integrates its consensus estimator and
//! observer over that interval in steps of the scenario's dt (the same [`Player`] equations as
//! a lockstep run: eq9 or eq12); then it publishes its estimates and its control input (eq8 =
//! eq11) at its new state. A neighbour whose latest estimates are older than the staleness limit
//! counts as a lost link for the tick (the paper's communication loss, a_ik = 0), and the
//! scenario's outage windows apply on top. Every message carries the sender's stamp, so that a
//! receiver knows its age.

use std::collections::VecDeque;

use nash_msgs::{phase, Control, Estimates as EstimatesMsg, Join, Measurement, Peer, Report, RunStatus};
use tracing::{info, warn};

use crate::integrator::Stepper;
use crate::player::{ControlInput, Estimates, Player};
use crate::scenario::{Method, PlayerSpec, SelfEstimate};

/// Ages of messages (receiver's clock minus sender's stamp), in a histogram of
/// [`AgeHistogram::PER_OCTAVE`] bins per octave from 1 µs: bin b holds [2^(b/8), 2^((b+1)/8)) µs
/// (bin 0 also everything below 1 µs, the last bin everything above ~16 s).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AgeHistogram {
    pub bins: Vec<u32>,
    pub max: f64,
}

impl AgeHistogram {
    pub const PER_OCTAVE: f64 = 8.0;
    pub const BINS: usize = 8 * 24;

    pub fn add(&mut self, age: f64) {
        let us = (age * 1e6).max(1.0);
        let b = ((us.log2() * Self::PER_OCTAVE) as usize).min(Self::BINS - 1);
        if self.bins.len() <= b {
            self.bins.resize(b + 1, 0);
        }
        self.bins[b] = self.bins[b].saturating_add(1);
        self.max = self.max.max(age);
    }

    /// Adds another histogram's counts (and its max).
    pub fn merge(&mut self, bins: &[u32], max: f64) {
        if self.bins.len() < bins.len() {
            self.bins.resize(bins.len().min(Self::BINS), 0);
        }
        for (a, &b) in self.bins.iter_mut().zip(bins) {
            *a = a.saturating_add(b);
        }
        self.max = self.max.max(max);
    }

    pub fn count(&self) -> u64 {
        self.bins.iter().map(|&c| c as u64).sum()
    }

    /// The q-quantile [s], as the geometric middle of its bin (within 4.4 % of the true value);
    /// None when empty.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let n = self.count();
        if n == 0 {
            return None;
        }
        let rank = ((q * n as f64).ceil() as u64).clamp(1, n);
        let mut seen = 0;
        for (b, &c) in self.bins.iter().enumerate() {
            seen += c as u64;
            if seen >= rank {
                let mid = 2f64.powf((b as f64 + 0.5) / Self::PER_OCTAVE) * 1e-6;
                return Some(mid.min(self.max));
            }
        }
        Some(self.max)
    }
}

/// What a real-time player needs besides its [`PlayerSpec`]. Times in seconds.
#[derive(Debug, Clone)]
pub struct RealtimePlayerConfig {
    pub scenario_hash: String,
    pub node_name: String,
    /// Join only this run (default: the run of any coordinator with the same scenario).
    pub run_id: Option<String>,
    /// This player's own DDS participant: it is admitted when the coordinator lists it.
    pub me: Peer,
    /// The timer rate [Hz].
    pub rate: f64,
    /// A neighbour's latest estimates older than this count as a lost link for the tick.
    pub staleness: f64,
    /// The coordinator silent this long while running ends the player.
    pub timeout: f64,
    /// Not admitted within this time ends the player.
    pub startup_timeout: f64,
    pub join_interval: f64,
    /// How often to send the coordinator a [`Report`].
    pub report_interval: f64,
}

/// A setting a real-time machine refuses: not a finite number above 0. (The shells check each
/// parameter's range first; the machines still guard themselves.)
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what} must be a finite number above 0, got {value}")]
pub struct InvalidSetting {
    pub what: &'static str,
    pub value: f64,
}

impl InvalidSetting {
    /// `value` if it is finite and above 0.
    pub fn check(what: &'static str, value: f64) -> Result<f64, InvalidSetting> {
        if value > 0.0 && value.is_finite() {
            Ok(value)
        } else {
            Err(InvalidSetting { what, value })
        }
    }
}

/// Something to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum RealtimeTransmit {
    Join(Join),
    Estimates(EstimatesMsg),
    Control(Control),
    Report(Report),
}

/// How a real-time player ended.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RealtimeOutcome {
    #[error("run {run_id} done at t = {t} (||x - x*|| = {ne_error:.3e})")]
    Done { run_id: String, t: f64, ne_error: f64 },
    #[error("the coordinator ended the run: {0}")]
    CoordinatorFailed(String),
    #[error("no coordinator admitted this player within {0} s")]
    NotAdmitted(f64),
    #[error("the coordinator has been silent for {0} s; it is gone")]
    CoordinatorSilent(f64),
    #[error("at t = {t} s: {message}")]
    Stage { t: f64, message: String },
}

/// The counters a real-time player reports.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RealtimeCounts {
    pub ticks: u64,
    /// Ticks that fired a whole period or more after they were due.
    pub overruns: u64,
    /// (tick, neighbour) pairs whose latest estimates were older than the staleness limit (or
    /// missing): a lost link for that tick.
    pub stale_neighbour_ticks: u64,
    pub received: u64,
    pub refused: u64,
    pub measurement_ages: AgeHistogram,
    pub estimates_ages: AgeHistogram,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Joining,
    Running,
    Ended,
}

/// The integration clock, set at the first tick that holds a measurement: the plant time
/// `t0` at our clock's `at`, and the steps integrated since.
#[derive(Debug, Clone, Copy)]
struct Clock {
    t0: f64,
    at: f64,
    steps: u64,
}

/// The longest interval a tick integrates over [s]: a longer one means this process did not run
/// (stopped, or starved; the lockstep machines' threshold, `protocol::SUSPENSION`), and its
/// held measurement and estimates say nothing of that stretch. Then only one timer period is
/// integrated (the clock jumps over the rest), and the tick counts as an overrun.
const MAX_INTERVAL_PER_TICK: f64 = crate::protocol::SUSPENSION.as_secs_f64();

/// One player's real-time machine.
pub struct RealtimePlayer {
    player: Player,
    cfg: RealtimePlayerConfig,
    me: u32,
    index: usize,
    dim: usize,
    players: usize,
    method: Method,
    dt: f64,
    self_estimate: SelfEstimate,
    neighbours: Vec<usize>,
    period: f64,
    phase: Phase,
    run_id: Option<String>,
    coordinator: Option<Peer>,
    roster: Vec<Peer>,
    measurement: Option<Measurement>,
    /// Each neighbour's latest estimates (indexed like `neighbours`).
    latest: Vec<Option<EstimatesMsg>>,
    clock: Option<Clock>,
    next_tick: f64,
    began: f64,
    last_heard: f64,
    next_join: f64,
    next_report: f64,
    outcome: Option<RealtimeOutcome>,
    out: VecDeque<RealtimeTransmit>,
    /// Scratch: the neighbour messages of a stage, and the control input.
    received: Vec<Estimates>,
    control: ControlInput,
    pub counts: RealtimeCounts,
}

impl RealtimePlayer {
    pub fn new(spec: PlayerSpec, cfg: RealtimePlayerConfig, now: f64) -> RealtimePlayer {
        let neighbours: Vec<usize> = spec.neighbours.iter().map(|&(k, _)| k).collect();
        RealtimePlayer {
            me: (spec.index + 1) as u32,
            index: spec.index,
            dim: spec.dim,
            players: spec.players,
            method: spec.method,
            dt: spec.dt,
            self_estimate: spec.self_estimate,
            latest: vec![None; neighbours.len()],
            neighbours,
            period: 1.0 / cfg.rate,
            player: Player::new(spec),
            run_id: cfg.run_id.clone(),
            phase: Phase::Joining,
            coordinator: None,
            roster: Vec::new(),
            measurement: None,
            clock: None,
            next_tick: now,
            began: now,
            last_heard: now,
            next_join: now,
            next_report: now,
            outcome: None,
            out: VecDeque::new(),
            received: Vec::new(),
            control: ControlInput { player: 0, u: Vec::new(), z_hat: Vec::new() },
            counts: RealtimeCounts::default(),
            cfg,
        }
    }

    pub fn player_number(&self) -> u32 {
        self.me
    }

    pub fn poll_transmit(&mut self) -> Option<RealtimeTransmit> {
        self.out.pop_front()
    }

    /// When [`RealtimePlayer::handle_timeout`] must be called next (None: ended).
    pub fn poll_timeout(&self) -> Option<f64> {
        match self.phase {
            Phase::Ended => None,
            Phase::Joining => Some(self.next_join.min(self.began + self.cfg.startup_timeout)),
            Phase::Running => Some(self.next_tick.min(self.next_report).min(self.last_heard + self.cfg.timeout)),
        }
    }

    pub fn outcome(&self) -> Option<&RealtimeOutcome> {
        self.outcome.as_ref()
    }

    /// The timer rate [Hz].
    pub fn rate(&self) -> f64 {
        self.cfg.rate
    }

    /// The staleness limit [s].
    pub fn staleness(&self) -> f64 {
        self.cfg.staleness
    }

    /// Changes the timer rate from the next tick on (parameter `realtime.rate`). The next tick is
    /// due one new period after the last one (after the instant it was due, or after the instant
    /// it fired if it was a period or more late), or at `now` when that has passed already; the
    /// ticks after it follow at the new period. Before the first tick only the rate changes (the
    /// first tick is at admission). The integration does not depend on the rate: a tick
    /// integrates over the interval it measures since the last one, in steps of dt.
    pub fn set_rate(&mut self, now: f64, rate: f64) -> Result<(), InvalidSetting> {
        let rate = InvalidSetting::check("the timer rate [Hz]", rate)?;
        let period = 1.0 / rate;
        if self.phase == Phase::Running && self.counts.ticks > 0 {
            // `tick` set next_tick one period after the reference instant of the last tick.
            let last = self.next_tick - self.period;
            self.next_tick = (last + period).max(now);
        }
        self.period = period;
        self.cfg.rate = rate;
        Ok(())
    }

    /// Changes the staleness limit from the next tick on (parameter `realtime.staleness`).
    pub fn set_staleness(&mut self, staleness: f64) -> Result<(), InvalidSetting> {
        self.cfg.staleness = InvalidSetting::check("the staleness limit [s]", staleness)?;
        Ok(())
    }

    /// Changes how long the coordinator may be silent (parameter `timeout`), counted from the last
    /// message heard, as before.
    pub fn set_timeout(&mut self, timeout: f64) -> Result<(), InvalidSetting> {
        self.cfg.timeout = InvalidSetting::check("the timeout [s]", timeout)?;
        Ok(())
    }

    pub fn is_running(&self) -> bool {
        self.phase == Phase::Running
    }

    fn end(&mut self, now: f64, o: RealtimeOutcome) {
        if self.phase == Phase::Running {
            // The last statistics, for the coordinator's summary.
            self.push_report(now);
        }
        if self.outcome.is_none() {
            self.outcome = Some(o);
        }
        self.phase = Phase::Ended;
    }

    fn refuse(&mut self, why: String) {
        self.counts.refused += 1;
        warn!("player {}: {why}", self.me);
    }

    pub fn handle_malformed(&mut self, topic: &str, error: &str) {
        self.refuse(format!("malformed message on {topic} refused: {error}"));
    }

    /// Timers: the Join while not admitted, the player's own tick, the report, the timeouts.
    pub fn handle_timeout(&mut self, now: f64) {
        match self.phase {
            Phase::Ended => {}
            Phase::Joining => {
                if now >= self.began + self.cfg.startup_timeout {
                    return self.end(now, RealtimeOutcome::NotAdmitted(self.cfg.startup_timeout));
                }
                if now >= self.next_join {
                    if let Some(run_id) = self.run_id.clone() {
                        self.out.push_back(RealtimeTransmit::Join(Join {
                            run_id,
                            player: self.me,
                            scenario_hash: self.cfg.scenario_hash.clone(),
                            node_name: self.cfg.node_name.clone(),
                        }));
                    }
                    self.next_join = now + self.cfg.join_interval;
                }
            }
            Phase::Running => {
                if now >= self.last_heard + self.cfg.timeout {
                    return self.end(now, RealtimeOutcome::CoordinatorSilent(self.cfg.timeout));
                }
                if now >= self.next_tick {
                    self.tick(now);
                }
                if now >= self.next_report {
                    self.push_report(now);
                    self.next_report = now + self.cfg.report_interval;
                }
            }
        }
    }

    fn push_report(&mut self, now: f64) {
        let c = &self.counts;
        self.out.push_back(RealtimeTransmit::Report(Report {
            run_id: self.run_id.clone().unwrap_or_default(),
            player: self.me,
            ticks: c.ticks,
            overruns: c.overruns,
            stale_neighbour_ticks: c.stale_neighbour_ticks,
            measurement_ages: c.measurement_ages.bins.clone(),
            estimates_ages: c.estimates_ages.bins.clone(),
            measurement_age_max: c.measurement_ages.max,
            estimates_age_max: c.estimates_ages.max,
            stamp: now,
            rate: self.cfg.rate,
            staleness: self.cfg.staleness,
        }));
    }

    /// A message on `<ns>/status`.
    pub fn handle_status(&mut self, now: f64, from: Peer, st: RunStatus) {
        if self.phase == Phase::Ended || st.scenario_hash != self.cfg.scenario_hash {
            return;
        }
        match &self.run_id {
            None => {
                info!("player {}: joining run {}", self.me, st.run_id);
                self.run_id = Some(st.run_id.clone());
                self.next_join = now;
            }
            Some(id) if *id != st.run_id => return,
            _ => {}
        }
        match self.coordinator {
            None => self.coordinator = Some(from),
            Some(c) if c != from => {
                return self.refuse(format!(
                    "status of run {} from participant {from} refused: the coordinator is {c}",
                    st.run_id
                ))
            }
            _ => {}
        }
        self.counts.received += 1;
        self.last_heard = now;
        if st.participants.len() == self.players {
            // Updated at every status: a restarted player comes back as a new participant.
            self.roster = st.participants.iter().map(|p| Peer::parse_hex(p).unwrap_or_default()).collect();
        }
        match st.phase.as_str() {
            phase::RUNNING if self.phase == Phase::Joining && self.roster.get(self.index) == Some(&self.cfg.me) => {
                info!("player {}: admitted at t = {:.3} s; ticking at {} Hz", self.me, st.t, self.cfg.rate);
                self.phase = Phase::Running;
                self.next_tick = now;
                self.next_report = now + self.cfg.report_interval;
            }
            phase::DONE if self.phase == Phase::Running => {
                self.end(now, RealtimeOutcome::Done { run_id: st.run_id, t: st.t, ne_error: st.ne_error })
            }
            phase::FAILED => self.end(now, RealtimeOutcome::CoordinatorFailed(st.message)),
            _ => {}
        }
    }

    /// A message on `<ns>/player_<i>/measured_action`: the latest is kept.
    pub fn handle_measurement(&mut self, now: f64, from: Peer, m: Measurement) {
        if self.phase == Phase::Ended
            || self.coordinator != Some(from)
            || self.run_id.as_deref() != Some(m.run_id.as_str())
        {
            return;
        }
        let (n, k) = (self.dim, self.neighbours.len());
        let neighbours_ok =
            m.neighbours.len() == k && m.neighbours.iter().zip(&self.neighbours).all(|(&a, &b)| a as usize == b + 1);
        if m.player != self.me
            || m.action.len() != n
            || !neighbours_ok
            || m.neighbour_actions.len() != k * n
            || m.action.iter().chain(&m.neighbour_actions).any(|v| !v.is_finite())
        {
            return self.refuse(format!(
                "malformed measurement refused (player {}, {} values)",
                m.player,
                m.action.len()
            ));
        }
        self.counts.received += 1;
        self.last_heard = now;
        if self.measurement.as_ref().is_none_or(|h| m.stamp > h.stamp) {
            self.measurement = Some(m);
        }
    }

    /// A message on neighbour `from_player`'s (zero-based) estimates topic, from participant
    /// `from` (None: handed over by this process's own node): the latest is kept, and only from
    /// the participant the coordinator lists for that player.
    pub fn handle_estimates(&mut self, _now: f64, from: Option<Peer>, from_player: usize, e: EstimatesMsg) {
        if self.phase == Phase::Ended {
            return;
        }
        if let Some(f) = from {
            if self.roster.get(from_player) != Some(&f) {
                self.counts.refused += 1;
                return;
            }
        }
        let Some(slot) = self.neighbours.iter().position(|&k| k == from_player) else {
            return self.refuse(format!("estimates of player {} refused: not a neighbour", from_player + 1));
        };
        let nd = self.players * self.dim;
        if self.run_id.as_deref() != Some(e.run_id.as_str())
            || e.player as usize != from_player + 1
            || e.estimates.len() != nd
            || e.action.len() != self.dim
            || e.estimates.iter().any(|v| !v.is_finite())
        {
            return self.refuse(format!(
                "estimates on player {}'s topic refused (run `{}`, player {}, {} estimates)",
                from_player + 1,
                e.run_id,
                e.player,
                e.estimates.len()
            ));
        }
        self.counts.received += 1;
        if self.latest[slot].as_ref().is_none_or(|h| e.stamp > h.stamp) {
            self.latest[slot] = Some(e);
        }
    }

    /// The neighbours' messages for a stage at plant time `t`: every neighbour whose link the
    /// schedule says is up, in neighbour order. A fresh one is its latest estimates (with its
    /// action as the plant measured it, as in a lockstep round); a stale one is replaced by the
    /// player's own estimates, so that every difference of eq9's first line it enters,
    /// a_ik (y_ij - y_kj) and a_ik (y_ik - x_k), is exactly zero: a_ik = 0 for the tick.
    fn stage_inputs(&mut self, t: f64, x_i: &[f64], fresh: &[bool]) {
        let (n, i) = (self.dim, self.index);
        let m = self.measurement.as_ref().expect("ticks integrate only with a measurement");
        self.received.clear();
        let mut own: Option<Vec<f64>> = None;
        for (slot, &k) in self.neighbours.iter().enumerate() {
            if !self.player.spec().schedule.link_up(i, k, t) {
                continue;
            }
            if fresh[slot] {
                let y_k = &self.latest[slot].as_ref().expect("fresh").estimates;
                self.received.push(Estimates::assemble(
                    k,
                    n,
                    self.self_estimate,
                    y_k,
                    &m.neighbour_actions[slot * n..(slot + 1) * n],
                ));
            } else {
                let y = own.get_or_insert_with(|| self.player.estimates(x_i).estimates);
                self.received.push(Estimates {
                    player: k,
                    action: y[k * n..(k + 1) * n].to_vec(),
                    estimates: y.clone(),
                });
            }
        }
    }

    /// One tick of the player's timer.
    fn tick(&mut self, now: f64) {
        let due = self.next_tick;
        self.counts.ticks += 1;
        let late = now >= due + self.period;
        if late {
            self.counts.overruns += 1;
        }
        self.next_tick = if due + self.period > now { due + self.period } else { now + self.period };
        let Some(m) = &self.measurement else { return };
        let x_i = m.action.clone();
        let age = (now - m.stamp).max(0.0);
        self.counts.measurement_ages.add(age);
        let clock = *self.clock.get_or_insert(Clock { t0: m.t + age, at: now, steps: 0 });
        // Which neighbours count for this tick.
        let mut fresh = vec![false; self.neighbours.len()];
        for (slot, f) in fresh.iter_mut().enumerate() {
            if let Some(e) = &self.latest[slot] {
                let a = (now - e.stamp).max(0.0);
                self.counts.estimates_ages.add(a);
                *f = a <= self.cfg.staleness;
            }
            if !*f {
                self.counts.stale_neighbour_ticks += 1;
            }
        }
        // Integrate over the interval since the last tick, in steps of dt on the plant's time.
        let mut target = ((now - clock.at) / self.dt + 1e-9).floor().max(0.0) as u64;
        let max_steps = ((MAX_INTERVAL_PER_TICK / self.dt).ceil() as u64).max(1);
        if target > clock.steps + max_steps {
            warn!(
                "player {}: this process was suspended for {:.3} s: that stretch is not integrated",
                self.me,
                (target - clock.steps) as f64 * self.dt
            );
            // One period of the timer is integrated, as a tick on time would.
            let keep = ((self.period / self.dt).ceil() as u64).clamp(1, max_steps);
            let skipped = target - clock.steps - keep;
            self.clock.as_mut().expect("set").t0 += skipped as f64 * self.dt;
            self.clock.as_mut().expect("set").at += skipped as f64 * self.dt;
            target -= skipped;
            if !late {
                self.counts.overruns += 1;
            }
        }
        let c = self.clock.expect("set");
        let stages = Stepper::stages(self.method);
        for k in c.steps..target {
            for s in 0..stages {
                let t = c.t0 + Stepper::stage_time(self.method, self.dt, k, s);
                self.stage_inputs(t, &x_i, &fresh);
                let r = std::mem::take(&mut self.received);
                let res = self.player.evaluate_into(t, &x_i, &r, &mut self.control);
                self.received = r;
                if let Err(e) = res {
                    return self.end(now, RealtimeOutcome::Stage { t, message: e.to_string() });
                }
                self.player.commit();
            }
        }
        self.clock.as_mut().expect("set").steps = target;
        // The control input at the new state (no integration: the stage's derivative is
        // overwritten by the next one).
        let t = c.t0 + target as f64 * self.dt;
        self.stage_inputs(t, &x_i, &fresh);
        let r = std::mem::take(&mut self.received);
        let res = self.player.evaluate_into(t, &x_i, &r, &mut self.control);
        self.received = r;
        if let Err(e) = res {
            return self.end(now, RealtimeOutcome::Stage { t, message: e.to_string() });
        }
        let y = self.player.estimates(&x_i).estimates;
        let run_id = self.run_id.clone().unwrap_or_default();
        self.out.push_back(RealtimeTransmit::Estimates(EstimatesMsg {
            run_id: run_id.clone(),
            player: self.me,
            step: target,
            stage: 0,
            action: x_i,
            estimates: y.clone(),
            stamp: now,
        }));
        self.out.push_back(RealtimeTransmit::Control(Control {
            run_id,
            player: self.me,
            step: target,
            stage: 0,
            u: self.control.u.clone(),
            z_hat: self.control.z_hat.clone(),
            estimates: y,
            stamp: now,
        }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    const COORDINATOR: Peer = Peer([9; 12]);
    const ME: Peer = Peer([1; 12]);

    /// Player 1 of Example 1 (RISE) at `rate`, admitted at t = 0 (virtual time); reports every
    /// `report` s, the coordinator's silence never ends it.
    fn admitted(rate: f64, report: f64) -> (RealtimePlayer, Scenario) {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios/example1_rise.yaml");
        let s = Scenario::load(&path).unwrap();
        let cfg = RealtimePlayerConfig {
            scenario_hash: s.hash.clone(),
            node_name: "/nash/player_1".into(),
            run_id: Some("r".into()),
            me: ME,
            rate,
            staleness: 0.05,
            timeout: 1e6,
            startup_timeout: 1e6,
            join_interval: 0.2,
            report_interval: report,
        };
        let mut p = RealtimePlayer::new(s.player_spec(0), cfg, 0.0);
        let mut participants = vec![Peer([2; 12]).to_string(); s.players];
        participants[0] = ME.to_string();
        let st = RunStatus {
            run_id: "r".into(),
            scenario_hash: s.hash.clone(),
            phase: phase::RUNNING.into(),
            participants,
            ..RunStatus::default()
        };
        p.handle_status(0.0, COORDINATOR, st);
        assert!(p.is_running());
        (p, s)
    }

    /// Runs the machine's timers in virtual time until `until` (each at the instant it asks
    /// for); returns the instants its ticks fired at.
    fn ticks_until(p: &mut RealtimePlayer, until: f64) -> Vec<f64> {
        let mut at = Vec::new();
        while let Some(t) = p.poll_timeout().filter(|&t| t <= until) {
            let before = p.counts.ticks;
            p.handle_timeout(t);
            if p.counts.ticks > before {
                at.push(t);
            }
        }
        at
    }

    /// Player 1's measurement, all zeros, stamped at t = 0.
    fn measurement_at_zero(s: &Scenario) -> Measurement {
        let neighbours: Vec<u32> = s.graph.neighbours(0).iter().map(|&(k, _)| (k + 1) as u32).collect();
        Measurement {
            run_id: "r".into(),
            player: 1,
            action: vec![0.0; s.dim],
            neighbour_actions: vec![0.0; neighbours.len() * s.dim],
            neighbours,
            ..Measurement::default()
        }
    }

    fn assert_period(at: &[f64], period: f64) {
        for w in at.windows(2) {
            assert!((w[1] - w[0] - period).abs() < 1e-9, "ticks {w:?}: not {period} s apart (all: {at:?})");
        }
    }

    #[test]
    fn a_rate_set_takes_effect_from_the_next_tick() {
        let (mut p, _) = admitted(500.0, 1e6);
        let before = ticks_until(&mut p, 0.0195);
        assert_eq!(before.len(), 10, "{before:?}");
        assert_period(&before, 0.002);
        // Lowered between two ticks: the next one is a new period after the last (0.018 + 0.01).
        p.set_rate(0.0195, 100.0).unwrap();
        assert!((p.poll_timeout().unwrap() - 0.028).abs() < 1e-12, "{:?}", p.poll_timeout());
        let after = ticks_until(&mut p, 0.1);
        assert!((after[0] - 0.028).abs() < 1e-12, "{after:?}");
        assert_eq!(after.len(), 8, "{after:?}");
        assert_period(&after, 0.01);
        // Raised long after the last tick (0.098): a new period after it has passed, so the
        // next tick is now, then every millisecond; none of them an overrun.
        p.set_rate(0.1005, 1000.0).unwrap();
        assert_eq!(p.poll_timeout(), Some(0.1005));
        let fast = ticks_until(&mut p, 0.1108);
        assert_eq!(fast.len(), 11, "{fast:?}");
        assert_eq!(fast[0], 0.1005);
        assert_period(&fast, 0.001);
        assert_eq!(p.counts.overruns, 0);
        assert_eq!(p.rate(), 1000.0);
    }

    #[test]
    fn a_rate_set_before_admission_sets_the_first_ticks() {
        let (mut p, _) = admitted(500.0, 1e6);
        // The first tick is at admission whatever the rate; the rate counts from there.
        p.set_rate(0.0, 50.0).unwrap();
        assert_eq!(p.poll_timeout(), Some(0.0));
        let at = ticks_until(&mut p, 0.105);
        assert_eq!(at.len(), 6, "{at:?}");
        assert_period(&at, 0.02);
    }

    #[test]
    fn bad_settings_are_refused_and_change_nothing() {
        let (mut p, _) = admitted(500.0, 1e6);
        ticks_until(&mut p, 0.0101);
        for bad in [0.0, -5.0, f64::NAN, f64::INFINITY] {
            let e = p.set_rate(0.0101, bad).unwrap_err();
            assert!(e.to_string().contains("timer rate"), "{e}");
            assert!(p.set_staleness(bad).is_err());
            assert!(p.set_timeout(bad).is_err());
        }
        assert_eq!((p.rate(), p.staleness()), (500.0, 0.05));
        assert_period(&ticks_until(&mut p, 0.03), 0.002);
    }

    #[test]
    fn a_suspended_player_does_not_integrate_the_stretch_it_missed() {
        let (mut p, s) = admitted(100.0, 10.0);
        p.handle_measurement(0.0, COORDINATOR, measurement_at_zero(&s));
        ticks_until(&mut p, 0.05);
        let (before, overruns) = (p.clock.expect("set"), p.counts.overruns);
        assert_eq!(before.steps, 50);
        // Stopped from 0.05 s to 3.0 s: the next tick integrates one period (10 steps of 1 ms),
        // not the 2.95 s it missed, and its plant time still follows the clock.
        p.handle_timeout(3.0);
        let after = p.clock.expect("set");
        assert_eq!(p.counts.overruns, overruns + 1);
        // (The clock's steps count what was integrated; t0 moved over the stretch skipped.)
        assert_eq!(after.steps - before.steps, 10, "{before:?} -> {after:?}");
        assert!((after.t0 - before.t0 - 2.94).abs() < 1e-9, "{before:?} -> {after:?}");
        assert!((after.t0 + after.steps as f64 * s.integration.dt - 3.0).abs() < 2e-3, "{after:?}");
        // A late tick within the limit (0.5 s) is integrated whole.
        p.handle_timeout(3.5);
        let later = p.clock.expect("set");
        assert_eq!((later.t0, later.steps - after.steps), (after.t0, 500));
    }

    #[test]
    fn staleness_and_rate_sets_reach_the_ticks_and_the_report() {
        let (mut p, s) = admitted(100.0, 0.03);
        let (n, np) = (s.dim, s.players);
        let neighbours: Vec<u32> = s.graph.neighbours(0).iter().map(|&(k, _)| (k + 1) as u32).collect();
        // A measurement and each neighbour's estimates, stamped at t = 0 and never renewed.
        p.handle_measurement(0.0, COORDINATOR, measurement_at_zero(&s));
        for &k in &neighbours {
            let e = EstimatesMsg {
                run_id: "r".into(),
                player: k,
                action: vec![0.0; n],
                estimates: vec![0.0; np * n],
                ..EstimatesMsg::default()
            };
            p.handle_estimates(0.0, Some(Peer([2; 12])), k as usize - 1, e);
        }
        // Ticks at 0, 0.01, ..., 0.04: the estimates are at most 40 ms old, within 50 ms.
        ticks_until(&mut p, 0.045);
        assert_eq!((p.counts.ticks, p.counts.stale_neighbour_ticks), (5, 0));
        // 10 ms and 50 Hz from now on: the ticks at 0.06 and 0.08 find every neighbour stale.
        p.set_staleness(0.01).unwrap();
        p.set_rate(0.045, 50.0).unwrap();
        ticks_until(&mut p, 0.085);
        assert_eq!(p.counts.ticks, 7);
        assert_eq!(p.counts.stale_neighbour_ticks, 2 * neighbours.len() as u64);
        let reports: Vec<Report> = std::iter::from_fn(|| p.poll_transmit())
            .filter_map(|t| match t {
                RealtimeTransmit::Report(r) => Some(r),
                _ => None,
            })
            .collect();
        // At 0.03 (the settings of the start) and 0.06.
        assert_eq!(reports.len(), 2, "{reports:?}");
        assert_eq!((reports[0].rate, reports[0].staleness), (100.0, 0.05));
        assert_eq!((reports[1].rate, reports[1].staleness), (50.0, 0.01), "the report carries the settings in force");
    }

    #[test]
    fn histogram_quantiles() {
        let mut h = AgeHistogram::default();
        for k in 1..=1000 {
            h.add(k as f64 * 1e-5);
        }
        let p50 = h.quantile(0.5).unwrap();
        assert!((p50 / 5e-3 - 1.0).abs() < 0.05, "p50 {p50}");
        let p99 = h.quantile(0.99).unwrap();
        assert!((p99 / 9.9e-3 - 1.0).abs() < 0.05, "p99 {p99}");
        assert_eq!(h.max, 1e-2);
        assert_eq!(h.count(), 1000);
        let mut g = AgeHistogram::default();
        g.merge(&h.bins, h.max);
        g.merge(&h.bins, h.max);
        assert_eq!(g.count(), 2000);
        assert_eq!(g.quantile(0.5), h.quantile(0.5));
        assert_eq!(AgeHistogram::default().quantile(0.5), None);
    }
}
