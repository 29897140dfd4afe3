//! The coordinator's protocol machines of a distributed run, one family with two clocks, in the
//! manner of `quinn-proto`: messages and ticks in, each with the [`Time`] it happens at
//! (the players' time type); messages to publish ([`Transmit`]), the next deadline and, at the
//! end, the run out. [`lockstep::Coordinator`]: every integrator stage a round that waits for
//! every player; [`realtime::Coordinator`]: the plant on the wall clock, waiting for nobody.
//!
//! What both do is here, once: the start-up barrier and the identity of each player
//! ([`Roster`]: a join is checked, and pins the player to the DDS participant it joined from),
//! the status they publish, the end of a run told to the players a few times ([`Ending`]), and
//! refused messages counted by kind and logged through the players' [`RefusalLog`] (each kind
//! once in full, then a summary a second at most: the machines tick at least every status
//! interval while a run is live, which is what flushes a summary).
//!
//! Architecture invariant: no I/O, no clock and no async runtime here; the ROS 2 node shell of
//! the `nash_coordinator` binary only moves messages between DDS and these machines.

pub mod lockstep;
pub mod realtime;

use nash_msgs::{Clock, Control, Estimates, Join, Measurement, Peer, Report, RunStatus};
use tracing::{info, warn};

pub use nash_agent::proto::{InvalidSetting, Refusal, RefusalLog, Span, Time, SUSPENSION};

use nash_agent::scenario::{ObserverGains, Scenario};

use crate::summary::MessageCounts;

/// Something to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum Transmit {
    /// To player `.0` (zero-based) on its `measured_action` topic.
    Measurement(usize, Measurement),
    Status(RunStatus),
    Clock(Clock),
}

/// What a coordinator's machine needs besides the scenario, whatever its clock.
#[derive(Debug, Clone)]
pub struct Config {
    pub run_id: String,
    /// Lockstep: a round unanswered this long ends the run; real time: every player silent
    /// this long ends it [s].
    pub timeout: Time,
    /// Players not all joined within this time ends the run [s].
    pub startup_timeout: Time,
    /// Status period while waiting and while running [s].
    pub status_interval: Time,
    /// The command line that starts a player of this run, without `--player` (the shell knows
    /// the binary, the file and the domain): what a start-up that timed out tells the user.
    pub agent_command: String,
}

impl Config {
    /// The defaults of `nash_coordinator` (docs/scenarios.md, "Defaults, and why").
    pub fn new(run_id: String) -> Config {
        Config {
            run_id,
            timeout: 5.0,
            startup_timeout: 60.0,
            status_interval: 0.2,
            agent_command: "nash_agent --scenario <this run's scenario file>".to_string(),
        }
    }

    /// The failure of a start-up that timed out with players `missing`, and how to start each.
    pub fn not_joined(&self, missing: &[u32], within: Span) -> String {
        let how: Vec<String> = missing.iter().map(|p| format!("{} --player {p}", self.agent_command)).collect();
        format!("players {missing:?} did not join within {within}; start each missing player: {}", how.join("; "))
    }
}

/// Where a run is, for the node's progress line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Simulated time [s] and the horizon T.
    pub t: f64,
    pub horizon: f64,
    /// ||x - x*||.
    pub ne_error: f64,
    pub rate: Rate,
}

/// How fast a run goes, as its progress line says it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// A lockstep run (in process or distributed): rounds per wall second.
    RoundsPerSecond(f64),
    /// A real-time run, which has no rounds: plant seconds per wall second since the run began
    /// (about 1 while the plant keeps to the wall clock; the summary's `real_time_factor_achieved`).
    RealTimeFactor(f64),
}

impl Rate {
    /// A real-time run's, at plant time `t` [s], `running_for` seconds after the run began.
    pub fn real_time(t: f64, running_for: Time) -> Rate {
        Rate::RealTimeFactor(t / running_for.max(1e-9))
    }
}

