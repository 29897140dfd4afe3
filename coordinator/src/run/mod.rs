//! What needs a whole run below it: the summary of a distributed run, assembled from what the
//! machine that ran it hands back, and the lockstep reference of a real-time run, run in process
//! or read back from an earlier run's outputs.

pub mod reference;
pub mod summarise;
