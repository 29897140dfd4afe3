//! The Nash equilibrium of the game (`nash_agent::game`) on the paper's examples as fixtures:
//! x* of Example 1 and Example 2 (against the values the paper prints), the exact Jacobian of the
//! pseudo-gradient, and a game that is not monotone (Assumption 2 fails), reported as such.
use nash_agent::scenario::Scenario;
use nash_agent::{Game, NashEquilibrium};

fn solve(yaml: &str) -> NashEquilibrium {
    let s = Scenario::from_yaml(yaml, "fixture").unwrap();
    Game { players: s.players, dim: s.dim, costs: &s.costs }.solve_nash(&s.initial_action).unwrap()
}

#[test]
fn example1_equilibrium_is_minus_one_half() {
    let ne = solve(include_str!("../../launch_scripts/scenarios/example1_rise.yaml"));
    for v in &ne.x {
        assert!((v + 0.5).abs() < 1e-12, "{:?}", ne.x);
    }
    assert!(ne.strongly_monotone && ne.monotonicity > 0.0);
}

#[test]
fn example2_equilibrium_matches_the_paper_to_4_digits() {
    let ne = solve(include_str!("../../launch_scripts/scenarios/example2_pi.yaml"));
    let paper = [-1.2304, -0.5, -0.5, -0.5, -0.5, -0.5, -0.5203, -0.5, -0.6217, -0.5];
    for (got, want) in ne.x.iter().zip(paper) {
        assert!((got - want).abs() < 0.5e-4, "{:?} vs paper {:?}", ne.x, paper);
    }
    assert!(ne.strongly_monotone);
}

#[test]
fn jacobian_is_exact_for_example2() {
    let s = Scenario::from_yaml(include_str!("../../launch_scripts/scenarios/example2_pi.yaml"), "fixture").unwrap();
    let g = Game { players: s.players, dim: s.dim, costs: &s.costs };
    let x = [0.3, -0.2, 0.1, 0.4, -0.7, 0.2, 0.0, 0.5, -0.1, 0.9];
    let j = g.pseudo_jacobian(&x);
    // Row of ∂f_1/∂x11 = 2 x11 + 1 + 10 e^{x11} + 2 (x11 - x21), by hand.
    assert!((j[(0, 0)] - (4.0 + 10.0 * 0.3f64.exp())).abs() < 1e-12);
    assert_eq!(j[(0, 2)], -2.0);
    assert_eq!(j[(0, 1)], 0.0);
    // Player 4: 2·4·x4 + 4 + 2(x4 - x2) + 2(x4 - x5) per coordinate.
    assert_eq!(j[(6, 6)], 12.0);
    assert_eq!(j[(6, 2)], -2.0);
    assert_eq!(j[(6, 8)], -2.0);
}

#[test]
fn a_game_that_is_not_monotone_is_reported() {
    // f_1 = x1^2 - 3 x1 x2, f_2 = x2^2 - 3 x1 x2: Υ = (2x1 - 3x2, 2x2 - 3x1), symmetric part
    // has eigenvalues 2 ± 3, so it is not monotone; the root x = 0 is still found.
    let yaml = r#"
players: 2
dim: 1
initial_action: [1, 2]
costs:
  - formula: "x1^2 - 3*x1*x2"
  - formula: "x2^2 - 3*x1*x2"
graph: {edges: [[1, 2]]}
strategy: {observer: gradient, theta: 1}
integration: {method: euler, dt: 0.01, horizon: 1}
"#;
    let ne = solve(yaml);
    assert!(ne.x.iter().all(|v| v.abs() < 1e-9));
    assert!(!ne.strongly_monotone);
    assert!((ne.monotonicity + 1.0).abs() < 1e-9);
}
