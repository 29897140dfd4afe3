//! The coordinator's side of a lockstep run. Start-up barrier: the run starts when all N players
//! have joined with this run's id and the scenario's hash; each player's identity is pinned to
//! the DDS participant that joined as it ([`Roster`]). Rounds: one per integrator stage. The
//! machine gives every player what it senses (its action and its neighbours' actions), collects
//! every player's control input (with its estimates at stage 0, for the consensus error) and
//! advances the plant, never without all of them, so the run equals the in-process one bit for
//! bit. An answer late by the retransmission timeout (adaptive: a few rounds' time, doubled on
//! each resend up to `retransmit`) makes it send the round again; a round unanswered for
//! `timeout` ends the run, naming the players that went silent.

use std::collections::VecDeque;

use nash_agent::player::ControlInput;
use nash_agent::scenario::Scenario;
use nash_msgs::{phase, Clock, Control, Estimates, Join, Measurement, Peer, RunStatus};
use tracing::{debug, info, warn};

use super::{
    ended_as, joined, refuse, tick_refusals, Claim, Ending, InvalidSetting, Machine, Phase, Progress, Rate, Refusal,
    RefusalLog, Roster, Span, Time, Transmit, BAD_CONTROL, CONTROL_OF_ANOTHER, CONTROL_UNPINNED, SUSPENSION,
    TWO_CLAIMS,
};
use crate::record::distance;
use crate::sim::rounds::Lockstep;
use crate::summary::{MessageCounts, Pacing};

/// What the lockstep machine needs besides the scenario and the common [`super::Config`].
#[derive(Debug, Clone)]
pub struct Config {
    pub common: super::Config,
    /// The longest wait before a late round is sent again (the adaptive timeout starts lower) [s].
    pub retransmit: Time,
    /// The shortest retransmission timeout [s].
    pub min_retransmit: Time,
    /// Pace simulated time at this multiple of the wall clock (None: as fast as possible).
    pub real_time_factor: Option<f64>,
}

impl Config {
    /// The defaults of `nash_coordinator` (docs/scenarios.md, "Defaults, and why").
    pub fn new(run_id: String) -> Config {
        Config { common: super::Config::new(run_id), retransmit: 0.05, min_retransmit: 0.001, real_time_factor: None }
    }
}

/// How a run ended.
pub struct Run {
    pub lockstep: Lockstep,
    /// From the first round to the end.
    pub wall_seconds: f64,
    pub rounds: u64,
    pub retransmissions: u64,
    pub messages: MessageCounts,
    pub failure: Option<String>,
    pub interrupted: bool,
    /// Simulated seconds per wall second.
    pub real_time_factor_achieved: f64,
    pub pacing: Option<Pacing>,
    /// The gains and θ_ij each player said it runs with when it joined.
    pub gains: super::JoinedGains,
}

impl Run {
    /// The scenario as the players ran it ([`super::as_ran`]).
    pub fn as_ran(&self, s: &Scenario) -> Scenario {
        super::as_ran(s, &self.gains)
    }
}

/// The round in flight: when it was sent, when it is sent again, and its adaptive timer.
#[derive(Debug, Clone)]
struct Retransmission {
    /// The current round was sent at (None: held back by pacing until `hold_until`).
    sent: Option<Time>,
    hold_until: Option<Time>,
    next_resend: Time,
    /// The current round has been sent more than once (`resends` times again).
    resent: bool,
    resends: u32,
    rto: Time,
    /// Smoothed round time (send to complete) and its mean deviation [s] (Jacobson's estimator,
    /// as TCP's retransmission timer: RFC 6298).
    srtt: Option<f64>,
    rttvar: f64,
    count: u64,
}

/// The coordinator's lockstep machine.
pub struct Coordinator {
    cfg: Config,
    hash: String,
    players: usize,
    dim: usize,
    output_stride: u64,
    horizon: f64,
    /// 1-based neighbours of each player.
    neighbours: Vec<Vec<u32>>,
    lockstep: Lockstep,
    phase: Phase,
    began: Time,
    roster: Roster,
    controls: Vec<Option<ControlInput>>,
    estimates: Vec<Option<Vec<f64>>>,
    /// When each player was last seen publishing estimates for the current round or a later
    /// one (when watching).
    published: Vec<Option<Time>>,
    watching: bool,
    rtx: Retransmission,
    next_status: Time,
    wall_start: Option<Time>,
    wall_end: Option<Time>,
    rounds: u64,
    counts: MessageCounts,
    refusals: RefusalLog,
    failure: Option<String>,
    interrupted: bool,
    /// The longest time this process was seen suspended [s].
    suspended: Option<Time>,
    pacing: Option<Pacing>,
    out: VecDeque<Transmit>,
}

