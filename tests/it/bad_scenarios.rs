//! Every kind of bad scenario gets the error meant for it, naming the field and the problem;
//! the binary exits non-zero with the file's name and never panics.

use std::process::Command;

use nash_agent::scenario::{Scenario, ScenarioError};
use nash_tests::{binary, machine_shared, scenario_text, with_field};

fn base() -> String {
    scenario_text("example1_rise")
}

/// Loads `yaml` and returns (field, message) of the validation error.
fn invalid(yaml: &str) -> (String, String) {
    match Scenario::from_yaml(yaml, "bad.yaml") {
        Err(ScenarioError::Invalid { file, field, message }) => {
            assert_eq!(file, "bad.yaml");
            (field, message)
        }
        Err(other) => panic!("expected a field error, got: {other}"),
        Ok(_) => panic!("a bad scenario was accepted"),
    }
}

fn assert_invalid(yaml: &str, field: &str, words: &str) {
    let (f, m) = invalid(yaml);
    assert_eq!(f, field, "message: {m}");
    assert!(m.contains(words), "`{m}` should say `{words}`");
}

#[test]
fn formula_that_does_not_parse() {
    let y = base().replace("\"x21\", \"x22\"", "\"x21 +\", \"x22\"");
    assert_invalid(&y, "plant.unmodeled[0]", "formula `x21 +`");
    let y = base().replacen(
        "connectivity: {r_ii: 1, r_i: [1, 1], b_i: 1, coupling: [{player: 2, c: 1}]}",
        "formula: \"x11^2 + (x12\"",
        1,
    );
    assert_invalid(&y, "costs[0].formula", "expected `)`");
}

#[test]
fn formula_with_unknown_variable_or_function() {
    let y = base().replacen(
        "connectivity: {r_ii: 1, r_i: [1, 1], b_i: 1, coupling: [{player: 2, c: 1}]}",
        "formula: \"x11^2 + x61\"",
        1,
    );
    assert_invalid(&y, "costs[0].formula", "unknown variable `x61`");
    let y = base().replacen(
        "connectivity: {r_ii: 1, r_i: [1, 1], b_i: 1, coupling: [{player: 2, c: 1}]}",
        "formula: \"x11^2 + t\"",
        1,
    );
    assert_invalid(&y, "costs[0].formula", "a cost may not use t");
    let y = base().replace("\"sin(t)\", \"sin(t)\"", "\"sinh(t)\", \"sin(t)\"");
    assert_invalid(&y, "plant.disturbance[0]", "unknown function `sinh`");
}

#[test]
fn cost_that_is_not_smooth() {
    let y = base().replacen(
        "connectivity: {r_ii: 1, r_i: [1, 1], b_i: 1, coupling: [{player: 2, c: 1}]}",
        "formula: \"abs(x11) + x12^2\"",
        1,
    );
    assert_invalid(&y, "costs[0].formula", "Assumption 1");
}

#[test]
fn graph_that_is_not_connected() {
    let y = base().replace("edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]", "edges: [[1, 2], [2, 3], [4, 5]]");
    assert_invalid(&y, "graph.edges", "not connected (Assumption 3)");
}

#[test]
fn player_index_out_of_range() {
    let y = base().replace("[5, 1]]", "[5, 6]]");
    assert_invalid(&y, "graph.edges[4]", "player 6 is out of range");
    let y = base().replace(
        "coupling: [{player: 2, c: 1}, {player: 5, c: 1}]",
        "coupling: [{player: 2, c: 1}, {player: 0, c: 1}]",
    );
    assert_invalid(&y, "costs[3].connectivity.coupling[1].player", "player 0 is out of range");
    let y = base()
        .replace("integration:", "communication:\n  outages:\n    - {from: 1, to: 2, links: [[1, 9]]}\nintegration:");
    assert_invalid(&y, "communication.outages[0].links[0]", "player 9 is out of range");
}

#[test]
fn missing_or_non_positive_gain() {
    let y = base().replace("  beta: 30\n", "");
    assert_invalid(&y, "strategy.beta", "missing");
    let y = with_field(&base(), "ks", "0");
    assert_invalid(&y, "strategy.ks", "positive");
    let y = with_field(&base(), "c", "[50, 50, -1, 50, 50]");
    assert_invalid(&y, "strategy.c[2]", "positive");
    let y = with_field(&base(), "c", "[50, 50]");
    assert_invalid(&y, "strategy.c", "one per player");
    let y = with_field(&base(), "theta", "-20");
    assert_invalid(&y, "strategy.theta", "positive");
    let y = base().replace("  beta: 30\n", "  beta: 30\n  sigma: 200\n");
    assert_invalid(&y, "strategy.sigma", "not a gain of the `rise` observer");
}

