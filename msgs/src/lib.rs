//! The wire contract of a distributed run: the message types (the same fields, in the same order,
//! as the ROS 2 interface package `nash_msgs` beside this crate), the topic names, the QoS of each
//! kind of traffic, the identity of a sender ([`Peer`]) and the wire formats the messages carry
//! ([`AgeHistogram`], the `ros2msg` schemas). Nothing here creates a participant, a node or an
//! endpoint: that is `nash_ros::dds`.

use ros2_client::{
    names::NameError,
    qos::{Durability, History, QosProfile, WhenFull},
    MessageTypeName, Name,
};
use serde::{Deserialize, Serialize};

pub use ros2_client;
pub use rustdds;

mod age;
pub use age::AgeHistogram;
pub mod geometry;

/// Declares a message struct and the list of its fields (name, Rust type) from the same tokens,
/// so that a test can compare the struct with its `.msg` file field by field.
macro_rules! wire_message {
    ($(#[$doc:meta])* $name:ident : $ros:literal { $($(#[$fdoc:meta])* $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
        pub struct $name {
            $($(#[$fdoc])* pub $field: $ty,)*
        }
        impl $name {
            /// The ROS 2 type name.
            pub const TYPE: &'static str = $ros;
            /// (field, Rust type) in declaration order.
            pub const FIELDS: &'static [(&'static str, &'static str)] = &[$((stringify!($field), stringify!($ty))),*];
            pub fn type_name() -> MessageTypeName {
                MessageTypeName::new("nash_msgs", $ros)
            }
        }
    };
}

wire_message!(
    /// `nash_msgs/msg/Join`: a player announces itself.
    Join: "Join" {
        run_id: String, player: u32, scenario_hash: String, node_name: String,
        /// The observer and gains the player runs with (after its parameter overrides), in
        /// docs/protocol.md's order, and its θ_ij for every j: what the coordinator reports.
        observer: String, gains: Vec<f64>, theta: Vec<f64>,
    }
);
wire_message!(
    /// `nash_msgs/msg/RunStatus`: the coordinator's view of the run.
    RunStatus: "RunStatus" {
        run_id: String, scenario_hash: String, phase: String, step: u64, t: f64, ne_error: f64,
        missing: Vec<u32>, message: String, participants: Vec<String>,
    }
);
wire_message!(
    /// `nash_msgs/msg/Measurement`: the plant gives a player its measured action.
    Measurement: "Measurement" {
        run_id: String, player: u32, step: u64, stage: u8, last: bool, t: f64, action: Vec<f64>,
        neighbours: Vec<u32>, neighbour_actions: Vec<f64>,
        /// The sender's clock when it sent the message (seconds since the UNIX epoch; 0 in lockstep runs).
        stamp: f64,
    }
);
wire_message!(
    /// `nash_msgs/msg/Estimates`: a player's action and consensus estimates, to its neighbours.
    Estimates: "Estimates" { run_id: String, player: u32, step: u64, stage: u8, action: Vec<f64>, estimates: Vec<f64>, stamp: f64 }
);
wire_message!(
    /// `nash_msgs/msg/Control`: a player's control input and observer estimate, to the coordinator.
    Control: "Control" { run_id: String, player: u32, step: u64, stage: u8, u: Vec<f64>, z_hat: Vec<f64>, estimates: Vec<f64>, stamp: f64 }
);
wire_message!(
    /// `nash_msgs/msg/Report`: a player's real-time statistics, to the coordinator.
    Report: "Report" {
        run_id: String, player: u32, ticks: u64, overruns: u64, stale_neighbour_ticks: u64,
        measurement_ages: Vec<u32>, estimates_ages: Vec<u32>, measurement_age_max: f64, estimates_age_max: f64, stamp: f64,
        /// The timer rate [Hz] and staleness limit [s] when the report was sent (both can be set while the player runs).
        rate: f64, staleness: f64,
    }
);

/// The DDS participant a message came from (the 12-byte GUID prefix of its writer): what the
/// protocol pins a player's or the coordinator's identity to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Peer(pub [u8; 12]);

impl Peer {
    /// The participant of the writer of a received sample.
    pub fn of(info: &ros2_client::MessageInfo) -> Peer {
        let mut p = [0u8; 12];
        p.copy_from_slice(&info.publisher_gid().as_bytes()[..12]);
        Peer(p)
    }
}

impl Peer {
    /// The 24 hex digits of [`Peer`]'s `Display`.
    pub fn parse_hex(s: &str) -> Option<Peer> {
        if s.len() != 24 || !s.is_ascii() {
            return None;
        }
        let mut p = [0u8; 12];
        for (k, b) in p.iter_mut().enumerate() {
            *b = u8::from_str_radix(&s[2 * k..2 * k + 2], 16).ok()?;
        }
        Some(Peer(p))
    }
}

impl std::fmt::Display for Peer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for b in self.0 {
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// `rosgraph_msgs/msg/Clock`: simulated time on `/clock`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Clock {
    pub clock: Time,
}

impl Clock {
    pub fn from_seconds(t: f64) -> Clock {
        Clock { clock: Time::from_seconds(t) }
    }
    pub fn type_name() -> MessageTypeName {
        MessageTypeName::new("rosgraph_msgs", "Clock")
    }
}

/// Run phases carried by [`RunStatus::phase`].
pub mod phase {
    pub const WAITING: &str = "waiting";
    pub const RUNNING: &str = "running";
    pub const DONE: &str = "done";
    pub const FAILED: &str = "failed";
}

/// The default namespace of a run.
pub const DEFAULT_NAMESPACE: &str = "/nash";

/// Topic and node names of a run under a namespace.
#[derive(Debug, Clone, PartialEq)]
pub struct Names {
    pub namespace: String,
}

impl Names {
    pub fn new(namespace: &str) -> Result<Names, String> {
        let ns = namespace.trim_end_matches('/');
        let ns = if ns.is_empty() { "/" } else { ns };
        if !ns.starts_with('/') {
            return Err(format!("namespace `{namespace}` must be absolute (start with /)"));
        }
        if ns.len() > 1
            && !ns[1..].split('/').all(|p| {
                !p.is_empty()
                    && p.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                    && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            })
        {
            return Err(format!("namespace `{namespace}` is not a valid ROS 2 namespace (tokens of letters, digits and _, not starting with a digit)"));
        }
        Ok(Names { namespace: ns.to_string() })
    }

    fn player_ns(&self, player: usize) -> String {
        if self.namespace == "/" {
            format!("/player_{player}")
        } else {
            format!("{}/player_{player}", self.namespace)
        }
    }

    /// The node name of player i (1-based): `player_<i>`.
    pub fn player_node(player: usize) -> String {
        format!("player_{player}")
    }

    pub const COORDINATOR_NODE: &'static str = "coordinator";

    pub fn measured_action(&self, player: usize) -> Result<Name, NameError> {
        Name::new(&self.player_ns(player), "measured_action")
    }
    pub fn estimates(&self, player: usize) -> Result<Name, NameError> {
        Name::new(&self.player_ns(player), "estimates")
    }
    pub fn control(&self, player: usize) -> Result<Name, NameError> {
        Name::new(&self.player_ns(player), "control")
    }
    /// Player i's real-time statistics (`--mode realtime`).
    pub fn report(&self, player: usize) -> Result<Name, NameError> {
        Name::new(&self.player_ns(player), "report")
    }
    /// A robot's measured pose for player i (`plant.external`, `geometry_msgs/PoseStamped`):
    /// `~/pose` of the player's node; `--ros-args -r ~/pose:=...` points it at a robot.
    pub fn pose(&self, player: usize) -> Result<Name, NameError> {
        Name::new(&self.player_ns(player), "pose")
    }
    /// A robot's odometry for player i (`plant.external`, `nav_msgs/Odometry`): `~/odom`.
    pub fn odom(&self, player: usize) -> Result<Name, NameError> {
        Name::new(&self.player_ns(player), "odom")
    }
    /// Player i's velocity command to its robot (`plant.external`, `geometry_msgs/Twist`):
    /// `~/cmd_vel`.
    pub fn cmd_vel(&self, player: usize) -> Result<Name, NameError> {
        Name::new(&self.player_ns(player), "cmd_vel")
    }
    pub fn join(&self) -> Result<Name, NameError> {
        Name::new(&self.namespace, "join")
    }
    pub fn status(&self) -> Result<Name, NameError> {
        Name::new(&self.namespace, "status")
    }
    pub fn clock() -> Result<Name, NameError> {
        Name::new("/", "clock")
    }
}

/// The kinds of traffic of a run, each with its QoS (on both ends).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Traffic {
    /// Measurement, Estimates, Control: a few samples per round, thousands per second.
    Round,
    /// RunStatus: a few per second.
    Status,
    /// Join: a few per second per player until the run starts.
    Join,
    /// /clock: every output sample.
    Clock,
    /// A robot's pose or odometry (`plant.external`), read best effort, as ROS 2's sensor-data
    /// profile does: it matches reliable and best-effort publishers alike.
    RobotState,
    /// A player's velocity command to its robot, published reliable (keep last): it matches
    /// rclpy's default subscription (reliable) and best-effort ones.
    RobotCommand,
}

impl Traffic {
    /// Is it sent reliable? A reliable write may wait (up to 100 ms) for a reader's
    /// acknowledgements, which only the participant's event loop can take in.
    pub fn is_reliable(self) -> bool {
        match self {
            Traffic::Round => round_reliability() == RoundReliability::Reliable,
            Traffic::Status | Traffic::Join | Traffic::RobotCommand => true,
            // rclpy's time source (use_sim_time) reads /clock best effort, as simulators offer it.
            Traffic::Clock | Traffic::RobotState => false,
        }
    }
}

/// The QoS of each kind of traffic: volatile, keep last `depth`; reliable except the round
/// traffic under [`RoundReliability::BestEffort`].
pub fn qos(traffic: Traffic) -> QosProfile {
    let depth = match traffic {
        Traffic::Round | Traffic::RobotState | Traffic::RobotCommand => ROUND_DEPTH,
        Traffic::Status | Traffic::Clock => STATUS_DEPTH,
        Traffic::Join => JOIN_DEPTH,
    };
    let q = QosProfile::subscription_default().durability(Durability::Volatile).history(History::KeepLast { depth });
    if traffic.is_reliable() {
        q.reliability_reliable(WhenFull::Wait(std::time::Duration::from_millis(100)))
    } else {
        q.reliability(ros2_client::qos::Reliability::BestEffort)
    }
}

/// The reliability of the round traffic: the protocol retransmits late rounds itself, so DDS's
/// acknowledgements are optional.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoundReliability {
    Reliable,
    BestEffort,
}

/// Best effort unless `NASH_ROUND_QOS=reliable` (a benchmark knob: set it for every process of
/// a run, or a reliable reader will not match a best-effort writer). Measured in `nash_bench
/// distributed` (docs/benchmarks.md): best effort is faster, and a subscriber that stops
/// acknowledging cannot block a best-effort writer.
pub fn round_reliability() -> RoundReliability {
    use std::sync::atomic::Ordering;
    match ROUND_RELIABILITY.load(Ordering::Relaxed) {
        1 => RoundReliability::Reliable,
        2 => RoundReliability::BestEffort,
        _ => {
            let r = match std::env::var("NASH_ROUND_QOS").as_deref() {
                Ok("reliable") => RoundReliability::Reliable,
                _ => RoundReliability::BestEffort,
            };
            set_round_reliability(r);
            r
        }
    }
}

/// Sets the round traffic's reliability for the endpoints this process creates from now on.
pub fn set_round_reliability(r: RoundReliability) {
    let v = match r {
        RoundReliability::Reliable => 1,
        RoundReliability::BestEffort => 2,
    };
    ROUND_RELIABILITY.store(v, std::sync::atomic::Ordering::Relaxed);
}

static ROUND_RELIABILITY: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

impl RoundReliability {
    /// The value of `NASH_ROUND_QOS`.
    pub fn env_value(self) -> &'static str {
        match self {
            RoundReliability::Reliable => "reliable",
            RoundReliability::BestEffort => "best_effort",
        }
    }
}

