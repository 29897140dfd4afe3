//! The player's side of the protocol: one family of deterministic state machines with two
//! clocks, in the manner of `quinn-proto`. A machine takes received messages and timer ticks,
//! each with the [`Time`] it happens at, and hands back what to publish
//! ([`Machine::poll_transmit`]), when it next needs a tick ([`Machine::poll_timeout`]) and how
//! it ended ([`Machine::outcome`]). It does no I/O and reads no clock: the node shell (the
//! `nash_agent` binary) only moves messages, and the tests drive it through a simulated network
//! in virtual time.
//!
//! What every player does whatever the clock (join its run, pin the coordinator and the
//! participant of each neighbour, check what arrives, end when the coordinator says so or goes
//! silent) is one [`session::Session`]. The clocks differ in what a round is:
//! - [`lockstep::Player`]: one integrator stage per round, answered when its measurement and every
//!   live neighbour's estimates are here (the run equals the in-process one bit for bit);
//! - [`realtime::Player`]: nobody waits; at every tick of its own timer the player integrates
//!   over the interval since the last one with the latest messages it holds.
//!
//! A refused message is counted and logged through a [`RefusalLog`] (each kind once in full,
//! then a summary a second at most), which the coordinator's machines use too.

pub mod lockstep;
mod machine;
pub mod realtime;
pub mod refusal;
pub mod session;

pub use machine::Machine;
pub use refusal::{Refusal, RefusalLog};

use nash_msgs::{Control, Estimates as EstimatesMsg, Join, Report};

pub use nash_msgs::AgeHistogram;

/// A point in time [s], on the clock the shell passes: CLOCK_MONOTONIC in a lockstep node,
/// CLOCK_REALTIME (the clock of the messages' stamps, shared by every process of a host) in a
/// real-time node, virtual time in the tests. Durations are seconds too.
pub type Time = f64;

/// A timer firing this much later than asked means the process was suspended (stopped with
/// SIGSTOP or Ctrl-Z, a debugger, a frozen container, or starved) [s].
pub const SUSPENSION: Time = 1.0;

/// A round of a lockstep run: (integration step, stage).
pub type Round = (u64, u8);

/// The round after `r` with `stages` stages per step.
pub fn next_round(r: Round, stages: u8) -> Round {
    if r.1 + 1 < stages {
        (r.0, r.1 + 1)
    } else {
        (r.0 + 1, 0)
    }
}

/// What a player's machine needs besides its [`crate::PlayerSpec`], whatever its clock.
#[derive(Debug, Clone)]
pub struct Config {
    /// SHA-256 of the scenario file, confirmed to the coordinator when joining.
    pub scenario_hash: String,
    /// The fully qualified node name, for the coordinator's messages.
    pub node_name: String,
    /// Join only this run (default: the run of any coordinator with the same scenario).
    pub run_id: Option<String>,
    /// The coordinator silent this long while running ends the player [s].
    pub timeout: Time,
    /// Not admitted within this time ends the player [s].
    pub startup_timeout: Time,
    /// How often to repeat the Join while not admitted [s].
    pub join_interval: Time,
}

/// Something to publish, on the player's own topics.
#[derive(Debug, Clone, PartialEq)]
pub enum Transmit {
    Join(Join),
    Estimates(EstimatesMsg),
    Control(Control),
    /// Real time only: the player's counters, for the coordinator's summary.
    Report(Report),
    /// Real time with `plant.external` only: the control input as the robot's velocity command
    /// (`~/cmd_vel`).
    Command(nash_msgs::geometry::Twist),
}

/// How a player ended.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Outcome {
    #[error("run {run_id} done at t = {t} (||x - x*|| = {ne_error:.3e})")]
    Done { run_id: String, t: f64, ne_error: f64 },
    #[error("the coordinator ended the run: {0}")]
    CoordinatorFailed(String),
    #[error("no coordinator admitted this player within {within}{}", .why.as_ref().map_or(String::new(), |w| format!(": {w}")))]
    NotAdmitted { within: Span, why: Option<String> },
    /// A coordinator of another scenario, which this player asked to join, ended its start-up
    /// because of it: its message says why (this player was started with another file).
    #[error("the coordinator of run {run_id} refused this player and ended its start-up: {message}")]
    Refused { run_id: String, message: String },
    /// `round`: the lockstep round waited for; `suspended`: this process itself was suspended
    /// longer than the timeout before (so the coordinator ended the run without it).
    #[error("the coordinator has been silent for {silent}{}; it is gone{}",
        .round.map_or(String::new(), |r| format!(" (waiting for round {}.{})", r.0, r.1)),
        .suspended.map_or(String::new(), |d| format!(" (this process was itself suspended for {d:.1} s before: longer than the timeout, so the coordinator will have ended the run without it)")))]
    CoordinatorSilent { silent: Span, round: Option<Round>, suspended: Option<Time> },
    /// The player's robot sent no valid pose for longer than the pose timeout (`plant.external`).
    #[error("no valid pose of its robot on {topic} for {silent:.3} s{}{}: the robot is gone, or its poses are refused; the run cannot go on without it",
        if *.refused > 0 { format!(" ({} refused meanwhile)", .refused) } else { String::new() },
        if *.ever { "" } else { " (none ever arrived)" })]
    PoseLost { topic: String, silent: Time, refused: u64, ever: bool },
    /// A stage of the player's equations failed (a cost that is not finite, ...).
    #[error("{at}: {message}")]
    Stage { at: StageAt, message: String },
}

/// A duration in an outcome, as each clock's machine has always said it: a lockstep machine as
/// Rust's `Duration` prints (`500ms`, `5s`), a real-time one in seconds (`0.5 s`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    pub seconds: Time,
    pub lockstep: bool,
}

impl std::fmt::Display for Span {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.lockstep {
            write!(f, "{:?}", std::time::Duration::from_secs_f64(self.seconds.max(0.0)))
        } else {
            write!(f, "{} s", self.seconds)
        }
    }
}

/// Where a stage failed: a lockstep round, or a real-time plant time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StageAt {
    Round(Round),
    Time(f64),
}

impl std::fmt::Display for StageAt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StageAt::Round(r) => write!(f, "round {}.{}", r.0, r.1),
            StageAt::Time(t) => write!(f, "at t = {t} s"),
        }
    }
}

/// What a player's machine counted. The tick counters are a real-time player's (zero in
/// lockstep).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counts {
    pub received: u64,
    pub refused: u64,
    pub sent: u64,
    pub ticks: u64,
    /// Ticks that fired a whole period or more after they were due.
    pub overruns: u64,
    /// (tick, neighbour) pairs whose latest estimates were older than the staleness limit (or
    /// missing): a lost link for that tick.
    pub stale_neighbour_ticks: u64,
    pub measurement_ages: AgeHistogram,
    pub estimates_ages: AgeHistogram,
}

/// A setting a machine refuses: not a finite number above 0. (The shells check each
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
