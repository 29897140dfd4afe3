//! The coordinator's side of the lockstep protocol, as a deterministic state machine with no
//! I/O, no clock and no async runtime (the design of `quinn-proto`): it takes received messages
//! and ticks, each with the instant it happens at, and hands back the messages to publish
//! ([`CoordinatorProtocol::poll_transmit`]), what the node must do besides
//! ([`CoordinatorProtocol::poll_event`]), when it next needs a tick
//! ([`CoordinatorProtocol::poll_timeout`]) and, at the end, the run ([`CoordinatorProtocol::finish`]).
//! The coordinator node only moves messages between DDS and this machine.
//!
//! Start-up barrier: the run starts when all N players have joined with this run's id and the
//! scenario's hash; each player's identity is pinned to the DDS participant that joined as it.
//! Rounds: one per integrator stage. The machine gives every player what it senses (its action
//! and its neighbours' actions), collects every player's control input (with its estimates at
//! stage 0, for the consensus error) and advances the plant, never without all of them. An
//! answer late by the retransmission timeout (adaptive: a few rounds' time, doubled on each
//! resend up to `retransmit`) makes it send the round again; a round unanswered for `timeout`
//! ends the run, naming the players that went silent.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use nash_agent::player::ControlInput;
use nash_agent::scenario::Scenario;
use nash_msgs::{phase, Clock, Control, Estimates, Join, Measurement, Peer, RunStatus};
use tracing::{debug, info, warn};

use crate::record::distance;
use crate::sim::rounds::Lockstep;
use crate::summary::{MessageCounts, Pacing};

/// What the machine needs besides the scenario.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    pub run_id: String,
    /// A round unanswered this long ends the run.
    pub timeout: Duration,
    /// Players not all joined within this time ends the run.
    pub startup_timeout: Duration,
    /// The longest wait before a late round is sent again (the adaptive timeout starts lower).
    pub retransmit: Duration,
    /// The shortest retransmission timeout.
    pub min_retransmit: Duration,
    /// Pace simulated time at this multiple of the wall clock (None: as fast as possible).
    pub real_time_factor: Option<f64>,
    /// Status period while waiting and while running.
    pub status_interval: Duration,
}

impl CoordinatorConfig {
    /// The defaults of `nash_coordinator` (README, "Defaults").
    pub fn new(run_id: String) -> CoordinatorConfig {
        CoordinatorConfig {
            run_id,
            timeout: Duration::from_secs(5),
            startup_timeout: Duration::from_secs(60),
            retransmit: Duration::from_millis(50),
            min_retransmit: Duration::from_millis(1),
            real_time_factor: None,
            status_interval: Duration::from_millis(200),
        }
    }
}

/// After the run, the final status is sent again this many times, this far apart.
const ENDING_REPEATS: u8 = 5;
const ENDING_INTERVAL: Duration = Duration::from_millis(100);

/// Something to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum CoordinatorTransmit {
    /// To player `.0` (zero-based) on its `measured_action` topic.
    Measurement(usize, Measurement),
    Status(RunStatus),
    Clock(Clock),
}

/// What the node must do besides publishing.
#[derive(Debug, Clone, PartialEq)]
pub enum CoordinatorEvent {
    /// Subscribe to every player's estimates topic and pass what arrives to
    /// [`CoordinatorProtocol::handle_estimates`]: a round is overdue and the machine wants to
    /// tell the silent player from those waiting for it.
    WatchEstimates,
    /// Every player joined; the rounds begin.
    Started,
}

/// How a run ended.
pub struct CoordinatorRun {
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
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Waiting,
    Running,
    /// Telling the players how it ended: `left` more status messages, the next at `next`.
    Ending {
        left: u8,
        next: Instant,
    },
    Finished,
}

