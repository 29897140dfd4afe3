//! Real-time runs of real processes (`--mode realtime`): the coordinator and five `nash_agent`s
//! on the wall clock, Example 1 RISE shortened to a few seconds. Outcomes only, never speed:
//! - the run converges to the tolerance below, on loopback and inside a network namespace of
//!   its own whose loopback drops 5 % of all packets (iptables) or delays them all by 1 to 3 ms
//!   (`nash_netem`);
//! - a player killed mid-run is named by the coordinator (log, summary, exit code);
//! - the coordinator killed mid-run ends every player within its timeout; stopped for 1.5 s
//!   (SIGSTOP), it says so and blames no player;
//! - a player killed and started again with the same command rejoins and the run ends within
//!   tolerance;
//! - the summary has the lockstep reference, run in process after the run; a `--reference` run
//!   of another scenario is refused before the run, naming the file.
//! - the real-time ROS parameters given at start (`-p`, `--params-file`) are what the run does:
//!   the plant's measurement rate and hold, a player's timer rate and staleness.
//!
//! The tolerance: on this builder (2 cores) a 4 s run measured ||x - x*|| ≤ 3e-3 to 6e-3 over its
//! last 10 % with the machine otherwise idle and ≤ 1.1e-2 with two busy loops taking both cores
//! (lockstep: 2.5e-4 at t = 3 s); with 5 % loss 6.6e-3 and 7.7e-3; after a kill and a restart
//! 3.5e-3 and 1.0e-2 (measurement ages p99 1-6 ms). The RISE term switches on inputs a tick old,
//! and the band grows with the delay (tests/it/realtime_sim.rs, about 7e-3 per ms), so 0.05 leaves a
//! factor of about five over the loaded runs and is 460 times below the initial error (≈ 23): a
//! run that does not converge, or converges elsewhere, fails. (Before the shells' timers were
//! precise, `nash_ros::WallTimer`, tokio's millisecond timer made the plant send 270 instead of
//! 1,000 measurements per second, ages reached 30-90 ms at p99 and bands 0.14.)

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use nash_harness::namespace::Faults;
use nash_tests::{
    binary, in_process_reference, machine_alone, machine_shared, run_in_namespace, scenario_text, shortened, temp_dir,
    wait_child, with_field, DistributedRun,
};

const TOLERANCE: f64 = 0.05;
/// With every datagram delayed 1 to 3 ms the band measured 2.8e-2 to 3.5e-2, idle and with both
/// cores busy alike (the delay sets it, not the load): 0.1 leaves a factor of about three.
const TOLERANCE_DELAYED: f64 = 0.1;

// Each real-time run holds the machine alone (`nash_tests::machine_alone`): no other run of
// real processes goes beside it on the builder's two cores.

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).unwrap()
}

fn start(scenario: &Path, out: &Path, domain: u16) -> DistributedRun {
    DistributedRun::start(
        scenario,
        5,
        domain,
        out,
        &["--mode", "realtime", "--no-plots"],
        &["--mode", "realtime"],
        &|_| scenario.to_path_buf(),
    )
}

fn agent(scenario: &Path, out: &Path, domain: u16, p: usize) -> Child {
    let log = std::fs::File::create(out.with_extension(format!("agent{p}.restarted.log"))).unwrap();
    nash_harness::agent(scenario, &p.to_string(), domain)
        .and_then(|mut c| c.args(["--mode", "realtime"]).stdout(Stdio::null()).stderr(log).spawn())
        .expect("start nash_agent")
}

fn within_tolerance(s: &serde_json::Value, what: &str, tolerance: f64) {
    let band = s["ne_error_max_last_10pct"].as_f64().unwrap();
    println!(
        "{what}: ||x(T) - x*|| {:.3e}, max over the last 10 % {band:.3e}; ages {} {} {}",
        s["ne_error_final"].as_f64().unwrap_or(f64::NAN),
        s["realtime"]["age_measurement"],
        s["realtime"]["age_estimates"],
        s["realtime"]["age_control"]
    );
    assert!(
        band < tolerance,
        "{what}: ||x - x*|| reaches {band:.3e} over the last 10 % (tolerance {tolerance}); realtime: {}",
        s["realtime"]
    );
}

