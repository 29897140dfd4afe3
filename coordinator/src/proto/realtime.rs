//! The coordinator's side of a real-time run (`--mode realtime`). After the start-up barrier
//! (every player joined, as in a lockstep run) the plant (eq15) runs on the wall clock: it
//! integrates in steps of the scenario's dt up to the present at every tick and before every
//! control input it applies, with each player's latest control input held in between
//! (zero-order hold), and publishes each player's measurement at the measurement rate, and
//! /clock. It waits for nobody: a player silent longer than the hold time gets u = 0, and is
//! named in the log and the summary; one that comes back (the same process, or a new one started
//! with the same command, which joins again) is admitted again and the run goes on.
//!
//! When the robots are the plant (`plant.external`) nothing is integrated and no measurement is
//! sent: each player measures its own robot. The plant's state is then what the players'
//! estimates say they measured ([`Robots`]), recorded on the same grid of dt; and a player
//! silent longer than the hold time fails the run, naming it: a robot cannot be held.

use std::collections::{BTreeMap, VecDeque};

use nash_agent::integrator::Method;
use nash_agent::integrator::Stepper;
use nash_agent::scenario::Scenario;
use nash_msgs::{phase, AgeHistogram, Clock, Control, Estimates, Join, Measurement, Peer, Report, RunStatus};
use tracing::{info, warn};

use super::{
    ended_as, joined, refuse, tick_refusals, Claim, Ending, InvalidSetting, Machine, Phase, Progress, Rate, Refusal,
    RefusalLog, Roster, Span, Time, Transmit, BAD_CONTROL, CONTROL_OF_ANOTHER, CONTROL_UNPINNED, SUSPENSION,
    TWO_CLAIMS,
};
use crate::record::{distance, grid_time, Recorder};
use crate::sim::plant::Plant;
use crate::sim::robots::Robots;
use crate::sim::rounds::diverged_state;
use crate::summary::{AgeStats, MessageCounts, PlayerStats, RealtimeSummary, Silence, Suspension};

/// What the real-time machine needs besides the scenario and the common [`super::Config`].
#[derive(Debug, Clone)]
pub struct Config {
    /// `timeout` here: every player silent this long ends the run.
    pub common: super::Config,
    /// The measurement rate [Hz] (parameter `realtime.measurement_rate`; None: the scenario's).
    pub measurement_rate: Option<f64>,
    /// The hold time [s] (parameter `realtime.hold`; None: the scenario's).
    pub hold: Option<f64>,
}

