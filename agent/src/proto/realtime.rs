//! A player's side of a real-time run (`--mode realtime`). Nobody waits for anybody. At every
//! tick of its timer (its own rate) the player takes the latest measurement of its action x_i
//! and the latest estimates y_k of each neighbour, holds them over the interval since its last
//! tick, and integrates its consensus estimator and observer over that interval in steps of the
//! scenario's dt (the same [`Equations`] as a lockstep run: eq9 or eq12); then it publishes its
//! estimates and its control input (eq8 = eq11) at its new state. A neighbour whose latest
//! estimates are older than the staleness limit counts as a lost link for the tick (the paper's
//! communication loss, a_ik = 0), and the scenario's outage windows apply on top. Every message
//! carries the sender's stamp on the clock every node shares, so that a receiver knows its age.
//!
//! When the robots are the plant (`plant.external`, [`crate::robot`]) the measurement is the
//! player's own robot's latest pose (checked first: finite, in order, no jump), a neighbour's
//! action is the one its estimates carry, and each tick also sends the control input to the
//! robot as a velocity command. A robot whose valid poses stop for the pose timeout ends the
//! player's run, naming its topic.

use nash_msgs::{phase, Control, Estimates as EstimatesMsg, Measurement, Peer, Report, RunStatus};
use tracing::{info, warn};

use super::session::{EstimatesRefusal, Session};
use super::{Config, InvalidSetting, Machine, Outcome, Refusal, StageAt, Time, Transmit, SUSPENSION};
use crate::integrator::{Method, Stepper};
use crate::player::{ControlInput, Estimates, Player as Equations};
use crate::robot::{Accepted, ExternalPlant, MeasuredPose, PoseRefusal};
use crate::scenario::{PlayerSpec, SelfEstimate};

/// What a real-time player needs besides its [`Config`]. Times in seconds.
#[derive(Debug, Clone)]
pub struct Settings {
    /// This player's own DDS participant: it is admitted when the coordinator lists it.
    pub me: Peer,
    /// The timer rate [Hz].
    pub rate: f64,
    /// A neighbour's latest estimates older than this count as a lost link for the tick.
    pub staleness: Time,
    /// How often to send the coordinator a [`Report`].
    pub report_interval: Time,
    /// The topic the robot's pose arrives on (`plant.external`), for the messages.
    pub pose_topic: String,
}

/// The player's robot (`plant.external`): how it maps, its latest pose accepted, and when.
#[derive(Debug, Clone)]
struct Robot {
    plant: ExternalPlant,
    pose: Option<Accepted>,
    /// Our clock when the last pose was accepted (or the run admitted us).
    heard: Time,
    /// Poses refused since the last one accepted.
    refused_since: u64,
    /// Our clock at the run's t = 0 (from the status that admitted us).
    run_start: Time,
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
    at: Time,
    steps: u64,
}

/// The longest interval a tick integrates over [s]: a longer one means this process did not run
/// (stopped, or starved), and its held measurement and estimates say nothing of that stretch.
/// Then only one timer period is integrated (the clock jumps over the rest), and the tick counts
/// as an overrun.
const MAX_INTERVAL_PER_TICK: Time = SUSPENSION;

/// One player's real-time machine.
pub struct Player {
    session: Session,
    player: Equations,
    settings: Settings,
    method: Method,
    dt: f64,
    self_estimate: SelfEstimate,
    period: Time,
    phase: Phase,
    measurement: Option<Measurement>,
    /// Each neighbour's latest estimates (indexed like the session's neighbours).
    latest: Vec<Option<EstimatesMsg>>,
    clock: Option<Clock>,
    robot: Option<Robot>,
    next_tick: Time,
    next_report: Time,
    /// Scratch: the neighbour messages of a stage, and the control input.
    received: Vec<Estimates>,
    control: ControlInput,
}