impl Coordinator {
    pub fn new(s: &Scenario, x_star: Vec<f64>, cfg: Config, now: Time) -> Coordinator {
        let players = s.players;
        let pacing = cfg.real_time_factor.map(|r| Pacing { requested: r, ..Pacing::default() });
        info!(run_id = %cfg.common.run_id, "waiting for {players} players");
        let rtx = Retransmission {
            sent: None,
            hold_until: None,
            next_resend: now,
            resent: false,
            resends: 0,
            rto: cfg.retransmit.min(0.01).max(cfg.min_retransmit),
            srtt: None,
            rttvar: 0.0,
            count: 0,
        };
        Coordinator {
            hash: s.hash.clone(),
            players,
            dim: s.dim,
            output_stride: s.integration.output_stride,
            horizon: s.integration.horizon,
            neighbours: (0..players)
                .map(|i| s.graph.neighbours(i).iter().map(|&(k, _)| (k + 1) as u32).collect())
                .collect(),
            lockstep: Lockstep::new(s, x_star),
            phase: Phase::Waiting,
            began: now,
            roster: Roster::new(&cfg.common.run_id, s),
            controls: vec![None; players],
            estimates: vec![None; players],
            published: vec![None; players],
            watching: false,
            rtx,
            next_status: now,
            wall_start: None,
            wall_end: None,
            rounds: 0,
            counts: MessageCounts::default(),
            refusals: RefusalLog::new(now),
            failure: None,
            interrupted: false,
            suspended: None,
            pacing,
            out: VecDeque::new(),
            cfg,
        }
    }

    pub fn lockstep(&self) -> &Lockstep {
        &self.lockstep
    }

    pub fn counts(&self) -> &MessageCounts {
        &self.counts
    }

    /// Is the run under way (every player joined, not ended)?
    pub fn is_running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// Rounds per wall second so far.
    pub fn rounds_per_second(&self, now: Time) -> f64 {
        match self.wall_start {
            Some(w) => self.rounds as f64 / (self.wall_end.unwrap_or(now) - w).max(1e-9),
            None => 0.0,
        }
    }

    /// The horizon T [s].
    pub fn horizon(&self) -> f64 {
        self.horizon
    }

    /// The run, once the machine is finished (or whenever the node must stop).
    pub fn finish(mut self, now: Time) -> Run {
        self.refusals.flush(now).iter().for_each(|line| warn!("{line}"));
        let end = self.wall_end.unwrap_or(now);
        let wall_seconds = self.wall_start.map_or(0.0, |w| end - w);
        let real_time_factor_achieved = self.lockstep.round().t / wall_seconds.max(1e-9);
        Run {
            lockstep: self.lockstep,
            wall_seconds,
            rounds: self.rounds,
            retransmissions: self.rtx.count,
            messages: self.counts,
            failure: self.failure,
            interrupted: self.interrupted,
            real_time_factor_achieved,
            pacing: self.pacing,
            gains: self.roster.gains,
        }
    }

    fn status(&self, phase: &str, missing: Vec<u32>, message: String) -> RunStatus {
        let r = self.lockstep.round();
        RunStatus {
            run_id: self.cfg.common.run_id.clone(),
            scenario_hash: self.hash.clone(),
            phase: phase.to_string(),
            step: r.step,
            t: r.t,
            ne_error: distance(self.lockstep.measured(), &self.lockstep.recorder.x_star),
            missing,
            message,
            participants: if self.phase == Phase::Waiting { Vec::new() } else { self.roster.participants() },
        }
    }

    fn missing(&self) -> Vec<u32> {
        (0..self.players).filter(|&i| self.roster.pins[i].is_none()).map(|i| (i + 1) as u32).collect()
    }

    /// Counts and logs refused message `r` ([`refuse`]).
    fn refuse(&mut self, now: Time, r: Refusal) {
        refuse(&mut self.counts, &mut self.refusals, now, r);
    }

    fn fail(&mut self, now: Time, message: String, missing: Vec<u32>) {
        if !matches!(self.phase, Phase::Waiting | Phase::Running) {
            return;
        }
        warn!("{message}");
        self.failure = Some(message.clone());
        let st = self.status(phase::FAILED, missing, message);
        self.end(now, st);
    }

