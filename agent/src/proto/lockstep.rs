//! A player's side of a lockstep run: one round per integrator stage, answered when its
//! measurement and every live neighbour's estimates are here, so that the distributed run
//! equals the in-process one bit for bit.
//!
//! A round has a two-hop critical path: the plant gives player i its measured action x_i and
//! its neighbours' actions x_k (Measurement); player i already holds its live neighbours'
//! consensus estimates y_k for the round, which each of them published as soon as it had
//! answered the previous round; it computes its stage and answers its control input (Control),
//! then publishes its own estimates for the next round. A round the plant sends again is
//! answered again (the answer is kept), and the estimates with it, so that a loss anywhere is
//! repaired by the plant's retransmission.

use nash_msgs::{phase, Control, Estimates as EstimatesMsg, Measurement, Peer, RunStatus};
use tracing::{debug, info, warn};

use super::session::{EstimatesRefusal, Session};
use super::{
    next_round, Config, InvalidSetting, Machine, Outcome, Refusal, Round, StageAt, Time, Transmit, SUSPENSION,
};
use crate::integrator::{Method, Stepper};
use crate::player::{Estimates, Player as Equations};
use crate::scenario::{PlayerSpec, SelfEstimate};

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

/// One player's lockstep machine.
pub struct Player {
    session: Session,
    player: Equations,
    method: Method,
    dt: f64,
    stages: u8,
    self_estimate: SelfEstimate,
    phase: Phase,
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
    /// The longest time this process was seen suspended [s].
    suspended: Option<Time>,
}

impl Player {
    pub fn new(spec: PlayerSpec, cfg: Config, now: Time) -> Player {
        let stages = Stepper::stages(spec.method) as u8;
        let session = Session::new(&spec, cfg, true, now);
        let fresh = |round| Held { round, from: vec![None; session.neighbours.len()] };
        Player {
            method: spec.method,
            dt: spec.dt,
            stages,
            self_estimate: spec.self_estimate,
            last_action: spec.initial_action.clone(),
            held: [fresh((0, 0)), fresh(next_round((0, 0), stages))],
            session,
            player: Equations::new(spec),
            phase: Phase::Joining,
            expected: (0, 0),
            measurement: None,
            own_estimates: None,
            last_control: None,
            last_estimates: None,
            answered_last: false,
            suspended: None,
        }
    }

    fn end(&mut self, o: Outcome) {
        self.session.end(o);
        self.phase = Phase::Ended;
    }

    /// A timer that fires far later than asked means this process was not running (stopped
    /// with SIGSTOP or Ctrl-Z, a debugger, a frozen container): that is not the coordinator's
    /// silence. Give it a fresh timeout to be heard again.
    fn notice_suspension(&mut self, now: Time) {
        if let Some(due) = self.poll_timeout() {
            if now > due + SUSPENSION {
                let d = now - due;
                warn!("player {}: this process was suspended for {d:.1} s", self.session.me);
                self.suspended = Some(self.suspended.map_or(d, |s| s.max(d)));
                self.session.last_heard = now;
                self.session.began += d;
            }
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
                    run_id: self.session.run_id.clone().unwrap_or_default(),
                    player: self.session.me,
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
        self.session.out.push_back(Transmit::Estimates(msg));
    }

    /// A measurement that passed the checks.
    fn take_measurement(&mut self, m: Measurement) {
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
            self.session.out.push_back(Transmit::Control(c));
            if let Some(e) = self.last_estimates.clone() {
                self.session.out.push_back(Transmit::Estimates(e));
            }
            // (After the final round `expected` is still that round.)
            self.publish_own_estimates();
        } else {
            debug!(
                "player {}: measurement of round {}.{} ignored (expecting {}.{})",
                self.session.me, r.0, r.1, self.expected.0, self.expected.1
            );
        }
    }

