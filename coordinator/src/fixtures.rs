//! The unit tests' fixtures (test code only): the paper's Example 1 (RISE) as a named scenario,
//! shortened, with its x*, and a real-time machine with every player joined.

use nash_agent::{NashEquilibrium, Scenario};
use nash_msgs::{Join, Peer};

use crate::proto::{realtime, Machine};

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

/// A real-time machine of run `r` with every player of `s` joined at t = 0 (player p from
/// participant `[p; 12]`), none sending control yet.
pub fn realtime_started(s: &Scenario, x_star: Vec<f64>, cfg: realtime::Config) -> realtime::Coordinator {
    let mut m = realtime::Coordinator::new(s, x_star, cfg, 0.0);
    for p in 1..=s.players {
        let j = Join {
            run_id: "r".into(),
            player: p as u32,
            scenario_hash: s.hash.clone(),
            node_name: format!("/nash/player_{p}"),
        };
        m.handle_join(0.0, Peer([p as u8; 12]), j);
    }
    m
}