/// A coordinator's machine, as its node shell drives it: the same calls in lockstep and in
/// real time. A message kind one clock does not use is refused by default.
pub trait Machine {
    fn poll_transmit(&mut self) -> Option<Transmit>;
    /// When [`Machine::handle_timeout`] must be called next (None: finished).
    fn poll_timeout(&self) -> Option<Time>;
    fn is_finished(&self) -> bool;
    fn progress(&self, now: Time) -> Option<Progress>;
    /// Must the node read every player's estimates topic (and pass what arrives to
    /// [`Machine::handle_estimates`])? A lockstep round that is overdue asks, to tell the silent
    /// player from those waiting for it.
    fn watching_estimates(&self) -> bool {
        false
    }
    fn handle_timeout(&mut self, now: Time);
    /// Ctrl-C.
    fn handle_interrupt(&mut self, now: Time);
    /// A message on one of our topics that could not be decoded.
    fn handle_malformed(&mut self, topic: &str, error: &str);
    /// A message on `<ns>/join` from participant `from`.
    fn handle_join(&mut self, now: Time, from: Peer, j: Join);
    /// A message on player `topic_player`'s (zero-based) `control` topic.
    fn handle_control(&mut self, now: Time, topic_player: usize, from: Peer, c: Control);
    /// A message on player `topic_player`'s (zero-based) `estimates` topic.
    fn handle_estimates(&mut self, _now: Time, _topic_player: usize, _from: Peer, _e: Estimates) {}
    /// A message on player `topic_player`'s (zero-based) `report` topic (real time).
    fn handle_report(&mut self, _now: Time, _topic_player: usize, _from: Peer, _r: Report) {}
    /// A parameter set while the node runs (`timeout`; in real time `realtime.hold` too).
    fn set_parameter(&mut self, name: &str, value: f64) -> Result<(), InvalidSetting>;
}

/// The players of a run as the coordinator knows them: each one's DDS participant, pinned at its
/// first join, and its node's name.
#[derive(Debug, Clone)]
pub struct Roster {
    run_id: String,
    hash: String,
    /// The scenario's observer (`strategy.observer`): a player must run that one.
    observer: &'static str,
    pub pins: Vec<Option<Peer>>,
    pub node_names: Vec<String>,
    /// The gains and θ_ij each player said it runs with when it joined (its parameter
    /// overrides applied).
    pub gains: JoinedGains,
    /// The scenario file, for the message that says how to start a player.
    file: Option<String>,
    /// When a missing player was first refused for having another scenario file.
    other_scenario_since: Vec<Option<Time>>,
}

/// What a join that passed [`Roster::check_join`] is to the roster.
#[derive(Debug, Clone, PartialEq)]
pub enum Claim {
    /// The participant already pinned as this player (a repeated join).
    Same,
    /// Another participant than the one pinned: two claim to be the player.
    Other(Peer),
    /// Nobody is pinned as this player yet.
    Free,
}

impl Roster {
    pub fn new(run_id: &str, s: &Scenario) -> Roster {
        Roster {
            run_id: run_id.to_string(),
            hash: s.hash.clone(),
            observer: s.observer.name(),
            pins: vec![None; s.players],
            node_names: vec![String::new(); s.players],
            gains: vec![None; s.players],
            file: s.file.as_ref().map(|f| f.display().to_string()),
            other_scenario_since: vec![None; s.players],
        }
    }

    /// A join refused for another scenario file ([`Roster::check_join`]'s [`OTHER_SCENARIO`]):
    /// the failure that ends the start-up, once player `j.player` has asked this run with
    /// another file for [`OTHER_SCENARIO_PATIENCE`] and is still missing. Waiting cannot cure
    /// that; a player that asked this run only while it had not yet heard of its own run (a
    /// second run of its file on the domain) stops asking within a status interval, and is
    /// never blamed.
    /// A join refused by [`Roster::check_join`] (`r`): the failure that ends the start-up while
    /// `waiting`, when waiting cannot cure it ([`Roster::other_scenario`]).
    pub fn incurable(&mut self, now: Time, r: &Refusal, j: &Join, waiting: bool) -> Option<String> {
        (waiting && r.kind == OTHER_SCENARIO).then(|| self.other_scenario(now, j)).flatten()
    }

