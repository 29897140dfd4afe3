//! The lockstep machines through the simulated network ([`crate::net`]): one
//! [`lockstep::Coordinator`] and N [`lockstep::Player`](PlayerProtocol)s, no DDS, no threads,
//! virtual time. Every round message can be lost, duplicated, delayed and reordered at random
//! (seeded; the seed is printed on failure); status and join messages, which ride on reliable
//! QoS, are delayed, duplicated and reordered but not lost. Properties, each over many seeds:
//! - with any schedule that eventually delivers, the run equals the in-process run bit for bit;
//! - a crashed player or coordinator makes every survivor end with a named failure within its
//!   timeout;
//! - no schedule makes a machine panic or wait forever (every run ends within a bound of
//!   virtual time and of steps).

use nash_agent::proto::lockstep::Player as PlayerProtocol;
use nash_agent::proto::{Config as PlayerConfig, Machine, Outcome as PlayerOutcome, Transmit as PlayerTransmit};
use nash_agent::scenario::Scenario;
use nash_coordinator::proto::lockstep::{self, Run as CoordinatorRun};
use nash_coordinator::proto::{Machine as _, Transmit as CoordinatorTransmit};
use nash_coordinator::Recorder;
use nash_msgs::{Control, Estimates, Join, Measurement, Peer, RunStatus};
use nash_tests::{load, shortened, Rng};

use crate::net::{Faults, Net};

/// Round traffic lost with probability `loss`, any message duplicated with probability
/// `duplication`, delays uniform in [min, max] µs (different delays reorder messages).
fn faults(loss: f64, duplication: f64, min_delay_us: u64, max_delay_us: u64) -> Faults {
    let (min_delay, max_delay) = (min_delay_us as f64 * 1e-6, max_delay_us as f64 * 1e-6);
    Faults { loss, duplication, min_delay, max_delay, reliable_in_order: false }
}

const CLEAN: Faults =
    Faults { loss: 0.0, duplication: 0.0, min_delay: 50e-6, max_delay: 50e-6, reliable_in_order: false };

/// Who receives what.
#[derive(Debug, Clone)]
enum Delivery {
    Join(Peer, Join),
    Control(usize, Peer, Control),
    /// Estimates of player `.1` to the coordinator (while it watches).
    EstimatesToCoordinator(usize, Peer, Estimates),
    Status(usize, Peer, RunStatus),
    Measurement(usize, Peer, Measurement),
    /// Estimates of player `.1` to player `.0`.
    Estimates(usize, usize, Estimates),
}

struct Sim {
    net: Net<Delivery>,
    coordinator: lockstep::Coordinator,
    coordinator_alive: bool,
    players: Vec<PlayerProtocol>,
    alive: Vec<bool>,
    neighbours: Vec<Vec<usize>>,
    /// When each machine ended (virtual s).
    coordinator_ended_at: Option<f64>,
    player_ended_at: Vec<Option<f64>>,
    /// A suspended machine (SIGSTOP) runs nothing until then (virtual s): index 0 is the
    /// coordinator, i + 1 player i. What reaches it meanwhile waits, as in a socket buffer.
    paused_until: Vec<f64>,
    /// Simulated times published on /clock, in order.
    clock: Vec<f64>,
}

const COORDINATOR: Peer = Peer([0xc0; 12]);

fn player_peer(i: usize) -> Peer {
    Peer([i as u8 + 1; 12])
}

impl Sim {
    fn new(s: &Scenario, x_star: Vec<f64>, seed: u64, faults: Faults) -> Sim {
        let timeout = 5.0;
        let mut cc = lockstep::Config::new(format!("sim-{seed}"));
        cc.common.timeout = timeout;
        cc.common.startup_timeout = 30.0;
        let coordinator = lockstep::Coordinator::new(s, x_star, cc, 0.0);
        let players = (0..s.players)
            .map(|i| {
                let cfg = PlayerConfig {
                    scenario_hash: s.hash.clone(),
                    node_name: format!("/sim/player_{}", i + 1),
                    run_id: None,
                    timeout,
                    startup_timeout: 30.0,
                    join_interval: 0.2,
                };
                PlayerProtocol::new(s.player_spec(i), cfg, 0.0)
            })
            .collect();
        Sim {
            net: Net::new(0.0, seed, faults),
            coordinator,
            coordinator_alive: true,
            players,
            alive: vec![true; s.players],
            neighbours: (0..s.players).map(|i| s.graph.neighbours(i).iter().map(|&(k, _)| k).collect()).collect(),
            coordinator_ended_at: None,
            player_ended_at: vec![None; s.players],
            paused_until: vec![0.0; s.players + 1],
            clock: Vec::new(),
        }
    }

