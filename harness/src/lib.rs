//! How the integration tests and `nash_bench` start the processes of a run, and end them: where
//! the built binaries are, the command lines of a coordinator and its players (DDS on loopback,
//! a domain id of the caller's), shorter versions of a scenario, network namespaces of their own
//! with faults on their loopback, waiting with a time limit, and a counting allocator. Only what
//! both use: what a test asserts and what a benchmark measures stay with them.
//!
//! Architecture invariant: nothing here panics on a failure of the machine (a binary not built, a
//! file not written); it returns the error, which a test unwraps and `nash_bench` reports.

pub mod allocations;
pub mod namespace;
pub mod processes;
pub mod scenario;

pub use processes::{agent, binary, coordinator, in_process, wait_child, wait_for};
pub use scenario::{with_field, Shortened};
