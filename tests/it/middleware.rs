//! The middleware's cost per sample, counted (issue 19): a best-effort publish is sent from the
//! publishing thread, so the participant's event-loop thread does not wake up for it (RustDDS
//! patch 12 in patches/PATCHES.md), and every sample still arrives, in order; a round is handled
//! on the DDS thread that received it (`nash_ros::arrival`), so it wakes no node's own thread.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use nash_msgs::{Estimates, Names, Traffic};
use nash_tests::{machine_shared, shortened, temp_dir, wait_child, DistributedRun};

/// The ids of this process's RustDDS event-loop threads ("RustDDS Participant N event loop",
/// cut to 15 characters in /proc).
fn event_loop_threads() -> BTreeSet<u32> {
    std::fs::read_dir("/proc/self/task")
        .expect("/proc/self/task")
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let tid: u32 = e.file_name().to_str()?.parse().ok()?;
            let comm = std::fs::read_to_string(e.path().join("comm")).ok()?;
            comm.starts_with("RustDDS Partici").then_some(tid)
        })
        .collect()
}

/// Voluntary context switches of thread `tid` of this process so far: the times it went to
/// sleep, so the times it was woken (the involuntary ones are preemptions, which count how busy
/// the machine is, not what woke the thread).
fn switches(tid: u32) -> u64 {
    thread_switches("self", tid).expect("thread status")
}

/// Voluntary context switches of thread `tid` of process `pid` ("self": this one) so far; None
/// once it is gone.
fn thread_switches(pid: &str, tid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/status")).ok()?;
    let n = status
        .lines()
        .filter(|l| l.starts_with("voluntary_ctxt_switches"))
        .filter_map(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        .sum();
    Some(n)
}

fn estimates(step: u64) -> Estimates {
    Estimates {
        run_id: "middleware".into(),
        player: 1,
        step,
        stage: 0,
        action: vec![0.5; 2],
        estimates: vec![0.25; 10],
        stamp: 0.0,
    }
}

#[test]
fn a_best_effort_publish_does_not_wake_the_event_loop_and_every_sample_arrives_in_order() {
    // Alone: a reader descheduled for four publishes (its history depth) loses one.
    let _m = nash_tests::machine_alone();
    let domain = 44;
    let net = nash_ros::dds::Network::Loopback;
    let off = &mut nash_ros::security::Security::Off;
    let before = event_loop_threads();
    let tx = nash_ros::dds::context(domain, &net, off).expect("participant");
    let writer_loop: Vec<u32> = event_loop_threads().difference(&before).copied().collect();
    assert_eq!(writer_loop.len(), 1, "one event-loop thread for the publishing participant: {writer_loop:?}");
    let writer_loop = writer_loop[0];
    let rx = nash_ros::dds::context(domain, &net, off).expect("participant");
    let names = Names::new("/nash_middleware").unwrap();
    let mut tn = nash_ros::dds::new_node(&tx, "/nash_middleware", "tx").unwrap();
    let mut rn = nash_ros::dds::new_node(&rx, "/nash_middleware", "rx").unwrap();
    let topic = names.estimates(1).unwrap();
    let publisher =
        nash_ros::dds::publisher::<Estimates>(&mut tn, &topic, Estimates::type_name(), Traffic::Round).unwrap();
    let sub =
        nash_ros::dds::subscription::<Estimates>(&mut rn, &topic, Estimates::type_name(), Traffic::Round).unwrap();

    // Matched once a sample gets through (steps from 1,000,000 up, told apart below).
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut warm = 1_000_000;
    'matched: loop {
        assert!(Instant::now() < deadline, "the subscription never heard the publisher within 20 s");
        publisher.publish(estimates(warm)).unwrap();
        warm += 1;
        std::thread::sleep(Duration::from_millis(20));
        if let Ok(Some(_)) = sub.take() {
            break 'matched;
        }
    }
    // Let discovery's last traffic settle, then drain what is left of the warm-up.
    std::thread::sleep(Duration::from_millis(300));
    while let Ok(Some(_)) = sub.take() {}

    let count = 300;
    let woken_before = switches(writer_loop);
    let mut got = Vec::with_capacity(count);
    for step in 0..count as u64 {
        publisher.publish(estimates(step)).unwrap();
        std::thread::sleep(Duration::from_millis(1));
        while let Ok(Some((m, _))) = sub.take() {
            got.push(m.step);
        }
    }
    let woken = switches(writer_loop) - woken_before;
    let end = Instant::now() + Duration::from_secs(2);
    while got.len() < count && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(5));
        while let Ok(Some((m, _))) = sub.take() {
            got.push(m.step);
        }
    }
    println!("{count} best-effort publishes 1 ms apart: the publisher's event loop was switched to {woken} times; {} samples arrived", got.len());
    assert!(got.windows(2).all(|w| w[0] < w[1]), "samples out of order or repeated: {got:?}");
    assert_eq!(got.len(), count, "samples lost on loopback: {} of {count} arrived", got.len());
    // Before the patch each publish woke the event loop (one switch or more per sample); now it
    // wakes only for its own timers and discovery.
    assert!(woken < count as u64 / 5, "the event loop woke {woken} times for {count} publishes");
}