    /// Puts a delivery on the wire, with the network's faults (`round`: round traffic).
    fn send(&mut self, d: Delivery, round: bool) {
        self.net.send(d, round);
    }

    /// Moves everything the machines want to publish onto the wire.
    fn flush(&mut self) {
        if self.coordinator_alive {
            while let Some(t) = self.coordinator.poll_transmit() {
                match t {
                    CoordinatorTransmit::Measurement(i, m) => self.send(Delivery::Measurement(i, COORDINATOR, m), true),
                    CoordinatorTransmit::Status(st) => {
                        for i in 0..self.players.len() {
                            self.send(Delivery::Status(i, COORDINATOR, st.clone()), false);
                        }
                    }
                    CoordinatorTransmit::Clock(c) => {
                        self.clock.push(c.clock.sec as f64 + c.clock.nanosec as f64 * 1e-9)
                    }
                }
            }
        }
        for i in 0..self.players.len() {
            if !self.alive[i] {
                continue;
            }
            while let Some(t) = self.players[i].poll_transmit() {
                match t {
                    PlayerTransmit::Join(j) => self.send(Delivery::Join(player_peer(i), j), false),
                    PlayerTransmit::Control(c) => self.send(Delivery::Control(i, player_peer(i), c), true),
                    PlayerTransmit::Estimates(e) => {
                        for k in self.neighbours[i].clone() {
                            self.send(Delivery::Estimates(k, i, e.clone()), true);
                        }
                        if self.coordinator.watching_estimates() {
                            self.send(Delivery::EstimatesToCoordinator(i, player_peer(i), e), true);
                        }
                    }
                    PlayerTransmit::Report(_) => panic!("a lockstep player sent a real-time report"),
                    PlayerTransmit::Command(_) => panic!("a lockstep player sent a robot command"),
                }
            }
        }
    }

    fn deliver(&mut self, d: Delivery) {
        let target = match &d {
            Delivery::Join(..) | Delivery::Control(..) | Delivery::EstimatesToCoordinator(..) => 0,
            Delivery::Status(i, ..) | Delivery::Measurement(i, ..) | Delivery::Estimates(i, ..) => i + 1,
        };
        if self.paused_until[target] > self.net.now {
            // Held until the process runs again.
            return self.net.deliver_at(self.paused_until[target], d);
        }
        let now = self.net.now;
        match d {
            Delivery::Join(p, j) if self.coordinator_alive => self.coordinator.handle_join(now, p, j),
            Delivery::Control(i, p, c) if self.coordinator_alive => self.coordinator.handle_control(now, i, p, c),
            Delivery::EstimatesToCoordinator(i, p, e) if self.coordinator_alive => {
                self.coordinator.handle_estimates(now, i, p, e)
            }
            Delivery::Status(i, p, st) if self.alive[i] => self.players[i].handle_status(now, p, st),
            Delivery::Measurement(i, p, m) if self.alive[i] => self.players[i].handle_measurement(now, p, m),
            Delivery::Estimates(i, k, e) if self.alive[i] => {
                self.players[i].handle_estimates(now, Some(player_peer(k)), k, e)
            }
            _ => {}
        }
    }

    fn record_ends(&mut self) {
        if self.coordinator_alive && self.coordinator_ended_at.is_none() && self.coordinator.is_finished() {
            self.coordinator_ended_at = Some(self.net.now);
        }
        for i in 0..self.players.len() {
            if self.alive[i] && self.player_ended_at[i].is_none() && self.players[i].outcome().is_some() {
                self.player_ended_at[i] = Some(self.net.now);
            }
        }
    }

