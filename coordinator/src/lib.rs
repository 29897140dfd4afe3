//! The coordinator's side of distributed robust Nash equilibrium seeking, in layers, each using
//! only those above it in this list:
//!
//! - [`record`]: the run's records as it goes (samples, the error at every step, `trajectory.csv`).
//! - [`summary`]: `summary.json`, typed: what the records sum up to, and the parts each kind of run
//!   adds.
//! - [`sim`]: the simulation without messages: the plant (eq15, with the unmodeled terms and
//!   disturbances the players never see), the lockstep rounds, the in-process run, generated games.
//! - [`proto`]: the coordinator's two protocol machines of a distributed run (lockstep, real time),
//!   with no I/O and no clock.
//! - [`run`]: what needs the whole run below it: a distributed run's summary, assembled from what
//!   its machine hands back, and the lockstep reference of a real-time run.
//! - [`output`]: figures, parameter sweeps and the paper report.
//!
//! The `nash_coordinator` binary (`src/bin/nash_coordinator/`) wraps this in a ROS 2 node, or runs
//! everything in process.

#[cfg(test)]
mod fixtures;
pub mod output;
pub mod proto;
pub mod record;
pub mod run;
pub mod sim;
pub mod summary;

pub use record::Recorder;
pub use sim::plant::Plant;
pub use sim::rounds::{Lockstep, Round, RunError};
pub use summary::Summary;
