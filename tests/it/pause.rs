//! Processes that are suspended and continued (SIGSTOP/SIGCONT: Ctrl-Z and `fg`, a debugger, a
//! frozen container) during distributed runs of the real binaries. A pause below the timeout
//! must leave the run bit-equal to the in-process run; a longer one must end it with a failure
//! that blames the paused process. (RustDDS 0.15.1 ended its event loop on the EINTR that
//! follows SIGCONT; patches/PATCHES.md.)

use std::time::Duration;

use nash_tests::{in_process_reference, machine_shared, shortened, temp_dir, wait_child, DistributedRun};

/// The scheduling state of process `pid` (the third field of `/proc/<pid>/stat`: `R`, `S`, `T`
/// stopped, `Z` exited but not reaped, ...), or None when it is gone.
fn process_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name, in parentheses, may hold spaces: the state follows its last `)`.
    stat.rsplit_once(')')?.1.trim_start().chars().next()
}

/// Suspends `pid` (SIGSTOP) and waits until the kernel says it is stopped (at most 10 s, however
/// loaded the machine: delivery needs the process scheduled once). False if it never stopped.
fn suspend(pid: u32) -> bool {
    // SAFETY: kill(2) with a pid this test started; no memory is shared.
    unsafe { libc::kill(pid as libc::pid_t, libc::SIGSTOP) };
    let start = std::time::Instant::now();
    loop {
        match process_state(pid) {
            Some('T') | Some('t') => return true,
            None | Some('Z') | Some('X') => return false,
            _ if start.elapsed() > Duration::from_secs(10) => return false,
            _ => std::thread::sleep(Duration::from_millis(1)),
        }
    }
}

fn resume(pid: u32) {
    // SAFETY: as in `suspend`.
    unsafe { libc::kill(pid as libc::pid_t, libc::SIGCONT) };
}

/// Exactly `pauses` pauses, one process after another (the coordinator, then players 1..5, again
/// and again), `pause` each with `gap` between them. Returns how many took effect: a pause counts
/// only when the kernel showed the process stopped.
fn pause_in_turn(pids: &[u32], pauses: u32, pause: Duration, gap: Duration) -> u32 {
    let mut applied = 0;
    for k in 0..pauses as usize {
        let pid = pids[k % pids.len()];
        if suspend(pid) {
            applied += 1;
        }
        std::thread::sleep(pause);
        resume(pid);
        std::thread::sleep(gap);
    }
    applied
}

/// Pauses the processes of a run in turn, `pauses` times, and checks that every pause fell inside
/// the run, that the run succeeded and that it equals the in-process run.
///
/// Whatever the machine's speed, the run outlasts the pauses: it is paced
/// (`--real-time-factor`), so it cannot end before `horizon / factor` s of wall time, and that is
/// set to twice what the pauses take (a lockstep round waits for every process, so a slow or
/// loaded machine only makes the run longer). The verdict is about the run under exactly
/// `pauses` pauses, never about how many fitted in.
fn paused_run(tag: &str, domain: u16, horizon: f64, pauses: u32, pause: Duration, gap: Duration) {
    let pausing = (pause + gap).as_secs_f64() * pauses as f64;
    let factor = horizon / (2.0 * pausing);
    let dir = temp_dir(tag);
    let scenario = shortened("example1_rise", horizon).write(&dir);
    let (dist, local) = (dir.join("distributed"), dir.join("in_process"));
    let rtf = format!("{factor}");
    let mut run =
        DistributedRun::start(&scenario, 5, domain, &dist, &["--real-time-factor", &rtf], &[], &|_| scenario.clone());
    run.wait_running(Duration::from_millis(200));
    let pids: Vec<u32> = std::iter::once(run.coordinator.id()).chain(run.agents.iter().map(|a| a.id())).collect();
    let applied = pause_in_turn(&pids, pauses, pause, gap);
    let ended_early = run.coordinator.try_wait().ok().flatten();
    assert_eq!(
        applied,
        pauses,
        "{tag}: only {applied} of {pauses} pauses stopped their process:\n{}",
        run.coordinator_log()
    );
    assert!(
        ended_early.is_none(),
        "{tag}: the run ended ({ended_early:?}) before its {pauses} pauses were over, although paced to last {:.1} s:\n{}",
        horizon / factor,
        run.coordinator_log()
    );
    let code = run.wait_coordinator(Duration::from_secs(300));
    assert_eq!(code, Some(0), "{tag}: the coordinator failed after {pauses} pauses:\n{}", run.coordinator_log());
    for (p, a) in run.agents.iter_mut().enumerate() {
        assert_eq!(
            wait_child(a, Duration::from_secs(60)),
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
}

#[test]
fn short_pauses_of_every_process_keep_the_run_bit_equal() {
    let _machine = machine_shared();
    paused_run("pause-short", 36, 2.5, 20, Duration::from_millis(300), Duration::from_millis(150));
}

#[test]
fn two_second_pauses_of_every_process_keep_the_run_bit_equal() {
    let _machine = machine_shared();
    paused_run("pause-long", 37, 1.0, 6, Duration::from_secs(2), Duration::from_millis(150));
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
    assert!(suspend(victim), "player 3 did not stop");
    // The coordinator ends the run 2 s after the round it waits for; the limit only bounds a hang.
    let code = run.wait_coordinator(Duration::from_secs(60));
    resume(victim);
    assert_eq!(code, Some(1), "{}", run.coordinator_log());
    let log = run.coordinator_log();
    assert!(log.contains("player 3 stopped answering"), "{log}");
    // The culprits are listed before "stopped answering" (`...: player 2, player 3 stopped
    // answering: ...`); the players that waited for them may follow in parentheses, as many as
    // the timing makes, and are not blamed.
    for line in log.lines().filter(|l| l.contains(" stopped answering")) {
        let before = &line[..line.find(" stopped answering").unwrap()];
        let culprits = before.rsplit(": ").next().unwrap_or(before);
        assert_eq!(culprits, "player 3", "only the paused player is blamed: {log}");
    }
    for p in [0, 1, 3, 4] {
        assert_eq!(wait_child(&mut run.agents[p], Duration::from_secs(60)), Some(1));
        assert!(run.agent_log(p + 1).contains("player 3 stopped answering"), "{}", run.agent_log(p + 1));
    }
    assert_eq!(wait_child(&mut run.agents[2], Duration::from_secs(60)), Some(1), "{}", run.agent_log(3));
    drop(run);

    // The coordinator paused 4 s: the players say it went silent, and so does it, of itself.
    let out = dir.join("coordinator");
    let mut run =
        DistributedRun::start(&scenario, 5, 39, &out, &["--timeout", "2"], &["--timeout", "2"], &|_| scenario.clone());
    run.wait_running(Duration::from_millis(500));
    let c = run.coordinator.id();
    assert!(suspend(c), "the coordinator did not stop");
    for p in 0..5 {
        assert_eq!(wait_child(&mut run.agents[p], Duration::from_secs(60)), Some(1), "{}", run.agent_log(p + 1));
        assert!(run.agent_log(p + 1).contains("the coordinator has been silent"), "{}", run.agent_log(p + 1));
    }
    std::thread::sleep(Duration::from_millis(1500));
    resume(c);
    assert_eq!(run.wait_coordinator(Duration::from_secs(60)), Some(1), "{}", run.coordinator_log());
    assert!(
        run.coordinator_log().contains("this process (the coordinator) was suspended for"),
        "{}",
        run.coordinator_log()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