    fn other_scenario(&mut self, now: Time, j: &Join) -> Option<String> {
        let i = (j.player as usize).checked_sub(1).filter(|&i| i < self.players())?;
        if self.pins[i].is_some() || j.run_id != self.run_id {
            return None;
        }
        let since = *self.other_scenario_since[i].get_or_insert(now);
        (now - since >= OTHER_SCENARIO_PATIENCE).then(|| {
            let file = self.file.as_deref().unwrap_or("this run's scenario file");
            format!(
                "player {} (`{}`) was started with another scenario file: its scenario has hash {}, this run's is {}; waiting cannot cure that, so the run does not start. Start it with this run's file: nash_agent --scenario {file} --player {}",
                j.player, j.node_name, j.scenario_hash, self.hash, j.player
            )
        })
    }

    /// The gains and θ_ij that joined player `j` says it runs with, or why they are refused:
    /// the scenario's observer, its gains finite and positive, one θ_ij per player.
    fn joined_gains(&self, j: &Join) -> Result<(ObserverGains, Vec<f64>), Refusal> {
        let gains = ObserverGains::from_named(&j.observer, &j.gains).filter(|g| g.observer() == self.observer);
        let theta_ok = j.theta.len() == self.players() && j.theta.iter().all(|t| t.is_finite() && *t > 0.0);
        match gains {
            Some(g) if theta_ok => Ok((g, j.theta.clone())),
            _ => Err(Refusal::new(
                "join with malformed gains",
                format!(
                    "join of player {} (`{}`) refused: it says it runs observer `{}` with gains {:?} and θ {:?}; this run's observer is `{}` (docs/protocol.md: its gains in order, finite and positive, and one θ_ij per player, {} here)",
                    j.player, j.node_name, j.observer, j.gains, j.theta, self.observer, self.players()
                ),
            )),
        }
    }

    pub fn players(&self) -> usize {
        self.pins.len()
    }

    /// Checks a join: a player of this run (1..=N), this run's id, this scenario's hash. The
    /// zero-based player, or why it is refused.
    pub fn check_join(&self, j: &Join) -> Result<usize, Refusal> {
        let p = j.player as usize;
        if p < 1 || p > self.players() {
            let why = format!(
                "join from `{}` refused: player {} is out of range 1..={}",
                j.node_name,
                j.player,
                self.players()
            );
            return Err(Refusal::new("join of a player out of range", why));
        }
        if j.run_id != self.run_id {
            let why = format!(
                "join of player {p} (`{}`) refused: run id `{}` is not this run's `{}`",
                j.node_name, j.run_id, self.run_id
            );
            return Err(Refusal::new("join of another run", why));
        }
        if j.scenario_hash != self.hash {
            let why = format!(
                "join of player {p} (`{}`) refused: its scenario has hash {}, this run's is {} — it was started with another scenario file",
                j.node_name, j.scenario_hash, self.hash
            );
            return Err(Refusal::new(OTHER_SCENARIO, why));
        }
        self.joined_gains(j)?;
        Ok(p - 1)
    }

    /// What participant `from` joining as player `i` (zero-based) is to the roster.
    pub fn claim(&self, i: usize, from: Peer) -> Claim {
        match self.pins[i] {
            Some(q) if q == from => Claim::Same,
            Some(q) => Claim::Other(q),
            None => Claim::Free,
        }
    }

    /// Pins player `i` (zero-based) to `from`, with the gains its join says (checked by
    /// [`Roster::check_join`]).
    pub fn pin(&mut self, i: usize, from: Peer, j: &Join) {
        self.pins[i] = Some(from);
        self.node_names[i] = j.node_name.clone();
        self.gains[i] = self.joined_gains(j).ok();
    }

    pub fn all_pinned(&self) -> bool {
        self.pins.iter().all(Option::is_some)
    }

    /// The failure of a start-up that two participants claim one player at: it ends the run.
    pub fn two_claims(&self, i: usize, first: Peer, from: Peer, node_name: &str) -> String {
        format!(
            "two participants claim to be player {}: `{}` (participant {first}) joined first, then `{node_name}` (participant {from}); refusing to start",
            i + 1,
            self.node_names[i]
        )
    }

    /// The participants as a status lists them (empty for a player not pinned).
    pub fn participants(&self) -> Vec<String> {
        self.pins.iter().map(|p| p.map(|p| p.to_string()).unwrap_or_default()).collect()
    }
}

/// The gains and θ_ij each player said it runs with when it joined (None: it never joined).
pub type JoinedGains = Vec<Option<(ObserverGains, Vec<f64>)>>;

