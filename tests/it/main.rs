//! The integration tests, one binary (each test binary would otherwise link the whole stack
//! again): one module per subject. Run one subject with `cargo test --release -p nash-tests
//! --test it distributed::`, one test with its full name (`distributed::ctrl_c_on_a_player_ends_the_run`).
//! The helpers they share are the library `nash_tests` (`tests/support.rs`).
//!
//! `tests/allocation.rs` is a binary of its own: it installs a counting global allocator, and a
//! binary has one allocator for all its tests.

mod bad_scenarios;
mod distributed;
mod equilibrium;
mod generated;
mod loss;
mod middleware;
mod multihost;
mod net;
mod paper_cases;
mod pause;
mod protocol_sim;
mod realtime;
mod realtime_sim;
mod ros_args;
mod scale;
mod security;
mod tools;