    fn all_ended(&self) -> bool {
        (!self.coordinator_alive || self.coordinator_ended_at.is_some())
            && (0..self.players.len()).all(|i| !self.alive[i] || self.player_ended_at[i].is_some())
    }

    /// The earliest timer of a live machine (virtual s).
    fn next_timer(&self) -> Option<f64> {
        let c = if self.coordinator_alive {
            self.coordinator.poll_timeout().map(|t| t.max(self.paused_until[0]))
        } else {
            None
        };
        let p = (0..self.players.len())
            .filter(|&i| self.alive[i])
            .filter_map(|i| self.players[i].poll_timeout().map(|t| t.max(self.paused_until[i + 1])));
        c.into_iter().chain(p).min_by(f64::total_cmp)
    }

    /// Runs until every live machine has ended; `crash` = (virtual s, None: coordinator, Some(i): player i).
    /// Panics (with the seed in the message of the caller) if it takes more than `limit` s.
    fn run(&mut self, limit: f64, crash: Option<(f64, Option<usize>)>) {
        let mut crashed = false;
        let mut iterations: u64 = 0;
        loop {
            self.flush();
            self.record_ends();
            if self.all_ended() {
                return;
            }
            iterations += 1;
            assert!(iterations < 50_000_000, "no progress: the machines loop without ending");
            let next_msg = self.net.next_at();
            let next_timer = self.next_timer();
            let next_crash = crash.filter(|_| !crashed).map(|(at, _)| at);
            let Some(at) = [next_msg, next_timer, next_crash].into_iter().flatten().min_by(f64::total_cmp) else {
                panic!("deadlock: nothing in flight, no timer, and not every machine has ended");
            };
            assert!(at <= limit, "the run did not end within {limit} s of virtual time");
            self.net.now = self.net.now.max(at);
            if next_crash == Some(at) {
                crashed = true;
                match crash.unwrap().1 {
                    None => self.coordinator_alive = false,
                    Some(i) => self.alive[i] = false,
                }
                continue;
            }
            if next_msg == Some(at) {
                let d = self.net.due().expect("due");
                self.deliver(d);
                continue;
            }
            self.fire_timers();
        }
    }

    fn fire_timers(&mut self) {
        let now = self.net.now;
        if self.coordinator_alive
            && self.paused_until[0] <= self.net.now
            && self.coordinator.poll_timeout().is_some_and(|t| t <= now)
        {
            self.coordinator.handle_timeout(now);
        }
        for i in 0..self.players.len() {
            if self.alive[i]
                && self.paused_until[i + 1] <= self.net.now
                && self.players[i].poll_timeout().is_some_and(|t| t <= now)
            {
                self.players[i].handle_timeout(now);
            }
        }
    }
}

/// A scenario of the paper, shortened, with the output every step, so that every sample is compared.
fn every_step(name: &str, horizon: f64) -> Scenario {
    shortened(name, horizon).with("output_every", "0.001").scenario()
}

