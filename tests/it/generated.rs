//! The generated game family through `nash_generate`: the file of each graph kind is what the
//! library writes, loads through the scenario loader, runs in process and reaches its x*; bad
//! arguments are refused with exit code 2, naming the option, and write nothing.

use std::process::Command;

use nash_agent::scenario::Scenario;
use nash_coordinator::sim::generated::{CostFamily, GameSpec, ObserverKind, Topology};
use nash_tests::{binary, machine_shared, run, temp_dir};

fn generate(args: &[&str]) -> std::process::Output {
    Command::new(binary("nash_generate")).args(args).output().unwrap()
}

#[test]
fn each_graph_kind_loads_runs_and_reaches_its_equilibrium() {
    let _machine = machine_shared();
    let dir = temp_dir("generated");
    let ring = GameSpec::ring(8, 3.0);
    let cases: [(&[&str], GameSpec, f64); 3] = [
        (&["--players", "8", "--horizon", "3"], ring, 1e-3),
        (
            &[
                "--players",
                "8",
                "--graph",
                "random",
                "--seed",
                "3",
                "--edges",
                "14",
                "--cost",
                "exponential",
                "--observer",
                "pi",
                "--horizon",
                "3",
            ],
            GameSpec {
                topology: Topology::Random { edges: 14, seed: 3 },
                cost: CostFamily::Exponential,
                observer: ObserverKind::Pi,
                ..ring
            },
            // PI: a band of order 1/σ (Theorem 1), not asymptotic convergence.
            2e-2,
        ),
        (
            &["--players", "9", "--graph", "grid", "--dim", "1", "--horizon", "3"],
            GameSpec { players: 9, dim: 1, topology: Topology::Grid { width: 3 }, ..ring },
            1e-3,
        ),
    ];
    for (args, spec, bound) in cases {
        let file = dir.join(format!("{}.yaml", spec.name()));
        let out = generate(&[args, &["--out", file.to_str().unwrap()]].concat());
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        let text = std::fs::read_to_string(&file).unwrap();
        assert_eq!(text, spec.scenario_yaml().unwrap(), "{args:?}: the file is not what the library generates");
        let s = Scenario::load(&file).unwrap();
        assert_eq!((s.players, s.dim), (spec.players, spec.dim));
        let summary = run(&s);
        assert!(summary.failure.is_none(), "{}: {:?}", spec.name(), summary.failure);
        assert!(summary.strongly_monotone, "{}: Assumption 2 should hold", spec.name());
        assert!(
            summary.ne_error_max_last_10pct < bound,
            "{}: max ||x - x*|| over the last 10 % = {:.3e}, not below {bound:e}",
            spec.name(),
            summary.ne_error_max_last_10pct
        );
    }
    // Without --out the YAML goes to stdout, the same text.
    let out = generate(&["--players", "5"]);
    assert!(out.status.success());
    assert_eq!(String::from_utf8(out.stdout).unwrap(), nash_coordinator::sim::generated::ring_game(5, 10.0));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_arguments_are_refused_with_exit_code_2_and_write_nothing() {
    let _machine = machine_shared();
    let dir = temp_dir("generated-bad");
    let file = dir.join("g.yaml");
    let f = file.to_str().unwrap();
    for (args, says) in [
        (vec!["--players", "2"], "--players: 2: a ring needs at least 3 players"),
        (vec!["--players", "5", "--graph", "random"], "--graph random needs --seed"),
        (
            vec!["--players", "5", "--graph", "random", "--seed", "1", "--edges", "11"],
            "--edges: 11: a connected graph of 5 players has between 4 and 10 edges",
        ),
        (vec!["--players", "5", "--width", "2"], "--width applies to --graph grid only"),
        (vec!["--players", "5", "--graph", "grid", "--width", "0"], "--width: 0"),
        (vec!["--players", "5", "--graph", "star"], "invalid value 'star' for '--graph"),
        (vec!["--players", "5", "--dim", "0"], "--dim: must be at least 1"),
        (
            vec!["--players", "5", "--horizon", "0.0005"],
            "--horizon: 0.0005: must be a positive whole number of 1 ms steps",
        ),
        (vec!["--players", "five"], "invalid value 'five' for '--players"),
    ] {
        let out = generate(&[args.as_slice(), &["--out", f]].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: `{err}` does not say `{says}`");
        assert!(!file.exists() && !dir.join("g.partial.yaml").exists(), "{args:?} left a file");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
