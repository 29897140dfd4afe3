//! Processes that are suspended and continued (SIGSTOP/SIGCONT: Ctrl-Z and `fg`, a debugger, a
//! frozen container) during distributed runs of the real binaries. A pause below the timeout
//! must leave the run bit-equal to the in-process run; a longer one must end it with a failure
//! that blames the paused process. (RustDDS 0.15.1 ended its event loop on the EINTR that
//! follows SIGCONT; patches/PATCHES.md.)

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::Duration;

use nash_tests::{in_process_reference, machine_shared, shortened, temp_dir, wait_child, DistributedRun};

fn signal(pid: u32, sig: &str) {
    let _ = std::process::Command::new("kill").args([sig, &pid.to_string()]).status();
}

/// Pauses the processes of a run in turn (coordinator, then players 1..5, again and again) for
/// `pause` each, with `gap` between pauses, until the coordinator exits; then checks that the run
/// succeeded and equals the in-process run. Returns the number of pauses.
fn paused_run(tag: &str, domain: u16, horizon: f64, pause: Duration, gap: Duration) -> u32 {
    let dir = temp_dir(tag);
    let scenario = shortened("example1_rise", horizon).write(&dir);
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let mut run = DistributedRun::start(&scenario, 5, domain, &dist, &[], &[], &|_| scenario.clone());
    run.wait_running(Duration::from_millis(200));
    let pids: Vec<u32> = std::iter::once(run.coordinator.id()).chain(run.agents.iter().map(|a| a.id())).collect();
    let stop = Arc::new(AtomicBool::new(false));
    let count = Arc::new(AtomicU32::new(0));
    let pauser = {
        let (stop, count) = (stop.clone(), count.clone());
        std::thread::spawn(move || {
            let mut k = 0;
            while !stop.load(Ordering::Relaxed) {
                let pid = pids[k % pids.len()];
                signal(pid, "-STOP");
                std::thread::sleep(pause);
                signal(pid, "-CONT");
                count.fetch_add(1, Ordering::Relaxed);
                k += 1;
                std::thread::sleep(gap);
            }
        })
    };
    let code = run.wait_coordinator(Duration::from_secs(300));
    stop.store(true, Ordering::Relaxed);
    pauser.join().unwrap();
    assert_eq!(
        code,
        Some(0),
        "{tag}: the coordinator failed after {} pauses:\n{}",
        count.load(Ordering::Relaxed),
        run.coordinator_log()
    );
    for (p, a) in run.agents.iter_mut().enumerate() {
        assert_eq!(
            wait_child(a, Duration::from_secs(15)),
            Some(0),
            "{tag}: player {}:\n{}",
            p + 1,
            run.agent_log(p + 1)
        );
    }
    for p in 1..=5 {
        assert!(
            !run.agent_log(p).contains("poll failed"),
            "{tag}: player {p}'s DDS event loop died:\n{}",
            run.agent_log(p)
        );
    }
    in_process_reference(&scenario, &local);
    let same =
        std::fs::read(dist.join("trajectory.csv")).unwrap() == std::fs::read(local.join("trajectory.csv")).unwrap();
    assert!(same, "{tag}: the paused run differs from the in-process run");
    let _ = std::fs::remove_dir_all(&dir);
    count.load(Ordering::Relaxed)
}

#[test]
fn short_pauses_of_every_process_keep_the_run_bit_equal() {
    let _machine = machine_shared();
    let n = paused_run("pause-short", 36, 2.5, Duration::from_millis(300), Duration::from_millis(150));
    assert!(n >= 20, "only {n} pauses happened during the run");
}

#[test]
fn two_second_pauses_of_every_process_keep_the_run_bit_equal() {
    let _machine = machine_shared();
    let n = paused_run("pause-long", 37, 1.0, Duration::from_secs(2), Duration::from_millis(150));
    assert!(n >= 6, "only {n} pauses happened during the run");
}

#[test]
fn a_pause_longer_than_the_timeout_blames_the_paused_process() {
    let _machine = machine_shared();
    let dir = temp_dir("pause-over");
    let scenario = shortened("example1_rise", 20.0).write(&dir);
    // A player paused 4 s against a 2 s timeout: the coordinator names it.
    let out = dir.join("player");
    let mut run =
        DistributedRun::start(&scenario, 5, 38, &out, &["--timeout", "2"], &["--timeout", "2"], &|_| scenario.clone());
    run.wait_running(Duration::from_millis(500));
    let victim = run.agents[2].id();
    signal(victim, "-STOP");
    let code = run.wait_coordinator(Duration::from_secs(4));
    signal(victim, "-CONT");
    assert_eq!(code, Some(1), "{}", run.coordinator_log());
    let log = run.coordinator_log();
    assert!(log.contains("player 3 stopped answering"), "{log}");
    assert!(!log.contains("player 1 stopped") && !log.contains("player 2,"), "only the paused player is blamed: {log}");
    for p in [0, 1, 3, 4] {
        assert_eq!(wait_child(&mut run.agents[p], Duration::from_secs(10)), Some(1));
        assert!(run.agent_log(p + 1).contains("player 3 stopped answering"), "{}", run.agent_log(p + 1));
    }
    assert_eq!(wait_child(&mut run.agents[2], Duration::from_secs(10)), Some(1), "{}", run.agent_log(3));
    drop(run);

    // The coordinator paused 4 s: the players say it went silent, and so does it, of itself.
    let out = dir.join("coordinator");
    let mut run =
        DistributedRun::start(&scenario, 5, 39, &out, &["--timeout", "2"], &["--timeout", "2"], &|_| scenario.clone());
    run.wait_running(Duration::from_millis(500));
    let c = run.coordinator.id();
    signal(c, "-STOP");
    for p in 0..5 {
        assert_eq!(wait_child(&mut run.agents[p], Duration::from_secs(6)), Some(1), "{}", run.agent_log(p + 1));
        assert!(run.agent_log(p + 1).contains("the coordinator has been silent"), "{}", run.agent_log(p + 1));
    }
    std::thread::sleep(Duration::from_millis(1500));
    signal(c, "-CONT");
    assert_eq!(run.wait_coordinator(Duration::from_secs(10)), Some(1), "{}", run.coordinator_log());
    assert!(
        run.coordinator_log().contains("this process (the coordinator) was suspended for"),
        "{}",
        run.coordinator_log()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
