//! Twenty players, one process each, on one host whose loopback interface is as Linux sets it up
//! (no MULTICAST flag), inside a network namespace of the test's own: discovery must find every
//! participant by unicast (RustDDS probed participant ids 0-11 only; patches/PATCHES.md), and
//! the run must equal the in-process run bit for bit; and once discovered, idle participants are
//! quiet. Needs root and util-linux `unshare`.

use nash_tests::{in_process_reference, machine_shared, run_in_namespace, temp_dir};

#[test]
fn twenty_players_on_a_loopback_without_multicast_are_bit_equal() {
    let _machine = machine_shared();
    twenty_players("scale20", &(1..=20).map(|p| p.to_string()).collect::<Vec<_>>());
}

/// The same twenty players hosted ten per process, each still its own node (`--player 1-10`).
#[test]
fn twenty_players_hosted_ten_per_process_are_bit_equal() {
    let _machine = machine_shared();
    twenty_players("scale20x10", &["1-10".to_string(), "11-20".to_string()]);
}

/// Runs the 20-player ring with one `nash_agent` per entry of `processes` (its `--player`).
fn twenty_players(tag: &str, processes: &[String]) {
    let n = 20;
    let dir = temp_dir(tag);
    let scenario = dir.join("ring20.yaml");
    std::fs::write(&scenario, nash_coordinator::sim::generated::ring_game(n, 0.05)).unwrap();
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    in_process_reference(&scenario, &local);
    let start = std::time::Instant::now();
    // Linux's default: no MULTICAST flag on lo.
    let setup = "if ip link show lo | grep -q MULTICAST; then ip link set lo multicast off; fi";
    let st = run_in_namespace(setup, &scenario, &dist, 6, processes, &["--startup-timeout", "60", "--timeout", "20"]);
    let log = std::fs::read_to_string(dist.with_extension("coordinator.log")).unwrap_or_default();
    assert!(
        st.status.success(),
        "{tag}: the 20-player run failed: {}\n{}",
        String::from_utf8_lossy(&st.stderr),
        &log[log.len().saturating_sub(3000)..]
    );
    assert!(
        std::fs::read(dist.join("trajectory.csv")).unwrap() == std::fs::read(local.join("trajectory.csv")).unwrap(),
        "the 20-player run differs from the in-process run"
    );
    println!(
        "{tag}: 20 players in {} processes, lo without multicast: {:.1} s from start to end",
        processes.len(),
        start.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Participants that have discovered each other and have nothing to say stay quiet: ten players
/// waiting for a coordinator, on a loopback without multicast, send only their SPDP
/// announcements (at most 120 datagrams each per 10 s). RustDDS matched every participant's own
/// builtin readers as remote ones, which never acknowledge, so its SEDP writers heartbeated all
/// their readers ten times a second forever and every reader answered (patches/PATCHES.md, 3):
/// 5,300 datagrams/s for ten participants, 168,000 for fifty, most of two cores.
#[test]
fn idle_participants_are_quiet_once_discovered() {
    let _machine = machine_shared();
    let dir = temp_dir("idle10");
    let scenario = dir.join("ring10.yaml");
    std::fs::write(&scenario, nash_coordinator::sim::generated::ring_game(10, 0.05)).unwrap();
    let script = format!(
        r#"udp() {{ awk '/^Udp:/ {{ getline; print $5; exit }}' /proc/net/snmp; }}
pids=""
for p in $(seq 1 10); do "{a}" --scenario "{s}" --player $p --domain-id 6 --startup-timeout 30 2>/dev/null & pids="$pids $!"; done
# Discovery first, however long the machine takes: 2 s windows until one sends no more than the
# one before it (+10 % and 200 datagrams), at most ten; the last window is the idle traffic.
sleep 2
prev=0; u0=$(udp)
for w in $(seq 1 10); do
  sleep 2; u1=$(udp); n=$((u1 - u0)); u0=$u1
  [ "$w" -gt 1 ] && [ $((n * 10)) -le $((prev * 11 + 2000)) ] && break
  prev=$n
done
kill $pids; wait
echo $n"#,
        a = nash_tests::binary("nash_agent").display(),
        s = scenario.display()
    );
    let out = nash_harness::namespace::command(&script).output().expect("unshare (util-linux) is needed");
    let sent: u64 = String::from_utf8_lossy(&out.stdout)
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("no count: {}", String::from_utf8_lossy(&out.stderr)));
    println!("ten idle players, once discovered, in 2 s: {sent} UDP datagrams");
    // SPDP: at most 10 × 120 in two seconds; the heartbeat storm sent about 10,600.
    assert!(sent < 2000, "ten idle participants sent {sent} UDP datagrams in 2 s");
    let _ = std::fs::remove_dir_all(&dir);
}
