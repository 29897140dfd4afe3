//! A player's membership of a run, the part of its protocol that does not depend on the clock:
//! which run it joins (its own `--run-id`, or the first coordinator with the same scenario
//! hash), the coordinator it pins at the first status of that run (trust on first contact: DDS
//! Security is what would authenticate that first contact), the participant the coordinator
//! lists for each player, the Join it repeats until admitted, and the checks every incoming
//! message passes before a machine looks at its values. Messages of another run, another
//! player, another round or another sender are refused and counted, never mixed in, and logged
//! through a [`RefusalLog`] (each kind once in full, then a summary a second at most).

use std::collections::{BTreeSet, VecDeque};

use nash_msgs::{phase, Estimates as EstimatesMsg, Join, Measurement, Peer, RunStatus};
use tracing::{debug, info, warn};

use super::{Config, Counts, Outcome, Refusal, RefusalLog, Span, Time, Transmit};
use crate::scenario::{ObserverGains, PlayerSpec};

/// The clock-independent state of one player's membership of a run.
#[derive(Debug, Clone)]
pub struct Session {
    pub cfg: Config,
    /// One-based player number.
    pub me: u32,
    /// Zero-based.
    pub index: usize,
    pub dim: usize,
    pub players: usize,
    /// Zero-based neighbours, in the order of the scenario's graph.
    pub neighbours: Vec<usize>,
    pub run_id: Option<String>,
    pub coordinator: Option<Peer>,
    /// The participant each player joined from, as the coordinator's statuses list it once the
    /// run is under way (empty before; None for a slot the status leaves empty).
    pub roster: Vec<Option<Peer>>,
    /// Runs of coordinators with another scenario we have warned about (bounded).
    other_runs: BTreeSet<String>,
    pub began: Time,
    pub last_heard: Time,
    pub next_join: Time,
    pub outcome: Option<Outcome>,
    pub counts: Counts,
    /// What of the refused messages is logged.
    pub refusals: RefusalLog,
    /// What to publish, in order.
    pub out: VecDeque<Transmit>,
    /// A lockstep player's (its outcomes' durations print as lockstep ones always have).
    lockstep: bool,
    /// A coordinator of another scenario that ended its start-up because of this player: its
    /// run id and message (the outcome at the next joining tick).
    refused: Option<(String, String)>,
    /// The observer, gains and θ_ij it runs with, said in every Join.
    gains: ObserverGains,
    theta: Vec<f64>,
}

/// Why an estimates message was not taken.
#[derive(Debug, Clone, PartialEq)]
pub enum EstimatesRefusal {
    /// The coordinator has not said yet which participant that player is (the round's
    /// retransmission, or the next tick, brings them again): dropped, not counted.
    RosterUnknown,
    /// Sent by another participant than the one the coordinator lists for that player. In
    /// lockstep that is an impostor; in real time it can also be a restarted player the next
    /// status will list.
    NotThePinnedParticipant(Refusal),
    /// Not a neighbour, another run, or values of the wrong size or not finite.
    Malformed(Refusal),
}

impl Session {
    pub fn new(spec: &PlayerSpec, cfg: Config, lockstep: bool, now: Time) -> Session {
        Session {
            me: (spec.index + 1) as u32,
            index: spec.index,
            dim: spec.dim,
            players: spec.players,
            neighbours: spec.neighbours.iter().map(|&(k, _)| k).collect(),
            run_id: cfg.run_id.clone(),
            cfg,
            coordinator: None,
            roster: Vec::new(),
            other_runs: BTreeSet::new(),
            began: now,
            last_heard: now,
            next_join: now,
            outcome: None,
            counts: Counts::default(),
            refusals: RefusalLog::new(now),
            out: VecDeque::new(),
            lockstep,
            refused: None,
            gains: spec.gains,
            theta: spec.theta.clone(),
        }
    }

    /// A duration as this player's outcomes say it.
    pub fn span(&self, seconds: Time) -> Span {
        Span { seconds, lockstep: self.lockstep }
    }