/// History depths. A round topic carries at most two rounds at a time (a player's estimates for
/// this round and the next), so 4 is ample, and it bounds what a flood of oversized samples on
/// a round topic can make a reader hold.
pub const ROUND_DEPTH: usize = 4;
pub const STATUS_DEPTH: usize = 16;
pub const JOIN_DEPTH: usize = 64;

/// The `ros2msg` schema text of each type, as rosbag2 stores it in MCAP files (`.msg` text,
/// with the definitions of nested types appended after a line of `=`).
pub fn ros2msg_schema(type_name: &str) -> Option<&'static str> {
    Some(match type_name {
        "nash_msgs/msg/Join" => include_str!("../nash_msgs/msg/Join.msg"),
        "nash_msgs/msg/RunStatus" => include_str!("../nash_msgs/msg/RunStatus.msg"),
        "nash_msgs/msg/Measurement" => include_str!("../nash_msgs/msg/Measurement.msg"),
        "nash_msgs/msg/Estimates" => include_str!("../nash_msgs/msg/Estimates.msg"),
        "nash_msgs/msg/Control" => include_str!("../nash_msgs/msg/Control.msg"),
        "nash_msgs/msg/Report" => include_str!("../nash_msgs/msg/Report.msg"),
        "rosgraph_msgs/msg/Clock" => concat!(
            "builtin_interfaces/Time clock\n",
            "================================================================================\n",
            "MSG: builtin_interfaces/Time\n",
            "int32 sec\n",
            "uint32 nanosec\n"
        ),
        _ => return None,
    })
}

