//! What needs a whole run below it: the lockstep reference of a real-time run, run in process
//! or read back from an earlier run's outputs.

pub mod reference;
