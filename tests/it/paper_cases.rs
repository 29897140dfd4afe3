//! The paper's eight numerical cases (Section VI), in process: each ends near x*, the PI bound
//! shrinks as σ grows (Theorem 1), and the gradient baseline does worse than both observers.

use nash_agent::scenario::Scenario;
use nash_tests::{load, run, scenario_text, with_field};

const RISE: [&str; 4] = ["example1_rise", "example1_rise_loss", "example2_rise", "example2_rise_loss"];
const PI: [&str; 4] = ["example1_pi", "example1_pi_loss", "example2_pi", "example2_pi_loss"];

#[test]
fn rise_cases_converge_within_1e_3() {
    for name in RISE {
        let s = run(&load(name));
        assert!(s.ne_error_final < 1e-3, "{name}: ||x(T) - x*|| = {}", s.ne_error_final);
        assert!(s.ne_error_max_last_period.unwrap() < 1e-3, "{name}: {:?}", s.ne_error_max_last_period);
    }
}

#[test]
fn pi_cases_end_in_a_small_neighbourhood() {
    for name in PI {
        let s = run(&load(name));
        let band = s.ne_error_max_last_period.unwrap();
        assert!(band < 0.1, "{name}: max ||x - x*|| over the last period = {band}");
    }
}

fn pi_band(name: &str, sigma: f64) -> f64 {
    let yaml = with_field(&scenario_text(name), "sigma", &sigma.to_string());
    let s = Scenario::from_yaml(&yaml, name).unwrap();
    run(&s).ne_error_max_last_period.unwrap()
}

#[test]
fn pi_bound_shrinks_as_sigma_grows() {
    for name in ["example1_pi", "example2_pi_loss"] {
        let low = pi_band(name, 100.0);
        let high = pi_band(name, 400.0);
        assert!(high < 0.6 * low, "{name}: band {low} at σ = 100, {high} at σ = 400");
    }
}

fn gradient_version(name: &str) -> Scenario {
    let text = scenario_text(name);
    let mut out = String::new();
    let mut skip = false;
    for line in text.lines() {
        if line.starts_with("strategy:") {
            out.push_str("strategy:\n  observer: gradient\n  theta: 20\n");
            skip = true;
            continue;
        }
        if skip && line.starts_with("  ") {
            continue;
        }
        skip = false;
        out.push_str(line);
        out.push('\n');
    }
    Scenario::from_yaml(&out, name).unwrap()
}

#[test]
fn gradient_baseline_does_not_reach_observer_accuracy() {
    for (pi, rise) in [("example1_pi", "example1_rise"), ("example2_pi_loss", "example2_rise_loss")] {
        let with_pi = run(&load(pi)).ne_error_max_last_period.unwrap();
        let without = run(&gradient_version(pi)).ne_error_max_last_period.unwrap();
        assert!(without > 3.0 * with_pi, "{pi}: gradient {without} vs PI {with_pi}");
        let with_rise = run(&load(rise)).ne_error_max_last_period.unwrap();
        let without = run(&gradient_version(rise)).ne_error_max_last_period.unwrap();
        assert!(without > 100.0 * with_rise, "{rise}: gradient {without} vs RISE {with_rise}");
    }
}

#[test]
fn euler_needs_a_smaller_step_for_rise() {
    // READING.md: the RISE residual is set by the step; Euler at 0.1 ms is about RK4 at 1 ms.
    let text = scenario_text("example1_rise");
    let euler = with_field(&with_field(&text, "method", "euler"), "dt", "0.0001");
    let s = Scenario::from_yaml(&euler, "euler").unwrap();
    let e = run(&s).ne_error_max_last_period.unwrap();
    assert!(e < 1e-3, "Euler at 0.1 ms: {e}");
}

#[test]
fn literal_self_estimate_is_an_option_and_still_converges_without_loss() {
    let text = scenario_text("example1_rise") + "self_estimate: literal\n";
    let s = Scenario::from_yaml(&text, "literal").unwrap();
    let sum = run(&s);
    assert_eq!(sum.self_estimate, "literal");
    assert!(sum.ne_error_final < 1e-2, "{}", sum.ne_error_final);
}

/// The keys of an in-process run's `summary.json`, as docs/outputs.md lists them, in its
/// order.
const DOCUMENTED_KEYS: &str = "scenario, strategy, players, dim, integrator, dt, horizon, steps, steps_completed, \
    nash_equilibrium, final_action, ne_error_final, ne_error_max_last_10pct, ne_error_max_last_period, \
    time_to_0_05, time_to_0_01, observer_error_final, observer_error_max_last_10pct, \
    consensus_error_final, wall_seconds, steps_per_second, failure";

#[test]
fn summary_has_the_documented_keys() {
    let s = run(&load("example1_pi"));
    let v = serde_json::to_value(&s).unwrap();
    for key in DOCUMENTED_KEYS.split(", ") {
        assert!(v.get(key).is_some(), "summary lacks `{key}`");
    }
    assert_eq!(v["steps"], 20000);
    assert!(v["time_to_0_05"].as_f64().unwrap() > 0.0);
}