/// A message as DDS carries it and rosbag2 stores it in MCAP (`cdr` message encoding):
/// little-endian CDR after the 4-byte encapsulation header (CDR_LE = 0x0001, options 0).
pub fn cdr<M: Serialize>(msg: &M) -> Result<Vec<u8>, String> {
    let body = rustdds::cdr_encoding::to_vec::<M, byteorder::LittleEndian>(msg)
        .map_err(|e| format!("CDR serialisation: {e}"))?;
    let mut v = Vec::with_capacity(body.len() + 4);
    v.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
    v.extend_from_slice(&body);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses a .msg file into (field, ROS type), skipping comments and blank lines.
    fn msg_fields(text: &str) -> Vec<(String, String)> {
        text.lines()
            .map(|l| l.split('#').next().unwrap().trim())
            .filter(|l| !l.is_empty())
            .map(|l| {
                let mut p = l.split_whitespace();
                let ty = p.next().unwrap().to_string();
                let name = p.next().unwrap().to_string();
                (name, ty)
            })
            .collect()
    }

    fn ros_type(rust: &str) -> String {
        let r = rust.replace(' ', "");
        match r.as_str() {
            "String" => "string".into(),
            "u8" => "uint8".into(),
            "u32" => "uint32".into(),
            "u64" => "uint64".into(),
            "i32" => "int32".into(),
            "f64" => "float64".into(),
            "bool" => "bool".into(),
            s if s.starts_with("Vec<") => format!("{}[]", ros_type(&s[4..s.len() - 1])),
            s => panic!("no ROS type for Rust type {s}"),
        }
    }

    fn check(name: &str, fields: &[(&str, &str)]) {
        let path = format!("{}/nash_msgs/msg/{name}.msg", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap();
        let msg = msg_fields(&text);
        let rust: Vec<(String, String)> = fields.iter().map(|(f, t)| (f.to_string(), ros_type(t))).collect();
        assert_eq!(rust, msg, "{path} and the Rust type {name} differ");
        let cmake =
            std::fs::read_to_string(format!("{}/nash_msgs/CMakeLists.txt", env!("CARGO_MANIFEST_DIR"))).unwrap();
        assert!(cmake.contains(&format!("\"msg/{name}.msg\"")), "CMakeLists.txt does not generate {name}");
    }

    #[test]
    fn rust_types_match_msg_files_field_by_field() {
        check(Join::TYPE, Join::FIELDS);
        check(RunStatus::TYPE, RunStatus::FIELDS);
        check(Measurement::TYPE, Measurement::FIELDS);
        check(Estimates::TYPE, Estimates::FIELDS);
        check(Control::TYPE, Control::FIELDS);
        check(Report::TYPE, Report::FIELDS);
        let dir = format!("{}/nash_msgs/msg", env!("CARGO_MANIFEST_DIR"));
        assert_eq!(std::fs::read_dir(dir).unwrap().count(), 6, "every .msg file has a Rust type here");
    }

    /// Every decoder of our messages, fed random, truncated and mutated bytes (a fixed budget of
    /// 20,000 inputs a type, seeded): an error or a value, never a panic, never a huge allocation
    /// (a sequence length of 2³² - 1 in 20 bytes must not allocate gigabytes).
    #[test]
    fn decoders_never_panic_on_hostile_bytes() {
        use rustdds::cdr_encoding::{from_bytes, to_vec};
        type Le = byteorder::LittleEndian;
        let mut seed: u64 = 0x2545_f491_4f6c_dd1d;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let samples: Vec<Vec<u8>> = vec![
            to_vec::<_, Le>(&Join {
                run_id: "r".into(),
                player: 2,
                scenario_hash: "ab".repeat(32),
                node_name: "/nash/player_2".into(),
                observer: "rise".into(),
                gains: vec![50.0, 50.0, 30.0],
                theta: vec![20.0; 5],
            })
            .unwrap(),
            to_vec::<_, Le>(&RunStatus {
                run_id: "r".into(),
                phase: "running".into(),
                missing: vec![1, 2],
                ..Default::default()
            })
            .unwrap(),
            to_vec::<_, Le>(&Measurement {
                run_id: "r".into(),
                player: 1,
                action: vec![1.0; 2],
                neighbours: vec![2, 5],
                neighbour_actions: vec![2.0; 4],
                ..Default::default()
            })
            .unwrap(),
            to_vec::<_, Le>(&Estimates {
                run_id: "r".into(),
                player: 1,
                action: vec![1.0; 2],
                estimates: vec![0.5; 10],
                ..Default::default()
            })
            .unwrap(),
            to_vec::<_, Le>(&Control {
                run_id: "r".into(),
                player: 1,
                u: vec![1.0; 2],
                z_hat: vec![0.0; 2],
                estimates: vec![0.5; 10],
                ..Default::default()
            })
            .unwrap(),
            to_vec::<_, Le>(&Report {
                run_id: "r".into(),
                player: 1,
                measurement_ages: vec![3; 8],
                estimates_ages: vec![1; 8],
                ..Default::default()
            })
            .unwrap(),
        ];
        fn all(bytes: &[u8]) {
            let _ = from_bytes::<Join, Le>(bytes);
            let _ = from_bytes::<RunStatus, Le>(bytes);
            let _ = from_bytes::<Measurement, Le>(bytes);
            let _ = from_bytes::<Estimates, Le>(bytes);
            let _ = from_bytes::<Control, Le>(bytes);
            let _ = from_bytes::<Report, Le>(bytes);
            let _ = from_bytes::<Clock, Le>(bytes);
        }
        for k in 0..20_000u64 {
            let mut b = samples[(k % samples.len() as u64) as usize].clone();
            match next() % 4 {
                0 => b.truncate((next() % (b.len() as u64 + 1)) as usize),
                1 => {
                    for _ in 0..1 + next() % 4 {
                        let i = (next() % b.len() as u64) as usize;
                        b[i] = next() as u8;
                    }
                }
                2 => {
                    // A huge length where a sequence or string length is.
                    let i = (next() % (b.len() as u64 / 4)) as usize * 4;
                    b[i..i + 4].copy_from_slice(&[0xff, 0xff, 0xff, 0x7f - (next() % 16) as u8]);
                }
                _ => b = (0..next() % 200).map(|_| next() as u8).collect(),
            }
            all(&b);
        }
    }

    #[test]
    fn names_and_clock() {
        let n = Names::new("/nash").unwrap();
        assert_eq!(n.namespace, "/nash");
        assert!(Names::new("nash").is_err());
        assert!(Names::new("/1bad").is_err());
        assert_eq!(Names::new("/a/b/").unwrap().namespace, "/a/b");
        assert_eq!(Clock::from_seconds(1.25), Clock { clock: Time { sec: 1, nanosec: 250_000_000 } });
    }
}