    /// Answers `expected` once its measurement and every live neighbour's estimates are here.
    fn try_complete(&mut self) {
        let Some(m) = &self.measurement else { return };
        let r = self.expected;
        let t = Stepper::stage_time(self.method, self.dt, r.0, r.1 as usize);
        let (n, held) = (self.session.dim, &self.held[0]);
        debug_assert_eq!(held.round, r);
        let mut received: Vec<Estimates> = Vec::with_capacity(self.session.neighbours.len());
        for (slot, &k) in self.session.neighbours.iter().enumerate() {
            if !self.player.spec().schedule.link_up(self.session.index, k, t) {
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
            Err(e) => return self.end(Outcome::Stage { at: StageAt::Round(r), message: e.to_string() }),
        };
        let estimates = if r.1 == 0 { self.player.estimates(&m.action).estimates } else { Vec::new() };
        let control = Control {
            run_id: m.run_id.clone(),
            player: self.session.me,
            step: r.0,
            stage: r.1,
            u: c.u,
            z_hat: c.z_hat,
            estimates,
            stamp: 0.0,
        };
        self.session.out.push_back(Transmit::Control(control.clone()));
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
        let fresh = Held { round: after, from: vec![None; self.session.neighbours.len()] };
        let old = std::mem::replace(&mut self.held[1], fresh);
        self.held[0] = old;
        // Our estimates for the next round go out now, while the plant advances.
        self.publish_own_estimates();
    }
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
            Phase::Joining => Some(s.wake(s.next_join.min(s.began + s.cfg.startup_timeout))),
            // Admitted: the coordinator's statuses keep coming while it waits for the others;
            // its silence, not this player's start-up clock, ends the wait.
            Phase::Admitted | Phase::Running => Some(s.wake(s.last_heard + s.cfg.timeout)),
        }
    }

    /// Changes how long the coordinator may be silent during a run (`timeout`); it counts from
    /// the last time the coordinator was heard.
    fn set_parameter(&mut self, _now: Time, name: &str, value: f64) -> Result<(), InvalidSetting> {
        if name == "timeout" {
            self.session.cfg.timeout = InvalidSetting::check("the timeout [s]", value)?;
        }
        Ok(())
    }

    fn handle_timeout(&mut self, now: Time) {
        self.notice_suspension(now);
        self.session.tick_refusals(now);
        match self.phase {
            Phase::Ended => {}
            Phase::Joining => {
                if let Some(o) = self.session.joining_tick(now) {
                    self.end(o);
                }
            }
            Phase::Admitted | Phase::Running => {
                let s = &self.session;
                if now >= s.last_heard + s.cfg.timeout {
                    let suspended = match self.phase {
                        Phase::Running => self.suspended.filter(|&d| d >= s.cfg.timeout),
                        _ => None,
                    };
                    let silent = s.span(s.cfg.timeout);
                    let o = Outcome::CoordinatorSilent { silent, round: Some(self.expected), suspended };
                    self.end(o);
                }
            }
        }
    }

    fn handle_status(&mut self, now: Time, from: Peer, st: RunStatus) {
        if self.phase == Phase::Ended || !self.session.accept_status(now, from, &st) {
            return;
        }
        match st.phase.as_str() {
            phase::WAITING => {
                if st.missing.contains(&self.session.me) {
                    return;
                }
                if self.phase == Phase::Joining {
                    info!("player {}: admitted; waiting for the others (missing: {:?})", self.session.me, st.missing);
                    self.phase = Phase::Admitted;
                    self.publish_own_estimates();
                }
            }
            phase::RUNNING => self.start(),
            phase::DONE => {
                if self.phase == Phase::Running || self.phase == Phase::Admitted {
                    self.end(Outcome::Done { run_id: st.run_id, t: st.t, ne_error: st.ne_error });
                }
            }
            phase::FAILED => self.end(Outcome::CoordinatorFailed(st.message)),
            other => {
                let why = format!("status with unknown phase `{other}` refused");
                self.session.refuse(now, Refusal::new("status with an unknown phase", why))
            }
        }
    }

    fn handle_measurement(&mut self, now: Time, from: Peer, m: Measurement) {
        if self.phase == Phase::Ended {
            return;
        }
        if self.session.is_early_measurement(&m) {
            return;
        }
        if let Err(r) = self.session.check_measurement(from, &m, self.stages) {
            return self.session.refuse(now, r);
        }
        self.session.counts.received += 1;
        self.session.last_heard = now;
        self.start();
        self.take_measurement(m);
    }

    /// Until the coordinator has said which participant each player is, estimates are dropped
    /// (the round's retransmission brings them again); then only the neighbour's own
    /// participant is heard.
    fn handle_estimates(&mut self, now: Time, from: Option<Peer>, from_player: usize, e: EstimatesMsg) {
        if self.phase == Phase::Ended {
            return;
        }
        let slot = match self.session.check_estimates(from, from_player, &e) {
            Ok(slot) => slot,
            Err(EstimatesRefusal::RosterUnknown) => return,
            Err(EstimatesRefusal::NotThePinnedParticipant(r) | EstimatesRefusal::Malformed(r)) => {
                return self.session.refuse(now, r)
            }
        };
        let r = (e.step, e.stage);
        let Some(h) = self.held.iter_mut().find(|h| h.round == r) else {
            if r > self.held[1].round {
                let why = format!(
                    "estimates of player {} for round {}.{} refused: more than one round ahead",
                    from_player + 1,
                    r.0,
                    r.1
                );
                self.session.refuse(now, Refusal::new("estimates more than one round ahead", why));
            }
            // Older: a retransmission of a round we are done with.
            return;
        };
        self.session.counts.received += 1;
        if h.from[slot].is_none() {
            h.from[slot] = Some(e.estimates);
        }
        self.try_complete();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// Player 1 of Example 1 (RISE), running at t = 0 (virtual time) under coordinator `[9; 12]`.
    fn running() -> (Player, Scenario) {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios/example1_rise.yaml");
        let s = Scenario::load(&path).unwrap();
        let cfg = Config {
            scenario_hash: s.hash.clone(),
            node_name: "/nash/player_1".into(),
            run_id: Some("r".into()),
            timeout: 5.0,
            startup_timeout: 60.0,
            join_interval: 0.2,
        };
        let mut p = Player::new(s.player_spec(0), cfg, 0.0);
        let st = RunStatus {
            run_id: "r".into(),
            scenario_hash: s.hash.clone(),
            phase: phase::RUNNING.into(),
            ..RunStatus::default()
        };
        p.handle_status(0.0, Peer([9; 12]), st);
        assert_eq!(p.phase, Phase::Running);
        (p, s)
    }

    #[test]
    fn a_player_that_refused_messages_wakes_to_summarise_them() {
        let (mut p, _) = running();
        // Nothing refused: only the coordinator's silence wakes it.
        assert_eq!(p.poll_timeout(), Some(5.0));
        let forged = Measurement { run_id: "r".into(), player: 1, ..Measurement::default() };
        for i in 0..100 {
            p.handle_measurement(0.5 + i as f64 * 1e-3, Peer([66; 12]), forged.clone());
        }
        assert_eq!(p.session.counts.refused, 100);
        // The first was logged in full at 0.5 s; the summary of the 99 others is due at 1.5 s.
        assert_eq!(p.poll_timeout(), Some(1.5));
        p.handle_timeout(1.5);
        assert_eq!(p.poll_timeout(), Some(5.0));
        assert_eq!(p.session.refusals.total(), 100);
    }
}
