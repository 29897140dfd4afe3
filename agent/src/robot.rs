//! A robot as the plant (`plant.external` in the scenario): which coordinates of a robot's
//! measured position are a player's action x_i, the checks a measured pose passes before the
//! player integrates with it, and the velocity command (`geometry_msgs/Twist`) its control input
//! u_i (eq8 = eq11) becomes. The player's equations are unchanged: only where x_i comes from and
//! where u_i goes. Pure: the node shell moves the messages.

use nash_msgs::geometry::{Odometry, PoseStamped, Twist, Vector3};
use serde::{Deserialize, Serialize};

/// Which standard message carries a robot's pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// `geometry_msgs/msg/PoseStamped` on the player's `~/pose`.
    PoseStamped,
    /// `nav_msgs/msg/Odometry` on the player's `~/odom` (its pose part).
    Odometry,
}

impl PoseSource {
    /// The topic, relative to the player's node (`~/pose`, `~/odom`).
    pub fn topic(self) -> &'static str {
        match self {
            PoseSource::PoseStamped => "pose",
            PoseSource::Odometry => "odom",
        }
    }
}

/// A coordinate of a position (`geometry_msgs/Point`) or of a linear velocity (`Vector3`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    fn index(self) -> usize {
        self as usize
    }
}

/// How a player's robot maps to its action, and what it accepts of it (validated by the
/// scenario loader: one distinct axis per coordinate of the action, positive limits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExternalPlant {
    pub source: PoseSource,
    /// Action coordinate j is the robot's position along `axes[j]`; u_j is its commanded linear
    /// velocity along the same axis.
    pub axes: Vec<Axis>,
    /// No valid pose for this long ends the player's run [s].
    pub pose_timeout: f64,
    /// A pose farther from the last one accepted than `max_jump + max_speed · Δt` (Δt between
    /// their stamps) is refused [m].
    pub max_jump: f64,
    /// The fastest a robot moves [m/s].
    pub max_speed: f64,
}

/// The documented defaults (docs/robots.md).
pub const DEFAULT_POSE_TIMEOUT: f64 = 0.5;
pub const DEFAULT_MAX_JUMP: f64 = 0.5;
pub const DEFAULT_MAX_SPEED: f64 = 20.0;

/// A pose as measured: the position and the stamp of its header (None when unset, 0 s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredPose {
    pub position: [f64; 3],
    pub stamp: Option<f64>,
}

impl From<&PoseStamped> for MeasuredPose {
    fn from(p: &PoseStamped) -> MeasuredPose {
        let q = p.pose.position;
        MeasuredPose { position: [q.x, q.y, q.z], stamp: stamp(&p.header) }
    }
}

impl From<&Odometry> for MeasuredPose {
    fn from(o: &Odometry) -> MeasuredPose {
        let q = o.pose.pose.position;
        MeasuredPose { position: [q.x, q.y, q.z], stamp: stamp(&o.header) }
    }
}

fn stamp(h: &nash_msgs::geometry::Header) -> Option<f64> {
    (h.stamp.sec != 0 || h.stamp.nanosec != 0).then(|| h.stamp.seconds())
}

/// Why a pose was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseRefusal {
    #[error("a pose that is not a finite number (position {0:?})")]
    NotFinite([f64; 3]),
    #[error("a pose {distance:.3} m from the last one accepted {dt:.3} s before (more than max_jump + max_speed · {dt:.3} s = {max:.3} m)")]
    Jump { distance: f64, dt: f64, max: f64 },
    #[error("a pose stamped {ahead:.3} s in the future (the robot's clock is not this host's)")]
    Future { ahead: f64 },
    #[error("a pose stamped before the last one accepted")]
    OutOfOrder,
}

/// The largest lead of a pose's stamp over the receiver's clock that is not an error [s]: both
/// ends read CLOCK_REALTIME, so only a clock that is not this host's (or sim time) goes beyond.
pub const MAX_FUTURE: f64 = 0.5;

/// A pose accepted: the action, and the instant it was measured at on the receiver's clock.
#[derive(Debug, Clone, PartialEq)]
pub struct Accepted {
    pub action: Vec<f64>,
    pub stamp: f64,
}

impl ExternalPlant {
    /// The action of a position.
    pub fn action(&self, position: &[f64; 3]) -> Vec<f64> {
        self.axes.iter().map(|a| position[a.index()]).collect()
    }

    /// The velocity command of control input `u` (one value per axis; the angular part zero).
    pub fn twist(&self, u: &[f64]) -> Twist {
        let mut v = [0.0; 3];
        for (a, &uj) in self.axes.iter().zip(u) {
            v[a.index()] = uj;
        }
        Twist { linear: Vector3 { x: v[0], y: v[1], z: v[2] }, ..Twist::default() }
    }