    /// The next message to publish (counted as sent).
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        let t = self.out.pop_front();
        if t.is_some() {
            self.counts.sent += 1;
        }
        t
    }

    /// Counts a refused message, and logs it as the [`RefusalLog`] says (the first of its kind
    /// in full, then a summary a second at most).
    pub fn refuse(&mut self, now: Time, r: Refusal) {
        self.counts.refused += 1;
        if let Some(line) = self.refusals.refuse(now, &r) {
            warn!("player {}: {line}", self.me);
        }
    }

    /// [`Session::refuse`] for a refusal the shell does not date (an undecodable message): at
    /// the latest time the machine was given.
    pub fn refuse_undated(&mut self, r: Refusal) {
        self.refuse(self.refusals.latest(), r);
    }

    /// At a tick: logs the summaries of refused messages that are due.
    pub fn tick_refusals(&mut self, now: Time) {
        for line in self.refusals.tick(now) {
            warn!("player {}: {line}", self.me);
        }
    }

    /// The tick a machine asks for at `t`, or earlier if a summary of refusals is due before.
    pub fn wake(&self, t: Time) -> Time {
        self.refusals.deadline().map_or(t, |d| d.min(t))
    }

    /// Records how the player ended (the first outcome stays).
    pub fn end(&mut self, o: Outcome) {
        if self.outcome.is_none() {
            self.outcome = Some(o);
        }
    }

    /// The start-up timeout and the repeated Join, while not admitted: the outcome if the wait
    /// is over.
    pub fn joining_tick(&mut self, now: Time) -> Option<Outcome> {
        if now >= self.began + self.cfg.startup_timeout {
            let why = (!self.other_runs.is_empty()).then(|| {
                let runs: Vec<&str> = self.other_runs.iter().map(String::as_str).collect();
                format!(
                    "the only coordinators heard of ({}) have another scenario file: start this player with the coordinator's file",
                    runs.join(", ")
                )
            });
            return Some(Outcome::NotAdmitted { within: self.span(self.cfg.startup_timeout), why });
        }
        if let Some((run_id, message)) = self.refused.take() {
            return Some(Outcome::Refused { run_id, message });
        }
        if now >= self.next_join {
            // Join our run; before we know it, ask every waiting coordinator we have heard of
            // (one with another scenario refuses us and says so in its log).
            let targets: Vec<String> = match &self.run_id {
                Some(id) => vec![id.clone()],
                None => self.other_runs.iter().cloned().collect(),
            };
            for run_id in targets {
                self.out.push_back(Transmit::Join(Join {
                    run_id,
                    player: self.me,
                    scenario_hash: self.cfg.scenario_hash.clone(),
                    node_name: self.cfg.node_name.clone(),
                    observer: self.gains.observer().to_string(),
                    gains: self.gains.named().iter().map(|&(_, v)| v).collect(),
                    theta: self.theta.clone(),
                }));
            }
            self.next_join = now + self.cfg.join_interval;
        }
        None
    }

    /// A status: is it of our run, from our coordinator? Adopts the run (the first with our
    /// scenario) and pins the coordinator on first contact; counts it and updates the roster.
    /// True when the machine is to act on its phase.
    pub fn accept_status(&mut self, now: Time, from: Peer, st: &RunStatus) -> bool {
        if st.scenario_hash != self.cfg.scenario_hash {
            // A run we asked, with another scenario, that ended its start-up naming us.
            if self.run_id.is_none()
                && st.phase == phase::FAILED
                && st.missing.contains(&self.me)
                && self.other_runs.contains(&st.run_id)
            {
                self.refused = Some((st.run_id.clone(), st.message.clone()));
            }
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
            return false;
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
                return false;
            }
            _ => {}
        }
        match self.coordinator {
            None => self.coordinator = Some(from),
            Some(c) if c != from => {
                let why =
                    format!("status of run {} from participant {from} refused: the coordinator is {c}", st.run_id);
                self.refuse(now, Refusal::new("status from an unpinned participant", why));
                return false;
            }
            _ => {}
        }
        self.counts.received += 1;
        self.last_heard = now;
        if st.participants.len() == self.players {
            // At every status: a restarted real-time player comes back as a new participant.
            self.roster = st.participants.iter().map(|p| Peer::parse_hex(p)).collect();
        }
        true
    }

    /// A measurement of our run (we were given its id) that arrives before the first status of
    /// it: the status is reliable and the measurement best effort, so at the start it can
    /// overtake it. Dropped, not counted as refused (the coordinator sends the round again).
    pub fn is_early_measurement(&self, m: &Measurement) -> bool {
        let early = self.coordinator.is_none() && self.run_id.as_deref() == Some(m.run_id.as_str());
        if early {
            debug!("player {}: a measurement of run {} before its first status: dropped", self.me, m.run_id);
        }
        early
    }

    /// Checks a measurement: our run, from our coordinator, for us, of the sizes of our action
    /// and our neighbours' (in graph order), every value finite, stage below `stages`.
    pub fn check_measurement(&self, from: Peer, m: &Measurement, stages: u8) -> Result<(), Refusal> {
        if self.run_id.as_deref() != Some(m.run_id.as_str()) {
            let why = format!("measurement of run `{}` refused (this player is in run {:?})", m.run_id, self.run_id);
            return Err(Refusal::new("measurement of another run", why));
        }
        if self.coordinator != Some(from) {
            let why = match self.coordinator {
                Some(c) => format!("measurement from participant {from} refused: the coordinator is participant {c}"),
                None => format!("measurement from participant {from} refused: no status of this run heard yet"),
            };
            return Err(Refusal::new("measurement from an unpinned participant", why));
        }
        let (n, k) = (self.dim, self.neighbours.len());
        let neighbours_ok =
            m.neighbours.len() == k && m.neighbours.iter().zip(&self.neighbours).all(|(&a, &b)| a as usize == b + 1);
        if m.player != self.me
            || m.action.len() != n
            || m.stage >= stages
            || !neighbours_ok
            || m.neighbour_actions.len() != k * n
            || m.action.iter().chain(&m.neighbour_actions).any(|v| !v.is_finite())
        {
            let why = format!(
                "malformed measurement refused (player {}, {} values, stage {}, neighbours {:?}, {} neighbour values)",
                m.player,
                m.action.len(),
                m.stage,
                m.neighbours,
                m.neighbour_actions.len()
            );
            return Err(Refusal::new("malformed measurement", why));
        }
        Ok(())
    }

    /// Checks estimates on neighbour `from_player`'s (zero-based) topic, from participant `from`
    /// (None: handed over by this process's own node): the neighbour's slot if they are taken.
    pub fn check_estimates(
        &self,
        from: Option<Peer>,
        from_player: usize,
        e: &EstimatesMsg,
    ) -> Result<usize, EstimatesRefusal> {
        if let Some(f) = from {
            match self.roster.get(from_player).copied().flatten() {
                None => return Err(EstimatesRefusal::RosterUnknown),
                Some(pin) if pin != f => {
                    let why = format!(
                        "estimates on player {}'s topic from participant {f} refused: player {} is participant {pin}",
                        from_player + 1,
                        from_player + 1
                    );
                    let r = Refusal::new("estimates from an unpinned participant", why);
                    return Err(EstimatesRefusal::NotThePinnedParticipant(r));
                }
                Some(_) => {}
            }
        }
        let Some(slot) = self.neighbours.iter().position(|&k| k == from_player) else {
            let why = format!("estimates of player {} refused: not a neighbour", from_player + 1);
            return Err(EstimatesRefusal::Malformed(Refusal::new("estimates of a player not a neighbour", why)));
        };
        if self.run_id.as_deref() != Some(e.run_id.as_str())
            || e.player as usize != from_player + 1
            || e.estimates.len() != self.players * self.dim
            || e.action.len() != self.dim
            || e.estimates.iter().any(|v| !v.is_finite())
        {
            let why = format!(
                "estimates on player {}'s topic refused (run `{}`, player {}, {} estimates)",
                from_player + 1,
                e.run_id,
                e.player,
                e.estimates.len()
            );
            return Err(EstimatesRefusal::Malformed(Refusal::new("estimates of another run or malformed", why)));
        }
        Ok(slot)
    }
}
