//! The player's side of the lockstep protocol, as a deterministic state machine with no I/O, no
//! clock and no async runtime (the design of `quinn-proto`): it takes received messages and
//! ticks, each with the instant it happens at, and hands back the messages to publish
//! ([`PlayerProtocol::poll_transmit`]), when it next needs a tick
//! ([`PlayerProtocol::poll_timeout`]) and how it ended ([`PlayerProtocol::outcome`]). The
//! `nash_agent` node only moves messages between DDS and this machine.
//!
//! A round (one integrator stage) has a two-hop critical path: the plant gives player i its
//! measured action x_i and its neighbours' actions x_k (Measurement); player i already holds its
//! live neighbours' consensus estimates y_k for the round, which each of them published as soon
//! as it had answered the previous round; it computes its stage and answers its control input
//! (Control), then publishes its own estimates for the next round. Messages of another run,
//! another player, another round or another sender are refused and counted, never mixed in.

use std::collections::BTreeSet;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

use nash_msgs::{phase, Control, Estimates as EstimatesMsg, Join, Measurement, Peer, RunStatus};
use tracing::{debug, info, warn};

use crate::integrator::Stepper;
use crate::player::{Estimates, Player};
use crate::scenario::{Method, PlayerSpec, SelfEstimate};

/// A round: (integration step, stage).
pub type Round = (u64, u8);

/// What a player's machine needs besides its [`PlayerSpec`].
#[derive(Debug, Clone)]
pub struct PlayerConfig {
    /// SHA-256 of the scenario file, confirmed to the coordinator at the barrier.
    pub scenario_hash: String,
    /// The fully qualified node name, for the coordinator's messages.
    pub node_name: String,
    /// Join only this run (default: the run of any coordinator with the same scenario).
    pub run_id: Option<String>,
    /// The coordinator silent this long while running ends the player.
    pub timeout: Duration,
    /// Not admitted within this time ends the player.
    pub startup_timeout: Duration,
    /// How often to repeat the Join while not admitted.
    pub join_interval: Duration,
}

/// Something to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum PlayerTransmit {
    Join(Join),
    Estimates(EstimatesMsg),
    Control(Control),
}

/// How a player ended.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlayerOutcome {
    #[error("run {run_id} done at t = {t} (||x - x*|| = {ne_error:.3e})")]
    Done { run_id: String, t: f64, ne_error: f64 },
    #[error("the coordinator ended the run: {0}")]
    CoordinatorFailed(String),
    #[error("no coordinator admitted this player within {0:?}")]
    NotAdmitted(Duration),
    #[error("the coordinator has been silent for {silent:?} (waiting for round {}.{}); it is gone{}", .round.0, .round.1,
        .suspended.map_or(String::new(), |d| format!(" (this process was itself suspended for {:.1} s before: longer than the timeout, so the coordinator will have ended the run without it)", d.as_secs_f64())))]
    CoordinatorSilent { silent: Duration, round: Round, suspended: Option<Duration> },
    #[error("round {}.{}: {message}", .round.0, .round.1)]
    Stage { round: Round, message: String },
}

/// Counters of what the machine received.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlayerCounts {
    pub received: u64,
    pub refused: u64,
    pub sent: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Joining,
    Admitted,
    Running,
    Ended,
}

/// The estimates a neighbour published for one round (the consensus part only).
#[derive(Debug, Clone)]
struct Held {
    round: Round,
    /// Indexed like `neighbours`.
    from: Vec<Option<Vec<f64>>>,
}

