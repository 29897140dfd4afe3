//! The in-process step loop allocates nothing once it runs: a counting allocator (this test
//! binary's global allocator) counts every allocation between the loop's first and last progress
//! call (one per simulated second), for every shipped case and a generated game of each graph
//! kind. `nash_bench in-process` prints the same count per step.

use nash_agent::scenario::Scenario;
use nash_agent::Game;
use nash_coordinator::sim::in_process;
use nash_harness::allocations::{allocations, CountingAllocator};
use nash_tests::Shortened;

/// Counts per thread (the tests run in parallel threads).
#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Allocations made by the loop of an in-process run of `s` between its first and last
/// progress call, and the number of those calls.
fn allocations_in_loop(s: &Scenario) -> (u64, usize) {
    let ne = Game { players: s.players, dim: s.dim, costs: &s.costs }.solve_nash(&s.initial_action).unwrap();
    let mut marks: Vec<u64> = Vec::with_capacity(64);
    let done = in_process::run(s, ne.x.clone(), |_, _| {
        if marks.len() < marks.capacity() {
            marks.push(allocations());
        }
    });
    assert!(done.failure.is_none(), "{}: {:?}", s.name, done.failure);
    assert!(marks.len() >= 3, "{}: the run must last at least 2 s for the count to mean anything", s.name);
    (marks[marks.len() - 1] - marks[0], marks.len())
}

#[test]
fn the_step_loop_of_every_shipped_case_allocates_nothing() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/scenarios");
    let mut cases: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        // Robot scenarios (plant.external) run on robots, not in process.
        .filter(|p| Scenario::load(p).unwrap().plant.external.is_none())
        .collect();
    cases.sort();
    assert_eq!(cases.len(), 8, "the paper's eight cases");
    for p in cases {
        // The loss cases' outage (0.01 < t < 2) stays inside the counted window.
        let s = Shortened::of(&p, 3.0).scenario();
        let (allocations, seconds) = allocations_in_loop(&s);
        assert_eq!(
            allocations,
            0,
            "{}: {allocations} allocations in {} simulated seconds of the step loop",
            s.name,
            seconds - 1
        );
    }
}

#[test]
fn the_step_loop_of_generated_games_allocates_nothing() {
    for n in [3, 12] {
        let s = Scenario::from_yaml(&nash_coordinator::sim::generated::ring_game(n, 3.0), &format!("ring{n}")).unwrap();
        let (allocations, _) = allocations_in_loop(&s);
        assert_eq!(allocations, 0, "{}: {allocations} allocations in the step loop", s.name);
    }
}