/// A generated game nobody tuned: N players on a ring with random chords, n = 1 or 2, quadratic
/// costs with random couplings (diagonally dominant, so strongly monotone), random disturbances,
/// a random observer and a random outage.
fn generated(seed: u64) -> Scenario {
    let mut r = Rng::new(seed ^ 0xabcdef);
    let np = 3 + r.below(4) as usize;
    let dim = 1 + r.below(2) as usize;
    let mut edges: Vec<(usize, usize)> = (1..=np).map(|i| (i, i % np + 1)).collect();
    for _ in 0..r.below(3) {
        let (a, b) = (1 + r.below(np as u64) as usize, 1 + r.below(np as u64) as usize);
        if a != b && !edges.iter().any(|&(p, q)| (p, q) == (a, b) || (p, q) == (b, a)) {
            edges.push((a, b));
        }
    }
    let v = |i: usize, k: usize| format!("x{i}_{k}");
    let mut costs = Vec::new();
    for i in 1..=np {
        let mut terms = Vec::new();
        for k in 1..=dim {
            let c = (r.unit() * 4.0 - 2.0) * 100.0;
            terms.push(format!("{:.1}*({} - {:.2})^2", 1.0 + r.unit() * 2.0, v(i, k), c.round() / 100.0));
            let j = 1 + (i + r.below(np as u64 - 1) as usize) % np;
            terms.push(format!("{:.2}*{}*{}", r.unit() * 0.6 - 0.3, v(i, k), v(j, k)));
        }
        costs.push(format!("  - formula: \"{}\"", terms.join(" + ")));
    }
    let disturbance: Vec<String> =
        (0..np * dim).map(|c| format!("\"{:.1}*sin({}*t)\"", r.unit() * 3.0, 1 + c % 4)).collect();
    let x0: Vec<String> = (0..np * dim).map(|_| format!("{:.1}", r.unit() * 10.0 - 5.0)).collect();
    let strategy = match r.below(3) {
        0 => "  observer: pi\n  theta: 15\n  sigma: 100\n  k1: 2\n  k2: 1\n".to_string(),
        1 => "  observer: rise\n  theta: 15\n  ks: 40\n  c: 40\n  beta: 20\n".to_string(),
        _ => "  observer: gradient\n  theta: 15\n".to_string(),
    };
    let (from, to) = (r.unit() * 0.02, 0.02 + r.unit() * 0.03);
    let method = if r.chance(0.5) { "rk4" } else { "euler" };
    let text = format!(
        "name: generated_{seed}\nplayers: {np}\ndim: {dim}\ninitial_action: [{}]\ncosts:\n{}\ngraph:\n  edges: [{}]\nplant:\n  disturbance: [{}]\nstrategy:\n{strategy}communication:\n  outages:\n    - {{from: {from:.4}, to: {to:.4}, links: [[1, 2]]}}\nintegration:\n  method: {method}\n  dt: 0.001\n  horizon: 0.06\n",
        x0.join(", "),
        costs.join("\n"),
        edges.iter().map(|(a, b)| format!("[{a}, {b}]")).collect::<Vec<_>>().join(", "),
        disturbance.join(", "),
    );
    Scenario::from_yaml(&text, "generated")
        .unwrap_or_else(|e| panic!("generated scenario {seed} is invalid: {e}\n{text}"))
}

fn x_star(s: &Scenario) -> Vec<f64> {
    nash_agent::Game { players: s.players, dim: s.dim, costs: &s.costs }.solve_nash(&s.initial_action).unwrap().x
}

fn reference(s: &Scenario) -> Recorder {
    let done = nash_coordinator::sim::in_process::run(s, x_star(s), |_, _| {});
    assert!(done.failure.is_none(), "{}: the in-process reference failed: {:?}", s.name, done.failure);
    done.lockstep.recorder
}

fn assert_bit_equal(a: &Recorder, b: &Recorder, what: &str) {
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(a.samples.len(), b.samples.len(), "{what}: number of samples");
    assert_eq!(bits(&a.ne_errors), bits(&b.ne_errors), "{what}: ||x - x*|| at every step");
    assert_eq!(bits(&a.observer_errors), bits(&b.observer_errors), "{what}: ||z - ẑ|| at every step");
    for (p, q) in a.samples.iter().zip(&b.samples) {
        assert_eq!(p.t.to_bits(), q.t.to_bits(), "{what}: sample times");
        assert_eq!(bits(&p.x), bits(&q.x), "{what}: x at t = {}", p.t);
        assert_eq!(bits(&p.z_hat), bits(&q.z_hat), "{what}: ẑ at t = {}", p.t);
        assert_eq!(p.consensus_error.to_bits(), q.consensus_error.to_bits(), "{what}: consensus error at t = {}", p.t);
    }
    assert_eq!(bits(&a.final_action), bits(&b.final_action), "{what}: x(T)");
}