#[test]
fn non_positive_step_and_bad_horizon() {
    assert_invalid(&with_field(&base(), "dt", "0"), "integration.dt", "positive");
    assert_invalid(&with_field(&base(), "dt", "-0.001"), "integration.dt", "positive");
    assert_invalid(&with_field(&base(), "horizon", "20.0005"), "integration.horizon", "whole number of steps");
    assert_invalid(&with_field(&base(), "output_every", "0.0015"), "integration.output_every", "whole number of steps");
}

#[test]
fn vectors_of_the_wrong_length() {
    let y = base().replace("initial_action: [-10, 2, -3, -8, -5, 6, 0, -8, -1, 10]", "initial_action: [-10, 2, -3]");
    assert_invalid(&y, "initial_action", "expected players × dim");
    let y = base().replace("\"x21\", \"x22\", ", "");
    assert_invalid(&y, "plant.unmodeled", "has 8 formulas, expected one per coordinate (10");
    let y = base().replace("r_i: [1, 1]", "r_i: [1]");
    assert_invalid(&y, "costs[0].connectivity.r_i", "expected dim = 2");
    let y = base().replace("players: 5", "players: 4");
    assert_invalid(&y, "initial_action", "expected players × dim");
}

#[test]
fn unknown_field_and_bad_yaml_name_the_place() {
    let y = base().replace("  ks: 50", "  kss: 50");
    match Scenario::from_yaml(&y, "bad.yaml") {
        Err(ScenarioError::Syntax { file, message }) => {
            assert_eq!(file, "bad.yaml");
            assert!(message.contains("unknown field `kss`") && message.contains("line"), "{message}");
        }
        other => panic!("expected a syntax error, got {other:?}"),
    }
    assert!(matches!(Scenario::from_yaml("players: [", "bad.yaml"), Err(ScenarioError::Syntax { .. })));
    assert!(matches!(Scenario::from_yaml("", "bad.yaml"), Err(ScenarioError::Syntax { .. })));
}

/// The YAML crate's messages, word for word: the field path, line and column. A change of YAML
/// crate (docs/scenarios.md, "Loading and its limits") must keep them.
#[test]
fn yaml_errors_keep_their_exact_text() {
    let cases = [
        (
            "  ks: 50",
            "  kss: 50",
            "strategy: unknown field `kss`, expected one of `observer`, `theta`, `theta_bar`, `sigma`, `k1`, `k2`, \
             `ks`, `c`, `beta` at line 21 column 3",
        ),
        ("players: 5", "players: five", "players: invalid type: string \"five\", expected i64 at line 4 column 10"),
        (
            "r_i: [1, 1]",
            "r_i: [1, x]",
            "costs[0].connectivity.r_i[1]: invalid type: string \"x\", expected f64 at line 8 column 38",
        ),
        (
            "{player: 3, c: 1}",
            "{player: 3, c: 1, d: 2}",
            "costs[1].connectivity.coupling[0]: unknown field `d`, expected `player` or `c` at line 9 column 79",
        ),
        (
            "  method: rk4",
            " method: rk4",
            "integration.method: unknown variant `rk4 dt`, expected `euler` or `rk4` at line 25 column 10",
        ),
        (
            "[[1, 2], [2, 3]",
            "[[1, 2] [2, 3]",
            "did not find expected ',' or ']' at line 14 column 18, while parsing a flow sequence at line 14 column 10",
        ),
    ];
    for (from, to, message) in cases {
        let y = base().replacen(from, to, 1);
        let e = Scenario::from_yaml(&y, "bad.yaml").expect_err("a bad scenario was accepted");
        assert_eq!(e.to_string(), format!("bad.yaml: not a valid scenario: {message}"));
    }
}