#[test]
fn a_round_wakes_no_node_thread() {
    // Each process's node runs on its main thread (a current-thread tokio runtime); the round
    // traffic is handled on the DDS thread that received it. Before, every process's main
    // thread woke for each round (a player for its measurement, the coordinator for each
    // control): 4,001 rounds meant 4,000 switches or more of each. Now it wakes for its timers,
    // the status and what the round moves earlier.
    let _m = machine_shared();
    let dir = temp_dir("middleware-arrival");
    let scenario = shortened("example1_rise", 1.0).write(&dir);
    let out = dir.join("run");
    let mut run = DistributedRun::start(&scenario, 5, 46, &out, &["--no-plots"], &[], &|_| scenario.clone());
    let pids: Vec<u32> = std::iter::once(&run.coordinator).chain(&run.agents).map(|c| c.id()).collect();
    // The last count seen of each process's main thread (its tid is its pid), sampled until
    // the process is gone.
    let mut last = vec![0u64; pids.len()];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(120) {
        let mut alive = false;
        for (i, &pid) in pids.iter().enumerate() {
            if let Some(n) = thread_switches(&pid.to_string(), pid) {
                last[i] = n;
                alive = true;
            }
        }
        if !alive || run.coordinator.try_wait().ok().flatten().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let code = run.wait_coordinator(Duration::from_secs(30));
    assert_eq!(code, Some(0), "coordinator failed:\n{}", run.coordinator_log());
    for (p, a) in run.agents.iter_mut().enumerate() {
        assert_eq!(wait_child(a, Duration::from_secs(10)), Some(0), "player {}:\n{}", p + 1, run.agent_log(p + 1));
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).unwrap();
    let rounds = s["rounds"].as_u64().expect("rounds");
    println!("{rounds} rounds: main-thread switches of the coordinator and players 1-5: {last:?}");
    assert_eq!(rounds, 4001);
    // What is left: start-up and status for all; the coordinator's retransmission timer, set
    // at each round's send (an RTO of about 1 ms), which fires (stale) every RTO or so and is
    // set again. Its fires grow with the run's wall time, but the RTO is at least the smoothed
    // round time (RFC 6298), so they stay below about one per round at any speed: the bound is
    // per round (1,259 were measured on an idle machine; the old shell woke 11,423 times,
    // 2.9 per round, for each control).
    let (coordinator, players) = (last[0], &last[1..]);
    assert!(coordinator < 2 * rounds, "the coordinator's main thread switched {coordinator} times in {rounds} rounds");
    for (i, n) in players.iter().enumerate() {
        assert!(*n < rounds / 10, "player {}'s main thread switched {n} times in {rounds} rounds", i + 1);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