/// The coordinator's protocol machine.
pub struct CoordinatorProtocol {
    cfg: CoordinatorConfig,
    hash: String,
    players: usize,
    dim: usize,
    output_stride: u64,
    horizon: f64,
    /// 1-based neighbours of each player.
    neighbours: Vec<Vec<u32>>,
    lockstep: Lockstep,
    phase: Phase,
    began: Instant,
    /// The participant each player joined from.
    pinned: Vec<Option<Peer>>,
    node_names: Vec<String>,
    controls: Vec<Option<ControlInput>>,
    estimates: Vec<Option<Vec<f64>>>,
    /// When each player was last seen publishing estimates for the current round or a later
    /// one (when watching).
    published: Vec<Option<Instant>>,
    watching: bool,
    /// The current round was sent at (None: held back by pacing until `hold_until`).
    round_sent: Option<Instant>,
    hold_until: Option<Instant>,
    next_resend: Instant,
    /// The current round has been sent more than once (`resends` times again).
    round_resent: bool,
    resends: u32,
    rto: Duration,
    /// Smoothed round time (send to complete) and its mean deviation [s] (Jacobson's estimator,
    /// as TCP's retransmission timer: RFC 6298).
    srtt: Option<f64>,
    rttvar: f64,
    next_status: Instant,
    wall_start: Option<Instant>,
    wall_end: Option<Instant>,
    rounds: u64,
    retransmissions: u64,
    counts: MessageCounts,
    failure: Option<String>,
    interrupted: bool,
    /// The longest time this process was seen suspended.
    suspended: Option<Duration>,
    pacing: Option<Pacing>,
    out: VecDeque<CoordinatorTransmit>,
    events: VecDeque<CoordinatorEvent>,
}

impl CoordinatorProtocol {
    pub fn new(s: &Scenario, x_star: Vec<f64>, cfg: CoordinatorConfig, now: Instant) -> CoordinatorProtocol {
        let players = s.players;
        let pacing = cfg.real_time_factor.map(|r| Pacing { requested: r, ..Pacing::default() });
        info!(run_id = %cfg.run_id, "waiting for {players} players");
        CoordinatorProtocol {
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
            pinned: vec![None; players],
            node_names: vec![String::new(); players],
            controls: vec![None; players],
            estimates: vec![None; players],
            published: vec![None; players],
            watching: false,
            round_sent: None,
            hold_until: None,
            next_resend: now,
            round_resent: false,
            resends: 0,
            rto: cfg.retransmit.min(Duration::from_millis(10)).max(cfg.min_retransmit),
            srtt: None,
            rttvar: 0.0,
            next_status: now,
            wall_start: None,
            wall_end: None,
            rounds: 0,
            retransmissions: 0,
            counts: MessageCounts::default(),
            failure: None,
            interrupted: false,
            suspended: None,
            pacing,
            out: VecDeque::new(),
            events: VecDeque::new(),
            cfg,
        }
    }

