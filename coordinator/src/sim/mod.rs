//! The simulation, without messages: the plant the players act on, the lockstep rounds that
//! advance it one integrator stage at a time, the in-process run (every player in this process,
//! bit-equal to a distributed lockstep run), the generated games that scale it up, and the
//! robots' measured state when they are the plant.
//!
//! Architecture invariant: nothing here sends or receives a message, or reads a clock except to
//! time a whole in-process run; the protocol machines ([`crate::proto`]) drive [`rounds`] from
//! the messages.

pub mod generated;
pub mod in_process;
pub mod plant;
pub mod robots;
pub mod rounds;