/// Scenario `s` as its players ran it: the gains and θ_ij they said when they joined, where
/// they differ from the file's ([`Scenario::as_ran`]); the file's for a player that never joined.
pub fn as_ran(s: &Scenario, joined: &JoinedGains) -> Scenario {
    let gains: Vec<ObserverGains> =
        (0..s.players).map(|i| joined.get(i).and_then(Option::as_ref).map_or(s.gains[i], |g| g.0)).collect();
    let theta: Vec<Vec<f64>> = (0..s.players)
        .map(|i| joined.get(i).and_then(Option::as_ref).map_or_else(|| s.theta_of(i), |g| g.1.clone()))
        .collect();
    s.as_ran(&gains, &theta)
}

/// A join with another scenario's hash ([`Roster::check_join`]).
pub(crate) const OTHER_SCENARIO: &str = "join with another scenario";
/// How long a missing player may keep asking this run with another scenario file before the
/// start-up ends [s]: ten status intervals, far longer than a player of another run of the
/// same domain asks before it hears its own run's status.
pub const OTHER_SCENARIO_PATIENCE: Time = 2.0;

/// Kinds of refused message ([`Refusal::kind`]) that both machines count.
pub(crate) const CONTROL_OF_ANOTHER: &str = "control of another run or player";
pub(crate) const CONTROL_UNPINNED: &str = "control from an unpinned participant";
/// A bad control input from a player's own participant: it ends the run (and that is logged).
pub(crate) const BAD_CONTROL: &str = "bad control input";
/// A join as a player that another participant is pinned as.
pub(crate) const TWO_CLAIMS: &str = "join as a player pinned to another participant";

/// Counts a refused message by its kind, and logs it as `log` says (the first of its kind in
/// full, then a summary a second at most).
pub(crate) fn refuse(counts: &mut MessageCounts, log: &mut RefusalLog, now: Time, r: Refusal) {
    counts.refuse(r.kind);
    if let Some(line) = log.refuse(now, &r) {
        warn!("{line}");
    }
}

/// At a tick: logs the summaries of refused messages that are due.
pub(crate) fn tick_refusals(log: &mut RefusalLog, now: Time) {
    for line in log.tick(now) {
        warn!("{line}");
    }
}

/// Logs a player's first join.
pub(crate) fn joined(i: usize, node_name: &str, from: Peer) {
    info!("player {} joined (`{node_name}`, participant {from})", i + 1);
}

/// Where a coordinator's machine is: waiting for the players to join, running, telling the
/// players how it ended, finished.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Phase {
    Waiting,
    Running,
    Ending(Ending),
    Finished,
}

impl Phase {
    /// At a tick while ending: is the final status due again now? (After the last time the
    /// phase is finished.)
    pub(crate) fn ending_due(&mut self, now: Time) -> bool {
        let Phase::Ending(e) = self else { return false };
        match e.tick(now) {
            None => false,
            Some(last) => {
                if last {
                    *self = Phase::Finished;
                }
                true
            }
        }
    }
}

/// The phase and message of the final status of a run that ended with `failure` (None: done).
pub(crate) fn ended_as(failure: &Option<String>) -> (&'static str, String) {
    match failure {
        None => (nash_msgs::phase::DONE, "done".to_string()),
        Some(f) => (nash_msgs::phase::FAILED, f.clone()),
    }
}

/// After the run, the final status is sent again this many times, this far apart: the status
/// topic is the only way the players learn it, and its reliable writer repairs losses only
/// while this process lives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ending {
    left: u8,
    next: Time,
}

impl Ending {
    const REPEATS: u8 = 5;
    const INTERVAL: Time = 0.1;

    /// The run ended at `now` (its final status just sent).
    pub fn new(now: Time) -> Ending {
        Ending { left: Ending::REPEATS, next: now + Ending::INTERVAL }
    }

    pub fn deadline(&self) -> Time {
        self.next
    }

    /// At a tick: is the final status to be sent again now, and is it the last time?
    pub fn tick(&mut self, now: Time) -> Option<bool> {
        if now < self.next {
            return None;
        }
        self.left = self.left.saturating_sub(1);
        self.next = now + Ending::INTERVAL;
        Some(self.left == 0)
    }
}
