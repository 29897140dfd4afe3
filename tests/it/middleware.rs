//! The middleware's cost per sample, counted (issue 19, RustDDS patch 12 in patches/PATCHES.md):
//! a best-effort publish is sent from the publishing thread, so the participant's event-loop
//! thread does not wake up for it; every sample still arrives, in order.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use nash_msgs::{Estimates, Names, Traffic};
use nash_tests::machine_shared;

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

/// Context switches (voluntary + involuntary) of thread `tid` of this process so far.
fn switches(tid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).expect("thread status");
    status
        .lines()
        .filter(|l| l.starts_with("voluntary_ctxt_switches") || l.starts_with("nonvoluntary_ctxt_switches"))
        .filter_map(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        .sum()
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
    let _m = machine_shared();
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