impl Player {
    pub fn new(spec: PlayerSpec, cfg: Config, settings: Settings, now: Time) -> Player {
        let session = Session::new(&spec, cfg, false, now);
        let robot = spec.external.clone().map(|plant| Robot {
            plant,
            pose: None,
            heard: now,
            refused_since: 0,
            run_start: now,
        });
        Player {
            method: spec.method,
            dt: spec.dt,
            self_estimate: spec.self_estimate,
            latest: vec![None; session.neighbours.len()],
            period: 1.0 / settings.rate,
            player: Equations::new(spec),
            session,
            settings,
            phase: Phase::Joining,
            measurement: None,
            clock: None,
            robot,
            next_tick: now,
            next_report: now,
            received: Vec::new(),
            control: ControlInput { player: 0, u: Vec::new(), z_hat: Vec::new() },
        }
    }

    /// The timer rate [Hz].
    pub fn rate(&self) -> f64 {
        self.settings.rate
    }

    /// The staleness limit [s].
    pub fn staleness(&self) -> Time {
        self.settings.staleness
    }

    pub fn is_running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// Changes the timer rate from the next tick on (parameter `realtime.rate`). The next tick is
    /// due one new period after the last one (after the instant it was due, or after the instant
    /// it fired if it was a period or more late), or at `now` when that has passed already; the
    /// ticks after it follow at the new period. Before the first tick only the rate changes (the
    /// first tick is at admission). The integration does not depend on the rate: a tick
    /// integrates over the interval it measures since the last one, in steps of dt.
    pub fn set_rate(&mut self, now: Time, rate: f64) -> Result<(), InvalidSetting> {
        let rate = InvalidSetting::check("the timer rate [Hz]", rate)?;
        let period = 1.0 / rate;
        if self.phase == Phase::Running && self.session.counts.ticks > 0 {
            // `tick` set next_tick one period after the reference instant of the last tick.
            let last = self.next_tick - self.period;
            self.next_tick = (last + period).max(now);
        }
        self.period = period;
        self.settings.rate = rate;
        Ok(())
    }

    /// Changes the staleness limit from the next tick on (parameter `realtime.staleness`).
    pub fn set_staleness(&mut self, staleness: Time) -> Result<(), InvalidSetting> {
        self.settings.staleness = InvalidSetting::check("the staleness limit [s]", staleness)?;
        Ok(())
    }

    /// Changes how long the coordinator may be silent (parameter `timeout`), counted from the last
    /// message heard, as before.
    pub fn set_timeout(&mut self, timeout: Time) -> Result<(), InvalidSetting> {
        self.session.cfg.timeout = InvalidSetting::check("the timeout [s]", timeout)?;
        Ok(())
    }

    fn end(&mut self, now: Time, o: Outcome) {
        if self.phase == Phase::Running {
            // The last statistics, for the coordinator's summary.
            self.push_report(now);
        }
        self.session.end(o);
        self.phase = Phase::Ended;
    }

    fn push_report(&mut self, now: Time) {
        let c = &self.session.counts;
        self.session.out.push_back(Transmit::Report(Report {
            run_id: self.session.run_id.clone().unwrap_or_default(),
            player: self.session.me,
            ticks: c.ticks,
            overruns: c.overruns,
            stale_neighbour_ticks: c.stale_neighbour_ticks,
            measurement_ages: c.measurement_ages.bins.clone(),
            estimates_ages: c.estimates_ages.bins.clone(),
            measurement_age_max: c.measurement_ages.max,
            estimates_age_max: c.estimates_ages.max,
            stamp: now,
            rate: self.settings.rate,
            staleness: self.settings.staleness,
        }));
    }

