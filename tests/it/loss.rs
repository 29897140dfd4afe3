//! Packet loss on loopback, inside a network namespace of the test's own (`unshare -n`, then
//! `iptables -A INPUT -i lo -m statistic --mode random --probability P -j DROP`; this kernel
//! has no netem). The lockstep must stay bit-equal to the in-process run at 1 %, 5 % and 20 %
//! loss; the slowdown against the same run without loss is printed (a benchmark figure, not an
//! assertion). Needs root, util-linux `unshare` and iptables (launch_scripts/test.sh installs it).

use std::path::Path;
use std::process::Command;

use nash_harness::namespace::Faults;
use nash_tests::{machine_shared, run_in_namespace, shortened, temp_dir};

/// Runs the five players and the coordinator in a fresh namespace whose loopback drops `loss`
/// of all packets; returns rounds per second.
fn lossy_run(scenario: &Path, out: &Path, loss: f64) -> f64 {
    let drop = Faults { loss, ..Faults::default() }.setup(out).unwrap();
    let players: Vec<String> = (1..=5).map(|p| p.to_string()).collect();
    let st = run_in_namespace(&drop, scenario, out, 5, &players, &["--timeout", "20"]);
    assert!(
        st.status.success(),
        "loss {loss}: the run failed: {}\n{}",
        String::from_utf8_lossy(&st.stderr),
        std::fs::read_to_string(out.with_extension("coordinator.log")).unwrap_or_default()
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    s["rounds_per_second"].as_f64().unwrap()
}

#[test]
fn lossy_loopback_keeps_the_lockstep_bit_equal() {
    let _machine = machine_shared();
    assert!(
        Command::new("iptables").arg("--version").output().is_ok_and(|o| o.status.success()),
        "iptables is needed (apt-get install iptables; .ci/run does)"
    );
    let dir = temp_dir("loss");
    let scenario = shortened("example1_rise_loss", 0.5).write(&dir);
    let local = dir.join("in_process");
    nash_tests::in_process_reference(&scenario, &local);
    let reference = std::fs::read(local.join("trajectory.csv")).unwrap();
    let base = lossy_run(&scenario, &dir.join("clean"), 0.0);
    for loss in [0.01, 0.05, 0.2] {
        let out = dir.join(format!("loss{loss}"));
        let rate = lossy_run(&scenario, &out, loss);
        assert!(
            std::fs::read(out.join("trajectory.csv")).unwrap() == reference,
            "loss {loss}: the trajectory differs from the in-process one"
        );
        println!(
            "loss {:>4.0} %: {rate:.0} rounds/s, {:.1}× slower than without loss ({base:.0})",
            loss * 100.0,
            base / rate
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