impl Config {
    pub fn new(run_id: String) -> Config {
        Config { common: super::Config::new(run_id), measurement_rate: None, hold: None }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Presence {
    Absent,
    Live,
    /// Silent longer than the hold time: u = 0.
    Silent,
}

/// One player as the plant sees it (its participant and name are the roster's).
#[derive(Debug, Clone)]
struct Slot {
    presence: Presence,
    last_heard: f64,
    /// The stamp of the control input held.
    stamp: f64,
    u: Vec<f64>,
    z_hat: Vec<f64>,
    estimates: Vec<f64>,
}

/// What the players act on: eq15 simulated here, or robots measured by the players.
#[derive(Debug, Clone)]
enum Physics {
    Simulated(Box<Plant>),
    Robots(Robots),
}

impl Physics {
    fn state(&self) -> &[f64] {
        match self {
            Physics::Simulated(p) => p.state(),
            Physics::Robots(r) => r.state(),
        }
    }

    fn extended_state(&mut self, t: f64, out: &mut [f64]) {
        match self {
            Physics::Simulated(p) => p.extended_state(t, out),
            Physics::Robots(r) => r.extended_state(out),
        }
    }

    /// One integrator stage (robots move by themselves).
    fn advance(&mut self, t: f64, u: &[f64]) {
        if let Physics::Simulated(p) = self {
            p.advance(t, u);
        }
    }

    fn robots(&self) -> bool {
        matches!(self, Physics::Robots(_))
    }
}

/// How a real-time run ended.
pub struct Run {
    pub recorder: Recorder,
    pub wall_seconds: f64,
    pub messages: MessageCounts,
    pub failure: Option<String>,
    pub interrupted: bool,
    pub summary: RealtimeSummary,
    /// The gains and θ_ij each player said it runs with when it joined.
    pub gains: super::JoinedGains,
}

impl Run {
    /// The scenario as the players ran it ([`super::as_ran`]).
    pub fn as_ran(&self, s: &Scenario) -> Scenario {
        super::as_ran(s, &self.gains)
    }
}

/// The coordinator's real-time machine.
pub struct Coordinator {
    cfg: Config,
    hash: String,
    players: usize,
    dim: usize,
    method: Method,
    dt: f64,
    steps: u64,
    output_stride: u64,
    rates: Vec<f64>,
    measurement_period: f64,
    staleness: f64,
    hold: f64,
    neighbours: Vec<Vec<u32>>,
    plant: Physics,
    pub recorder: Recorder,
    roster: Roster,
    phase: Phase,
    began: f64,
    /// Our clock when the plant's t = 0.
    start: f64,
    step: u64,
    slots: Vec<Slot>,
    next_measurement: f64,
    measurement_index: u64,
    next_status: f64,
    wall_end: Option<f64>,
    failure: Option<String>,
    interrupted: bool,
    all_silent_since: Option<f64>,
    silences: Vec<Silence>,
    /// Our clock at the last event handled, and the suspensions seen.
    last_event: f64,
    suspensions: Vec<Suspension>,
    reports: BTreeMap<(usize, Peer), Report>,
    control_ages: AgeHistogram,
    counts: MessageCounts,
    refusals: RefusalLog,
    measurements_sent: u64,
    controls_applied: u64,
    out: VecDeque<Transmit>,
    /// Scratch: u, ẑ, z (N·n values).
    u: Vec<f64>,
    z_hat: Vec<f64>,
    z: Vec<f64>,
}

impl Coordinator {
    pub fn new(s: &Scenario, x_star: Vec<f64>, cfg: Config, now: Time) -> Coordinator {
        let (np, n) = (s.players, s.dim);
        let slots = (0..np)
            .map(|i| {
                // Before a player's first control input: u = 0, ẑ = 0, its initial estimates.
                let mut y = s.initial_estimates[i].clone();
                if s.self_estimate == nash_agent::scenario::SelfEstimate::Measured {
                    y[i * n..(i + 1) * n].copy_from_slice(&s.initial_action[i * n..(i + 1) * n]);
                }
                Slot {
                    presence: Presence::Absent,
                    last_heard: now,
                    stamp: f64::NEG_INFINITY,
                    u: vec![0.0; n],
                    z_hat: vec![0.0; n],
                    estimates: y,
                }
            })
            .collect();
        info!(run_id = %cfg.common.run_id, "real time: waiting for {np} players");
        Coordinator {
            hash: s.hash.clone(),
            players: np,
            dim: n,
            method: s.integration.method,
            dt: s.integration.dt,
            steps: s.integration.steps,
            output_stride: s.integration.output_stride,
            rates: s.realtime.rate.clone(),
            measurement_period: 1.0 / cfg.measurement_rate.unwrap_or(s.realtime.measurement_rate),
            staleness: s.realtime.staleness,
            hold: cfg.hold.unwrap_or(s.realtime.hold),
            neighbours: (0..np).map(|i| s.graph.neighbours(i).iter().map(|&(k, _)| (k + 1) as u32).collect()).collect(),
            plant: match s.plant.external {
                None => Physics::Simulated(Box::new(Plant::new(s))),
                Some(_) => Physics::Robots(Robots::new(s)),
            },
            recorder: Recorder::new(s, x_star),
            roster: Roster::new(&cfg.common.run_id, s),
            phase: Phase::Waiting,
            began: now,
            start: now,
            step: 0,
            slots,
            next_measurement: now,
            measurement_index: 0,
            next_status: now,
            wall_end: None,
            failure: None,
            interrupted: false,
            all_silent_since: None,
            silences: Vec::new(),
            last_event: now,
            suspensions: Vec::new(),
            reports: BTreeMap::new(),
            control_ages: AgeHistogram::default(),
            counts: MessageCounts::default(),
            refusals: RefusalLog::new(now),
            measurements_sent: 0,
            controls_applied: 0,
            out: VecDeque::new(),
            u: vec![0.0; np * n],
            z_hat: vec![0.0; np * n],
            z: vec![0.0; np * n],
            cfg,
        }
    }

    pub fn is_running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// The plant's time [s] and ||x - x*||.
    pub fn t_and_error(&self) -> (f64, f64) {
        (grid_time(self.step, self.dt), distance(self.plant.state(), &self.recorder.x_star))
    }

    pub fn horizon(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    /// Changes the hold time (parameter `realtime.hold`): from now on a live player silent longer
    /// than `hold` since it was last heard gets u = 0, at the next tick (one that is silent longer
    /// already, at once); a player silent already stays so until it is heard again.
    pub fn set_hold(&mut self, hold: f64) -> Result<(), InvalidSetting> {
        self.hold = InvalidSetting::check("the hold time [s]", hold)?;
        Ok(())
    }

    /// Changes how long every player may be silent before the run ends (parameter `timeout`).
    pub fn set_timeout(&mut self, timeout: f64) -> Result<(), InvalidSetting> {
        self.cfg.common.timeout = InvalidSetting::check("the timeout [s]", timeout)?;
        Ok(())
    }

    fn missing(&self) -> Vec<u32> {
        (0..self.players).filter(|&i| self.slots[i].presence != Presence::Live).map(|i| (i + 1) as u32).collect()
    }

    fn status(&self, ph: &str, message: String) -> RunStatus {
        let (t, ne_error) = self.t_and_error();
        RunStatus {
            run_id: self.cfg.common.run_id.clone(),
            scenario_hash: self.hash.clone(),
            phase: ph.to_string(),
            step: self.step,
            t,
            ne_error,
            missing: self.missing(),
            message,
            participants: if self.phase == Phase::Waiting { Vec::new() } else { self.roster.participants() },
        }
    }

    fn push_status(&mut self, now: Time) {
        let st = match self.phase {
            Phase::Waiting => {
                let m = self.missing();
                self.status(phase::WAITING, format!("waiting for players {m:?}"))
            }
            _ => self.status(phase::RUNNING, String::new()),
        };
        self.out.push_back(Transmit::Status(st));
        self.next_status = now + self.cfg.common.status_interval;
    }

    /// Counts and logs refused message `r` ([`refuse`]).
    fn refuse(&mut self, now: Time, r: Refusal) {
        refuse(&mut self.counts, &mut self.refusals, now, r);
    }

    fn end(&mut self, now: Time, failure: Option<String>) {
        if !matches!(self.phase, Phase::Waiting | Phase::Running) {
            return;
        }
        self.wall_end = Some(now);
        let st = match &failure {
            None => self.status(phase::DONE, "done".into()),
            Some(f) => {
                warn!("{f}");
                self.status(phase::FAILED, f.clone())
            }
        };
        self.failure = failure;
        self.out.push_back(Transmit::Status(st));
        self.phase = Phase::Ending(Ending::new(now));
    }

    /// Called first by every handler. While waiting or running the machine asks to be called at
    /// least every status interval (0.2 s), so an event more than [`SUSPENSION`] after the last
    /// one means that this process did not run meanwhile: the players are not to blame for the
    /// silence (each gets a fresh hold from now) and the start-up clock does not count it.
    fn notice(&mut self, now: Time) {
        let gap = now - self.last_event;
        self.last_event = self.last_event.max(now);
        if gap <= SUSPENSION || !matches!(self.phase, Phase::Waiting | Phase::Running) {
            return;
        }
        let t = self.t_and_error().0;
        warn!(
            "this process (the plant) was suspended for {gap:.3} s (from t = {t:.3} s): the players are not blamed for its silence; the plant runs on with the inputs held"
        );
        for s in self.slots.iter_mut().filter(|s| s.presence == Presence::Live) {
            s.last_heard = s.last_heard.max(now);
        }
        self.all_silent_since = None;
        if self.phase == Phase::Waiting {
            self.began += gap;
        }
        self.suspensions.push(Suspension { at: t, seconds: gap });
    }

    /// Players silent longer than the hold time get u = 0 and are named.
    fn check_silence(&mut self, now: Time) {
        let t = self.t_and_error().0;
        for i in 0..self.players {
            let s = &mut self.slots[i];
            if s.presence == Presence::Live && now >= s.last_heard + self.hold && self.plant.robots() {
                let m = format!(
                    "player {} (`{}`) silent for {:.3} s at t = {t:.3} s: its robot's pose may have stopped, or the player ended (see its log); a robot cannot be held, so the run fails",
                    i + 1,
                    self.roster.node_names[i],
                    now - s.last_heard
                );
                return self.end(now, Some(m));
            }
            if s.presence == Presence::Live && now >= s.last_heard + self.hold {
                s.presence = Presence::Silent;
                s.u.iter_mut().for_each(|u| *u = 0.0);
                warn!(
                    "player {} (`{}`) silent for {:.3} s at t = {t:.3} s: its control input is now zero; it is admitted again when it comes back",
                    i + 1,
                    self.roster.node_names[i],
                    now - s.last_heard
                );
                self.silences.push(Silence { player: i + 1, zeroed_at: t, back_at: None });
                let st = self.status(phase::RUNNING, format!("player {} silent", i + 1));
                self.out.push_back(Transmit::Status(st));
            }
        }
        if self.slots.iter().all(|s| s.presence != Presence::Live) {
            let since = *self.all_silent_since.get_or_insert(now);
            if now >= since + self.cfg.common.timeout {
                let m = format!(
                    "every player silent for {} s (players {:?}) at t = {t:.3} s",
                    self.cfg.common.timeout,
                    self.missing()
                );
                self.end(now, Some(m));
            }
        } else {
            self.all_silent_since = None;
        }
    }

    fn push_measurements(&mut self, now: Time) {
        if self.plant.robots() {
            return; // each player measures its own robot
        }
        let (t, n) = (self.t_and_error().0, self.dim);
        let x = self.plant.state();
        for i in 0..self.players {
            let nb = &self.neighbours[i];
            let m = Measurement {
                run_id: self.cfg.common.run_id.clone(),
                player: (i + 1) as u32,
                step: self.step,
                stage: 0,
                last: false,
                t,
                action: x[i * n..(i + 1) * n].to_vec(),
                neighbours: nb.clone(),
                neighbour_actions: nb
                    .iter()
                    .flat_map(|&k| x[(k as usize - 1) * n..k as usize * n].iter().copied())
                    .collect(),
                stamp: now,
            };
            self.out.push_back(Transmit::Measurement(i, m));
            self.measurements_sent += 1;
        }
    }

    /// Records the state at the start of the current step.
    fn record(&mut self, last: bool) {
        let (n, t) = (self.dim, self.step as f64 * self.dt);
        self.plant.extended_state(t, &mut self.z);
        for (i, s) in self.slots.iter().enumerate() {
            self.z_hat[i * n..(i + 1) * n].copy_from_slice(&s.z_hat);
        }
        let estimates: Vec<&[f64]> = self.slots.iter().map(|s| s.estimates.as_slice()).collect();
        self.recorder.record(self.step, last, self.plant.state(), &self.z_hat, &self.z, &estimates);
    }

    /// Integrates the plant up to `now` (whole steps of dt) with the inputs held. Returns false
    /// when the run ended (horizon reached, or diverged).
    fn advance_to(&mut self, now: Time) -> bool {
        if self.phase != Phase::Running {
            return false;
        }
        let target = (((now - self.start) / self.dt + 1e-9).floor().max(0.0) as u64).min(self.steps);
        let n = self.dim;
        for (i, s) in self.slots.iter().enumerate() {
            self.u[i * n..(i + 1) * n].copy_from_slice(&s.u);
        }
        let stages = Stepper::stages(self.method);
        while self.step < target {
            self.record(false);
            if let Some(e) = diverged_state(self.step, grid_time(self.step, self.dt), self.plant.state()) {
                self.end(now, Some(e.to_string()));
                return false;
            }
            for st in 0..stages {
                let t = Stepper::stage_time(self.method, self.dt, self.step, st);
                self.plant.advance(t, &self.u);
            }
            self.step += 1;
            if self.step.is_multiple_of(self.output_stride) {
                self.out.push_back(Transmit::Clock(Clock::from_seconds(self.step as f64 * self.dt)));
            }
        }
        if self.step == self.steps {
            self.record(true);
            info!("real-time run done at t = {} s", self.horizon());
            let silent: Vec<usize> =
                (0..self.players).filter(|&i| self.slots[i].presence != Presence::Live).map(|i| i + 1).collect();
            let failure = (!silent.is_empty()).then(|| {
                let list = silent.iter().map(|p| format!("player {p}")).collect::<Vec<_>>().join(", ");
                format!(
                    "{list} silent at the end of the run (control input zero since t = {})",
                    self.silence_list(&silent)
                )
            });
            self.end(now, failure);
            return false;
        }
        true
    }

    fn silence_list(&self, players: &[usize]) -> String {
        players
            .iter()
            .map(|&p| {
                self.silences
                    .iter()
                    .rev()
                    .find(|s| s.player == p)
                    .map_or("the start".to_string(), |s| format!("{:.3} s", s.zeroed_at))
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn start(&mut self, now: Time) {
        info!("all {} players present; running in real time for {} s", self.players, self.horizon());
        self.phase = Phase::Running;
        self.start = now;
        self.next_measurement = now;
        for s in &mut self.slots {
            s.last_heard = now;
        }
        self.push_status(now);
        self.push_measurements(now);
        self.measurement_index = 1;
        self.next_measurement = now + self.measurement_period;
    }

    /// The summary's `realtime` part so far.
    pub fn summary(&self) -> RealtimeSummary {
        let (mut m, mut e) = (AgeHistogram::default(), AgeHistogram::default());
        let mut players: Vec<PlayerStats> = (0..self.players)
            .map(|i| PlayerStats {
                player: i + 1,
                rate: self.rates[i],
                staleness: self.staleness,
                ..PlayerStats::default()
            })
            .collect();
        // Each player's settings as its latest report says (a sender without them sends 0).
        let mut latest: Vec<f64> = vec![f64::NEG_INFINITY; self.players];
        for ((i, _), r) in &self.reports {
            if r.stamp >= latest[*i] && r.rate > 0.0 && r.staleness > 0.0 {
                latest[*i] = r.stamp;
                (players[*i].rate, players[*i].staleness) = (r.rate, r.staleness);
            }
        }
        for ((i, _), r) in &self.reports {
            m.merge(&r.measurement_ages, r.measurement_age_max);
            e.merge(&r.estimates_ages, r.estimates_age_max);
            let ps = &mut players[*i];
            ps.ticks += r.ticks;
            ps.timer_overruns += r.overruns;
            ps.stale_neighbour_ticks += r.stale_neighbour_ticks;
            ps.processes += 1;
        }
        RealtimeSummary {
            measurement_rate: 1.0 / self.measurement_period,
            staleness: self.staleness,
            hold: self.hold,
            age_measurement: AgeStats::of(&m),
            age_estimates: AgeStats::of(&e),
            age_control: AgeStats::of(&self.control_ages),
            players,
            silences: self.silences.clone(),
            suspensions: self.suspensions.clone(),
            measurements_sent: self.measurements_sent,
            controls_applied: self.controls_applied,
        }
    }

    pub fn finish(mut self, now: Time) -> Run {
        self.refusals.flush(now).iter().for_each(|line| warn!("{line}"));
        let summary = self.summary();
        let end = self.wall_end.unwrap_or(now);
        let wall_seconds = if self.phase == Phase::Waiting { 0.0 } else { (end - self.start).max(0.0) };
        Run {
            recorder: self.recorder,
            wall_seconds,
            messages: self.counts,
            failure: self.failure,
            interrupted: self.interrupted,
            summary,
            gains: self.roster.gains,
        }
    }
}

impl Machine for Coordinator {
    fn progress(&self, now: Time) -> Option<Progress> {
        let (t, ne_error) = self.t_and_error();
        let rate = Rate::real_time(t, self.wall_end.unwrap_or(now) - self.start);
        self.is_running().then_some(Progress { t, horizon: self.horizon(), ne_error, rate })
    }

    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), InvalidSetting> {
        match name {
            "realtime.hold" => self.set_hold(value),
            "timeout" => self.set_timeout(value),
            _ => Ok(()),
        }
    }

    fn poll_transmit(&mut self) -> Option<Transmit> {
        let t = self.out.pop_front();
        if t.is_some() {
            self.counts.sent += 1;
        }
        t
    }

    fn is_finished(&self) -> bool {
        self.phase == Phase::Finished
    }

    fn poll_timeout(&self) -> Option<f64> {
        match self.phase {
            Phase::Finished => None,
            Phase::Ending(e) => Some(e.deadline()),
            Phase::Waiting => Some(self.next_status.min(self.began + self.cfg.common.startup_timeout)),
            Phase::Running => {
                let silence = self
                    .slots
                    .iter()
                    .filter(|s| s.presence == Presence::Live)
                    .map(|s| s.last_heard + self.hold)
                    .fold(f64::INFINITY, f64::min);
                let end = self.start + self.horizon();
                Some(self.next_measurement.min(self.next_status).min(silence).min(end))
            }
        }
    }

    fn handle_interrupt(&mut self, now: Time) {
        if matches!(self.phase, Phase::Waiting | Phase::Running) {
            self.interrupted = true;
        }
        let t = self.t_and_error().0;
        self.end(now, Some(format!("interrupted (Ctrl-C) at t = {t:.3} s")));
    }

    fn handle_malformed(&mut self, topic: &str, error: &str) {
        self.refuse(self.last_event, Refusal::undecodable(topic, error));
    }

    fn handle_timeout(&mut self, now: Time) {
        self.notice(now);
        tick_refusals(&mut self.refusals, now);
        match self.phase {
            Phase::Finished => {}
            Phase::Ending(_) => {
                if self.phase.ending_due(now) {
                    let (ph, m) = ended_as(&self.failure);
                    let st = self.status(ph, m);
                    self.out.push_back(Transmit::Status(st));
                }
            }
            Phase::Waiting => {
                if now >= self.began + self.cfg.common.startup_timeout {
                    let m = self.missing();
                    return self.end(
                        now,
                        Some(
                            self.cfg
                                .common
                                .not_joined(&m, Span { seconds: self.cfg.common.startup_timeout, lockstep: false }),
                        ),
                    );
                }
                if now >= self.next_status {
                    self.push_status(now);
                }
            }
            Phase::Running => {
                if !self.advance_to(now) {
                    return;
                }
                self.check_silence(now);
                if self.phase != Phase::Running {
                    return;
                }
                if now >= self.next_measurement {
                    self.push_measurements(now);
                    self.measurement_index += 1;
                    let next = self.start + self.measurement_index as f64 * self.measurement_period;
                    // Behind by more than a period: skip ahead rather than send a burst.
                    if next <= now {
                        self.measurement_index = ((now - self.start) / self.measurement_period).floor() as u64 + 1;
                    }
                    self.next_measurement = self.start + self.measurement_index as f64 * self.measurement_period;
                }
                if now >= self.next_status {
                    self.push_status(now);
                }
            }
        }
    }

    /// A message on `<ns>/join`: before the run, the barrier; during it, a player that was
    /// silent longer than the hold time (a restarted process is a new participant) is admitted
    /// again.
    fn handle_join(&mut self, now: Time, from: Peer, j: Join) {
        self.notice(now);
        let i = match self.roster.check_join(&j) {
            Ok(i) => i,
            Err(r) => {
                let incurable = self.roster.incurable(now, &r, &j, self.phase == Phase::Waiting);
                self.refuse(now, r);
                return incurable.into_iter().for_each(|m| self.end(now, Some(m)));
            }
        };
        let p = i + 1;
        let t = self.t_and_error().0;
        match (self.phase, self.slots[i].presence, self.roster.claim(i, from)) {
            (Phase::Waiting, _, Claim::Same) => self.counts.received += 1,
            (Phase::Waiting, _, Claim::Other(q)) => {
                self.counts.refuse(TWO_CLAIMS);
                let m = self.roster.two_claims(i, q, from, &j.node_name);
                self.end(now, Some(m));
            }
            (Phase::Waiting, _, Claim::Free) => {
                self.counts.received += 1;
                joined(i, &j.node_name, from);
                self.roster.pin(i, from, &j);
                self.slots[i].presence = Presence::Live;
                if self.roster.all_pinned() {
                    self.start(now);
                }
            }
            (Phase::Running, Presence::Silent, _) => {
                self.counts.received += 1;
                info!("player {p} rejoined at t = {t:.3} s (`{}`, participant {from})", j.node_name);
                self.roster.pin(i, from, &j);
                let s = &mut self.slots[i];
                s.presence = Presence::Live;
                s.last_heard = now;
                s.stamp = f64::NEG_INFINITY;
                if let Some(x) = self.silences.iter_mut().rev().find(|x| x.player == p) {
                    x.back_at = Some(t);
                }
                self.push_status(now);
            }
            (Phase::Running, _, Claim::Same) => self.counts.received += 1,
            _ => {
                let why = format!(
                    "join of player {p} from participant {from} (`{}`) refused: player {p} is live",
                    j.node_name
                );
                self.refuse(now, Refusal::new("join as a live player", why));
            }
        }
    }

    /// A message on player `topic_player`'s (zero-based) control topic: applied from now on.
    fn handle_control(&mut self, now: Time, topic_player: usize, from: Peer, c: Control) {
        self.notice(now);
        if self.phase != Phase::Running {
            return;
        }
        let (p, n, nd) = (topic_player + 1, self.dim, self.players * self.dim);
        // Counted, not logged: a restarted player's old participant may still be sending.
        if c.run_id != self.cfg.common.run_id || c.player as usize != p {
            return self.counts.refuse(CONTROL_OF_ANOTHER);
        }
        if self.roster.pins[topic_player] != Some(from) {
            return self.counts.refuse(CONTROL_UNPINNED);
        }
        if c.u.len() != n
            || c.z_hat.len() != n
            || c.estimates.len() != nd
            || c.u.iter().chain(&c.z_hat).chain(&c.estimates).any(|v| !v.is_finite())
        {
            self.counts.refuse(BAD_CONTROL);
            let m = format!(
                "player {p} (`{}`) sent a bad control input ({} u, {} ẑ, {} estimates values, or a non-finite one)",
                self.roster.node_names[topic_player],
                c.u.len(),
                c.z_hat.len(),
                c.estimates.len()
            );
            return self.end(now, Some(m));
        }
        self.counts.received += 1;
        if c.stamp <= self.slots[topic_player].stamp {
            return; // older than the one held (reordered, or duplicated)
        }
        // The held input acts until now.
        if !self.advance_to(now) {
            return;
        }
        self.control_ages.add((now - c.stamp).max(0.0));
        self.controls_applied += 1;
        let t = self.t_and_error().0;
        let s = &mut self.slots[topic_player];
        if s.presence == Presence::Silent {
            info!("player {p} heard again at t = {t:.3} s");
            if let Some(x) = self.silences.iter_mut().rev().find(|x| x.player == p) {
                x.back_at = Some(t);
            }
        }
        s.presence = Presence::Live;
        s.last_heard = now;
        s.stamp = c.stamp;
        s.u = c.u;
        s.z_hat = c.z_hat;
        s.estimates = c.estimates;
    }

    /// A message on player `topic_player`'s (zero-based) report topic: its latest counters.
    /// Robots only: the nodes read the players' estimates, whose action is what each measured.
    fn watching_estimates(&self) -> bool {
        self.plant.robots()
    }

    /// A message on player `topic_player`'s (zero-based) estimates topic: with robots as the
    /// plant, its action is that player's robot as measured at its stamp.
    fn handle_estimates(&mut self, now: Time, topic_player: usize, from: Peer, e: Estimates) {
        self.notice(now);
        if self.phase != Phase::Running || !self.plant.robots() {
            return;
        }
        if e.run_id != self.cfg.common.run_id || e.player as usize != topic_player + 1 {
            return self.counts.refuse("estimates of another run or player");
        }
        if self.roster.pins[topic_player] != Some(from) {
            return self.counts.refuse("estimates from an unpinned participant");
        }
        if e.action.len() != self.dim || e.action.iter().any(|v| !v.is_finite()) || !e.stamp.is_finite() {
            return self.counts.refuse("estimates with a bad measured action");
        }
        if !self.advance_to(now) {
            return;
        }
        let u = self.slots[topic_player].u.clone();
        if let Physics::Robots(r) = &mut self.plant {
            r.observe(topic_player, &e.action, e.stamp, &u);
        }
    }

    fn handle_report(&mut self, now: Time, topic_player: usize, from: Peer, r: Report) {
        self.notice(now);
        if r.run_id != self.cfg.common.run_id
            || r.player as usize != topic_player + 1
            || r.measurement_ages.len() > AgeHistogram::BINS
            || r.estimates_ages.len() > AgeHistogram::BINS
        {
            return self.counts.refuse("report of another run or player, or malformed");
        }
        self.counts.received += 1;
        let key = (topic_player, from);
        if self.reports.get(&key).is_none_or(|h| r.stamp >= h.stamp) {
            self.reports.insert(key, r);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A real-time machine of run `r` with every player of `s` joined at t = 0 (player p from
    /// participant `[p; 12]`), none sending control yet.
    pub(crate) fn started_with(s: &Scenario, x_star: Vec<f64>, cfg: Config) -> Coordinator {
        let mut m = Coordinator::new(s, x_star, cfg, 0.0);
        for p in 1..=s.players {
            let j = s.join(p - 1, "r", &format!("/nash/player_{p}"));
            m.handle_join(0.0, Peer([p as u8; 12]), j);
        }
        m
    }

    /// Example 1 (RISE) with every player joined at t = 0 (virtual time), none sending control.
    fn started() -> Coordinator {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios/example1_rise.yaml");
        let s = Scenario::load(&path).unwrap();
        let m = started_with(&s, vec![0.0; s.players * s.dim], Config::new("r".into()));
        assert!(m.is_running());
        m
    }

    fn run_until(m: &mut Coordinator, until: f64) {
        while let Some(t) = m.poll_timeout().filter(|&t| t <= until) {
            m.handle_timeout(t);
        }
    }

    #[test]
    fn a_hold_set_while_running_applies_to_the_silences_from_then_on() {
        // The scenario's hold, 0.5 s: nobody is silent at 0.15 s.
        let mut m = started();
        run_until(&mut m, 0.15);
        assert!(m.summary().silences.is_empty());
        // Set to 0.1 s at 0.05 s: every player, unheard since the start, is silent from 0.1 s.
        let mut m = started();
        run_until(&mut m, 0.05);
        m.set_hold(0.1).unwrap();
        run_until(&mut m, 0.15);
        let s = m.summary();
        assert_eq!(s.silences.len(), 5, "{:?}", s.silences);
        assert!(s.silences.iter().all(|x| (x.zeroed_at - 0.1).abs() < 1e-9), "{:?}", s.silences);
        assert_eq!(s.hold, 0.1);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(m.set_hold(bad).unwrap_err().to_string().contains("hold"));
            assert!(m.set_timeout(bad).is_err());
        }
        assert_eq!(m.summary().hold, 0.1);
    }

    #[test]
    fn the_progress_of_a_real_time_run_is_its_real_time_factor_not_a_step_count() {
        // Half a second of plant time at the wall clock's pace (virtual time): the progress line
        // says a real-time factor of 1 (the shell once passed t/dt, 500, as rounds per second).
        let mut m = started();
        run_until(&mut m, 0.5);
        let p = m.progress(0.5).expect("running");
        assert!((p.t - 0.5).abs() < 2e-3, "{p:?}");
        match p.rate {
            Rate::RealTimeFactor(f) => assert!((f - 1.0).abs() < 5e-3, "{p:?}"),
            other => panic!("a real-time run's progress says {other:?}"),
        }
        // Behind the wall clock (the machine asked at 1.0 s, plant time still 0.5 s): below 1.
        let Rate::RealTimeFactor(f) = m.progress(1.0).expect("running").rate else { unreachable!() };
        assert!((f - 0.5).abs() < 5e-3, "{f}");
    }

    #[test]
    fn a_suspension_of_the_plant_is_noticed_and_blames_no_player() {
        // (Example 1 without any control input diverges at t = 1.726 s: x11' = x11² + ...; every
        // time below stays before it.)
        let mut m = started();
        run_until(&mut m, 0.1);
        // Nothing handled for 1.1 s (SIGSTOP): the next event notices it.
        m.handle_timeout(1.2);
        let s = m.summary();
        assert!(s.silences.is_empty(), "{:?}", s.silences);
        assert_eq!(s.suspensions.len(), 1, "{:?}", s.suspensions);
        assert!((s.suspensions[0].seconds - 1.1).abs() < 0.01, "{:?}", s.suspensions);
        // The plant ran on to the present with the inputs held.
        assert!((m.t_and_error().0 - 1.2).abs() < 2e-3, "t = {}", m.t_and_error().0);
        // Each player got a fresh hold (0.5 s) from 1.2 s: nobody silent at 1.65 s; at 1.7 s
        // every player (none has ever sent a control input) is.
        run_until(&mut m, 1.65);
        assert!(m.summary().silences.is_empty());
        run_until(&mut m, 1.71);
        assert_eq!(m.summary().silences.len(), 5);
        // The ticks in between were no suspensions.
        assert_eq!(m.summary().suspensions.len(), 1);
    }

    #[test]
    fn a_flood_of_forged_joins_and_controls_is_counted_exactly_by_kind() {
        let mut m = started();
        let forger = Peer([77; 12]);
        // Within the hold time (0.5 s): every player stays live, none can be joined as again.
        let (n, per_tick) = (3000, 30);
        for i in 0..n {
            let now = i as f64 * 1e-4;
            if i % per_tick == 0 {
                run_until(&mut m, now);
            }
            let j =
                Join { scenario_hash: m.hash.clone(), ..crate::fixtures::example1_rise(1.0).join(1, "r", "/forged") };
            m.handle_join(now, forger, j);
            let c = Control { run_id: "r".into(), player: 3, stamp: now, ..Control::default() };
            m.handle_control(now, 2, forger, c);
        }
        m.handle_malformed("/nash/join", "garbage");
        let run = m.finish(0.3);
        assert_eq!(run.messages.refused, 2 * n + 1);
        let by_kind: Vec<(&str, u64)> = run.messages.refused_by_kind.iter().map(|(k, n)| (k.as_str(), *n)).collect();
        assert_eq!(by_kind, [(CONTROL_UNPINNED, n), ("join as a live player", n), ("undecodable message", 1)]);
    }

    #[test]
    fn the_measurement_rate_and_hold_of_the_config_replace_the_scenarios() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios/example1_rise.yaml");
        let s = Scenario::load(&path).unwrap();
        let mut cfg = Config::new("r".into());
        (cfg.measurement_rate, cfg.hold) = (Some(250.0), Some(0.2));
        let m = Coordinator::new(&s, vec![0.0; s.players * s.dim], cfg, 0.0);
        let r = m.summary();
        assert_eq!((r.measurement_rate, r.hold), (250.0, 0.2));
        assert_eq!(r.players[0].rate, s.realtime.rate[0], "before any report, the scenario's rate");
    }
}
