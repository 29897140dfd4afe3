//! The coordinator's protocol machines of a distributed run, in the manner of `quinn-proto`:
//! messages and ticks in, each with the time it happens at; messages to publish, the next
//! deadline and, at the end, the run out. [`lockstep`]: every integrator stage a round that waits
//! for every player; [`realtime`]: the plant on the wall clock, waiting for nobody.
//!
//! Architecture invariant: no I/O, no clock and no async runtime here; the ROS 2 node shells of
//! the `nash_coordinator` binary only move messages between DDS and these machines.

pub mod lockstep;
pub mod realtime;
