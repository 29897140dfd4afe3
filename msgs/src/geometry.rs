//! The standard ROS 2 messages a robot speaks (`geometry_msgs`, `nav_msgs`, `std_msgs/Header`):
//! what a player reads its measured action from (`PoseStamped` or `Odometry`) and what it sends
//! its control input in (`Twist`), when the plant is a robot (`plant.external`). The fields are
//! those of the ROS 2 Kilted interfaces, in the same order, so that the CDR on the wire is theirs.
//! Which fields map to the action is the player's business (`nash_agent::robot`).

use ros2_client::MessageTypeName;
use serde::{Deserialize, Serialize};

use crate::Time;

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion` (ROS's default is the identity, w = 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Quaternion {
        Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// A 6×6 covariance, row major (`float64[36]`: 36 values, no length on the wire).
pub type Covariance = [[f64; 6]; 6];

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

impl PoseStamped {
    pub fn type_name() -> MessageTypeName {
        MessageTypeName::new("geometry_msgs", "PoseStamped")
    }
}

impl Twist {
    pub fn type_name() -> MessageTypeName {
        MessageTypeName::new("geometry_msgs", "Twist")
    }
}

impl Odometry {
    pub fn type_name() -> MessageTypeName {
        MessageTypeName::new("nav_msgs", "Odometry")
    }
}

impl Time {
    /// Seconds since the epoch of the clock the stamp is on.
    pub fn seconds(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    /// The stamp of `t` seconds (nanoseconds rounded; saturating at i32's range).
    pub fn from_seconds(t: f64) -> Time {
        let sec = t.floor();
        let nanosec = ((t - sec) * 1e9).round().min(999_999_999.0);
        Time { sec: sec.clamp(i32::MIN as f64, i32::MAX as f64) as i32, nanosec: nanosec as u32 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CDR of each type has the size its ROS 2 definition gives (fixed arrays carry no
    /// length; strings a 4-byte length, their bytes and a NUL, then padding to 8 for doubles).
    #[test]
    fn the_wire_sizes_are_the_ros_definitions() {
        let body = |v: Vec<u8>| v.len() - 4;
        assert_eq!(body(crate::cdr(&Twist::default()).unwrap()), 48);
        // Header with frame_id "map": 8 (stamp) + 4 + 4 ("map\0") = 16, then 7 doubles.
        let p = PoseStamped { header: Header { frame_id: "map".into(), ..Header::default() }, ..Default::default() };
        assert_eq!(body(crate::cdr(&p).unwrap()), 16 + 56);
        // Odometry: header 16, child_frame_id "" (4 + 1, padded to 24), pose 56 + 288, twist 48 + 288.
        let o = Odometry { header: p.header.clone(), ..Odometry::default() };
        assert_eq!(body(crate::cdr(&o).unwrap()), 24 + 56 + 288 + 48 + 288);
    }

    #[test]
    fn stamps_round_trip() {
        let t = Time::from_seconds(1_766_000_000.25);
        assert_eq!((t.sec, t.nanosec), (1_766_000_000, 250_000_000));
        assert_eq!(t.seconds(), 1_766_000_000.25);
    }
}
