//! The unit tests' fixtures (test code only): the paper's Example 1 (RISE) as a named scenario,
//! shortened, with its x*. A leaf: it uses nothing of this crate.

use nash_agent::{NashEquilibrium, Scenario};

/// Example 1 (RISE) with the horizon `horizon` [s].
pub fn example1_rise(horizon: f64) -> Scenario {
    let text = include_str!("../../launch_scripts/scenarios/example1_rise.yaml")
        .replace("  horizon: 20", &format!("  horizon: {horizon}"));
    Scenario::from_yaml(&text, "example1_rise (test)").unwrap()
}

/// The Nash equilibrium of `s`.
pub fn nash(s: &Scenario) -> NashEquilibrium {
    nash_agent::Game { players: s.players, dim: s.dim, costs: &s.costs }.solve_nash(&s.initial_action).unwrap()
}