    /// The neighbours' messages for a stage at plant time `t`: every neighbour whose link the
    /// schedule says is up, in neighbour order. A fresh one is its latest estimates (with its
    /// action as the plant measured it, as in a lockstep round); a stale one is replaced by the
    /// player's own estimates, so that every difference of eq9's first line it enters,
    /// a_ik (y_ij - y_kj) and a_ik (y_ik - x_k), is exactly zero: a_ik = 0 for the tick.
    fn stage_inputs(&mut self, t: f64, x_i: &[f64], fresh: &[bool]) {
        let (n, i) = (self.session.dim, self.session.index);
        let m = self.measurement.as_ref().expect("ticks integrate only with a measurement");
        let external = self.robot.is_some();
        self.received.clear();
        let mut own: Option<Vec<f64>> = None;
        for (slot, &k) in self.session.neighbours.iter().enumerate() {
            if !self.player.spec().schedule.link_up(i, k, t) {
                continue;
            }
            if fresh[slot] {
                let e = self.latest[slot].as_ref().expect("fresh");
                // A robot's neighbour: the action its estimates carry (its own robot's pose).
                let x_k = if external { &e.action[..] } else { &m.neighbour_actions[slot * n..(slot + 1) * n] };
                self.received.push(Estimates::assemble(k, n, self.self_estimate, &e.estimates, x_k));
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

    /// The control input (eq8 = eq11) at plant time `t`, with the neighbours of this tick, into
    /// `self.control`: the outcome of a stage that fails.
    fn evaluate(&mut self, t: f64, x_i: &[f64], fresh: &[bool]) -> Result<(), Outcome> {
        self.stage_inputs(t, x_i, fresh);
        let r = std::mem::take(&mut self.received);
        let res = self.player.evaluate_into(t, x_i, &r, &mut self.control);
        self.received = r;
        res.map_err(|e| Outcome::Stage { at: StageAt::Time(t), message: e.to_string() })
    }

    /// Which neighbours count for the tick at `now`: those whose latest estimates are within the
    /// staleness limit (their ages go into the histogram).
    fn fresh_neighbours(&mut self, now: Time) -> Vec<bool> {
        let c = &mut self.session.counts;
        let mut fresh = vec![false; self.latest.len()];
        for (slot, f) in fresh.iter_mut().enumerate() {
            if let Some(e) = &self.latest[slot] {
                let a = (now - e.stamp).max(0.0);
                c.estimates_ages.add(a);
                *f = a <= self.settings.staleness;
            }
            if !*f {
                c.stale_neighbour_ticks += 1;
            }
        }
        fresh
    }

    /// The step to integrate to at `now`, on the integration clock; a stretch longer than
    /// [`MAX_INTERVAL_PER_TICK`] since the last tick is skipped but for one timer period.
    fn target_step(&mut self, now: Time, late: bool) -> u64 {
        let clock = self.clock.as_mut().expect("set");
        let mut target = ((now - clock.at) / self.dt + 1e-9).floor().max(0.0) as u64;
        let max_steps = ((MAX_INTERVAL_PER_TICK / self.dt).ceil() as u64).max(1);
        if target > clock.steps + max_steps {
            warn!(
                "player {}: this process was suspended for {:.3} s: that stretch is not integrated",
                self.session.me,
                (target - clock.steps) as f64 * self.dt
            );
            // One period of the timer is integrated, as a tick on time would.
            let keep = ((self.period / self.dt).ceil() as u64).clamp(1, max_steps);
            let skipped = target - clock.steps - keep;
            clock.t0 += skipped as f64 * self.dt;
            clock.at += skipped as f64 * self.dt;
            target -= skipped;
            if !late {
                self.session.counts.overruns += 1;
            }
        }
        target
    }

    /// One tick of the player's timer.
    fn tick(&mut self, now: Time) {
        let due = self.next_tick;
        self.session.counts.ticks += 1;
        let late = now >= due + self.period;
        if late {
            self.session.counts.overruns += 1;
        }
        self.next_tick = if due + self.period > now { due + self.period } else { now + self.period };
        if let Some(r) = &self.robot {
            if now - r.heard > r.plant.pose_timeout {
                let o = Outcome::PoseLost {
                    topic: self.settings.pose_topic.clone(),
                    silent: now - r.heard,
                    refused: r.refused_since,
                    ever: r.pose.is_some(),
                };
                return self.end(now, o);
            }
        }
        let Some(m) = &self.measurement else { return };
        let x_i = m.action.clone();
        let age = (now - m.stamp).max(0.0);
        self.session.counts.measurement_ages.add(age);
        self.clock.get_or_insert(Clock { t0: m.t + age, at: now, steps: 0 });
        let fresh = self.fresh_neighbours(now);
        // Integrate over the interval since the last tick, in steps of dt on the plant's time.
        let target = self.target_step(now, late);
        let c = self.clock.expect("set");
        let stages = Stepper::stages(self.method);
        for k in c.steps..target {
            for s in 0..stages {
                let t = c.t0 + Stepper::stage_time(self.method, self.dt, k, s);
                if let Err(o) = self.evaluate(t, &x_i, &fresh) {
                    return self.end(now, o);
                }
                self.player.commit();
            }
        }
        self.clock.as_mut().expect("set").steps = target;
        // The control input at the new state (no integration: the stage's derivative is
        // overwritten by the next one).
        let t = c.t0 + target as f64 * self.dt;
        if let Err(o) = self.evaluate(t, &x_i, &fresh) {
            return self.end(now, o);
        }
        self.publish(now, target, x_i);
    }

    /// The estimates and control input of the tick at `now`, at integration step `step`.
    fn publish(&mut self, now: Time, step: u64, x_i: Vec<f64>) {
        let y = self.player.estimates(&x_i).estimates;
        let run_id = self.session.run_id.clone().unwrap_or_default();
        let me = self.session.me;
        if let Some(r) = &self.robot {
            self.session.out.push_back(Transmit::Command(r.plant.twist(&self.control.u)));
        }
        self.session.out.push_back(Transmit::Estimates(EstimatesMsg {
            run_id: run_id.clone(),
            player: me,
            step,
            stage: 0,
            action: x_i,
            estimates: y.clone(),
            stamp: now,
        }));
        self.session.out.push_back(Transmit::Control(Control {
            run_id,
            player: me,
            step,
            stage: 0,
            u: self.control.u.clone(),
            z_hat: self.control.z_hat.clone(),
            estimates: y,
            stamp: now,
        }));
    }
}

/// A robot's pose accepted, as the measurement a tick integrates with: the plant time of its
/// stamp on the run's clock, no neighbour actions (those come with the neighbours' estimates).
fn robot_measurement(p: &Accepted, run_start: Time) -> Measurement {
    Measurement { t: p.stamp - run_start, action: p.action.clone(), stamp: p.stamp, ..Measurement::default() }
}

impl Machine for Player {
    fn session(&self) -> &Session {
        &self.session
    }

    fn session_mut(&mut self) -> &mut Session {
        &mut self.session
    }

    fn poll_timeout(&self) -> Option<Time> {
        let s = &self.session;
        match self.phase {
            Phase::Ended => None,
            Phase::Joining if self.robot.as_ref().is_some_and(|r| r.pose.is_none()) => {
                Some(s.wake(s.began + s.cfg.startup_timeout))
            }
            Phase::Joining => Some(s.wake(s.next_join.min(s.began + s.cfg.startup_timeout))),
            Phase::Running => Some(s.wake(self.next_tick.min(self.next_report).min(s.last_heard + s.cfg.timeout))),
        }
    }

    fn set_parameter(&mut self, now: Time, name: &str, value: f64) -> Result<(), InvalidSetting> {
        match name {
            "realtime.rate" => self.set_rate(now, value),
            "realtime.staleness" => self.set_staleness(value),
            "timeout" => self.set_timeout(value),
            _ => Ok(()),
        }
    }

    fn handle_timeout(&mut self, now: Time) {
        self.session.tick_refusals(now);
        match self.phase {
            Phase::Ended => {}
            Phase::Joining => {
                // A robot's player joins once it has measured its robot: the start-up barrier
                // then holds the run until every robot is seen.
                if let Some(r) = self.robot.as_ref().filter(|r| r.pose.is_none()) {
                    let s = &self.session;
                    if now >= s.began + s.cfg.startup_timeout {
                        let o = Outcome::PoseLost {
                            topic: self.settings.pose_topic.clone(),
                            silent: now - s.began,
                            refused: r.refused_since,
                            ever: false,
                        };
                        self.end(now, o);
                    }
                    return;
                }
                if let Some(o) = self.session.joining_tick(now) {
                    self.end(now, o);
                }
            }
            Phase::Running => {
                let s = &self.session;
                if now >= s.last_heard + s.cfg.timeout {
                    let o = Outcome::CoordinatorSilent { silent: s.span(s.cfg.timeout), round: None, suspended: None };
                    return self.end(now, o);
                }
                if now >= self.next_tick {
                    self.tick(now);
                }
                if now >= self.next_report {
                    self.push_report(now);
                    self.next_report = now + self.settings.report_interval;
                }
            }
        }
    }

    fn handle_status(&mut self, now: Time, from: Peer, st: RunStatus) {
        if self.phase == Phase::Ended || !self.session.accept_status(now, from, &st) {
            return;
        }
        let listed = self.session.roster.get(self.session.index).copied().flatten() == Some(self.settings.me);
        match st.phase.as_str() {
            phase::RUNNING if self.phase == Phase::Joining && listed => {
                info!(
                    "player {}: admitted at t = {:.3} s; ticking at {} Hz",
                    self.session.me, st.t, self.settings.rate
                );
                self.phase = Phase::Running;
                if let Some(r) = &mut self.robot {
                    (r.heard, r.run_start) = (now, now - st.t);
                    self.measurement = None;
                    if let Some(p) = r.pose.clone() {
                        self.measurement = Some(robot_measurement(&p, r.run_start));
                    }
                }
                self.next_tick = now;
                self.next_report = now + self.settings.report_interval;
            }
            phase::DONE if self.phase == Phase::Running => {
                self.end(now, Outcome::Done { run_id: st.run_id, t: st.t, ne_error: st.ne_error })
            }
            phase::FAILED => self.end(now, Outcome::CoordinatorFailed(st.message)),
            _ => {}
        }
    }

    /// The latest measurement is kept.
    fn handle_measurement(&mut self, now: Time, from: Peer, m: Measurement) {
        if self.phase == Phase::Ended {
            return;
        }
        if self.robot.is_some() {
            let why = format!("a measurement from {from}: this player's robot is its plant (plant.external)");
            return self.session.refuse(now, Refusal::new("measurement in a run of robots", why));
        }
        if self.session.is_early_measurement(&m) {
            return;
        }
        if let Err(r) = self.session.check_measurement(from, &m, 1) {
            return self.session.refuse(now, r);
        }
        self.session.counts.received += 1;
        self.session.last_heard = now;
        if self.measurement.as_ref().is_none_or(|h| m.stamp > h.stamp) {
            self.measurement = Some(m);
        }
    }

    /// A pose of the player's robot: checked ([`ExternalPlant::accept`]), then the latest is the
    /// measurement. Refused poses are counted and logged by kind; they do not renew the pose
    /// timeout.
    fn handle_pose(&mut self, now: Time, p: &MeasuredPose) {
        if self.phase == Phase::Ended {
            return;
        }
        let Some(r) = &mut self.robot else {
            let why = "a pose, but this run's plant is simulated (no plant.external)".to_string();
            return self.session.refuse(now, Refusal::new("pose without plant.external", why));
        };
        match r.plant.accept(now, p, r.pose.as_ref()) {
            Ok(a) => {
                r.heard = now;
                r.refused_since = 0;
                if self.phase == Phase::Running {
                    self.measurement = Some(robot_measurement(&a, r.run_start));
                }
                r.pose = Some(a);
                self.session.counts.received += 1;
            }
            Err(e) => {
                r.refused_since += 1;
                let kind = match e {
                    PoseRefusal::NotFinite(_) => "pose not finite",
                    PoseRefusal::Jump { .. } => "pose jump",
                    PoseRefusal::Future { .. } => "pose from the future",
                    PoseRefusal::OutOfOrder => "pose out of order",
                };
                let why = format!("{e} on {}: refused, not integrated", self.settings.pose_topic);
                self.session.refuse(now, Refusal::new(kind, why));
            }
        }
    }

    /// The latest estimates are kept, and only from the participant the coordinator lists for
    /// that player (a restarted player's new participant is heard once a status lists it).
    fn handle_estimates(&mut self, now: Time, from: Option<Peer>, from_player: usize, e: EstimatesMsg) {
        if self.phase == Phase::Ended {
            return;
        }
        let slot = match self.session.check_estimates(from, from_player, &e) {
            Ok(slot) => slot,
            Err(EstimatesRefusal::RosterUnknown | EstimatesRefusal::NotThePinnedParticipant(_)) => {
                self.session.counts.refused += 1;
                return;
            }
            Err(EstimatesRefusal::Malformed(r)) => return self.session.refuse(now, r),
        };
        self.session.counts.received += 1;
        if self.latest[slot].as_ref().is_none_or(|h| e.stamp > h.stamp) {
            self.latest[slot] = Some(e);
        }
    }

    fn up_note(&self) -> String {
        match &self.robot {
            None => format!(" (real time, {} Hz)", self.settings.rate),
            Some(_) => {
                format!(" (real time, {} Hz; its robot's pose on {})", self.settings.rate, self.settings.pose_topic)
            }
        }
    }

    fn done_note(&self) -> String {
        let c = &self.session.counts;
        format!(
            "{} ticks, {} overruns, {} stale neighbour ticks, {} messages refused",
            c.ticks, c.overruns, c.stale_neighbour_ticks, c.refused
        )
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
    fn admitted(rate: f64, report: f64) -> (Player, Scenario) {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios/example1_rise.yaml");
        let s = Scenario::load(&path).unwrap();
        let cfg = Config {
            scenario_hash: s.hash.clone(),
            node_name: "/nash/player_1".into(),
            run_id: Some("r".into()),
            timeout: 1e6,
            startup_timeout: 1e6,
            join_interval: 0.2,
        };
        let settings = Settings { me: ME, rate, staleness: 0.05, report_interval: report, pose_topic: String::new() };
        let mut p = Player::new(s.player_spec(0), cfg, settings, 0.0);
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
    fn ticks_until(p: &mut Player, until: f64) -> Vec<f64> {
        let mut at = Vec::new();
        while let Some(t) = p.poll_timeout().filter(|&t| t <= until) {
            let before = p.counts().ticks;
            p.handle_timeout(t);
            if p.counts().ticks > before {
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
        assert_eq!(p.counts().overruns, 0);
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
    fn a_flood_of_forged_measurements_is_counted_exactly_and_logged_by_kind() {
        let (mut p, s) = admitted(100.0, 1e6);
        let n = 3000;
        for i in 0..n {
            let now = i as f64 * 1e-3;
            ticks_until(&mut p, now);
            p.handle_measurement(now, Peer([66; 12]), measurement_at_zero(&s));
        }
        p.handle_malformed("measured_action", "garbage");
        assert_eq!(p.counts().refused, n + 1);
        let totals: Vec<_> = p.session.refusals.totals().collect();
        assert_eq!(totals, [("measurement from an unpinned participant", n), ("undecodable message", 1)]);
        assert!(p.is_running(), "a forged measurement changes nothing");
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
        let (before, overruns) = (p.clock.expect("set"), p.counts().overruns);
        assert_eq!(before.steps, 50);
        // Stopped from 0.05 s to 3.0 s: the next tick integrates one period (10 steps of 1 ms),
        // not the 2.95 s it missed, and its plant time still follows the clock.
        p.handle_timeout(3.0);
        let after = p.clock.expect("set");
        assert_eq!(p.counts().overruns, overruns + 1);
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
        assert_eq!((p.counts().ticks, p.counts().stale_neighbour_ticks), (5, 0));
        // 10 ms and 50 Hz from now on: the ticks at 0.06 and 0.08 find every neighbour stale.
        p.set_staleness(0.01).unwrap();
        p.set_rate(0.045, 50.0).unwrap();
        ticks_until(&mut p, 0.085);
        assert_eq!(p.counts().ticks, 7);
        assert_eq!(p.counts().stale_neighbour_ticks, 2 * neighbours.len() as u64);
        let reports: Vec<Report> = std::iter::from_fn(|| p.poll_transmit())
            .filter_map(|t| match t {
                Transmit::Report(r) => Some(r),
                _ => None,
            })
            .collect();
        // At 0.03 (the settings of the start) and 0.06.
        assert_eq!(reports.len(), 2, "{reports:?}");
        assert_eq!((reports[0].rate, reports[0].staleness), (100.0, 0.05));
        assert_eq!((reports[1].rate, reports[1].staleness), (50.0, 0.01), "the report carries the settings in force");
    }
}
