//! Distributed runs of the real binaries: a coordinator and five `nash_agent` processes over
//! ROS 2 / DDS on loopback. Each test has its own DDS domain, so they can run in parallel.
//!
//! The paper's cases are shortened to T = 2.5 s (the communication loss is 0.01 < t < 2), so the
//! suite stays fast; the trajectory of the distributed run must equal the in-process one byte for
//! byte (every coordinate of every sample, as f64).

use std::path::Path;
use std::time::{Duration, Instant};

use nash_tests::{in_process_reference, interrupt, machine_shared, shortened, temp_dir, wait_child, DistributedRun};

const HORIZON: f64 = 2.5;

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary.json")).unwrap()
}

fn bit_equal(name: &str, domain: u16) {
    bit_equal_with(name, domain, HORIZON, None);
}

/// `method`: replace the integrator (None: the file's RK4).
fn bit_equal_with(name: &str, domain: u16, horizon: f64, method: Option<&str>) {
    let dir = temp_dir(&format!("{name}-{}", method.unwrap_or("rk4")));
    let scenario = shortened(name, horizon).write(&dir);
    if let Some(m) = method {
        let text = std::fs::read_to_string(&scenario).unwrap().replace("method: rk4", &format!("method: {m}"));
        std::fs::write(&scenario, text).unwrap();
    }
    let stages: u64 = if method == Some("euler") { 1 } else { 4 };
    let steps = (horizon / 0.001).round() as u64;
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let mut run = DistributedRun::start(&scenario, 5, domain, &dist, &["--timeout", "10"], &[], &|_| scenario.clone());
    let code = run.wait_coordinator(Duration::from_secs(240));
    assert_eq!(code, Some(0), "coordinator failed:\n{}", run.coordinator_log());
    for (p, a) in run.agents.iter_mut().enumerate() {
        assert_eq!(
            wait_child(a, Duration::from_secs(10)),
            Some(0),
            "player {} did not end cleanly:\n{}",
            p + 1,
            run.agent_log(p + 1)
        );
    }
    in_process_reference(&scenario, &local);
    let (d, l) = (summary(&dist), summary(&local));
    assert_eq!(d["mode"], "distributed");
    let (dx, lx) = (d["final_action"].as_array().unwrap(), l["final_action"].as_array().unwrap());
    for (a, b) in dx.iter().zip(lx) {
        assert_eq!(a.as_f64().unwrap().to_bits(), b.as_f64().unwrap().to_bits(), "x(T) differs: {dx:?} vs {lx:?}");
    }
    let dt = std::fs::read(dist.join("trajectory.csv")).unwrap();
    let lt = std::fs::read(local.join("trajectory.csv")).unwrap();
    assert!(dt == lt, "{name}: the distributed trajectory differs from the in-process one");
    assert_eq!(d["messages"]["refused"], 0);
    assert_eq!(d["rounds"].as_u64().unwrap(), stages * steps + 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn euler_is_bit_equal_too() {
    let _machine = machine_shared();
    bit_equal_with("example2_pi_loss", 19, 2.5, Some("euler"));
}

#[test]
fn example1_pi_is_bit_equal() {
    let _machine = machine_shared();
    bit_equal("example1_pi", 11);
}
#[test]
fn example1_pi_loss_is_bit_equal() {
    let _machine = machine_shared();
    bit_equal("example1_pi_loss", 12);
}
#[test]
fn example1_rise_is_bit_equal() {
    let _machine = machine_shared();
    bit_equal("example1_rise", 13);
}
#[test]
fn example1_rise_loss_is_bit_equal() {
    let _machine = machine_shared();
    bit_equal("example1_rise_loss", 14);
}
#[test]
fn example2_pi_is_bit_equal() {
    let _machine = machine_shared();
    bit_equal("example2_pi", 15);
}
#[test]
fn example2_pi_loss_is_bit_equal() {
    let _machine = machine_shared();
    bit_equal("example2_pi_loss", 16);
}
#[test]
fn example2_rise_is_bit_equal() {
    let _machine = machine_shared();
    bit_equal("example2_rise", 17);
}
#[test]
fn example2_rise_loss_is_bit_equal() {
    let _machine = machine_shared();
    bit_equal("example2_rise_loss", 18);
}

#[test]
fn a_killed_player_ends_the_run_within_the_timeout_naming_it() {
    let _machine = machine_shared();
    let dir = temp_dir("killed");
    let scenario = shortened("example1_rise", 20.0).write(&dir);
    let out = dir.join("run");
    let mut run =
        DistributedRun::start(&scenario, 5, 21, &out, &["--timeout", "2", "--real-time-factor", "2"], &[], &|_| {
            scenario.clone()
        });
    // Wait until the run is under way, then kill player 3.
    run.wait_running(Duration::from_millis(1500));
    run.agents[2].kill().unwrap();
    let killed = Instant::now();
    // When the coordinator says so (its log), not when it has exited: the figures and files it
    // writes after that take what the machine gives them. The exit's limit only bounds a hang.
    while !run.coordinator_log().contains("stopped answering") && killed.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let waited = killed.elapsed();
    let code = run.wait_coordinator(Duration::from_secs(60));
    let log = run.coordinator_log();
    assert_eq!(code, Some(1), "{log}");
    assert!(waited < Duration::from_secs(6), "the coordinator took {waited:?} to notice (timeout 2 s)");
    assert!(log.contains("player 3 stopped answering"), "{log}");
    // It wrote what it had, and says it failed.
    let s = summary(&out);
    assert!(s["failure"].as_str().unwrap().contains("player 3"));
    let done = s["steps_completed"].as_u64().unwrap();
    assert!(done > 0 && done < 20_000, "steps completed: {done}");
    // The other players end too (they hear the failure, or notice the silence) and do not hang.
    for p in [0, 1, 3, 4] {
        let c = wait_child(&mut run.agents[p], Duration::from_secs(10));
        assert!(c.is_some(), "player {} hangs after the run failed", p + 1);
        assert_ne!(c, Some(0), "player {} reports success for a failed run", p + 1);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_agent_with_another_scenario_is_refused() {
    let _machine = machine_shared();
    let dir = temp_dir("other-scenario");
    let scenario = shortened("example1_rise", HORIZON).write(&dir);
    let other = dir.join("other.yaml");
    std::fs::write(&other, std::fs::read_to_string(&scenario).unwrap().replace("beta: 30", "beta: 31")).unwrap();
    // A copy that differs only in a comment and blank lines is the same scenario (its hash is
    // of what it means): player 4 starts with it and is admitted.
    let commented = dir.join("commented.yaml");
    std::fs::write(&commented, format!("# a comment\n\n{}", std::fs::read_to_string(&scenario).unwrap())).unwrap();
    let out = dir.join("run");
    // The start-up timeouts are the defaults (60 s): what ends the start-up is the refusal, which
    // waiting cannot cure, and both ends say why.
    let mut run = DistributedRun::start(&scenario, 5, 22, &out, &[], &[], &|p| match p {
        2 => other.clone(),
        4 => commented.clone(),
        _ => scenario.clone(),
    });
    let code = run.wait_coordinator(Duration::from_secs(120));
    let log = run.coordinator_log();
    assert_eq!(code, Some(1), "{log}");
    assert!(
        log.contains("join of player 2") && log.contains("refused") && log.contains("another scenario file"),
        "{log}"
    );
    assert!(log.contains("player 4 joined"), "the commented copy was not admitted: {log}");
    assert!(
        log.contains("player 2 (`/nash/player_2`) was started with another scenario file")
            && log.contains(&format!("nash_agent --scenario {} --player 2", scenario.display())),
        "the coordinator does not say the cause and its cure: {log}"
    );
    assert!(!log.contains("did not join within"), "the start-up waited for its timeout: {log}");
    assert_eq!(wait_child(&mut run.agents[1], Duration::from_secs(60)), Some(1), "{}", run.agent_log(2));
    let said = run.agent_log(2);
    assert!(
        said.contains("refused this player and ended its start-up") && said.contains("another scenario file"),
        "{said}"
    );
    let s = summary(&out);
    assert!(s["messages"]["refused"].as_u64().unwrap() > 0);
    assert_eq!(s["steps"], 2500);
    assert_eq!(s["steps_completed"], 0);
    assert!(s["final_action"].as_array().unwrap()[0].as_f64().unwrap() == -10.0, "no step was taken");
    let c = wait_child(&mut run.agents[1], Duration::from_secs(15));
    assert_eq!(c, Some(1), "the refused agent gives up with an error: {}", run.agent_log(2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_runs_in_parallel_on_one_domain_do_not_disturb_each_other() {
    let _machine = machine_shared();
    // Same domain, same namespace, same scenario: only the run id tells them apart.
    let dir = temp_dir("parallel");
    let scenario = shortened("example2_rise_loss", 1.0).write(&dir);
    let (a, b, local) = (dir.join("a"), dir.join("b"), dir.join("local"));
    let mut ra = DistributedRun::start(
        &scenario,
        5,
        23,
        &a,
        &["--run-id", "run-a", "--timeout", "20"],
        &["--run-id", "run-a"],
        &|_| scenario.clone(),
    );
    let mut rb = DistributedRun::start(
        &scenario,
        5,
        23,
        &b,
        &["--run-id", "run-b", "--timeout", "20"],
        &["--run-id", "run-b"],
        &|_| scenario.clone(),
    );
    assert_eq!(ra.wait_coordinator(Duration::from_secs(240)), Some(0), "{}", ra.coordinator_log());
    assert_eq!(rb.wait_coordinator(Duration::from_secs(240)), Some(0), "{}", rb.coordinator_log());
    in_process_reference(&scenario, &local);
    let lt = std::fs::read(local.join("trajectory.csv")).unwrap();
    for d in [&a, &b] {
        assert!(
            std::fs::read(d.join("trajectory.csv")).unwrap() == lt,
            "{} differs from the in-process run",
            d.display()
        );
    }
    // Each saw the other's traffic on the shared topics and refused it.
    let refused =
        summary(&a)["messages"]["refused"].as_u64().unwrap() + summary(&b)["messages"]["refused"].as_u64().unwrap();
    assert!(refused > 0, "the runs did not see each other at all; the test proves nothing");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_on_the_coordinator_ends_every_process_cleanly() {
    let _machine = machine_shared();
    let dir = temp_dir("ctrl-c");
    let scenario = shortened("example1_pi", 20.0).write(&dir);
    let out = dir.join("run");
    let mut run =
        DistributedRun::start(&scenario, 5, 24, &out, &["--real-time-factor", "1"], &[], &|_| scenario.clone());
    run.wait_running(Duration::from_millis(800));
    interrupt(&run.coordinator);
    assert_eq!(run.wait_coordinator(Duration::from_secs(10)), Some(130), "{}", run.coordinator_log());
    let s = summary(&out);
    assert!(s["failure"].as_str().unwrap().contains("interrupted"));
    for p in 0..5 {
        assert!(
            wait_child(&mut run.agents[p], Duration::from_secs(10)).is_some(),
            "player {} hangs after Ctrl-C",
            p + 1
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_on_a_player_ends_the_run() {
    let _machine = machine_shared();
    let dir = temp_dir("ctrl-c-player");
    let scenario = shortened("example1_pi", 20.0).write(&dir);
    let out = dir.join("run");
    let mut run =
        DistributedRun::start(&scenario, 5, 25, &out, &["--real-time-factor", "1", "--timeout", "2"], &[], &|_| {
            scenario.clone()
        });
    run.wait_running(Duration::from_millis(800));
    interrupt(&run.agents[0]);
    assert_eq!(wait_child(&mut run.agents[0], Duration::from_secs(5)), Some(130), "{}", run.agent_log(1));
    assert_eq!(run.wait_coordinator(Duration::from_secs(10)), Some(1));
    assert!(run.coordinator_log().contains("player 1 stopped answering"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn players_end_when_the_coordinator_is_killed() {
    let _machine = machine_shared();
    let dir = temp_dir("coordinator-killed");
    let scenario = shortened("example1_rise", 20.0).write(&dir);
    let out = dir.join("run");
    let mut run =
        DistributedRun::start(&scenario, 5, 26, &out, &["--real-time-factor", "1"], &["--timeout", "2"], &|_| {
            scenario.clone()
        });
    run.wait_running(Duration::from_millis(800));
    run.coordinator.kill().unwrap();
    let killed = Instant::now();
    for p in 0..5 {
        let c = wait_child(&mut run.agents[p], Duration::from_secs(10));
        assert_eq!(c, Some(1), "player {} did not give up on its own: {}", p + 1, run.agent_log(p + 1));
        assert!(run.agent_log(p + 1).contains("the coordinator has been silent"), "{}", run.agent_log(p + 1));
    }
    assert!(killed.elapsed() < Duration::from_secs(6), "players took {:?} (timeout 2 s)", killed.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A node of our own that floods a run's topics with messages that must be refused: another run
/// id, the wrong player, wrong lengths, and bytes that are not the type at all.
fn rogue(domain: u16, stop: std::sync::Arc<std::sync::atomic::AtomicBool>) {
    use nash_msgs::{Control, Estimates, Measurement, Names};
    #[derive(serde::Serialize)]
    struct Garbage {
        a: u8,
    }
    let ctx = nash_ros::dds::context(domain, &nash_ros::dds::Network::Loopback, &mut nash_ros::security::Security::Off)
        .unwrap();
    let mut node = nash_ros::dds::new_node(&ctx, "/nash", "rogue").unwrap();
    let names = Names::new("/nash").unwrap();
    let est = nash_ros::dds::publisher::<Estimates>(
        &mut node,
        &names.estimates(1).unwrap(),
        Estimates::type_name(),
        nash_msgs::Traffic::Round,
    )
    .unwrap();
    let meas = nash_ros::dds::publisher::<Measurement>(
        &mut node,
        &names.measured_action(2).unwrap(),
        Measurement::type_name(),
        nash_msgs::Traffic::Round,
    )
    .unwrap();
    let ctl = nash_ros::dds::publisher::<Control>(
        &mut node,
        &names.control(3).unwrap(),
        Control::type_name(),
        nash_msgs::Traffic::Round,
    )
    .unwrap();
    let junk = nash_ros::dds::publisher::<Garbage>(
        &mut node,
        &names.estimates(4).unwrap(),
        Estimates::type_name(),
        nash_msgs::Traffic::Round,
    )
    .unwrap();
    let mut k = 0u64;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let _ = est.publish(Estimates {
            run_id: "rogue".into(),
            player: 1,
            step: k,
            stage: 0,
            action: vec![1e9; 2],
            estimates: vec![1e9; 10],
            stamp: 0.0,
        });
        let _ = est.publish(Estimates {
            run_id: String::new(),
            player: 7,
            step: k,
            stage: 0,
            action: vec![1.0],
            estimates: vec![],
            stamp: 0.0,
        });
        let _ = meas.publish(Measurement {
            run_id: "rogue".into(),
            player: 2,
            step: k,
            stage: 0,
            last: false,
            t: 0.0,
            action: vec![5.0; 2],
            neighbours: vec![1, 3],
            neighbour_actions: vec![5.0; 4],
            stamp: 0.0,
        });
        let _ = meas.publish(Measurement {
            run_id: String::new(),
            player: 9,
            step: 0,
            stage: 9,
            last: true,
            t: -1.0,
            action: vec![],
            neighbours: vec![],
            neighbour_actions: vec![],
            stamp: 0.0,
        });
        let _ = ctl.publish(Control {
            run_id: "rogue".into(),
            player: 3,
            step: k,
            stage: 0,
            u: vec![1e9; 2],
            z_hat: vec![0.0; 2],
            estimates: vec![],
            stamp: 0.0,
        });
        let _ = junk.publish(Garbage { a: 7 });
        k += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn malformed_and_foreign_messages_are_refused_and_never_mixed_in() {
    let _machine = machine_shared();
    let dir = temp_dir("rogue");
    let scenario = shortened("example1_rise_loss", 1.0).write(&dir);
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let s2 = stop.clone();
    let flood = std::thread::spawn(move || rogue(27, s2));
    let flooding = Instant::now();
    let mut run = DistributedRun::start(&scenario, 5, 27, &dist, &["--timeout", "10"], &[], &|_| scenario.clone());
    let code = run.wait_coordinator(Duration::from_secs(240));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let seconds = flooding.elapsed().as_secs_f64();
    flood.join().unwrap();
    assert_eq!(code, Some(0), "{}", run.coordinator_log());
    for p in 0..5 {
        assert_eq!(wait_child(&mut run.agents[p], Duration::from_secs(10)), Some(0), "{}", run.agent_log(p + 1));
        assert!(!run.agent_log(p + 1).contains("panicked"));
    }
    in_process_reference(&scenario, &local);
    assert!(
        std::fs::read(dist.join("trajectory.csv")).unwrap() == std::fs::read(local.join("trajectory.csv")).unwrap(),
        "foreign messages changed the run"
    );
    let refused = summary(&dist)["messages"]["refused"].as_u64().unwrap();
    assert!(refused > 0, "the coordinator saw none of the rogue control inputs");
    // A flood is logged by kind, once in full, then at most a line a second (RefusalLog), never
    // a line per message. The flood lasts as long as the run, which a slow machine makes
    // longer: the bound is per second of flood, for at most KINDS kinds of refusal a process
    // can see from this flood (the coordinator's and each player's are fewer).
    const KINDS: f64 = 10.0;
    let limit = (KINDS * (2.0 + seconds)) as usize;
    let lines = run.coordinator_log().lines().filter(|l| l.contains("refused")).count();
    println!(
        "the coordinator refused {refused} messages and wrote {lines} lines about them in {seconds:.1} s of flood"
    );
    assert!(lines <= limit, "{lines} log lines for {refused} refused messages:\n{}", run.coordinator_log());
    for p in 1..=5 {
        let lines = run.agent_log(p).lines().filter(|l| l.contains("refused")).count();
        assert!(lines <= limit, "player {p}: {lines} log lines about refused messages:\n{}", run.agent_log(p));
    }
    // The players say what they refused.
    assert!(run.agent_log(2).contains("refused"), "{}", run.agent_log(2));
    assert!(run.agent_log(5).contains("refused") || run.agent_log(3).contains("refused"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn namespace_remapping_is_honoured() {
    let _machine = machine_shared();
    let dir = temp_dir("namespace");
    let scenario = shortened("example1_pi", 0.3).write(&dir);
    let out = dir.join("run");
    let ros = ["--ros-args", "-r", "__ns:=/team_b"];
    let mut run = DistributedRun::start(&scenario, 5, 28, &out, &ros, &ros, &|_| scenario.clone());
    assert_eq!(run.wait_coordinator(Duration::from_secs(60)), Some(0), "{}", run.coordinator_log());
    assert!(run.coordinator_log().contains("namespace=/team_b"), "{}", run.coordinator_log());
    assert!(run.agent_log(1).contains("/team_b/player_1"), "{}", run.agent_log(1));
    // Players in another namespace are not this run's: the coordinator waits for them in vain.
    let out2 = dir.join("run2");
    let mut other = DistributedRun::start(
        &scenario,
        5,
        29,
        &out2,
        &["--ros-args", "-r", "__ns:=/team_a", "--", "--startup-timeout", "3"],
        &["--startup-timeout", "4"],
        &|_| scenario.clone(),
    );
    assert_eq!(other.wait_coordinator(Duration::from_secs(30)), Some(1));
    assert!(other.coordinator_log().contains("did not join"), "{}", other.coordinator_log());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Peak resident memory of a live process [kB].
fn peak_rss_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

/// 600 Estimates of 1.6 MB each (all refused for their length) on two players' topics, during a
/// run (issue 8, §3): the run must finish bit-equal, and the players' memory stay bounded.
#[test]
fn a_flood_of_oversized_messages_costs_bounded_memory_and_changes_nothing() {
    // Alone: the peak memory is how far a player's DDS thread falls behind the flood, which grows
    // with what else the machine runs (75-155 MB idle, 226 MB under CI load).
    let _machine = nash_tests::machine_alone();
    use nash_msgs::{Estimates, Names};
    let dir = temp_dir("flood");
    let scenario = shortened("example2_rise", 1.5).write(&dir);
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let mut run = DistributedRun::start(&scenario, 5, 30, &dist, &["--timeout", "20"], &["--timeout", "20"], &|_| {
        scenario.clone()
    });
    run.wait_running(Duration::from_millis(100));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let s2 = stop.clone();
    let flood = std::thread::spawn(move || {
        let ctx = nash_ros::dds::context(30, &nash_ros::dds::Network::Loopback, &mut nash_ros::security::Security::Off)
            .unwrap();
        let mut node = nash_ros::dds::new_node(&ctx, "/nash", "flood").unwrap();
        let names = Names::new("/nash").unwrap();
        let pubs: Vec<_> = [1, 4]
            .iter()
            .map(|&p| {
                nash_ros::dds::publisher::<Estimates>(
                    &mut node,
                    &names.estimates(p).unwrap(),
                    Estimates::type_name(),
                    nash_msgs::Traffic::Round,
                )
                .unwrap()
            })
            .collect();
        let mut sent = 0;
        while sent < 600 && !s2.load(std::sync::atomic::Ordering::Relaxed) {
            let big = Estimates {
                run_id: String::new(),
                player: 1,
                step: sent,
                stage: 0,
                action: vec![0.0; 2],
                estimates: vec![1.0; 200_000],
                stamp: 0.0,
            };
            let _ = pubs[(sent % 2) as usize].publish(big);
            sent += 1;
            std::thread::sleep(Duration::from_millis(2));
        }
        sent
    });
    let pids: Vec<u32> = run.agents.iter().map(|a| a.id()).collect();
    let mut peak = [0u64; 5];
    let code = loop {
        for (k, &pid) in pids.iter().enumerate() {
            peak[k] = peak[k].max(peak_rss_kb(pid));
        }
        if let Ok(Some(st)) = run.coordinator.try_wait() {
            break st.code();
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = flood.join().unwrap();
    assert_eq!(code, Some(0), "{}", run.coordinator_log());
    for p in 0..5 {
        assert_eq!(wait_child(&mut run.agents[p], Duration::from_secs(10)), Some(0), "{}", run.agent_log(p + 1));
    }
    in_process_reference(&scenario, &local);
    assert!(
        std::fs::read(dist.join("trajectory.csv")).unwrap() == std::fs::read(local.join("trajectory.csv")).unwrap(),
        "the flood changed the run"
    );
    let worst = peak.iter().copied().max().unwrap() / 1024;
    println!(
        "flood: {sent} messages of 1.6 MB; peak RSS of the players {:?} MB",
        peak.iter().map(|k| k / 1024).collect::<Vec<_>>()
    );
    // About 1 GB is sent; a player's peak depends on how far its DDS thread falls behind (75-155
    // MB on an idle machine, 226 MB once under CI load): bounded, not small.
    assert!(worst < 512, "a player's memory grew to {worst} MB under the flood");
    let _ = std::fs::remove_dir_all(&dir);
}