/// Runs one seeded schedule to the end and checks the properties of a run without crashes.
fn delivered_run(s: &Scenario, reference: &Recorder, seed: u64, faults: Faults) -> CoordinatorRun {
    let mut sim = Sim::new(s, reference.x_star.clone(), seed, faults);
    let what = format!("{} seed {seed} ({faults:?})", s.name);
    let limit = 600.0; // s of virtual time
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| sim.run(limit, None)));
    if let Err(e) = r {
        panic!(
            "{what}: {}",
            e.downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        );
    }
    let clock = std::mem::take(&mut sim.clock);
    let run = sim.finish_well(&what);
    assert_eq!(run.messages.refused, 0, "{what}: nothing is refused in a run of honest machines");
    assert_bit_equal(&run.lockstep.recorder, reference, &what);
    // /clock: t = 0 first, then every output sample to T, once each.
    let stride = s.integration.output_stride;
    let want: Vec<f64> = (0..=s.integration.steps)
        .filter(|k| k % stride == 0)
        .map(|k| (k as f64 * s.integration.dt * 1e9).round() * 1e-9)
        .collect();
    assert_eq!(clock.len(), want.len(), "{what}: /clock samples {clock:?}");
    for (c, w) in clock.iter().zip(&want) {
        assert!((c - w).abs() < 1e-9, "{what}: /clock {clock:?}, want {want:?}");
    }
    run
}

#[test]
fn clean_network_is_bit_equal_for_the_paper_cases() {
    for name in ["example1_pi", "example1_rise_loss", "example2_pi_loss", "example2_rise"] {
        let s = every_step(name, 0.05);
        let r = reference(&s);
        let run = delivered_run(&s, &r, 1, CLEAN);
        assert_eq!(run.retransmissions, 0, "{name}: a clean network needs no retransmission");
        assert_eq!(run.rounds, 4 * 50 + 1);
    }
}

#[test]
fn lossy_duplicating_reordering_networks_are_bit_equal() {
    let cases = ["example1_rise_loss", "example2_pi", "example2_rise_loss", "example1_pi_loss"];
    let faults =
        [faults(0.05, 0.05, 20, 400), faults(0.2, 0.0, 50, 80), faults(0.0, 0.3, 1, 2000), faults(0.4, 0.2, 10, 5000)];
    let mut retransmitted = 0;
    for seed in 0..200u64 {
        let name = cases[seed as usize % cases.len()];
        let s = every_step(name, 0.02);
        let r = reference(&s);
        retransmitted += delivered_run(&s, &r, seed, faults[(seed / 4) as usize % faults.len()]).retransmissions;
    }
    assert!(retransmitted > 0, "the lossy schedules did exercise retransmission");
}

#[test]
fn generated_games_are_bit_equal_under_faults() {
    for seed in 0..60u64 {
        let s = generated(seed);
        let r = reference(&s);
        let faults = faults(0.1 * (seed % 3) as f64, 0.1, 10, 300 + 100 * seed);
        delivered_run(&s, &r, seed, faults);
    }
}

#[test]
fn a_crashed_player_is_named_and_every_survivor_ends_within_the_timeout() {
    for seed in 0..40u64 {
        let s = every_step(["example1_rise", "example2_pi_loss", "example1_pi"][seed as usize % 3], 0.05);
        let r = reference(&s);
        let mut sim = Sim::new(&s, r.x_star.clone(), seed, faults(0.05, 0.05, 20, 300));
        let victim = (seed as usize) % s.players;
        // Somewhere in the run.
        sim.run_until(|sim| sim.coordinator.is_running());
        let at = sim.net.now + sim.net.rng.below(20_000) as f64 * 1e-6;
        sim.run(60.0, Some((at, Some(victim))));
        let what = format!("seed {seed}: player {} crashed at {at} s", victim + 1);
        let end = sim.coordinator_ended_at.expect("the coordinator ended");
        let now = sim.net.now;
        let run = sim.coordinator.finish(now);
        let failure = run.failure.clone().unwrap_or_else(|| panic!("{what}: the run did not fail"));
        assert!(
            failure.starts_with(&format!("player {} stopped answering", victim + 1)),
            "{what}: the failure names the victim, and only it: {failure}"
        );
        assert!(end <= at + 5.5 + 1.0, "{what}: the coordinator ended {} s after the crash", end - at);
        for i in (0..s.players).filter(|&i| i != victim) {
            let o = sim.players[i].outcome().unwrap_or_else(|| panic!("{what}: player {} never ended", i + 1));
            assert!(
                matches!(o, PlayerOutcome::CoordinatorFailed(m) if m.contains(&format!("player {}", victim + 1))),
                "{what}: player {} ended with {o:?}",
                i + 1
            );
            assert!(sim.player_ended_at[i].unwrap() <= end + 1.0, "{what}: player {} ended late", i + 1);
        }
    }
}