    fn end(&mut self, now: Time, st: RunStatus) {
        self.wall_end = Some(now);
        self.out.push_back(Transmit::Status(st));
        self.phase = Phase::Ending(Ending::new(now));
    }

    /// A timer that fires far later than asked means this process was not running (SIGSTOP,
    /// Ctrl-Z, a debugger, a frozen container): the players did not keep it waiting. Start the
    /// round's clock again and send it at once.
    fn notice_suspension(&mut self, now: Time) {
        if let Some(due) = self.poll_timeout() {
            if now > due + SUSPENSION {
                let d = now - due;
                warn!("this process (the coordinator) was suspended for {d:.1} s");
                self.suspended = Some(self.suspended.map_or(d, |s| s.max(d)));
                self.began += d;
                if self.phase == Phase::Running && self.rtx.sent.is_some() {
                    self.rtx.sent = Some(now);
                    self.rtx.next_resend = now;
                }
            }
        }
    }

    fn push_status(&mut self, now: Time, phase: &str, missing: Vec<u32>, message: String) {
        let st = self.status(phase, missing, message);
        self.out.push_back(Transmit::Status(st));
        self.next_status = now + self.cfg.common.status_interval;
    }

    /// The message naming the players a round overdue by the timeout waited for.
    fn silence_message(&self, now: Time, waiting: &[usize]) -> String {
        let r = self.lockstep.round();
        let timeout = self.cfg.common.timeout;
        // Every live player publishes its estimates for the round again when the round is
        // retransmitted (and one that has answered, those of the next round too), so a player
        // never seen publishing them since the watch began is the one that went silent, whether
        // or not it had answered; the others that did not answer were waiting for it.
        let recent = now - timeout / 2.0;
        let silent: Vec<usize> =
            (1..=self.players).filter(|&p| self.published[p - 1].is_none_or(|at| at < recent)).collect();
        let blocked: Vec<usize> = waiting.iter().copied().filter(|p| !silent.contains(p)).collect();
        let list = |v: &[usize]| v.iter().map(|p| format!("player {p}")).collect::<Vec<_>>().join(", ");
        let culprits = if silent.is_empty() { waiting } else { &silent };
        let mut m = format!(
            "{} stopped answering: no answer to round step {} stage {} (t = {} s) within {}",
            list(culprits),
            r.step,
            r.stage,
            r.t,
            Span { seconds: timeout, lockstep: true }
        );
        if !silent.is_empty() && !blocked.is_empty() {
            m += &format!(" ({} waited for it)", list(&blocked));
        }
        if let Some(d) = self.suspended.filter(|&d| d >= timeout) {
            m = format!(
                "this process (the coordinator) was suspended for {d:.1} s, longer than the players' timeout ({}), so they gave up on it: {m}",
                Span { seconds: timeout, lockstep: true }
            );
        }
        m
    }

    /// A round that is taking long: retransmit, watch the estimates, or give up.
    fn check_round(&mut self, now: Time, sent: Time) {
        let r = self.lockstep.round();
        let waiting: Vec<usize> = (0..self.players)
            .filter(|&i| self.controls[i].is_none() || (r.stage == 0 && self.estimates[i].is_none()))
            .map(|i| i + 1)
            .collect();
        let late = now - sent;
        let timeout = self.cfg.common.timeout;
        if late >= timeout {
            let m = self.silence_message(now, &waiting);
            let missing = waiting.iter().map(|&p| p as u32).collect();
            return self.fail(now, m, missing);
        }
        if !self.watching && late >= (timeout / 4.0).max(self.cfg.retransmit) {
            self.watching = true;
        }
        if now >= self.rtx.next_resend {
            debug!("round {}.{}: waiting for players {waiting:?}; retransmitting", r.step, r.stage);
            self.rtx.count += 1;
            self.rtx.resent = true;
            self.push_measurements();
            // Back off only when resending does not help: losses here are independent (a full
            // socket buffer, a lossy link), rarely congestion.
            self.rtx.resends += 1;
            if self.rtx.resends >= 3 {
                self.rtx.rto = (self.rtx.rto * 2.0).min(self.cfg.retransmit);
            }
            self.rtx.next_resend = now + self.rtx.rto;
        }
    }