/// One player's protocol machine.
pub struct PlayerProtocol {
    player: Player,
    cfg: PlayerConfig,
    me: u32,
    index: usize,
    dim: usize,
    players: usize,
    method: Method,
    dt: f64,
    stages: u8,
    self_estimate: SelfEstimate,
    /// Zero-based neighbours, in the order of the scenario's graph.
    neighbours: Vec<usize>,
    phase: Phase,
    run_id: Option<String>,
    coordinator: Option<Peer>,
    /// The participant each player joined from, as the coordinator says once the run is under
    /// way: estimates are accepted only from the neighbour's own participant.
    roster: Option<Vec<Peer>>,
    /// Runs of coordinators with another scenario we have warned about (bounded).
    other_runs: BTreeSet<String>,
    /// The round to answer next.
    expected: Round,
    /// The measurement of `expected`, while waiting for neighbours.
    measurement: Option<Measurement>,
    /// Neighbours' estimates for `expected` and for the round after it (nothing else can arrive
    /// legitimately: a neighbour cannot be two rounds ahead, the plant waits for everybody).
    held: [Held; 2],
    /// Our estimates for `expected` (re-published when a round is retransmitted).
    own_estimates: Option<EstimatesMsg>,
    /// Our answer to the round before `expected`, and our estimates for it.
    last_control: Option<Control>,
    last_estimates: Option<EstimatesMsg>,
    /// x_i as last measured.
    last_action: Vec<f64>,
    /// The final round has been answered.
    answered_last: bool,
    began: Instant,
    last_heard: Instant,
    /// The longest time this process was seen suspended (a timer that fired far too late).
    suspended: Option<Duration>,
    next_join: Instant,
    outcome: Option<PlayerOutcome>,
    out: VecDeque<PlayerTransmit>,
    pub counts: PlayerCounts,
}

impl PlayerProtocol {
    pub fn new(spec: PlayerSpec, cfg: PlayerConfig, now: Instant) -> PlayerProtocol {
        let neighbours = spec.neighbours.iter().map(|&(k, _)| k).collect::<Vec<_>>();
        let fresh = |round| Held { round, from: vec![None; neighbours.len()] };
        PlayerProtocol {
            me: (spec.index + 1) as u32,
            index: spec.index,
            dim: spec.dim,
            players: spec.players,
            method: spec.method,
            dt: spec.dt,
            stages: Stepper::stages(spec.method) as u8,
            self_estimate: spec.self_estimate,
            last_action: spec.initial_action.clone(),
            held: [fresh((0, 0)), fresh(next_round((0, 0), Stepper::stages(spec.method) as u8))],
            neighbours,
            player: Player::new(spec),
            run_id: cfg.run_id.clone(),
            cfg,
            phase: Phase::Joining,
            coordinator: None,
            roster: None,
            other_runs: BTreeSet::new(),
            expected: (0, 0),
            measurement: None,
            own_estimates: None,
            last_control: None,
            last_estimates: None,
            answered_last: false,
            began: now,
            last_heard: now,
            suspended: None,
            next_join: now,
            outcome: None,
            out: VecDeque::new(),
            counts: PlayerCounts::default(),
        }
    }

    /// One-based player number.
    pub fn player_number(&self) -> u32 {
        self.me
    }