#[test]
fn a_crashed_coordinator_ends_every_player_within_the_timeout() {
    for seed in 0..30u64 {
        let s = every_step(["example2_rise", "example1_pi_loss"][seed as usize % 2], 0.05);
        let r = reference(&s);
        let mut sim = Sim::new(&s, r.x_star.clone(), seed, faults(0.02, 0.02, 20, 200));
        // Before the run (seed 0) or in it.
        if seed > 0 {
            sim.run_until(|sim| sim.coordinator.is_running());
        }
        let at = sim.net.now + sim.net.rng.below(20_000) as f64 * 1e-6;
        sim.run(60.0, Some((at, None)));
        for i in 0..s.players {
            let what = format!("seed {seed}: coordinator crashed at {at} s; player {}", i + 1);
            let o = sim.players[i].outcome().unwrap_or_else(|| panic!("{what} never ended"));
            let ended = sim.player_ended_at[i].unwrap();
            match o {
                PlayerOutcome::CoordinatorSilent { .. } => {
                    assert!(ended <= at + 5.0 + 1e-3, "{what}: ended {} s after", ended - at)
                }
                // Crashed before the run began: the start-up timeout.
                PlayerOutcome::NotAdmitted { .. } => {}
                other => panic!("{what}: {other:?}"),
            }
        }
    }
}

/// Messages from a participant that is not the pinned one never change a run.
#[test]
fn impostor_controls_and_measurements_are_refused() {
    let s = every_step("example1_rise", 0.02);
    let r = reference(&s);
    let mut sim = Sim::new(&s, r.x_star.clone(), 7, CLEAN);
    let rogue = Peer([0xee; 12]);
    // Run until the rounds are under way, then inject forged traffic for every round.
    let mut forged = 0;
    sim.run_until(|sim| sim.coordinator.is_running());
    while !sim.all_ended() {
        let round = sim.coordinator.lockstep().round();
        let now = sim.net.now;
        let c = Control {
            run_id: "sim-7".into(),
            player: 2,
            step: round.step,
            stage: round.stage as u8,
            u: vec![9.0; 2],
            z_hat: vec![9.0; 2],
            estimates: if round.stage == 0 { vec![9.0; 10] } else { vec![] },
            stamp: 0.0,
        };
        sim.coordinator.handle_control(now, 1, rogue, c);
        let m = Measurement {
            run_id: "sim-7".into(),
            player: 3,
            step: round.step,
            stage: round.stage as u8,
            last: false,
            t: round.t,
            action: vec![7.0; 2],
            neighbours: vec![2, 4],
            neighbour_actions: vec![7.0; 4],
            stamp: 0.0,
        };
        sim.players[2].handle_measurement(now, rogue, m);
        forged += 2;
        sim.step_once();
        assert!(forged < 20_000_000, "the run does not end at {} s", sim.net.now);
    }
    let refused = sim.coordinator.counts().refused + sim.players[2].counts().refused;
    let now = sim.net.now;
    let run = sim.coordinator.finish(now);
    assert_eq!(run.failure, None);
    assert_bit_equal(&run.lockstep.recorder, &r, "impostor");
    assert!(refused >= forged / 2, "forged messages are counted as refused ({refused} of {forged})");
}

