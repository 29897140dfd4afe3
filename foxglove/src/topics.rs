//! What the bridge watches: the run's own topics (`<ns>/status`, `/clock`), then each player's
//! (`measured_action`, `estimates`, `control`, and `report` in real-time runs), the players
//! learnt from the status, never a fixed count.

use std::collections::BTreeMap;

use nash_msgs::ros2_client::{names::NameError, Name};
use nash_msgs::{Names, RunStatus, Traffic};

/// The kinds of topic the bridge serves, each one ROS type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kind {
    Status,
    Clock,
    MeasuredAction,
    Estimates,
    Control,
    Report,
}

impl Kind {
    /// The ROS 2 type name, as the Foxglove channel's schema name and `nash_msgs::ros2msg_schema` key.
    pub fn type_name(self) -> &'static str {
        match self {
            Kind::Status => "nash_msgs/msg/RunStatus",
            Kind::Clock => "rosgraph_msgs/msg/Clock",
            Kind::MeasuredAction => "nash_msgs/msg/Measurement",
            Kind::Estimates => "nash_msgs/msg/Estimates",
            Kind::Control => "nash_msgs/msg/Control",
            Kind::Report => "nash_msgs/msg/Report",
        }
    }

    /// The traffic whose depth the bridge's (best-effort) reader keeps.
    pub fn traffic(self) -> Traffic {
        match self {
            Kind::Status | Kind::Report => Traffic::Status,
            Kind::Clock => Traffic::Clock,
            Kind::MeasuredAction | Kind::Estimates | Kind::Control => Traffic::Round,
        }
    }
}

/// The topics of the run itself.
pub fn run_topics(names: &Names) -> Result<Vec<(Kind, Name)>, NameError> {
    Ok(vec![(Kind::Status, names.status()?), (Kind::Clock, Names::clock()?)])
}

/// Player `p`'s topics (1-based).
pub fn player_topics(names: &Names, p: usize) -> Result<Vec<(Kind, Name)>, NameError> {
    Ok(vec![
        (Kind::MeasuredAction, names.measured_action(p)?),
        (Kind::Estimates, names.estimates(p)?),
        (Kind::Control, names.control(p)?),
        (Kind::Report, names.report(p)?),
    ])
}

/// How many players a status shows: once running, one participant per player; while waiting,
/// at least the highest player still missing.
pub fn players_of(status: &RunStatus) -> usize {
    let missing = status.missing.iter().map(|&m| m as usize).max().unwrap_or(0);
    status.participants.len().max(missing)
}

/// The metadata of every channel: its rate limit and the policy.
pub fn channel_metadata(rate: f64) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("nash.rate_limit_hz".to_string(), format!("{rate}")),
        ("nash.policy".to_string(), "latest sample".to_string()),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_players_come_from_the_status() {
        let mut s = RunStatus { phase: nash_msgs::phase::WAITING.into(), missing: vec![2, 7], ..Default::default() };
        assert_eq!(players_of(&s), 7);
        s.missing.clear();
        s.participants = vec![String::new(); 5];
        assert_eq!(players_of(&s), 5);
        assert_eq!(players_of(&RunStatus::default()), 0);
    }

    #[test]
    fn topics_follow_the_namespace_and_every_type_has_a_schema() {
        let names = Names::new("/x/y").unwrap();
        let t = player_topics(&names, 3).unwrap();
        assert_eq!(t[0].1.to_string(), "/x/y/player_3/measured_action");
        assert_eq!(t[3].1.to_string(), "/x/y/player_3/report");
        let r = run_topics(&names).unwrap();
        assert_eq!(r[0].1.to_string(), "/x/y/status");
        assert_eq!(r[1].1.to_string(), "/clock");
        for (k, _) in r.iter().chain(&t) {
            assert!(nash_msgs::ros2msg_schema(k.type_name()).is_some(), "{k:?}");
        }
        assert_eq!(channel_metadata(60.0)["nash.rate_limit_hz"], "60");
    }
}