#[test]
fn example1_rise_converges_in_real_time() {
    let _machine = machine_alone();
    let dir = temp_dir("realtime");
    let sc = shortened("example1_rise", 4.0).write(&dir);
    let out = dir.join("run");
    let mut run = start(&sc, &out, 61);
    let code = run.wait_coordinator(Duration::from_secs(60));
    assert_eq!(code, Some(0), "{}", run.coordinator_log());
    let s = summary(&out);
    within_tolerance(&s, "loopback", TOLERANCE);
    let rt = &s["realtime"];
    for p in rt["players"].as_array().unwrap() {
        assert!(p["ticks"].as_u64().unwrap() > 0 && p["processes"] == 1, "{p}");
    }
    for class in ["age_measurement", "age_estimates", "age_control"] {
        assert!(
            rt[class]["count"].as_u64().unwrap() > 0 && rt[class]["p50"].as_f64().unwrap() > 0.0,
            "{class}: {}",
            rt[class]
        );
    }
    assert_eq!(s["mode"], "realtime");
    // The lockstep reference: the in-process run of the same scenario, beside the run's band.
    let lockstep = nash_tests::run(&nash_agent::Scenario::load(&sc).unwrap());
    let r = &s["reference"];
    assert_eq!(r["source"], "in-process lockstep", "{r}");
    assert_eq!(r["ne_error_max_last_10pct"].as_f64(), Some(lockstep.ne_error_max_last_10pct), "{r}");
    assert_eq!(r["time_to_0_05"].as_f64(), lockstep.time_to_0_05, "{r}");
    let ratio = s["ne_error_max_last_10pct"].as_f64().unwrap() / lockstep.ne_error_max_last_10pct;
    assert_eq!(r["band_ratio"].as_f64(), Some(ratio), "{r}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_reference_of_another_scenario_is_refused_naming_the_file() {
    let _machine = machine_shared();
    let dir = temp_dir("realtime-reference");
    let other = shortened("example1_rise", 2.0).write(&dir);
    let lockstep = dir.join("lockstep");
    in_process_reference(&other, &lockstep);
    let sc = dir.join("example1_rise_4s.yaml");
    std::fs::write(&sc, with_field(&scenario_text("example1_rise"), "horizon", "4")).unwrap();
    let out = dir.join("run");
    // Refused before the run starts: no player is needed, and nothing is written.
    let o = Command::new(binary("nash_coordinator"))
        .args(["--scenario", sc.to_str().unwrap(), "--mode", "realtime", "--domain-id", "64"])
        .args(["--reference", lockstep.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let file = lockstep.join("summary.json").display().to_string();
    assert!(err.contains(&file) && err.contains("another scenario"), "{err}");
    assert!(!out.exists(), "{} was created", out.display());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn example1_rise_converges_in_real_time_with_5_percent_loss() {
    let _machine = machine_alone();
    assert!(
        Command::new("iptables").arg("--version").output().is_ok_and(|o| o.status.success()),
        "iptables is needed (apt-get install iptables; .ci/run does)"
    );
    let dir = temp_dir("realtime-loss");
    let sc = shortened("example1_rise", 4.0).write(&dir);
    let out = dir.join("run");
    let players: Vec<String> = (1..=5).map(|p| p.to_string()).collect();
    let drop = Faults { loss: 0.05, ..Faults::default() }.setup(&out).unwrap();
    let st = run_in_namespace(&drop, &sc, &out, 5, &players, &["--mode", "realtime"]);
    assert!(
        st.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&st.stderr),
        std::fs::read_to_string(out.with_extension("coordinator.log")).unwrap_or_default()
    );
    within_tolerance(&summary(&out), "5 % loss", TOLERANCE);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every datagram on the namespace's loopback held 1 to 3 ms by `nash_netem` (NFQUEUE): the
/// delay shows in the measurements' ages (p50 ≥ 1.5 ms, where a clean loopback measured
/// 0.45-1.1 ms even with both cores busy), and the run still converges.
#[test]
fn example1_rise_converges_in_real_time_with_2_ms_delay_and_jitter() {
    let _machine = machine_alone();
    let dir = temp_dir("realtime-delay");
    let sc = shortened("example1_rise", 4.0).write(&dir);
    let out = dir.join("run");
    let players: Vec<String> = (1..=5).map(|p| p.to_string()).collect();
    let delay = Faults { delay_ms: 2.0, jitter_ms: 1.0, ..Faults::default() }.setup(&out).unwrap();
    let st = run_in_namespace(&delay, &sc, &out, 6, &players, &["--mode", "realtime"]);
    assert!(
        st.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&st.stderr),
        std::fs::read_to_string(out.with_extension("coordinator.log")).unwrap_or_default()
    );
    let s = summary(&out);
    within_tolerance(&s, "2 ± 1 ms delay", TOLERANCE_DELAYED);
    let p50 = s["realtime"]["age_measurement"]["p50"].as_f64().unwrap();
    assert!(p50 >= 1.5e-3, "measurement age p50 {:.2} ms: the delay was not applied", p50 * 1e3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_player_is_named_and_a_restarted_one_rejoins() {
    let _machine = machine_alone();
    let dir = temp_dir("realtime-kill");
    // Killed and not restarted: named in the log, the summary and the exit code.
    let sc = shortened("example1_rise", 3.0).write(&dir);
    let out = dir.join("killed");
    let mut run = start(&sc, &out, 62);
    run.wait_running(Duration::from_secs(1));
    run.agents[2].kill().unwrap();
    let code = run.wait_coordinator(Duration::from_secs(60));
    let log = run.coordinator_log();
    assert_eq!(code, Some(1), "{log}");
    assert!(log.contains("player 3 (`/nash/player_3`) silent"), "{log}");
    let s = summary(&out);
    assert!(s["failure"].as_str().unwrap().contains("player 3 silent at the end"), "{}", s["failure"]);
    assert_eq!(s["realtime"]["silences"].as_array().unwrap().len(), 1, "{}", s["realtime"]["silences"]);
    assert_eq!(s["realtime"]["silences"][0]["player"], 3);
    drop(run);

    // Killed, then started again with the same command: admitted again, the run ends within
    // tolerance (10 s: the rejoined player starts from its initial estimates, and a game started
    // afresh takes 1.5 s to come within 0.05 even in lockstep).
    let sc = shortened("example1_rise", 10.0).write(&dir);
    let out = dir.join("restarted");
    let mut run = start(&sc, &out, 63);
    run.wait_running(Duration::from_millis(1500));
    run.agents[2].kill().unwrap();
    let _ = run.agents[2].wait();
    std::thread::sleep(Duration::from_secs(1));
    let mut again = agent(&sc, &out, 63, 3);
    let code = run.wait_coordinator(Duration::from_secs(60));
    let log = run.coordinator_log();
    assert_eq!(code, Some(0), "{log}");
    assert!(log.contains("player 3 rejoined"), "{log}");
    assert_eq!(wait_child(&mut again, Duration::from_secs(10)), Some(0), "the restarted player ends with the run");
    let s = summary(&out);
    let silences = s["realtime"]["silences"].as_array().unwrap();
    println!("silences {silences:?}");
    assert!(silences.len() == 1 && silences[0]["player"] == 3 && silences[0]["back_at"].is_number(), "{silences:?}");
    assert_eq!(s["realtime"]["players"][2]["processes"], 2);
    within_tolerance(&s, "after a restart", TOLERANCE);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The coordinator killed mid-run (no last status): every player ends on its own within its
/// `--timeout` (2 s here), exit code 1, saying the coordinator fell silent; none waits forever.
#[test]
fn players_end_when_the_coordinator_is_killed_in_real_time() {
    let _machine = machine_alone();
    let dir = temp_dir("realtime-coordinator-killed");
    let sc = shortened("example1_rise", 20.0).write(&dir);
    let out = dir.join("run");
    let mut run = DistributedRun::start(
        &sc,
        5,
        64,
        &out,
        &["--mode", "realtime", "--no-plots"],
        &["--mode", "realtime", "--timeout", "2"],
        &|_| sc.to_path_buf(),
    );
    run.wait_running(Duration::from_secs(1));
    run.coordinator.kill().unwrap();
    let _ = run.coordinator.wait();
    for p in 0..5 {
        let c = wait_child(&mut run.agents[p], Duration::from_secs(15));
        let log = run.agent_log(p + 1);
        assert_eq!(c, Some(1), "player {} did not give up on its own: {log}", p + 1);
        assert!(log.contains("the coordinator has been silent for 2 s"), "player {}: {log}", p + 1);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn realtime_parameter_overrides_are_what_the_run_does() {
    let _machine = machine_alone();
    let dir = temp_dir("realtime-params");
    let sc = shortened("example1_rise", 1.5).write(&dir);
    let out = dir.join("run");
    let file = dir.join("player_1.yaml");
    std::fs::write(
        &file,
        "/nash/player_1:\n  ros__parameters:\n    realtime:\n      rate: 100.0\n      staleness: 0.02\n",
    )
    .unwrap();
    let coordinator = ["--mode", "realtime", "--no-plots", "--ros-args", "-p", "realtime.measurement_rate:=500.0"];
    let coordinator: Vec<&str> = coordinator.into_iter().chain(["-p", "realtime.hold:=2.0"]).collect();
    let players = ["--mode", "realtime", "--ros-args", "--params-file", file.to_str().unwrap()];
    let mut run = DistributedRun::start(&sc, 5, 97, &out, &coordinator, &players, &|_| sc.clone());
    let code = run.wait_coordinator(Duration::from_secs(60));
    assert_eq!(code, Some(0), "{}", run.coordinator_log());
    let rt = &summary(&out)["realtime"];
    println!("realtime: {rt}");
    assert_eq!((rt["measurement_rate"].as_f64(), rt["hold"].as_f64()), (Some(500.0), Some(2.0)), "{rt}");
    let p = rt["players"].as_array().unwrap();
    // The rate and staleness each player reported: player 1's from the file, the others' the
    // scenario's (500 Hz, 50 ms).
    assert_eq!((p[0]["rate"].as_f64(), p[0]["staleness"].as_f64()), (Some(100.0), Some(0.02)), "{}", p[0]);
    for q in &p[1..] {
        assert_eq!((q["rate"].as_f64(), q["staleness"].as_f64()), (Some(500.0), Some(0.05)), "{q}");
    }
    // And the ticks: a fifth of the others' (2/5 leaves room for their missed ticks on a loaded machine).
    let ticks: Vec<u64> = p.iter().map(|q| q["ticks"].as_u64().unwrap()).collect();
    assert!(ticks[0] > 0 && ticks[1..].iter().all(|&t| 5 * ticks[0] < 2 * t), "ticks {ticks:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The coordinator stopped (SIGSTOP) for 1.5 s mid-run and continued: it says it was suspended,
/// blames no player (nobody silent, exit 0), and the game converges again (the plant ran on
/// with the inputs held, 1.5 s open loop near x*).
#[test]
fn a_suspended_coordinator_blames_no_player_in_real_time() {
    let _machine = machine_alone();
    let dir = temp_dir("realtime-coordinator-stopped");
    let sc = shortened("example1_rise", 8.0).write(&dir);
    let out = dir.join("run");
    let mut run = start(&sc, &out, 65);
    run.wait_running(Duration::from_secs(3));
    let pid = run.coordinator.id().to_string();
    let signal = |s: &str| assert!(Command::new("kill").args([s, &pid]).status().unwrap().success());
    signal("-STOP");
    std::thread::sleep(Duration::from_millis(1500));
    signal("-CONT");
    let code = run.wait_coordinator(Duration::from_secs(60));
    let log = run.coordinator_log();
    assert_eq!(code, Some(0), "{log}");
    assert!(log.contains("this process (the plant) was suspended for"), "{log}");
    let s = summary(&out);
    let rt = &s["realtime"];
    assert_eq!(rt["silences"].as_array().unwrap().len(), 0, "{}", rt["silences"]);
    let sus = rt["suspensions"].as_array().unwrap();
    assert!(sus.len() == 1 && (1.2..3.0).contains(&sus[0]["seconds"].as_f64().unwrap()), "{}", rt["suspensions"]);
    within_tolerance(&s, "after the coordinator's suspension", TOLERANCE);
    let _ = std::fs::remove_dir_all(&dir);
}
