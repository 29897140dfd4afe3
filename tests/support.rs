//! Shared helpers of the integration tests: where the paper's scenarios and our binaries are,
//! and a one-call in-process run.

use std::path::{Path, PathBuf};

use nash_agent::scenario::Scenario;
use nash_agent::Game;
use nash_coordinator::{in_process, Summary};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// `launch_scripts/scenarios/NAME.yaml`.
pub fn scenario_path(name: &str) -> PathBuf {
    root().join("launch_scripts/scenarios").join(format!("{name}.yaml"))
}

pub fn scenario_text(name: &str) -> String {
    std::fs::read_to_string(scenario_path(name)).expect("scenario file")
}

pub fn load(name: &str) -> Scenario {
    Scenario::load(&scenario_path(name)).expect("valid scenario")
}

/// Replaces the line `  KEY: ...` (two-space indented, as in the shipped files) by `  KEY: VALUE`.
pub fn with_field(yaml: &str, key: &str, value: &str) -> String {
    let prefix = format!("  {key}:");
    let mut found = false;
    let out: Vec<String> = yaml
        .lines()
        .map(|l| {
            if l.starts_with(&prefix) {
                found = true;
                format!("{prefix} {value}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(found, "no line `{prefix}` in the scenario");
    out.join("\n") + "\n"
}

/// Runs a scenario in process; returns its summary and final x.
pub fn run(s: &Scenario) -> Summary {
    let game = Game { players: s.players, dim: s.dim, costs: &s.costs };
    let nash = game.solve_nash(&s.initial_action).expect("equilibrium");
    let done = in_process::run(s, nash.x.clone(), |_, _| {}).expect("run");
    done.lockstep.recorder.summary(s, "in_process", done.wall_seconds, &nash)
}

/// A built binary of the workspace, next to the test executable's directory
/// (target/<profile>/deps/.. ).
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target/<profile>");
    let p = dir.join(name);
    assert!(p.exists(), "{} is not built; run `cargo build --release --workspace --bins` first", p.display());
    p
}