/// Random messages of every kind, with random fields (run ids, players, rounds, lengths,
/// non-finite values), from participants that are not part of the run, never make a machine
/// panic and never change the run.
#[test]
fn random_foreign_messages_never_panic_nor_change_the_run() {
    for seed in 0..40u64 {
        let s = every_step(["example1_rise_loss", "example2_pi"][seed as usize % 2], 0.01);
        let r = reference(&s);
        let run_id = format!("sim-{seed}");
        let mut sim = Sim::new(&s, r.x_star.clone(), seed, faults(0.05, 0.05, 10, 200));
        let mut g = Rng::new(seed + 1000);
        let mut n = 0u64;
        // Joins are refused before the start too, but a second participant joining as a player
        // that has joined stops the start-up on purpose (both are named): inject from the start
        // of the rounds on.
        sim.run_until(|sim| sim.coordinator.is_running());
        while !sim.all_ended() {
            n += 1;
            assert!(n < 5_000_000, "seed {seed}: the run does not end");
            if g.chance(0.3) {
                let rogue = Peer([0x80 | g.below(8) as u8; 12]);
                let now = sim.net.now;
                let id = if g.chance(0.7) { run_id.clone() } else { "other".into() };
                let len = |g: &mut Rng| g.below(12) as usize;
                let val = |g: &mut Rng| [f64::NAN, f64::INFINITY, -1e308, 0.0, 1.5][g.below(5) as usize];
                let vec = |g: &mut Rng| {
                    let l = len(g);
                    (0..l).map(|_| val(g)).collect::<Vec<f64>>()
                };
                let round = sim.coordinator.lockstep().round();
                let step = if g.chance(0.5) { round.step } else { g.next_u64() % 1000 };
                let stage = g.below(6) as u8;
                let player = g.below(8) as u32;
                let target = g.below(s.players as u64) as usize;
                match g.below(5) {
                    0 => sim.coordinator.handle_join(
                        now,
                        rogue,
                        Join {
                            run_id: id,
                            player,
                            scenario_hash: if g.chance(0.5) { s.hash.clone() } else { "x".into() },
                            node_name: "rogue".into(),
                            ..s.join(0, "", "")
                        },
                    ),
                    1 => sim.coordinator.handle_control(
                        now,
                        target,
                        rogue,
                        Control {
                            run_id: id,
                            player,
                            step,
                            stage,
                            u: vec(&mut g),
                            z_hat: vec(&mut g),
                            estimates: vec(&mut g),
                            stamp: 0.0,
                        },
                    ),
                    2 => sim.players[target].handle_measurement(
                        now,
                        rogue,
                        Measurement {
                            run_id: id,
                            player,
                            step,
                            stage,
                            last: g.chance(0.5),
                            t: val(&mut g),
                            action: vec(&mut g),
                            neighbours: (0..len(&mut g)).map(|_| g.below(7) as u32).collect(),
                            neighbour_actions: vec(&mut g),
                            stamp: 0.0,
                        },
                    ),
                    3 => {
                        let phase = ["waiting", "running", "done", "failed", "bogus"][g.below(5) as usize].to_string();
                        sim.players[target].handle_status(
                            now,
                            rogue,
                            RunStatus {
                                run_id: id,
                                scenario_hash: s.hash.clone(),
                                phase,
                                step,
                                t: 0.0,
                                ne_error: 0.0,
                                missing: vec![],
                                message: "forged".into(),
                                participants: vec![],
                            },
                        );
                    }
                    _ => {
                        // Estimates on a neighbour's topic from another participant, well formed
                        // or not, for this round or another: refused.
                        let k = sim.neighbours[target][0];
                        let r = sim.coordinator.lockstep().round();
                        let e = if g.chance(0.5) {
                            Estimates {
                                run_id: id,
                                player: k as u32 + 1,
                                step: r.step,
                                stage: r.stage as u8,
                                action: vec![7.0; s.dim],
                                estimates: vec![7.0; s.players * s.dim],
                                stamp: 0.0,
                            }
                        } else {
                            Estimates {
                                run_id: id,
                                player: player.max(1),
                                step,
                                stage,
                                action: vec![f64::NAN; s.dim],
                                estimates: vec(&mut g),
                                stamp: 0.0,
                            }
                        };
                        sim.players[target].handle_estimates(now, Some(rogue), k, e);
                    }
                }
            }
            sim.step_once();
        }
        let run = sim.finish_well(&format!("seed {seed}"));
        assert_bit_equal(&run.lockstep.recorder, &r, &format!("seed {seed}"));
    }
}

impl Sim {
    /// The run of a schedule that ended well: every player done, no failure (else a panic
    /// saying `what` and how it ended).
    fn finish_well(self, what: &str) -> CoordinatorRun {
        for (i, p) in self.players.iter().enumerate() {
            assert!(
                matches!(p.outcome(), Some(PlayerOutcome::Done { .. })),
                "{what}: player {} ended with {:?}",
                i + 1,
                p.outcome()
            );
        }
        let now = self.net.now;
        let run = self.coordinator.finish(now);
        assert_eq!(run.failure, None, "{what}");
        run
    }

