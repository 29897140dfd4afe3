//! The coordinator's side of distributed robust Nash equilibrium seeking: the plant (eq15, with
//! the unmodeled terms and disturbances the players never see), the lockstep round machine, the
//! protocol machine of a distributed run (no I/O), the in-process simulator, the run's bookkeeping
//! (summary, trajectory), the lockstep reference of a real-time run, and the figures. The
//! `nash_coordinator` binary wraps this in a ROS 2 node, or runs everything in process.

pub mod generated;
pub mod in_process;
pub mod lockstep;
pub mod plant;
pub mod plot;
pub mod protocol;
pub mod realtime;
pub mod realtime_plot;
pub mod record;
pub mod reference;
pub mod report;
pub mod sweep;

pub use lockstep::{Lockstep, Round, RunError};
pub use plant::Plant;
pub use record::{Recorder, Summary};