    fn start(&mut self, now: Time) {
        info!("all {} players present; running {} rounds", self.players, self.lockstep.total_rounds());
        self.phase = Phase::Running;
        self.wall_start = Some(now);
        self.push_status(now, phase::RUNNING, vec![], "running".into());
        // Simulated time starts: /clock says t = 0 before the first round (then every output
        // sample), so a use_sim_time node and a recording see the start.
        self.out.push_back(Transmit::Clock(Clock::from_seconds(self.lockstep.round().t)));
        self.send_round(now);
    }

    fn push_measurements(&mut self) {
        let r = self.lockstep.round();
        let (x, n) = (self.lockstep.measured(), self.dim);
        for i in 0..self.players {
            let nb = &self.neighbours[i];
            let m = Measurement {
                run_id: self.cfg.common.run_id.clone(),
                player: (i + 1) as u32,
                step: r.step,
                stage: r.stage as u8,
                last: r.last,
                t: r.t,
                action: x[i * n..(i + 1) * n].to_vec(),
                neighbours: nb.clone(),
                neighbour_actions: nb
                    .iter()
                    .flat_map(|&k| x[(k as usize - 1) * n..k as usize * n].iter().copied())
                    .collect(),
                stamp: 0.0,
            };
            self.out.push_back(Transmit::Measurement(i, m));
        }
    }

    fn send_round(&mut self, now: Time) {
        self.push_measurements();
        let rtx = &mut self.rtx;
        rtx.sent = Some(now);
        rtx.resends = 0;
        // RFC 6298's timer on the round time: srtt + 4 rttvar, within [min_retransmit, retransmit]
        // (10 ms before the first round has been timed).
        let rto = rtx.srtt.map_or(self.cfg.retransmit.min(0.01), |s| s + 4.0 * rtx.rttvar);
        rtx.rto = rto.clamp(self.cfg.min_retransmit, self.cfg.retransmit.max(self.cfg.min_retransmit));
        rtx.next_resend = now + rtx.rto;
    }

    /// Checks a control input of the current round from the pinned player: its values' sizes
    /// and finiteness (a bad one is that player's failure, not the plant's).
    fn bad_control(&self, c: &Control) -> Option<String> {
        let (n, nd) = (self.dim, self.players * self.dim);
        if c.u.len() != n || c.z_hat.len() != n || (c.stage == 0 && c.estimates.len() != nd) {
            Some(format!(
                "{} u, {} ẑ, {} estimates values (expected {n}, {n}, {})",
                c.u.len(),
                c.z_hat.len(),
                c.estimates.len(),
                if c.stage == 0 { nd } else { 0 }
            ))
        } else if c.u.iter().chain(&c.z_hat).chain(&c.estimates).any(|v| !v.is_finite()) {
            Some("a non-finite value".to_string())
        } else {
            None
        }
    }

    /// Times a round that was sent once (Karn's rule: a round that was sent again says nothing
    /// about the round time).
    fn time_round(&mut self, now: Time) {
        let resent = std::mem::take(&mut self.rtx.resent);
        if let Some(sent) = self.rtx.sent.take().filter(|_| !resent) {
            let took = now - sent;
            match self.rtx.srtt {
                None => {
                    self.rtx.srtt = Some(took);
                    self.rtx.rttvar = took / 2.0;
                }
                Some(s) => {
                    self.rtx.rttvar = 0.75 * self.rtx.rttvar + 0.25 * (s - took).abs();
                    self.rtx.srtt = Some(0.875 * s + 0.125 * took);
                }
            }
        }
    }

    fn complete(&mut self, now: Time) {
        let r = self.lockstep.round();
        let cs: Vec<ControlInput> = self.controls.iter_mut().map(|c| c.take().expect("complete")).collect();
        let es: Vec<Vec<f64>> = if r.stage == 0 {
            self.estimates.iter_mut().map(|e| e.take().expect("complete")).collect()
        } else {
            Vec::new()
        };
        let refs: Vec<&[f64]> = es.iter().map(Vec::as_slice).collect();
        self.rounds += 1;
        self.time_round(now);
        match self.lockstep.complete(&cs, &refs) {
            Ok(true) => {
                info!("run done: {} rounds", self.rounds);
                let st = self.status(phase::DONE, vec![], "done".into());
                return self.end(now, st);
            }
            Ok(false) => {}
            Err(e) => return self.fail(now, e.to_string(), vec![]),
        }
        let next = self.lockstep.round();
        if next.stage == 0 && next.step.is_multiple_of(self.output_stride) {
            self.out.push_back(Transmit::Clock(Clock::from_seconds(next.t)));
        }
        if next.stage == 0 && self.hold_for_pace(now, next.t) {
            return;
        }
        self.send_round(now);
    }

