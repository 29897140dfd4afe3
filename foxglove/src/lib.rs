//! A live view of a run in Foxglove. The bridge (`nash_foxglove`) is an ordinary participant
//! of the run: best-effort readers of the run's topics, never on its critical path. Each DDS
//! topic becomes one Foxglove channel (the ROS name, schema `ros2msg`, message encoding `cdr`:
//! the bytes rosbag2 stores in MCAP), sent at most `--rate` times a second, the latest sample.
//!
//! This library is the pure part: the rate limit ([`limiter`]), what is watched ([`topics`])
//! and which channels need a reader ([`demand`]). The binary is the shell: DDS readers in, the SDK's WebSocket server out.

pub mod demand;
pub mod limiter;
pub mod topics;

pub use limiter::Limiter;
