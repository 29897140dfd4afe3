//! The calls a node shell makes to a player's machine, whatever its clock ([`Machine`]); what
//! the machines answer from their [`Session`] alone is provided here, once.

use nash_msgs::{Estimates as EstimatesMsg, Measurement, Peer, RunStatus};

use crate::robot::MeasuredPose;

use super::session::Session;
use super::{Counts, InvalidSetting, Outcome, Refusal, Time, Transmit};

/// A player's machine, as its node shell drives it: the same calls in lockstep and in real time.
/// What the machines share is their [`Session`]: the calls it answers alone are
/// provided here.
pub trait Machine {
    /// The player's membership of its run.
    fn session(&self) -> &Session;
    fn session_mut(&mut self) -> &mut Session;
    /// When [`Machine::handle_timeout`] must be called next (None: ended).
    fn poll_timeout(&self) -> Option<Time>;
    /// Timers: the Join while not admitted, the start-up and silence timeouts, a real-time
    /// player's own tick and report.
    fn handle_timeout(&mut self, now: Time);
    /// A message on `<ns>/status` from participant `from`.
    fn handle_status(&mut self, now: Time, from: Peer, st: RunStatus);
    /// A message on `<ns>/player_<i>/measured_action` from participant `from`.
    fn handle_measurement(&mut self, now: Time, from: Peer, m: Measurement);
    /// A message on neighbour `from_player`'s (zero-based) estimates topic, from participant
    /// `from` (None: handed over by this process's own node, for a co-hosted neighbour).
    fn handle_estimates(&mut self, now: Time, from: Option<Peer>, from_player: usize, e: EstimatesMsg);
    /// A parameter set while the node runs (`timeout`, and in real time `realtime.rate` and
    /// `realtime.staleness`); others are not the machine's.
    fn set_parameter(&mut self, now: Time, name: &str, value: f64) -> Result<(), InvalidSetting>;

    /// A pose of the player's robot (`plant.external`, real time); a lockstep player has no
    /// robot and refuses it.
    fn handle_pose(&mut self, now: Time, _p: &MeasuredPose) {
        let why = "a pose, but a lockstep player has no robot".to_string();
        self.session_mut().refuse(now, Refusal::new("pose in lockstep", why));
    }

    /// One-based player number.
    fn player_number(&self) -> u32 {
        self.session().me
    }
    /// The next message to publish.
    fn poll_transmit(&mut self) -> Option<Transmit> {
        self.session_mut().poll_transmit()
    }
    /// How the player ended, once it has.
    fn outcome(&self) -> Option<&Outcome> {
        self.session().outcome.as_ref()
    }
    fn counts(&self) -> &Counts {
        &self.session().counts
    }
    /// A message on one of our topics that could not be decoded.
    fn handle_malformed(&mut self, topic: &str, error: &str) {
        self.session_mut().refuse_undated(Refusal::undecodable(topic, error));
    }
    /// What the node logs after "player i up" (a real-time player: its rate).
    fn up_note(&self) -> String {
        String::new()
    }
    /// What the node logs of a run that ended well, after the outcome.
    fn done_note(&self) -> String {
        format!("{} messages refused", self.counts().refused)
    }
}