    /// `--real-time-factor`: holds the next step back until its due time (true), or measures how
    /// late it is.
    fn hold_for_pace(&mut self, now: Time, t: f64) -> bool {
        let (Some(p), Some(w)) = (self.pacing.as_mut(), self.wall_start) else { return false };
        let target = w + t / p.requested;
        if now < target {
            self.rtx.hold_until = Some(target);
            return true;
        }
        let lag = now - target;
        let step_wall = self.lockstep.dt() / p.requested;
        p.max_lag_seconds = p.max_lag_seconds.max(lag);
        if lag > step_wall {
            p.overruns += 1;
        }
        if !p.warned && lag > (2.0 * step_wall).max(0.01) {
            p.warned = true;
            let achieved = t / (now - w).max(1e-9);
            warn!(
                "cannot keep --real-time-factor {}: {lag:.3} s behind at t = {t:.3} s (achieved {achieved:.2} so far); the run goes on as fast as it can and the summary says what it achieved",
                p.requested
            );
        }
        false
    }
}

impl Machine for Coordinator {
    fn poll_transmit(&mut self) -> Option<Transmit> {
        let t = self.out.pop_front();
        if t.is_some() {
            self.counts.sent += 1;
        }
        t
    }

    fn poll_timeout(&self) -> Option<Time> {
        match self.phase {
            Phase::Finished => None,
            Phase::Ending(e) => Some(e.deadline()),
            Phase::Waiting => Some(self.next_status.min(self.began + self.cfg.common.startup_timeout)),
            Phase::Running => {
                let round = match (self.rtx.sent, self.rtx.hold_until) {
                    (Some(sent), _) => self.rtx.next_resend.min(sent + self.cfg.common.timeout),
                    (None, Some(h)) => h,
                    (None, None) => self.next_status,
                };
                Some(round.min(self.next_status))
            }
        }
    }

    fn is_finished(&self) -> bool {
        self.phase == Phase::Finished
    }

    fn progress(&self, now: Time) -> Option<Progress> {
        let ls = &self.lockstep;
        self.is_running().then(|| Progress {
            t: ls.round().t,
            horizon: self.horizon,
            ne_error: distance(ls.measured(), &ls.recorder.x_star),
            rate: Rate::RoundsPerSecond(self.rounds_per_second(now)),
        })
    }

    fn watching_estimates(&self) -> bool {
        self.watching
    }