#[test]
fn binary_refuses_a_bad_file_with_its_name_and_no_panic() {
    let _machine = machine_shared();
    let dir = std::env::temp_dir().join(format!("nash-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("disconnected.yaml");
    std::fs::write(
        &file,
        base().replace("edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]", "edges: [[1, 2], [3, 4], [4, 5]]"),
    )
    .unwrap();
    for args in [
        vec!["--scenario", file.to_str().unwrap(), "--in-process", "--out", dir.join("o").to_str().unwrap()],
        vec!["--scenario", "/nonexistent/x.yaml", "--in-process"],
    ] {
        let out = Command::new(binary("nash_coordinator")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "stderr: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.contains(args[1]), "the error names the file: {err}");
    }
    let out = Command::new(binary("nash_coordinator"))
        .args(["--scenario", file.to_str().unwrap(), "--in-process"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("graph.edges"));
    std::fs::remove_dir_all(&dir).ok();
}

/// No input makes loading panic: thousands of deterministic random mutations of a valid file
/// (bytes replaced, deleted, duplicated, lines swapped) either load or give an error.
#[test]
fn mutated_files_never_panic() {
    let base = base().into_bytes();
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let alphabet = b" -+*/^()[]{}:,.0123456789exty_\n#\"'!&|";
    let mut errors = 0;
    for _ in 0..3000 {
        let mut b = base.clone();
        for _ in 0..1 + next() % 4 {
            let at = (next() as usize) % b.len();
            match next() % 4 {
                0 => b[at] = alphabet[(next() as usize) % alphabet.len()],
                1 => {
                    b.remove(at);
                }
                2 => {
                    let len = (next() as usize % 20).min(b.len() - at);
                    let piece = b[at..at + len].to_vec();
                    b.splice(at..at, piece);
                }
                _ => b.insert(at, alphabet[(next() as usize) % alphabet.len()]),
            }
        }
        let text = String::from_utf8_lossy(&b).into_owned();
        let r = std::panic::catch_unwind(|| Scenario::from_yaml(&text, "mutated.yaml"));
        match r {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => {
                errors += 1;
                assert!(e.to_string().starts_with("mutated.yaml: "), "{e}");
            }
            Err(_) => panic!("loading panicked on:\n{text}"),
        }
    }
    assert!(errors > 1000, "the mutations should mostly be refused ({errors} errors)");
}

#[test]
fn random_formulas_never_panic() {
    let mut seed: u64 = 12345;
    let mut next = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        seed >> 33
    };
    let pieces = [
        "x11", "x52", "t", "sin(", "exp(", "ln(", "sqrt(", "abs(", ")", "(", "+", "-", "*", "/", "^", "2", "0",
        "1e308", "1e-308", ".5", "pi", "e", "x", "_", " ",
    ];
    for _ in 0..5000 {
        let f: String = (0..1 + next() % 12).map(|_| pieces[(next() % pieces.len() as u64) as usize]).collect();
        let yaml = base().replace("\"x21\", \"x22\"", &format!("\"{f}\", \"x22\"")).replacen(
            "connectivity: {r_ii: 1, r_i: [1, 1], b_i: 1, coupling: [{player: 2, c: 1}]}",
            &format!("formula: \"x11^2 + {f}\""),
            1,
        );
        let r = std::panic::catch_unwind(|| Scenario::from_yaml(&yaml, "f.yaml"));
        assert!(r.is_ok(), "panicked on formula `{f}`");
    }
}

// ---- Inputs that pass the old validation but would exhaust the machine (issue 8, §5).

#[test]
fn deeply_nested_yaml_is_refused_before_parsing() {
    for text in [
        format!("name: deep\nplayers: 2\ndim: 1\ninitial_action: {}{}\n", "[".repeat(100_000), "]".repeat(100_000)),
        format!("a:\n{}", (0..1000).map(|i| format!("{}- \n", " ".repeat(2 * i))).collect::<String>()),
        format!("a: {}1{}\n", "{b: ".repeat(200), "}".repeat(200)),
    ] {
        let start = std::time::Instant::now();
        match Scenario::from_yaml(&text, "deep.yaml") {
            Err(ScenarioError::Syntax { message, .. }) => {
                assert!(message.contains("nested") && message.contains("at most 64"), "{message}")
            }
            other => panic!("expected the nesting to be refused, got {:?}", other.err()),
        }
        assert!(start.elapsed() < std::time::Duration::from_secs(1), "took {:?}", start.elapsed());
    }
    let big = format!("name: big\n# {}\n", "x".repeat(5 * 1024 * 1024));
    assert!(
        matches!(Scenario::from_yaml(&big, "big.yaml"), Err(ScenarioError::Syntax { message, .. }) if message.contains("at most"))
    );
}

#[test]
fn a_run_that_would_not_fit_in_memory_is_refused_naming_the_field() {
    assert_invalid(&with_field(&base(), "horizon", "1e7"), "integration.horizon", "more than the 2.0 GB a run may use");
    let y = base().replace("players: 5", "players: 200").replace("dim: 2", "dim: 100");
    assert_invalid(&y, "players", "equilibrium Jacobian");
}

#[test]
fn a_cost_whose_derivatives_explode_is_refused() {
    let product = vec!["x11"; 600].join("*");
    let y = base().replacen(
        "connectivity: {r_ii: 1, r_i: [1, 1], b_i: 1, coupling: [{player: 2, c: 1}]}",
        &format!("formula: \"{product}\""),
        1,
    );
    let start = std::time::Instant::now();
    assert_invalid(&y, "costs[0].formula", "derivatives grow beyond");
    assert!(start.elapsed() < std::time::Duration::from_secs(10), "took {:?}", start.elapsed());
}

#[test]
fn a_diverging_run_fails_and_says_where_in_process() {
    let _machine = machine_shared();
    let dir = std::env::temp_dir().join(format!("nash-diverge-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let y = with_field(
        &with_field(
            &with_field(&with_field(&scenario_text("example1_pi"), "method", "euler"), "dt", "0.1"),
            "sigma",
            "1000",
        ),
        "output_every",
        "0.1",
    );
    let file = dir.join("diverge.yaml");
    std::fs::write(&file, y).unwrap();
    let out = dir.join("out");
    let o = Command::new(binary("nash_coordinator"))
        .args([
            "--scenario",
            file.to_str().unwrap(),
            "--in-process",
            "--no-plots",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("diverged"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["failure"].as_str().unwrap().contains("diverged at step"), "{summary}");
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(!csv.contains("inf") && !csv.contains("NaN"), "the trajectory holds only what was finite");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_output_directory_and_player_number_fail_before_the_run() {
    let _machine = machine_shared();
    let dir = std::env::temp_dir().join(format!("nash-badout-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("a_file");
    std::fs::write(&file, "x").unwrap();
    let start = std::time::Instant::now();
    let o = Command::new(binary("nash_coordinator"))
        .args(["--scenario", "example1_rise", "--in-process", "--out", file.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("is not a directory"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        start.elapsed() < std::time::Duration::from_secs(2),
        "checked before the run, not after: {:?}",
        start.elapsed()
    );
    for p in ["0", "6"] {
        let o =
            Command::new(binary("nash_agent")).args(["--scenario", "example1_rise", "--player", p]).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "--player {p}: a bad command line");
        assert!(String::from_utf8_lossy(&o.stderr).contains("out of range"));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn robots_as_the_plant_are_validated() {
    let robots = scenario_text("example1_rise_mujoco");
    assert!(Scenario::from_yaml(&robots, "ok.yaml").is_ok());
    let y = robots.replace("action: [x, y]", "action: [x, x]");
    assert_invalid(&y, "plant.external.action", "axis X is given twice");
    let y = robots.replace("action: [x, y]", "action: [x]");
    assert_invalid(&y, "plant.external.action", "has 1 axes, expected one per coordinate");
    let y = robots.replace("pose_timeout: 0.5", "pose_timeout: -1");
    assert_invalid(&y, "plant.external.pose_timeout", "must be a positive number");
    let y = robots.replace("max_speed: 20", "max_speed: .nan");
    assert_invalid(&y, "plant.external.max_speed", "must be a positive number");
    // Formulas of a simulated plant mean nothing with robots.
    let y = robots.replace(
        "  external:\n",
        "  disturbance: [\"sin(t)\", \"0\", \"0\", \"0\", \"0\", \"0\", \"0\", \"0\", \"0\", \"0\"]\n  external:\n",
    );
    assert_invalid(&y, "plant.disturbance", "has no meaning with plant.external");
    // An unknown axis or message is a syntax error naming the field.
    for (from, to) in [("action: [x, y]", "action: [x, w]"), ("pose: pose_stamped", "pose: laser")] {
        match Scenario::from_yaml(&robots.replace(from, to), "bad.yaml") {
            Err(ScenarioError::Syntax { message, .. }) => assert!(message.contains("plant.external"), "{message}"),
            other => panic!("{to}: {other:?}"),
        }
    }
}

#[test]
fn robots_need_a_distributed_real_time_run() {
    let dir = tempfile_dir("robots-mode");
    let file = dir.join("robots.yaml");
    std::fs::write(&file, scenario_text("example1_rise_mujoco")).unwrap();
    for (bin, args) in [
        ("nash_agent", vec!["--player", "1", "--startup-timeout", "1"]),
        ("nash_coordinator", vec!["--in-process", "--out", dir.join("out").to_str().unwrap()]),
        ("nash_coordinator", vec!["--out", dir.join("out").to_str().unwrap()]),
    ] {
        let out = Command::new(binary(bin)).arg("--scenario").arg(&file).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bin} {args:?} ran a robot scenario outside a real-time run");
        assert!(err.contains("plant.external") && err.contains("--mode realtime"), "{bin}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

fn tempfile_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("nash-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}
