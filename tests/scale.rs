//! Twenty players, one process each, on one host whose loopback interface is as Linux sets it up
//! (no MULTICAST flag), inside a network namespace of the test's own: discovery must find every
//! participant by unicast (RustDDS probed participant ids 0-11 only; patches/PATCHES.md), and
//! the run must equal the in-process run bit for bit. Needs root and util-linux `unshare`.

use nash_tests::{in_process_reference, run_in_namespace, temp_dir};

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
    std::fs::write(&scenario, nash_coordinator::generated::ring_game(n, 0.05)).unwrap();
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    in_process_reference(&scenario, &local);
    let start = std::time::Instant::now();
    // Linux's default: no MULTICAST flag on lo.
    let setup = "if ip link show lo | grep -q MULTICAST; then ip link set lo multicast off; fi";
    let st = run_in_namespace(setup, &scenario, &dist, 6, processes, &["--startup-timeout", "60", "--timeout", "20"]);
    let log = std::fs::read_to_string(dist.with_extension("coordinator.log")).unwrap_or_default();
    assert!(st.status.success(), "{tag}: the 20-player run failed: {}\n{}", String::from_utf8_lossy(&st.stderr), &log[log.len().saturating_sub(3000)..]);
    assert!(std::fs::read(dist.join("trajectory.csv")).unwrap() == std::fs::read(local.join("trajectory.csv")).unwrap(), "the 20-player run differs from the in-process run");
    println!("{tag}: 20 players in {} processes, lo without multicast: {:.1} s from start to end", processes.len(), start.elapsed().as_secs_f64());
    let _ = std::fs::remove_dir_all(&dir);
}