    /// Changes how long a round may stay unanswered before the run ends (the `timeout`
    /// parameter, settable while the node runs); a pending round is judged by the new value.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.cfg.timeout = timeout;
    }

    pub fn lockstep(&self) -> &Lockstep {
        &self.lockstep
    }

    pub fn counts(&self) -> &MessageCounts {
        &self.counts
    }

    pub fn is_finished(&self) -> bool {
        self.phase == Phase::Finished
    }

    /// Is the run under way (every player joined, not ended)?
    pub fn is_running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// Rounds per wall second so far.
    pub fn rounds_per_second(&self, now: Instant) -> f64 {
        match self.wall_start {
            Some(w) => self.rounds as f64 / (self.wall_end.unwrap_or(now) - w).as_secs_f64().max(1e-9),
            None => 0.0,
        }
    }

    /// A message on one of our topics that could not be decoded.
    pub fn handle_malformed(&mut self, topic: &str, error: &str) {
        self.refuse(format!("malformed message on {topic} refused: {error}"));
    }

    pub fn poll_transmit(&mut self) -> Option<CoordinatorTransmit> {
        let t = self.out.pop_front();
        if t.is_some() {
            self.counts.sent += 1;
        }
        t
    }

    pub fn poll_event(&mut self) -> Option<CoordinatorEvent> {
        self.events.pop_front()
    }

    /// When [`CoordinatorProtocol::handle_timeout`] must be called next (None: finished).
    pub fn poll_timeout(&self) -> Option<Instant> {
        match self.phase {
            Phase::Finished => None,
            Phase::Ending { next, .. } => Some(next),
            Phase::Waiting => Some(self.next_status.min(self.began + self.cfg.startup_timeout)),
            Phase::Running => {
                let round = match (self.round_sent, self.hold_until) {
                    (Some(sent), _) => self.next_resend.min(sent + self.cfg.timeout),
                    (None, Some(h)) => h,
                    (None, None) => self.next_status,
                };
                Some(round.min(self.next_status))
            }
        }
    }

    fn status(&self, phase: &str, missing: Vec<u32>, message: String) -> RunStatus {
        let r = self.lockstep.round();
        RunStatus {
            run_id: self.cfg.run_id.clone(),
            scenario_hash: self.hash.clone(),
            phase: phase.to_string(),
            step: r.step,
            t: r.t,
            ne_error: distance(self.lockstep.measured(), &self.lockstep.recorder.x_star),
            missing,
            message,
            participants: if self.phase == Phase::Waiting {
                Vec::new()
            } else {
                self.pinned.iter().map(|p| p.map(|p| p.to_string()).unwrap_or_default()).collect()
            },
        }
    }

    fn missing(&self) -> Vec<u32> {
        (0..self.players).filter(|&i| self.pinned[i].is_none()).map(|i| (i + 1) as u32).collect()
    }

    fn fail(&mut self, now: Instant, message: String, missing: Vec<u32>) {
        if !matches!(self.phase, Phase::Waiting | Phase::Running) {
            return;
        }
        warn!("{message}");
        self.failure = Some(message.clone());
        let st = self.status(phase::FAILED, missing, message);
        self.end(now, st);
    }

    fn end(&mut self, now: Instant, st: RunStatus) {
        self.wall_end = Some(now);
        self.out.push_back(CoordinatorTransmit::Status(st));
        // Tell the players a few times, over half a second: the status topic is the only way
        // they learn it, and its reliable writer repairs losses only while this process lives.
        self.phase = Phase::Ending { left: ENDING_REPEATS, next: now + ENDING_INTERVAL };
    }

    /// Ctrl-C.
    pub fn handle_interrupt(&mut self, now: Instant) {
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

    pub fn handle_timeout(&mut self, now: Instant) {
        // A timer that fires far later than asked means this process was not running (SIGSTOP,
        // Ctrl-Z, a debugger, a frozen container): the players did not keep it waiting. Start
        // the round's clock again and send it at once.
        if let Some(due) = self.poll_timeout() {
            if now > due + Duration::from_secs_f64(nash_agent::proto::SUSPENSION) {
                let d = now - due;
                warn!("this process (the coordinator) was suspended for {:.1} s", d.as_secs_f64());
                self.suspended = Some(self.suspended.map_or(d, |s| s.max(d)));
                self.began += d;
                if self.phase == Phase::Running && self.round_sent.is_some() {
                    self.round_sent = Some(now);
                    self.next_resend = now;
                }
            }
        }
        match self.phase {
            Phase::Finished => {}
            Phase::Ending { left, next } => {
                if now >= next {
                    let (ph, msg) = match &self.failure {
                        None => (phase::DONE, "done".to_string()),
                        Some(f) => (phase::FAILED, f.clone()),
                    };
                    let st = self.status(ph, vec![], msg);
                    self.out.push_back(CoordinatorTransmit::Status(st));
                    self.phase = if left <= 1 {
                        Phase::Finished
                    } else {
                        Phase::Ending { left: left - 1, next: now + ENDING_INTERVAL }
                    };
                }
            }
            Phase::Waiting => {
                let missing = self.missing();
                if now >= self.began + self.cfg.startup_timeout {
                    let m = format!("players {missing:?} did not join within {:?}", self.cfg.startup_timeout);
                    return self.fail(now, m, missing);
                }
                if now >= self.next_status {
                    let st = self.status(phase::WAITING, missing.clone(), format!("waiting for players {missing:?}"));
                    self.out.push_back(CoordinatorTransmit::Status(st));
                    self.next_status = now + self.cfg.status_interval;
                }
            }
            Phase::Running => {
                if now >= self.next_status {
                    let st = self.status(phase::RUNNING, vec![], String::new());
                    self.out.push_back(CoordinatorTransmit::Status(st));
                    self.next_status = now + self.cfg.status_interval;
                }
                match (self.round_sent, self.hold_until) {
                    (None, Some(h)) if now >= h => {
                        self.hold_until = None;
                        self.send_round(now);
                    }
                    (Some(sent), _) => self.check_round(now, sent),
                    _ => {}
                }
            }
        }
    }

    /// A round that is taking long: retransmit, watch the estimates, or give up.
    fn check_round(&mut self, now: Instant, sent: Instant) {
        let r = self.lockstep.round();
        let waiting: Vec<usize> = (0..self.players)
            .filter(|&i| self.controls[i].is_none() || (r.stage == 0 && self.estimates[i].is_none()))
            .map(|i| i + 1)
            .collect();
        let late = now - sent;
        if late >= self.cfg.timeout {
            // Every live player publishes its estimates for the round again when the round is
            // retransmitted (and one that has answered, those of the next round too), so a
            // player never seen publishing them since the watch began is the one that went
            // silent, whether or not it had answered; the others that did not answer were
            // waiting for it.
            let recent = now - self.cfg.timeout / 2;
            let silent: Vec<usize> =
                (1..=self.players).filter(|&p| self.published[p - 1].is_none_or(|at| at < recent)).collect();
            let blocked: Vec<usize> = waiting.iter().copied().filter(|p| !silent.contains(p)).collect();
            let list = |v: &[usize]| v.iter().map(|p| format!("player {p}")).collect::<Vec<_>>().join(", ");
            let culprits = if silent.is_empty() { &waiting } else { &silent };
            let mut m = format!(
                "{} stopped answering: no answer to round step {} stage {} (t = {} s) within {:?}",
                list(culprits),
                r.step,
                r.stage,
                r.t,
                self.cfg.timeout
            );
            if !silent.is_empty() && !blocked.is_empty() {
                m += &format!(" ({} waited for it)", list(&blocked));
            }
            if let Some(d) = self.suspended.filter(|&d| d >= self.cfg.timeout) {
                m = format!(
                    "this process (the coordinator) was suspended for {:.1} s, longer than the players' timeout ({:?}), so they gave up on it: {m}",
                    d.as_secs_f64(),
                    self.cfg.timeout
                );
            }
            let missing = waiting.iter().map(|&p| p as u32).collect();
            return self.fail(now, m, missing);
        }
        if !self.watching && late >= (self.cfg.timeout / 4).max(self.cfg.retransmit) {
            self.watching = true;
            self.events.push_back(CoordinatorEvent::WatchEstimates);
        }
        if now >= self.next_resend {
            debug!("round {}.{}: waiting for players {waiting:?}; retransmitting", r.step, r.stage);
            self.retransmissions += 1;
            self.round_resent = true;
            self.push_measurements();
            // Back off only when resending does not help: losses here are independent (a full
            // socket buffer, a lossy link), rarely congestion.
            self.resends += 1;
            if self.resends >= 3 {
                self.rto = (self.rto * 2).min(self.cfg.retransmit);
            }
            self.next_resend = now + self.rto;
        }
    }

    /// A message on `<ns>/join`.
    pub fn handle_join(&mut self, now: Instant, from: Peer, j: Join) {
        let p = j.player as usize;
        if p < 1 || p > self.players {
            return self.refuse(format!(
                "join from `{}` refused: player {} is out of range 1..={}",
                j.node_name, j.player, self.players
            ));
        }
        if j.run_id != self.cfg.run_id {
            return self.refuse(format!(
                "join of player {p} (`{}`) refused: run id `{}` is not this run's `{}`",
                j.node_name, j.run_id, self.cfg.run_id
            ));
        }
        if j.scenario_hash != self.hash {
            return self.refuse(format!(
                "join of player {p} (`{}`) refused: its scenario has hash {}, this run's is {} — it was started with another scenario file",
                j.node_name, j.scenario_hash, self.hash
            ));
        }
        match self.pinned[p - 1] {
            Some(q) if q == from => self.counts.received += 1,
            Some(q) => {
                self.counts.refused += 1;
                if self.phase == Phase::Waiting {
                    let m = format!(
                        "two participants claim to be player {p}: `{}` (participant {q}) joined first, then `{}` (participant {from}); refusing to start",
                        self.node_names[p - 1],
                        j.node_name
                    );
                    self.fail(now, m, vec![j.player]);
                } else {
                    warn!(
                        "join of player {p} from participant {from} (`{}`) refused: player {p} is participant {q}",
                        j.node_name
                    );
                }
            }
            None if self.phase == Phase::Waiting => {
                self.counts.received += 1;
                info!("player {p} joined (`{}`, participant {from})", j.node_name);
                self.pinned[p - 1] = Some(from);
                self.node_names[p - 1] = j.node_name;
                if self.pinned.iter().all(Option::is_some) {
                    self.start(now);
                }
            }
            None => self.refuse(format!("join of player {p} refused: the run has started")),
        }
    }

    fn refuse(&mut self, why: String) {
        self.counts.refused += 1;
        warn!("{why}");
    }

    fn start(&mut self, now: Instant) {
        info!("all {} players present; running {} rounds", self.players, self.lockstep.total_rounds());
        self.phase = Phase::Running;
        self.wall_start = Some(now);
        let st = self.status(phase::RUNNING, vec![], "running".into());
        self.out.push_back(CoordinatorTransmit::Status(st));
        self.next_status = now + self.cfg.status_interval;
        self.events.push_back(CoordinatorEvent::Started);
        // Simulated time starts: /clock says t = 0 before the first round (then every output
        // sample), so a use_sim_time node and a recording see the start.
        self.out.push_back(CoordinatorTransmit::Clock(Clock::from_seconds(self.lockstep.round().t)));
        self.send_round(now);
    }

    fn push_measurements(&mut self) {
        let r = self.lockstep.round();
        let (x, n) = (self.lockstep.measured(), self.dim);
        for i in 0..self.players {
            let nb = &self.neighbours[i];
            let m = Measurement {
                run_id: self.cfg.run_id.clone(),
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
            self.out.push_back(CoordinatorTransmit::Measurement(i, m));
        }
    }

    fn send_round(&mut self, now: Instant) {
        self.push_measurements();
        self.round_sent = Some(now);
        self.resends = 0;
        // RFC 6298's timer on the round time: srtt + 4 rttvar, within [min_retransmit, retransmit]
        // (10 ms before the first round has been timed).
        let rto = self.srtt.map_or(self.cfg.retransmit.min(Duration::from_millis(10)), |s| {
            Duration::from_secs_f64(s + 4.0 * self.rttvar)
        });
        self.rto = rto.clamp(self.cfg.min_retransmit, self.cfg.retransmit.max(self.cfg.min_retransmit));
        self.next_resend = now + self.rto;
    }

    /// A message on player `topic_player`'s (zero-based) `control` topic.
    pub fn handle_control(&mut self, now: Instant, topic_player: usize, from: Peer, c: Control) {
        if self.phase != Phase::Running {
            return;
        }
        let p = topic_player + 1;
        if c.run_id != self.cfg.run_id || c.player as usize != p {
            return self.refuse(format!(
                "control input on player {p}'s topic refused (run `{}`, player {})",
                c.run_id, c.player
            ));
        }
        let pin = self.pinned[topic_player].expect("running: every player is pinned");
        if from != pin {
            return self.refuse(format!(
                "control input for player {p} from participant {from} refused: player {p} is participant {pin}"
            ));
        }
        let r = self.lockstep.round();
        let (n, nd) = (self.dim, self.players * self.dim);
        if (c.step, c.stage as usize) != (r.step, r.stage) {
            if (c.step, c.stage as usize) > (r.step, r.stage) {
                return self
                    .refuse(format!("control input of player {p} for a future round {}.{} refused", c.step, c.stage));
            }
            return; // a retransmission of a round that is complete
        }
        // The pinned player itself sent a bad value: that is its failure, not the plant's.
        let bad = if c.u.len() != n || c.z_hat.len() != n || (c.stage == 0 && c.estimates.len() != nd) {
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
        };
        if let Some(b) = bad {
            self.counts.refused += 1;
            let m = format!(
                "player {p} (`{}`, participant {pin}) sent a bad control input for round {}.{}: {b}",
                self.node_names[topic_player], r.step, r.stage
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

    fn complete(&mut self, now: Instant) {
        let r = self.lockstep.round();
        let cs: Vec<ControlInput> = self.controls.iter_mut().map(|c| c.take().expect("complete")).collect();
        let es: Vec<Vec<f64>> = if r.stage == 0 {
            self.estimates.iter_mut().map(|e| e.take().expect("complete")).collect()
        } else {
            Vec::new()
        };
        let refs: Vec<&[f64]> = es.iter().map(Vec::as_slice).collect();
        self.rounds += 1;
        let resent = self.round_resent;
        self.round_resent = false;
        // Karn's rule: a round that was sent again says nothing about the round time.
        if let Some(sent) = self.round_sent.take().filter(|_| !resent) {
            let took = (now - sent).as_secs_f64();
            match self.srtt {
                None => {
                    self.srtt = Some(took);
                    self.rttvar = took / 2.0;
                }
                Some(s) => {
                    self.rttvar = 0.75 * self.rttvar + 0.25 * (s - took).abs();
                    self.srtt = Some(0.875 * s + 0.125 * took);
                }
            }
        }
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
            self.out.push_back(CoordinatorTransmit::Clock(Clock::from_seconds(next.t)));
        }
        if let (Some(p), Some(w), 0) = (self.pacing.as_mut(), self.wall_start, next.stage) {
            let target = w + Duration::from_secs_f64(next.t / p.requested);
            if now < target {
                self.hold_until = Some(target);
                return;
            }
            let lag = (now - target).as_secs_f64();
            let step_wall = self.lockstep.dt() / p.requested;
            p.max_lag_seconds = p.max_lag_seconds.max(lag);
            if lag > step_wall {
                p.overruns += 1;
            }
            if !p.warned && lag > (2.0 * step_wall).max(0.01) {
                p.warned = true;
                let achieved = next.t / (now - w).as_secs_f64().max(1e-9);
                warn!(
                    "cannot keep --real-time-factor {}: {lag:.3} s behind at t = {:.3} s (achieved {achieved:.2} so far); the run goes on as fast as it can and the summary says what it achieved",
                    p.requested, next.t
                );
            }
        }
        self.send_round(now);
    }

    /// A message on player `topic_player`'s (zero-based) `estimates` topic, while watching.
    pub fn handle_estimates(&mut self, now: Instant, topic_player: usize, from: Peer, e: Estimates) {
        let p = topic_player + 1;
        if e.run_id != self.cfg.run_id || e.player as usize != p || self.pinned[topic_player].is_some_and(|q| q != from)
        {
            self.counts.refused += 1;
            return;
        }
        let current = self.lockstep.round();
        if (e.step, e.stage as usize) >= (current.step, current.stage) {
            self.published[topic_player] = Some(now);
        }
    }

    /// The run, once the machine is finished (or whenever the node must stop).
    pub fn finish(self, now: Instant) -> CoordinatorRun {
        let end = self.wall_end.unwrap_or(now);
        let wall_seconds = self.wall_start.map_or(0.0, |w| (end - w).as_secs_f64());
        let real_time_factor_achieved = self.lockstep.round().t / wall_seconds.max(1e-9);
        CoordinatorRun {
            lockstep: self.lockstep,
            wall_seconds,
            rounds: self.rounds,
            retransmissions: self.retransmissions,
            messages: self.counts,
            failure: self.failure,
            interrupted: self.interrupted,
            real_time_factor_achieved,
            pacing: self.pacing,
        }
    }

    /// The horizon T [s].
    pub fn horizon(&self) -> f64 {
        self.horizon
    }
}