    /// Checks pose `p` received at `now` against the last one accepted: finite, not from the
    /// future, not older than the last, within `max_jump` of it. An unstamped pose counts as
    /// measured when it arrived.
    pub fn accept(&self, now: f64, p: &MeasuredPose, last: Option<&Accepted>) -> Result<Accepted, PoseRefusal> {
        if p.position.iter().any(|v| !v.is_finite()) || p.stamp.is_some_and(|s| !s.is_finite()) {
            return Err(PoseRefusal::NotFinite(p.position));
        }
        let stamp = p.stamp.unwrap_or(now);
        if stamp > now + MAX_FUTURE {
            return Err(PoseRefusal::Future { ahead: stamp - now });
        }
        let action = self.action(&p.position);
        if let Some(l) = last {
            if stamp < l.stamp {
                return Err(PoseRefusal::OutOfOrder);
            }
            let distance = action.iter().zip(&l.action).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
            let dt = stamp - l.stamp;
            let max = self.max_jump + self.max_speed * dt;
            if distance > max {
                return Err(PoseRefusal::Jump { distance, dt, max });
            }
        }
        Ok(Accepted { action, stamp })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nash_msgs::geometry::{Header, Point, Pose};
    use nash_msgs::Time;

    fn planar() -> ExternalPlant {
        ExternalPlant {
            source: PoseSource::PoseStamped,
            axes: vec![Axis::X, Axis::Y],
            pose_timeout: 0.5,
            max_jump: 1.0,
            max_speed: 10.0,
        }
    }

    fn pose_at(x: f64, y: f64, z: f64, stamp: f64) -> PoseStamped {
        PoseStamped {
            header: Header {
                stamp: if stamp == 0.0 { Time::default() } else { Time::from_seconds(stamp) },
                frame_id: "map".into(),
            },
            pose: Pose { position: Point { x, y, z }, ..Pose::default() },
        }
    }

    #[test]
    fn the_action_is_the_position_along_the_chosen_axes() {
        let p = MeasuredPose::from(&pose_at(1.5, -2.0, 7.0, 100.25));
        assert_eq!(p, MeasuredPose { position: [1.5, -2.0, 7.0], stamp: Some(100.25) });
        assert_eq!(planar().action(&p.position), [1.5, -2.0]);
        let swapped = ExternalPlant { axes: vec![Axis::Z, Axis::X], ..planar() };
        assert_eq!(swapped.action(&p.position), [7.0, 1.5]);
        let line = ExternalPlant { axes: vec![Axis::Y], ..planar() };
        assert_eq!(line.action(&p.position), [-2.0]);
    }

    #[test]
    fn odometry_gives_its_pose_part() {
        let mut o = Odometry::default();
        o.header.stamp = Time::from_seconds(5.5);
        o.pose.pose.position = Point { x: 3.0, y: 4.0, z: 0.0 };
        o.twist.twist.linear.x = 99.0;
        assert_eq!(MeasuredPose::from(&o), MeasuredPose { position: [3.0, 4.0, 0.0], stamp: Some(5.5) });
    }

    #[test]
    fn the_command_is_u_along_the_same_axes_and_nothing_else() {
        let t = planar().twist(&[0.25, -3.0]);
        assert_eq!((t.linear.x, t.linear.y, t.linear.z), (0.25, -3.0, 0.0));
        assert_eq!(t.angular, Vector3::default());
        let t = ExternalPlant { axes: vec![Axis::Z, Axis::X], ..planar() }.twist(&[1.0, 2.0]);
        assert_eq!((t.linear.x, t.linear.y, t.linear.z), (2.0, 0.0, 1.0));
    }

    #[test]
    fn an_unstamped_pose_is_measured_when_it_arrives() {
        let p = MeasuredPose::from(&pose_at(0.0, 0.0, 0.0, 0.0));
        assert_eq!(p.stamp, None);
        assert_eq!(planar().accept(42.0, &p, None).unwrap().stamp, 42.0);
    }

    #[test]
    fn bad_poses_are_refused() {
        let e = planar();
        let first = e.accept(10.0, &MeasuredPose::from(&pose_at(1.0, 1.0, 0.0, 10.0)), None).unwrap();
        assert_eq!(first, Accepted { action: vec![1.0, 1.0], stamp: 10.0 });
        let check = |x: f64, y: f64, s: f64| {
            e.accept(10.1, &MeasuredPose { position: [x, y, 0.0], stamp: Some(s) }, Some(&first))
        };
        assert!(matches!(check(f64::NAN, 1.0, 10.05), Err(PoseRefusal::NotFinite(_))));
        assert!(matches!(check(1.0, f64::INFINITY, 10.05), Err(PoseRefusal::NotFinite(_))));
        // A jump of kilometres, and one just over the limit (1 m + 10 m/s · 0.05 s).
        assert!(matches!(check(2000.0, 1.0, 10.05), Err(PoseRefusal::Jump { .. })));
        let Err(PoseRefusal::Jump { distance, max, .. }) = check(2.0, 2.2, 10.05) else { panic!() };
        assert!((distance - 1.5620).abs() < 1e-3 && (max - 1.5).abs() < 1e-9, "{distance} {max}");
        assert!(check(2.0, 2.0, 10.05).is_ok(), "1.414 m in 0.05 s is within 1.5 m");
        // The same distance 0.5 s later is within 1 m + 10 m/s · 0.5 s.
        assert!(check(2.0, 2.2, 10.55).is_ok());
        assert_eq!(check(1.0, 1.0, 9.0), Err(PoseRefusal::OutOfOrder));
        assert!(matches!(check(1.0, 1.0, 20.0), Err(PoseRefusal::Future { .. })));
        // Within the limits.
        assert_eq!(check(1.5, 1.5, 10.05).unwrap().action, [1.5, 1.5]);
        // z does not count for a planar robot.
        assert!(check(1.0, 1.0, 10.05).is_ok());
        let e3 = e.accept(10.1, &MeasuredPose { position: [1.0, 1.0, 500.0], stamp: Some(10.05) }, Some(&first));
        assert!(e3.is_ok());
        let msg = check(2000.0, 1.0, 10.05).unwrap_err().to_string();
        assert!(msg.contains("max_jump + max_speed"), "{msg}");
    }
}
