//! Twenty players, one process each, on one host whose loopback interface is as Linux sets it up
//! (no MULTICAST flag), inside a network namespace of the test's own: discovery must find every
//! participant by unicast (RustDDS probed participant ids 0-11 only; patches/PATCHES.md), and
//! the run must equal the in-process run bit for bit. Needs root and util-linux `unshare`.

use std::process::Command;

use nash_tests::{binary, in_process_reference, temp_dir};

/// A ring game of `n` players in the plane (the connectivity cost of eq16, RISE observer).
fn ring(n: usize, horizon: f64) -> String {
    let mut y = format!("name: ring{n}\nplayers: {n}\ndim: 2\ninitial_action: [");
    y += &(0..2 * n).map(|c| format!("{}", (c % 7) as f64 - 3.0)).collect::<Vec<_>>().join(", ");
    y += "]\ncosts:\n";
    for i in 1..=n {
        let (a, b) = (if i == 1 { n } else { i - 1 }, if i == n { 1 } else { i + 1 });
        y += &format!("  - connectivity: {{r_ii: {}, r_i: [1, 1], b_i: 0, coupling: [{{player: {a}, c: 1}}, {{player: {b}, c: 1}}]}}\n", 1 + i % 5);
    }
    y += "graph:\n  edges: [";
    y += &(1..=n).map(|i| format!("[{i}, {}]", if i == n { 1 } else { i + 1 })).collect::<Vec<_>>().join(", ");
    y += "]\nplant:\n  disturbance: [";
    y += &(1..=n).flat_map(|i| [format!("\"sin({} * t)\"", 1 + i % 5), format!("\"sin({} * t)\"", 1 + i % 5)]).collect::<Vec<_>>().join(", ");
    y += &format!("]\nstrategy: {{observer: rise, theta: 20, ks: 50, c: 50, beta: 30}}\nintegration: {{method: rk4, dt: 0.001, horizon: {horizon}}}\n");
    y
}

#[test]
fn twenty_players_on_a_loopback_without_multicast_are_bit_equal() {
    twenty_players("scale20", &(1..=20).map(|p| p.to_string()).collect::<Vec<_>>());
}

/// The same twenty players hosted ten per process, each still its own node (`--player 1-10`).
#[test]
fn twenty_players_hosted_ten_per_process_are_bit_equal() {
    twenty_players("scale20x10", &["1-10".to_string(), "11-20".to_string()]);
}

/// Runs the 20-player ring with one `nash_agent` per entry of `processes` (its `--player`).
fn twenty_players(tag: &str, processes: &[String]) {
    let n = 20;
    let dir = temp_dir(tag);
    let scenario = dir.join("ring20.yaml");
    std::fs::write(&scenario, ring(n, 0.05)).unwrap();
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    in_process_reference(&scenario, &local);
    let (c, a) = (binary("nash_coordinator"), binary("nash_agent"));
    let script = format!(
        r#"set -e
ip link set lo up
# Linux's default: no MULTICAST flag on lo.
if ip link show lo | grep -q MULTICAST; then ip link set lo multicast off; fi
"{c}" --scenario "{s}" --out "{o}" --domain-id 6 --quiet --no-plots --startup-timeout 60 --timeout 20 2> "{o}.coordinator.log" &
C=$!
for p in {players}; do "{a}" --scenario "{s}" --player $p --domain-id 6 --startup-timeout 60 --timeout 20 2> "{o}.agent$p.log" & done
wait $C
wait"#,
        c = c.display(),
        a = a.display(),
        s = scenario.display(),
        o = dist.display(),
        players = processes.join(" ")
    );
    let start = std::time::Instant::now();
    let st = Command::new("unshare").args(["-n", "bash", "-c", &script]).output().expect("unshare (util-linux) is needed");
    let log = std::fs::read_to_string(dist.with_extension("coordinator.log")).unwrap_or_default();
    assert!(st.status.success(), "{tag}: the 20-player run failed: {}\n{}", String::from_utf8_lossy(&st.stderr), &log[log.len().saturating_sub(3000)..]);
    assert!(std::fs::read(dist.join("trajectory.csv")).unwrap() == std::fs::read(local.join("trajectory.csv")).unwrap(), "the 20-player run differs from the in-process run");
    println!("{tag}: 20 players in {} processes, lo without multicast: {:.1} s from start to end", processes.len(), start.elapsed().as_secs_f64());
    let _ = std::fs::remove_dir_all(&dir);
}