    /// Changes how long a round may stay unanswered before the run ends (`timeout`); a pending
    /// round is judged by the new value.
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), InvalidSetting> {
        if name == "timeout" {
            self.cfg.common.timeout = InvalidSetting::check("the timeout [s]", value)?;
        }
        Ok(())
    }

    fn handle_malformed(&mut self, topic: &str, error: &str) {
        let now = self.refusals.latest();
        self.refuse(now, Refusal::undecodable(topic, error));
    }

    fn handle_interrupt(&mut self, now: Time) {
        let r = self.lockstep.round();
        let m = if self.phase == Phase::Waiting {
            "interrupted (Ctrl-C) while waiting for players".to_string()
        } else {
            format!("interrupted (Ctrl-C) at step {}, t = {}", r.step, r.t)
        };
        if matches!(self.phase, Phase::Waiting | Phase::Running) {
            self.interrupted = true;
        }
        self.fail(now, m, vec![]);
    }

    fn handle_timeout(&mut self, now: Time) {
        self.notice_suspension(now);
        tick_refusals(&mut self.refusals, now);
        match self.phase {
            Phase::Finished => {}
            Phase::Ending(_) => {
                if self.phase.ending_due(now) {
                    let (ph, m) = ended_as(&self.failure);
                    let st = self.status(ph, vec![], m);
                    self.out.push_back(Transmit::Status(st));
                }
            }
            Phase::Waiting => {
                let missing = self.missing();
                if now >= self.began + self.cfg.common.startup_timeout {
                    let within = Span { seconds: self.cfg.common.startup_timeout, lockstep: true };
                    let m = self.cfg.common.not_joined(&missing, within);
                    return self.fail(now, m, missing);
                }
                if now >= self.next_status {
                    let m = format!("waiting for players {missing:?}");
                    self.push_status(now, phase::WAITING, missing, m);
                }
            }
            Phase::Running => {
                if now >= self.next_status {
                    self.push_status(now, phase::RUNNING, vec![], String::new());
                }
                match (self.rtx.sent, self.rtx.hold_until) {
                    (None, Some(h)) if now >= h => {
                        self.rtx.hold_until = None;
                        self.send_round(now);
                    }
                    (Some(sent), _) => self.check_round(now, sent),
                    _ => {}
                }
            }
        }
    }

    fn handle_join(&mut self, now: Time, from: Peer, j: Join) {
        let i = match self.roster.check_join(&j) {
            Ok(i) => i,
            Err(r) => {
                let incurable = self.roster.incurable(now, &r, &j, self.phase == Phase::Waiting);
                self.refuse(now, r);
                return incurable.into_iter().for_each(|m| self.fail(now, m, vec![j.player]));
            }
        };
        let p = i + 1;
        match self.roster.claim(i, from) {
            Claim::Same => self.counts.received += 1,
            Claim::Other(q) if self.phase == Phase::Waiting => {
                self.counts.refuse(TWO_CLAIMS);
                let m = self.roster.two_claims(i, q, from, &j.node_name);
                self.fail(now, m, vec![j.player]);
            }
            Claim::Other(q) => {
                let why = format!(
                    "join of player {p} from participant {from} (`{}`) refused: player {p} is participant {q}",
                    j.node_name
                );
                self.refuse(now, Refusal::new(TWO_CLAIMS, why));
            }
            Claim::Free if self.phase == Phase::Waiting => {
                self.counts.received += 1;
                joined(i, &j.node_name, from);
                self.roster.pin(i, from, &j);
                if self.roster.all_pinned() {
                    self.start(now);
                }
            }
            Claim::Free => {
                let why = format!("join of player {p} refused: the run has started");
                self.refuse(now, Refusal::new("join after the start", why));
            }
        }
    }

    fn handle_control(&mut self, now: Time, topic_player: usize, from: Peer, c: Control) {
        if self.phase != Phase::Running {
            return;
        }
        let p = topic_player + 1;
        if c.run_id != self.cfg.common.run_id || c.player as usize != p {
            let why = format!("control input on player {p}'s topic refused (run `{}`, player {})", c.run_id, c.player);
            return self.refuse(now, Refusal::new(CONTROL_OF_ANOTHER, why));
        }
        let pin = self.roster.pins[topic_player].expect("running: every player is pinned");
        if from != pin {
            let why = format!(
                "control input for player {p} from participant {from} refused: player {p} is participant {pin}"
            );
            return self.refuse(now, Refusal::new(CONTROL_UNPINNED, why));
        }
        let r = self.lockstep.round();
        if (c.step, c.stage as usize) != (r.step, r.stage) {
            if (c.step, c.stage as usize) > (r.step, r.stage) {
                let why = format!("control input of player {p} for a future round {}.{} refused", c.step, c.stage);
                return self.refuse(now, Refusal::new("control for a future round", why));
            }
            return; // a retransmission of a round that is complete
        }
        if let Some(b) = self.bad_control(&c) {
            self.counts.refuse(BAD_CONTROL);
            let m = format!(
                "player {p} (`{}`, participant {pin}) sent a bad control input for round {}.{}: {b}",
                self.roster.node_names[topic_player], r.step, r.stage
            );
            return self.fail(now, m, vec![p as u32]);
        }
        self.counts.received += 1;
        if self.controls[topic_player].is_some() {
            return; // a duplicate
        }
        if c.stage == 0 {
            self.estimates[topic_player] = Some(c.estimates);
        }
        self.controls[topic_player] = Some(ControlInput { player: topic_player, u: c.u, z_hat: c.z_hat });
        if self.controls.iter().all(Option::is_some) {
            self.complete(now);
        }
    }

    /// While watching: who is still publishing estimates for this round or a later one.
    fn handle_estimates(&mut self, now: Time, topic_player: usize, from: Peer, e: Estimates) {
        let p = topic_player + 1;
        if e.run_id != self.cfg.common.run_id
            || e.player as usize != p
            || self.roster.pins[topic_player].is_some_and(|q| q != from)
        {
            // Counted, not logged: watching is a diagnosis, these are not the run's.
            self.counts.refuse("estimates of another run, player or participant");
            return;
        }
        let current = self.lockstep.round();
        if (e.step, e.stage as usize) >= (current.step, current.stage) {
            self.published[topic_player] = Some(now);
        }
    }
}