    /// Changes how long the coordinator may be silent during a run (the `timeout` parameter,
    /// settable while the node runs); it counts from the last time the coordinator was heard.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.cfg.timeout = timeout;
    }

    /// The next message to publish.
    pub fn poll_transmit(&mut self) -> Option<PlayerTransmit> {
        let t = self.out.pop_front();
        if t.is_some() {
            self.counts.sent += 1;
        }
        t
    }

    /// When [`PlayerProtocol::handle_timeout`] must be called next (None: ended).
    pub fn poll_timeout(&self) -> Option<Instant> {
        match self.phase {
            Phase::Ended => None,
            Phase::Joining => Some(self.next_join.min(self.began + self.cfg.startup_timeout)),
            // Admitted: the coordinator's statuses keep coming while it waits for the others;
            // its silence, not this player's start-up clock, ends the wait.
            Phase::Admitted => Some(self.last_heard + self.cfg.timeout),
            Phase::Running => Some(self.last_heard + self.cfg.timeout),
        }
    }

    /// How the player ended, once it has.
    pub fn outcome(&self) -> Option<&PlayerOutcome> {
        self.outcome.as_ref()
    }

    fn end(&mut self, o: PlayerOutcome) {
        if self.outcome.is_none() {
            self.outcome = Some(o);
        }
        self.phase = Phase::Ended;
    }

    fn refuse(&mut self, why: String) {
        self.counts.refused += 1;
        warn!("player {}: {why}", self.me);
    }

    /// A message on one of our topics that could not be decoded.
    pub fn handle_malformed(&mut self, topic: &str, error: &str) {
        self.refuse(format!("malformed message on {topic} refused: {error}"));
    }

    /// Timers: the Join while not admitted, the start-up and silence timeouts.
    pub fn handle_timeout(&mut self, now: Instant) {
        // A timer that fires far later than asked means this process was not running (stopped
        // with SIGSTOP or Ctrl-Z, a debugger, a frozen container): that is not the
        // coordinator's silence. Give it a fresh timeout to be heard again.
        if let Some(due) = self.poll_timeout() {
            if now > due + SUSPENSION {
                let d = now - due;
                warn!("player {}: this process was suspended for {:.1} s", self.me, d.as_secs_f64());
                self.suspended = Some(self.suspended.map_or(d, |s| s.max(d)));
                self.last_heard = now;
                self.began += d;
            }
        }
        match self.phase {
            Phase::Ended => {}
            Phase::Admitted => {
                if now >= self.last_heard + self.cfg.timeout {
                    self.end(PlayerOutcome::CoordinatorSilent {
                        silent: self.cfg.timeout,
                        round: self.expected,
                        suspended: None,
                    });
                }
            }
            Phase::Joining => {
                if now >= self.began + self.cfg.startup_timeout {
                    return self.end(PlayerOutcome::NotAdmitted(self.cfg.startup_timeout));
                }
                if now >= self.next_join {
                    // Join our run; before we know it, ask every waiting coordinator we have heard
                    // of (one with another scenario refuses us and says so in its log).
                    let targets: Vec<String> = match &self.run_id {
                        Some(id) => vec![id.clone()],
                        None => self.other_runs.iter().cloned().collect(),
                    };
                    for run_id in targets {
                        self.out.push_back(PlayerTransmit::Join(Join {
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
                    let suspended = self.suspended.filter(|&d| d >= self.cfg.timeout);
                    self.end(PlayerOutcome::CoordinatorSilent {
                        silent: self.cfg.timeout,
                        round: self.expected,
                        suspended,
                    });
                }
            }
        }
    }

    /// Is `from` the coordinator? It is pinned at the first status of our run (trust on first
    /// contact: DDS Security is what authenticates that first contact).
    fn is_coordinator(&self, from: Peer) -> bool {
        self.coordinator == Some(from)
    }

    /// A message on `<ns>/status`.
    pub fn handle_status(&mut self, now: Instant, from: Peer, st: RunStatus) {
        if self.phase == Phase::Ended {
            return;
        }
        if st.scenario_hash != self.cfg.scenario_hash {
            if self.run_id.is_none()
                && st.phase == phase::WAITING
                && self.other_runs.len() < 16
                && self.other_runs.insert(st.run_id.clone())
            {
                warn!(
                    "player {}: coordinator of run {} has scenario hash {}…, this player's file has {}…: not the same scenario file",
                    self.me,
                    st.run_id,
                    st.scenario_hash.get(..12).unwrap_or(&st.scenario_hash),
                    self.cfg.scenario_hash.get(..12).unwrap_or(&self.cfg.scenario_hash)
                );
            }
            return;
        }
        match &self.run_id {
            None => {
                info!("player {}: joining run {}", self.me, st.run_id);
                self.run_id = Some(st.run_id.clone());
                // Join at once rather than at the next Join tick.
                self.next_join = now;
            }
            Some(id) if *id != st.run_id => {
                self.counts.refused += 1;
                debug!("status of run {} refused (this player is in run {id})", st.run_id);
                return;
            }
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
        if self.roster.is_none() && st.participants.len() == self.players {
            let roster: Option<Vec<Peer>> = st.participants.iter().map(|p| Peer::parse_hex(p)).collect();
            match roster {
                Some(r) => self.roster = Some(r),
                None => warn!(
                    "player {}: the coordinator's list of participants does not parse; estimates stay refused",
                    self.me
                ),
            }
        }
        match st.phase.as_str() {
            phase::WAITING => {
                if st.missing.contains(&self.me) {
                    return;
                }
                if self.phase == Phase::Joining {
                    info!("player {}: admitted; waiting for the others (missing: {:?})", self.me, st.missing);
                    self.phase = Phase::Admitted;
                    self.publish_own_estimates();
                }
            }
            phase::RUNNING => self.start(),
            phase::DONE => {
                if self.phase == Phase::Running || self.phase == Phase::Admitted {
                    self.end(PlayerOutcome::Done { run_id: st.run_id, t: st.t, ne_error: st.ne_error });
                }
            }
            phase::FAILED => self.end(PlayerOutcome::CoordinatorFailed(st.message)),
            other => self.refuse(format!("status with unknown phase `{other}` refused")),
        }
    }

    fn start(&mut self) {
        if matches!(self.phase, Phase::Joining | Phase::Admitted) {
            if self.phase == Phase::Joining {
                self.publish_own_estimates();
            }
            self.phase = Phase::Running;
        }
    }

    /// Our estimates for `expected` (y_i after the previous round; y_ii the action as last
    /// measured), published again when a round is retransmitted.
    fn publish_own_estimates(&mut self) {
        let msg = match &self.own_estimates {
            Some(m) if (m.step, m.stage) == self.expected => m.clone(),
            _ => {
                let e = self.player.estimates(&self.last_action);
                let m = EstimatesMsg {
                    run_id: self.run_id.clone().unwrap_or_default(),
                    player: self.me,
                    step: self.expected.0,
                    stage: self.expected.1,
                    action: e.action,
                    estimates: e.estimates,
                    stamp: 0.0,
                };
                self.own_estimates = Some(m.clone());
                m
            }
        };
        self.out.push_back(PlayerTransmit::Estimates(msg));
    }

    /// A message on `<ns>/player_<i>/measured_action`.
    pub fn handle_measurement(&mut self, now: Instant, from: Peer, m: Measurement) {
        if self.phase == Phase::Ended {
            return;
        }
        if self.run_id.as_deref() != Some(m.run_id.as_str()) {
            return self.refuse(format!(
                "measurement of run `{}` refused (this player is in run {:?})",
                m.run_id, self.run_id
            ));
        }
        if !self.is_coordinator(from) {
            return self.refuse(format!(
                "measurement from participant {from} refused: the coordinator is {:?}",
                self.coordinator.map(|c| c.to_string())
            ));
        }
        let (n, k) = (self.dim, self.neighbours.len());
        let neighbours_ok =
            m.neighbours.len() == k && m.neighbours.iter().zip(&self.neighbours).all(|(&a, &b)| a as usize == b + 1);
        if m.player != self.me
            || m.action.len() != n
            || m.stage >= self.stages
            || !neighbours_ok
            || m.neighbour_actions.len() != k * n
            || m.action.iter().chain(&m.neighbour_actions).any(|v| !v.is_finite())
        {
            return self.refuse(format!(
                "malformed measurement refused (player {}, {} values, stage {}, neighbours {:?}, {} neighbour values)",
                m.player,
                m.action.len(),
                m.stage,
                m.neighbours,
                m.neighbour_actions.len()
            ));
        }
        self.counts.received += 1;
        self.last_heard = now;
        self.start();
        let r = (m.step, m.stage);
        if r == self.expected && !self.answered_last {
            // Retransmitted or first: (re-)publish our estimates for it, so that a neighbour that
            // missed them gets them.
            if self.measurement.is_some() || r == (0, 0) {
                self.publish_own_estimates();
            }
            if self.measurement.is_none() {
                let t = Stepper::stage_time(self.method, self.dt, m.step, m.stage as usize);
                if t.to_bits() != m.t.to_bits() {
                    debug!("round {}.{}: coordinator time {} vs local {t}", r.0, r.1, m.t);
                }
                self.measurement = Some(m);
            }
            self.try_complete();
        } else if let Some(c) = self.last_control.clone().filter(|c| (c.step, c.stage) == r) {
            // A retransmission of the round we answered: the plant missed our answer, or a
            // neighbour missed our estimates for it (or, already, for the next round).
            self.out.push_back(PlayerTransmit::Control(c));
            if let Some(e) = self.last_estimates.clone() {
                self.out.push_back(PlayerTransmit::Estimates(e));
            }
            // (After the final round `expected` is still that round.)
            self.publish_own_estimates();
        } else {
            debug!(
                "player {}: measurement of round {}.{} ignored (expecting {}.{})",
                self.me, r.0, r.1, self.expected.0, self.expected.1
            );
        }
    }

    /// A message on neighbour `from_player`'s (zero-based) `<ns>/player_<k>/estimates`, from
    /// participant `from` (None: handed over by this process's own node, for a co-hosted
    /// neighbour). Until the coordinator has said which participant each player is, estimates
    /// are dropped (the round's retransmission brings them again); then only the neighbour's own
    /// participant is heard.
    pub fn handle_estimates(&mut self, _now: Instant, from: Option<Peer>, from_player: usize, e: EstimatesMsg) {
        if self.phase == Phase::Ended {
            return;
        }
        if let Some(f) = from {
            match self.roster.as_ref().and_then(|r| r.get(from_player)) {
                None => return,
                Some(&pin) if pin != f => {
                    return self.refuse(format!(
                        "estimates on player {}'s topic from participant {f} refused: player {} is participant {pin}",
                        from_player + 1,
                        from_player + 1
                    ))
                }
                Some(_) => {}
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
        let r = (e.step, e.stage);
        let Some(h) = self.held.iter_mut().find(|h| h.round == r) else {
            if r > self.held[1].round {
                self.refuse(format!(
                    "estimates of player {} for round {}.{} refused: more than one round ahead",
                    from_player + 1,
                    r.0,
                    r.1
                ));
            }
            // Older: a retransmission of a round we are done with.
            return;
        };
        self.counts.received += 1;
        if h.from[slot].is_none() {
            h.from[slot] = Some(e.estimates);
        }
        self.try_complete();
    }

    /// Answers `expected` once its measurement and every live neighbour's estimates are here.
    fn try_complete(&mut self) {
        let Some(m) = &self.measurement else { return };
        let r = self.expected;
        let t = Stepper::stage_time(self.method, self.dt, r.0, r.1 as usize);
        let (n, held) = (self.dim, &self.held[0]);
        debug_assert_eq!(held.round, r);
        let mut received: Vec<Estimates> = Vec::with_capacity(self.neighbours.len());
        for (slot, &k) in self.neighbours.iter().enumerate() {
            if !self.player.spec().schedule.link_up(self.index, k, t) {
                continue;
            }
            let Some(y_k) = &held.from[slot] else { return };
            received.push(Estimates::assemble(
                k,
                n,
                self.self_estimate,
                y_k,
                &m.neighbour_actions[slot * n..(slot + 1) * n],
            ));
        }
        let refs: Vec<&Estimates> = received.iter().collect();
        let m = self.measurement.take().expect("checked above");
        let c = match self.player.evaluate(t, &m.action, &refs) {
            Ok(c) => c,
            Err(e) => return self.end(PlayerOutcome::Stage { round: r, message: e.to_string() }),
        };
        let estimates = if r.1 == 0 { self.player.estimates(&m.action).estimates } else { Vec::new() };
        let control = Control {
            run_id: m.run_id.clone(),
            player: self.me,
            step: r.0,
            stage: r.1,
            u: c.u,
            z_hat: c.z_hat,
            estimates,
            stamp: 0.0,
        };
        self.out.push_back(PlayerTransmit::Control(control.clone()));
        self.last_control = Some(control);
        self.last_action = m.action;
        if m.last {
            // The evaluation round at t = T: no integration, no next round.
            self.answered_last = true;
            return;
        }
        self.player.commit();
        self.last_estimates = self.own_estimates.take();
        let next = next_round(r, self.stages);
        self.expected = next;
        let after = next_round(next, self.stages);
        let old = std::mem::replace(&mut self.held[1], Held { round: after, from: vec![None; self.neighbours.len()] });
        self.held[0] = old;
        // Our estimates for the next round go out now, while the plant advances.
        self.publish_own_estimates();
    }

    /// Is the player holding this round's measurement, waiting only for neighbours' estimates?
    /// (Until then a node need not wake for estimates: it can read them when the measurement
    /// arrives, as they travel one hop against the measurement's two.)
    pub fn waiting_for_neighbours(&self) -> bool {
        self.measurement.is_some()
    }
}

/// A timer firing this much later than asked means the process was suspended.
pub const SUSPENSION: Duration = Duration::from_secs(1);

/// The round after `r` with `stages` stages per step.
pub fn next_round(r: Round, stages: u8) -> Round {
    if r.1 + 1 < stages {
        (r.0, r.1 + 1)
    } else {
        (r.0 + 1, 0)
    }
}