    /// Runs until `stop` holds (or everything ended).
    fn run_until(&mut self, stop: impl Fn(&Sim) -> bool) {
        let mut n = 0u64;
        while !stop(self) && !self.all_ended() {
            self.step_once();
            n += 1;
            assert!(n < 10_000_000, "no progress at {} s", self.net.now);
        }
    }

    /// One event: flush, then the earliest delivery or timer.
    fn step_once(&mut self) {
        self.flush();
        self.record_ends();
        if self.all_ended() {
            return;
        }
        let next_msg = self.net.next_at();
        let Some(at) = [next_msg, self.next_timer()].into_iter().flatten().min_by(f64::total_cmp) else {
            panic!("deadlock")
        };
        self.net.now = self.net.now.max(at);
        if next_msg == Some(at) {
            let d = self.net.due().expect("due");
            self.deliver(d);
            return;
        }
        self.fire_timers();
    }
}

#[test]
fn shipped_names_load() {
    // The helpers above rely on these files and fields.
    let s = load("example1_rise");
    assert_eq!(s.players, 5);
}

/// A process suspended (SIGSTOP, Ctrl-Z) for less than the timeout and continued: the run goes on
/// and stays bit-equal. Suspended for longer: the survivors end with a failure that blames the
/// suspended process.
#[test]
fn suspensions_below_the_timeout_keep_the_run_bit_equal_and_longer_ones_blame_the_suspended() {
    let s = every_step("example1_rise_loss", 0.03);
    let r = reference(&s);
    for seed in 0..24u64 {
        let who = (seed % (s.players as u64 + 1)) as usize; // 0: the coordinator
        let pause = [0.3, 2.0, 4.0][seed as usize % 3];
        let mut sim = Sim::new(&s, r.x_star.clone(), seed, faults(0.02, 0.02, 20, 200));
        sim.run_until(|sim| sim.coordinator.is_running());
        let at = sim.net.now + sim.net.rng.below(10_000) as f64 * 1e-6;
        sim.run_until(|sim| sim.net.now >= at);
        sim.paused_until[who] = sim.net.now + pause;
        let what = format!(
            "seed {seed}: {} suspended {} s",
            if who == 0 { "coordinator".to_string() } else { format!("player {who}") },
            pause
        );
        sim.run(600.0, None);
        let run = sim.finish_well(&what);
        assert_bit_equal(&run.lockstep.recorder, &r, &what);
    }
    for (seed, who) in [(1u64, 0usize), (2, 3)] {
        let mut sim = Sim::new(&s, r.x_star.clone(), seed, CLEAN);
        sim.run_until(|sim| sim.coordinator.is_running());
        sim.paused_until[who] = sim.net.now + 7.0;
        sim.run(600.0, None);
        let now = sim.net.now;
        let outcomes: Vec<_> = sim.players.iter().map(|p| p.outcome().cloned()).collect();
        let run = sim.coordinator.finish(now);
        let failure =
            run.failure.unwrap_or_else(|| panic!("a 7 s suspension of {who} (timeout 5 s) did not fail the run"));
        if who == 0 {
            assert!(failure.starts_with("this process (the coordinator) was suspended for "), "{failure}");
            for o in outcomes {
                assert!(matches!(o, Some(PlayerOutcome::CoordinatorSilent { suspended: None, .. })), "{o:?}");
            }
        } else {
            assert!(failure.starts_with(&format!("player {who} stopped answering")), "{failure}");
            for (i, o) in outcomes.iter().enumerate() {
                if i + 1 == who {
                    // Its coordinator ended the run while it was suspended; it says it was.
                    assert!(
                        matches!(
                            o,
                            Some(PlayerOutcome::CoordinatorFailed(_))
                                | Some(PlayerOutcome::CoordinatorSilent { suspended: Some(_), .. })
                        ),
                        "{o:?}"
                    );
                } else {
                    assert!(
                        matches!(o, Some(PlayerOutcome::CoordinatorFailed(m)) if m.starts_with(&format!("player {who} stopped"))),
                        "{o:?}"
                    );
                }
            }
        }
    }
}
