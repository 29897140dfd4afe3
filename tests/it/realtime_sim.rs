//! The real-time machines through a simulated network in virtual time (no DDS, no threads): one
//! [`RealtimePlant`] and N [`RealtimePlayer`]s, each on its own timer, every message stamped on
//! the shared (virtual) clock. Round traffic (measurements, estimates, control inputs, reports)
//! is lost, delayed and jittered at random (seeded; delays reorder); status and join messages
//! are delayed but not lost (reliable QoS). Properties:
//! - Example 1 (RISE) converges in real time to the tolerance below, with and without faults;
//! - a player killed mid-run is named (log, summary, failure at the end);
//! - a player restarted as a new process rejoins and the run ends within tolerance.
//! - with robots as the plant (`plant.external`, [`SimRobots`]: first-order velocity lag,
//!   saturation, poses at 200 Hz over the same network) Example 1 converges; a robot whose poses
//!   stop is named and fails the run; NaN and far-away poses are refused, never integrated.
//!
//! The tolerances are measured, not chosen: in lockstep Example 1 RISE is at ||x - x*|| ≈
//! 2.5e-4 by t = 3 s and stays below 3e-4 (in-process run, T = 20 s). In real time each input
//! is held for a tick or more and arrives late, so the RISE term β sgn(x - x̂) switches on stale
//! values and the error chatters in a band that grows with the delay, about 7e-3 per ms
//! (`fault_map` below, the worst of seeds 1-4 over the last second of a 6 s run: 5.0e-3 on a
//! clean loopback, 2.1e-2 at 5 % loss and 0.2-2 ms delays, 4.3e-2 at 20 % loss and 0.5-5 ms).
//! Each test's tolerance is about twice the band measured at its condition, and even the widest
//! (0.1) is 200 times below the initial error (≈ 23): a run that does not converge, or converges
//! elsewhere, fails.

use nash_agent::proto::realtime::{Player as RealtimePlayer, Settings};
use nash_agent::proto::{Config, Machine, Outcome as RealtimeOutcome, Transmit as RealtimeTransmit};
use nash_agent::robot::MeasuredPose;
use nash_agent::scenario::Scenario;
use nash_agent::Game;
use nash_coordinator::output::realtime_plot::{write_error_curves, Curve};
use nash_coordinator::proto::realtime::{self, Run as RealtimeRun};
use nash_coordinator::proto::{Machine as _, Transmit as PlantTransmit};
use nash_msgs::geometry::Twist;
use nash_msgs::{Control, Estimates, Join, Measurement, Peer, Report, RunStatus};
use nash_tests::{scenario_text, with_field};

use crate::net::{Faults, Net};

/// Example 1 RISE in real time on a clean loopback stays within this of x* over its last
/// second (see the module's documentation).
const TOLERANCE: f64 = 0.01;

/// Round traffic lost with probability `loss` and delayed uniformly in [min, max] s; reliable
/// traffic (status, join, reports) in order after `max`.
pub fn faults(loss: f64, min_delay: f64, max_delay: f64) -> Faults {
    Faults { loss, duplication: 0.0, min_delay, max_delay, reliable_in_order: true }
}

const LOOPBACK: Faults =
    Faults { loss: 0.0, duplication: 0.0, min_delay: 100e-6, max_delay: 300e-6, reliable_in_order: true };

#[derive(Debug, Clone)]
enum Delivery {
    Join(Peer, Join),
    Control(usize, Peer, Control),
    Report(usize, Peer, Report),
    Status(usize, Peer, RunStatus),
    Measurement(usize, Peer, Measurement),
    /// Estimates of player `.1` (sent by participant `.2`) to player `.0`.
    Estimates(usize, usize, Peer, Estimates),
    /// Robots only: player `.0`'s estimates to the coordinator, its robot's pose to it, and its
    /// velocity command to its robot.
    EstimatesToCoordinator(usize, Peer, Estimates),
    Pose(usize, MeasuredPose),
    Command(usize, Twist),
}

/// Robots for `plant.external` in virtual time: each a point whose velocity follows its command,
/// saturated, with time constant `tau` (dv/dt = (sat(u) - v) / tau, dx/dt = v), integrated at
/// 1 kHz; a pose of each every `pose_period`, sent as round traffic.
struct SimRobots {
    x: Vec<[f64; 2]>,
    v: Vec<[f64; 2]>,
    u: Vec<[f64; 2]>,
    tau: f64,
    speed_limit: f64,
    pose_period: f64,
    next_pose: f64,
    t: f64,
    /// Robot `.0`'s poses stop at plant time `.1`.
    stop: Option<(usize, f64)>,
    /// (plant time, robot, position): a bad pose sent once instead of the true one.
    bad: Vec<(f64, usize, [f64; 3])>,
}

impl SimRobots {
    fn new(x0: &[f64], now: f64) -> SimRobots {
        let n = x0.len() / 2;
        SimRobots {
            x: (0..n).map(|i| [x0[2 * i], x0[2 * i + 1]]).collect(),
            v: vec![[0.0; 2]; n],
            u: vec![[0.0; 2]; n],
            tau: 0.005,
            speed_limit: 10.0,
            pose_period: 0.005,
            next_pose: now,
            t: now,
            stop: None,
            bad: Vec::new(),
        }
    }

    /// Moves the robots up to `now`; returns the poses due (robot, pose).
    fn advance(&mut self, now: f64, plant_t: f64) -> Vec<(usize, MeasuredPose)> {
        const DT: f64 = 1e-3;
        while self.t + DT <= now {
            for i in 0..self.x.len() {
                for k in 0..2 {
                    let u = self.u[i][k].clamp(-self.speed_limit, self.speed_limit);
                    self.v[i][k] += DT * (u - self.v[i][k]) / self.tau;
                    self.x[i][k] += DT * self.v[i][k];
                }
            }
            self.t += DT;
        }
        let mut out = Vec::new();
        if now >= self.next_pose {
            self.next_pose += self.pose_period;
            for i in 0..self.x.len() {
                if self.stop.is_some_and(|(r, at)| r == i && plant_t >= at) {
                    continue;
                }
                let mut position = [self.x[i][0], self.x[i][1], 0.0];
                if let Some(k) = self.bad.iter().position(|&(at, r, _)| r == i && plant_t >= at) {
                    position = self.bad.remove(k).2;
                }
                out.push((i, MeasuredPose { position, stamp: Some(now) }));
            }
        }
        out
    }

    fn next_at(&self) -> f64 {
        self.next_pose.min(self.t + 1e-3)
    }
}

const COORDINATOR: Peer = Peer([0xc0; 12]);

/// A CLOCK_REALTIME-like origin, so that stamps have the magnitude they have in the shells.
const EPOCH: f64 = 1.8e9;

/// A fault to inject at a plant time.
#[derive(Debug, Clone, Copy)]
pub enum Action {
    Kill(usize),
    Restart(usize),
}

struct Sim {
    net: Net<Delivery>,
    scenario: Scenario,
    plant: realtime::Coordinator,
    players: Vec<Option<RealtimePlayer>>,
    peers: Vec<Peer>,
    incarnation: Vec<u8>,
    neighbours: Vec<Vec<usize>>,
    ended: Vec<Option<RealtimeOutcome>>,
    robots: Option<SimRobots>,
    /// The run's scenario, seed, faults and actions, for [`dump`].
    label: String,
}

fn player_peer(i: usize, incarnation: u8) -> Peer {
    let mut p = [i as u8 + 1; 12];
    p[11] = incarnation;
    Peer(p)
}

impl Sim {
    fn new(s: Scenario, seed: u64, faults: Faults) -> Sim {
        let game = Game { players: s.players, dim: s.dim, costs: &s.costs };
        let x_star = game.solve_nash(&s.initial_action).expect("Nash equilibrium").x;
        let now = EPOCH;
        let plant = realtime::Coordinator::new(&s, x_star, realtime::Config::new(format!("rt-{seed}")), now);
        let mut sim = Sim {
            net: Net::new(now, seed, faults),
            plant,
            players: (0..s.players).map(|_| None).collect(),
            peers: (0..s.players).map(|i| player_peer(i, 0)).collect(),
            incarnation: vec![0; s.players],
            neighbours: (0..s.players).map(|i| s.graph.neighbours(i).iter().map(|&(k, _)| k).collect()).collect(),
            ended: vec![None; s.players],
            robots: s.plant.external.as_ref().map(|_| SimRobots::new(&s.initial_action, now)),
            label: format!("{}_{}_{}_{seed}_{faults:?}", s.name, s.realtime.rate[0], s.integration.horizon),
            scenario: s,
        };
        for i in 0..sim.players.len() {
            sim.spawn(i);
        }
        sim
    }

    fn spawn(&mut self, i: usize) {
        let s = &self.scenario;
        let cfg = Config {
            scenario_hash: s.hash.clone(),
            node_name: format!("/sim/player_{}", i + 1),
            run_id: None,
            timeout: 5.0,
            startup_timeout: 30.0,
            join_interval: 0.2,
        };
        let settings = Settings {
            me: self.peers[i],
            rate: s.realtime.rate[i],
            staleness: s.realtime.staleness,
            report_interval: 0.25,
            pose_topic: format!("/robot_{}/pose", i + 1),
        };
        self.players[i] = Some(RealtimePlayer::new(s.player_spec(i), cfg, settings, self.net.now));
    }

    fn send(&mut self, d: Delivery, round: bool) {
        self.net.send(d, round);
    }

    fn flush(&mut self) {
        while let Some(t) = self.plant.poll_transmit() {
            match t {
                PlantTransmit::Measurement(i, m) => self.send(Delivery::Measurement(i, COORDINATOR, m), true),
                PlantTransmit::Status(st) => {
                    for i in 0..self.players.len() {
                        self.send(Delivery::Status(i, COORDINATOR, st.clone()), false);
                    }
                }
                PlantTransmit::Clock(_) => {}
            }
        }
        for i in 0..self.players.len() {
            let peer = self.peers[i];
            let mut out = Vec::new();
            if let Some(p) = self.players[i].as_mut() {
                while let Some(t) = p.poll_transmit() {
                    out.push(t);
                }
            }
            for t in out {
                match t {
                    RealtimeTransmit::Join(j) => self.send(Delivery::Join(peer, j), false),
                    RealtimeTransmit::Control(c) => self.send(Delivery::Control(i, peer, c), true),
                    // Reports ride reliable QoS, as statuses and joins do.
                    RealtimeTransmit::Report(r) => self.send(Delivery::Report(i, peer, r), false),
                    RealtimeTransmit::Command(c) => {
                        assert!(self.robots.is_some(), "a player of a simulated plant sent a robot command");
                        self.send(Delivery::Command(i, c), true)
                    }
                    RealtimeTransmit::Estimates(e) => {
                        for k in self.neighbours[i].clone() {
                            self.send(Delivery::Estimates(k, i, peer, e.clone()), true);
                        }
                        if self.plant.watching_estimates() {
                            self.send(Delivery::EstimatesToCoordinator(i, peer, e), true);
                        }
                    }
                }
            }
        }
    }

    fn deliver(&mut self, d: Delivery) {
        let now = self.net.now;
        match d {
            Delivery::Join(from, j) => self.plant.handle_join(now, from, j),
            Delivery::Control(i, from, c) => self.plant.handle_control(now, i, from, c),
            Delivery::Report(i, from, r) => self.plant.handle_report(now, i, from, r),
            Delivery::Status(i, from, st) => {
                if let Some(p) = self.players[i].as_mut() {
                    p.handle_status(now, from, st)
                }
            }
            Delivery::Measurement(i, from, m) => {
                if let Some(p) = self.players[i].as_mut() {
                    p.handle_measurement(now, from, m)
                }
            }
            Delivery::Estimates(to, from_player, from, e) => {
                if let Some(p) = self.players[to].as_mut() {
                    p.handle_estimates(now, Some(from), from_player, e)
                }
            }
            Delivery::EstimatesToCoordinator(i, from, e) => self.plant.handle_estimates(now, i, from, e),
            Delivery::Pose(i, pose) => {
                if let Some(p) = self.players[i].as_mut() {
                    p.handle_pose(now, &pose)
                }
            }
            Delivery::Command(i, c) => {
                if let Some(r) = self.robots.as_mut() {
                    r.u[i] = [c.linear.x, c.linear.y];
                }
            }
        }
    }

    /// Runs to the end (bounded), applying `actions` at their plant times.
    fn run(mut self, mut actions: Vec<(f64, Action)>) -> (RealtimeRun, Vec<Option<RealtimeOutcome>>) {
        actions.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.label += &format!("_{actions:?}");
        let limit = EPOCH + self.scenario.integration.horizon + 60.0;
        loop {
            self.flush();
            if self.plant.is_finished()
                && self.players.iter().all(|p| p.as_ref().is_none_or(|p| p.poll_timeout().is_none()))
            {
                break;
            }
            if let Some(r) = self.robots.as_mut() {
                let t = if self.plant.is_running() { self.plant.t_and_error().0 } else { 0.0 };
                for (i, pose) in r.advance(self.net.now, t) {
                    self.net.send(Delivery::Pose(i, pose), true);
                }
            }
            let mut next = self.net.next_at().unwrap_or(f64::INFINITY);
            if let Some(r) = &self.robots {
                next = next.min(r.next_at());
            }
            next = next.min(self.plant.poll_timeout().unwrap_or(f64::INFINITY));
            for p in self.players.iter().flatten() {
                next = next.min(p.poll_timeout().unwrap_or(f64::INFINITY));
            }
            assert!(
                next.is_finite() && next < limit,
                "the simulation does not end (virtual time {} s)",
                self.net.now - EPOCH
            );
            self.net.now = self.net.now.max(next);
            while let Some(&(at, a)) = actions.first() {
                if !self.plant.is_running() || self.plant.t_and_error().0 < at {
                    break;
                }
                actions.remove(0);
                match a {
                    Action::Kill(i) => self.players[i] = None,
                    Action::Restart(i) => {
                        self.incarnation[i] += 1;
                        self.peers[i] = player_peer(i, self.incarnation[i]);
                        self.spawn(i);
                    }
                }
            }
            while let Some(d) = self.net.due() {
                self.deliver(d);
            }
            let now = self.net.now;
            if self.plant.poll_timeout().is_some_and(|t| t <= now) {
                self.plant.handle_timeout(now);
            }
            for i in 0..self.players.len() {
                if let Some(p) = self.players[i].as_mut() {
                    if p.poll_timeout().is_some_and(|t| t <= now) {
                        p.handle_timeout(now);
                    }
                    if let Some(o) = p.outcome() {
                        self.ended[i] = Some(o.clone());
                    }
                }
            }
        }
        let run = self.plant.finish(self.net.now);
        dump(&self.scenario, &self.label, &run);
        (run, self.ended)
    }
}

/// With `NASH_SIM_DUMP=DIR`, every simulated run writes its trajectory and its real-time
/// summary there, named after its scenario, seed, faults and actions: two builds' runs can then
/// be compared file by file.
fn dump(s: &Scenario, label: &str, run: &RealtimeRun) {
    let Ok(dir) = std::env::var("NASH_SIM_DUMP") else { return };
    let name: String = label.chars().map(|c| if c.is_ascii_alphanumeric() || c == '.' { c } else { '_' }).collect();
    let dir = std::path::Path::new(&dir);
    std::fs::create_dir_all(dir).expect("NASH_SIM_DUMP directory");
    run.recorder.write_csv(s, &dir.join(format!("{name}.csv"))).expect("dump trajectory");
    let summary = serde_json::to_string_pretty(&run.summary).expect("summary");
    std::fs::write(dir.join(format!("{name}.json")), summary).expect("dump summary");
}

/// Example 1 RISE (or `name`) with `horizon`, and `rate` Hz for every player.
pub fn scenario(name: &str, horizon: f64, rate: f64) -> Scenario {
    let text =
        with_field(&scenario_text(name), "horizon", &horizon.to_string()) + &format!("realtime:\n  rate: {rate}\n");
    Scenario::from_yaml(&text, name).expect("valid scenario")
}

fn max_last(run: &RealtimeRun, seconds: f64) -> f64 {
    let e = &run.recorder.ne_errors;
    let k = (seconds / run.recorder.dt) as usize;
    e[e.len().saturating_sub(k)..].iter().copied().fold(0.0, f64::max)
}

#[test]
fn example1_rise_converges_in_real_time_with_loss_delay_and_jitter() {
    for (seed, faults, tolerance) in
        [(1, LOOPBACK, TOLERANCE), (2, faults(0.05, 0.2e-3, 2e-3), 0.04), (3, faults(0.2, 0.5e-3, 5e-3), 0.1)]
    {
        let (run, ended) = Sim::new(scenario("example1_rise", 4.0, 500.0), seed, faults).run(vec![]);
        let band = max_last(&run, 1.0);
        let e = *run.recorder.ne_errors.last().unwrap();
        println!(
            "seed {seed} {faults:?}: ||x(T) - x*|| = {e:.3e}, max over the last second {band:.3e}; {:?}",
            run.summary.age_estimates
        );
        assert!(run.failure.is_none(), "seed {seed}: {:?}", run.failure);
        assert!(
            band < tolerance,
            "seed {seed} {faults:?}: the error over the last second reaches {band:.3e} (tolerance {tolerance})"
        );
        for (i, o) in ended.iter().enumerate() {
            assert!(matches!(o, Some(RealtimeOutcome::Done { .. })), "seed {seed}: player {} ended with {o:?}", i + 1);
        }
        let s = &run.summary;
        assert_eq!(
            s.players.iter().map(|p| p.processes).collect::<Vec<_>>(),
            vec![1; 5],
            "one report stream per player"
        );
        assert!(s.players.iter().all(|p| p.ticks >= 1900), "500 Hz for 4 s: {:?}", s.players);
        assert!(s.age_measurement.count > 0 && s.age_control.count > 0 && s.age_estimates.count > 0);
        // The ages the players saw are the network's delays plus up to a period of holding.
        assert!(s.age_control.max <= faults.max_delay + 1e-9, "control ages {:?}", s.age_control);
        if faults.loss == 0.0 {
            // Only at the first tick or two, before the neighbours' first estimates arrive.
            assert!(s.players.iter().all(|p| (2..=4).contains(&p.stale_neighbour_ticks)), "{:?}", s.players);
        }
    }
}

#[test]
fn a_stale_neighbour_is_a_lost_link() {
    // Estimates always older than the staleness limit: every link is lost at every tick, the
    // consensus estimator gets nothing and the players do not reach the equilibrium (their
    // estimates of the others stay at the initial ones).
    let text = with_field(&scenario_text("example1_rise"), "horizon", "2") + "realtime:\n  staleness: 0.0005\n";
    let s = Scenario::from_yaml(&text, "stale").unwrap();
    let (run, _) = Sim::new(s, 4, faults(0.0, 1e-3, 1e-3)).run(vec![]);
    let p = &run.summary.players;
    assert!(p.iter().all(|p| p.stale_neighbour_ticks >= 2 * p.ticks - 2), "every (tick, neighbour) stale: {p:?}");
    let e = *run.recorder.ne_errors.last().unwrap();
    assert!(e > 10.0 * TOLERANCE, "without links the game does not converge (||x - x*|| = {e})");
}

#[test]
fn a_killed_player_is_named_and_a_restarted_one_rejoins() {
    // Killed at t = 2 s and never back: named in the summary and the failure, u = 0 after hold.
    let (run, ended) = Sim::new(scenario("example1_rise", 4.0, 500.0), 5, LOOPBACK).run(vec![(2.0, Action::Kill(2))]);
    let f = run.failure.clone().expect("a player silent at the end fails the run");
    assert!(f.contains("player 3 silent"), "{f}");
    assert_eq!(run.summary.silences.len(), 1);
    let s = &run.summary.silences[0];
    assert_eq!((s.player, s.back_at), (3, None));
    assert!(
        (s.zeroed_at - 2.0 - run.summary.hold).abs() < 0.01,
        "zeroed at {} (killed at 2 s, hold {})",
        s.zeroed_at,
        run.summary.hold
    );
    for (i, o) in ended.iter().enumerate().filter(|&(i, _)| i != 2) {
        assert!(
            matches!(o, Some(RealtimeOutcome::CoordinatorFailed(m)) if m.contains("player 3")),
            "player {}: {o:?}",
            i + 1
        );
    }

    // Killed at 2 s, a new process at 3 s: admitted again, the run ends within tolerance.
    let (run, ended) = Sim::new(scenario("example1_rise", 6.0, 500.0), 6, LOOPBACK)
        .run(vec![(2.0, Action::Kill(2)), (3.0, Action::Restart(2))]);
    assert!(run.failure.is_none(), "{:?}", run.failure);
    let s = &run.summary.silences;
    assert_eq!(s.len(), 1, "{s:?}");
    let back = s[0].back_at.expect("player 3 back");
    assert!((3.0..3.6).contains(&back), "player 3 back at {back}");
    assert_eq!(run.summary.players[2].processes, 2, "two processes reported as player 3");
    let e_kill = run.recorder.ne_errors[(2.5 / run.recorder.dt) as usize];
    let band = max_last(&run, 1.0);
    println!("restart: ||x - x*|| {e_kill:.3e} at 2.5 s, max over the last second {band:.3e}");
    assert!(band < TOLERANCE, "after the restart the error over the last second reaches {band:.3e}");
    assert!(ended.iter().all(|o| matches!(o, Some(RealtimeOutcome::Done { .. }))), "{ended:?}");
}

/// The rate sweep of docs/realtime.md (`NASH_FIGURE_DIR=docs/realtime cargo test --release -p nash-tests
/// --test it realtime_sim::rate_sweep -- --ignored --nocapture`): for the four paper cases, the
/// Nash error at player rates of 1000, 500, 200, 100 and 50 Hz (measurements at 1 kHz,
/// 0.1-0.3 ms delays), against the lockstep run: the table, and one figure per case.
#[test]
#[ignore]
fn rate_sweep() {
    let dir = std::env::var("NASH_FIGURE_DIR").map(std::path::PathBuf::from).unwrap_or_else(|_| std::env::temp_dir());
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["example1_rise", "example1_pi", "example2_rise", "example2_pi"] {
        let base = scenario(name, 20.0, 500.0);
        let nash =
            Game { players: base.players, dim: base.dim, costs: &base.costs }.solve_nash(&base.initial_action).unwrap();
        let lockstep = nash_coordinator::sim::in_process::run(&base, nash.x.clone(), |_, _| {}).lockstep.recorder;
        let ls = lockstep.summary(&base, "in_process", 0.0, &nash);
        println!(
            "{name:14} lockstep: final {:.2e}  max last period {:.2e}  to 0.05 {:?}",
            ls.ne_error_final,
            ls.ne_error_max_last_period.unwrap_or(f64::NAN),
            ls.time_to_0_05
        );
        let mut runs = Vec::new();
        for rate in [1000.0, 500.0, 200.0, 100.0, 50.0] {
            let sc = scenario(name, 20.0, rate);
            let (run, _) = Sim::new(sc.clone(), 1, LOOPBACK).run(vec![]);
            let s = run.recorder.summary(&sc, "realtime", 0.0, &nash);
            println!(
                "{name:14} {rate:6.0} Hz: final {:.2e}  max last period {:.2e}  to 0.05 {:?}  failure {:?}",
                s.ne_error_final,
                s.ne_error_max_last_period.unwrap_or(f64::NAN),
                s.time_to_0_05,
                run.failure
            );
            runs.push((rate, run));
        }
        let mut curves = vec![Curve { label: "lockstep".into(), dt: lockstep.dt, error: &lockstep.ne_errors }];
        curves.extend(runs.iter().map(|(rate, run)| Curve {
            label: format!("real time, {rate} Hz"),
            dt: run.recorder.dt,
            error: &run.recorder.ne_errors,
        }));
        let files = write_error_curves(
            &dir,
            &format!("rates_{name}"),
            &format!("{name}: Nash error at player rates (virtual time, 0.1-0.3 ms delays)"),
            &curves,
        )
        .unwrap();
        println!("  figure {}", files[0].display());
    }
    // A player killed at t = 5 s and started again at t = 7 s (Example 1 RISE, 500 Hz).
    let sc = scenario("example1_rise", 20.0, 500.0);
    let (run, _) = Sim::new(sc, 7, LOOPBACK).run(vec![(5.0, Action::Kill(2)), (7.0, Action::Restart(2))]);
    let e = &run.recorder.ne_errors;
    let at = |t: f64| e[(t / run.recorder.dt) as usize];
    let settle = e.iter().rposition(|&v| v >= 0.05).map(|k| k as f64 * run.recorder.dt);
    println!(
        "kill at 5 s, restart at 7 s: {:?}; ||x - x*|| {:.2e} at 5 s, {:.2e} at 7 s, max {:.2e}; last above 0.05 at {settle:?} s; final {:.2e}",
        run.summary.silences,
        at(5.0),
        at(7.0),
        e.iter().copied().fold(0.0, f64::max),
        e.last().unwrap()
    );
    let files = write_error_curves(
        &dir,
        "kill_restart_example1_rise",
        "example1_rise, 500 Hz: player 3 killed at t = 5 s, restarted at t = 7 s (virtual time)",
        &[Curve { label: "real time".into(), dt: run.recorder.dt, error: e }],
    )
    .unwrap();
    println!("  figure {}", files[0].display());
}

/// The robustness map of docs/realtime.md in virtual time (`cargo test --release -p nash-tests --test it
/// realtime_sim::fault_map -- --ignored --nocapture`): Example 1 RISE at 500 Hz, T = 6 s, the
/// largest error over the last second for loss × delay (uniform jitter from a tenth of the
/// delay to the delay), over seeds 1-4 (the worst seed).
#[test]
#[ignore]
fn fault_map() {
    for loss in [0.0, 0.01, 0.05, 0.2] {
        let mut row = format!("loss {:>4.0} %:", loss * 100.0);
        for delay in [0.3e-3, 1e-3, 2e-3, 5e-3] {
            let worst = (1..=4)
                .map(|seed| {
                    let (run, _) =
                        Sim::new(scenario("example1_rise", 6.0, 500.0), seed, faults(loss, delay / 10.0, delay))
                            .run(vec![]);
                    max_last(&run, 1.0)
                })
                .fold(0.0, f64::max);
            row += &format!("  {:.1} ms: {worst:.2e}", delay * 1e3);
        }
        println!("{row}");
    }
}

#[test]
fn the_realtime_section_is_validated() {
    let base = scenario_text("example1_rise");
    let s = Scenario::from_yaml(&base, "default").unwrap();
    assert_eq!(
        (s.realtime.rate.clone(), s.realtime.measurement_rate, s.realtime.staleness, s.realtime.hold),
        (vec![500.0; 5], 1000.0, 0.05, 0.5),
        "the documented defaults"
    );
    let s = Scenario::from_yaml(
        &(base.clone() + "realtime:\n  rate: [100, 200, 300, 400, 500]\n  hold: 2\n"),
        "per player",
    )
    .unwrap();
    assert_eq!((s.realtime.rate[2], s.realtime.hold), (300.0, 2.0));
    for (bad, field) in [
        ("realtime:\n  rate: [100, 200]\n", "realtime.rate"),
        ("realtime:\n  rate: 0.5\n", "realtime.rate"),
        ("realtime:\n  measurement_rate: -1\n", "realtime.measurement_rate"),
        ("realtime:\n  staleness: 0\n", "realtime.staleness"),
        ("realtime:\n  hold: .nan\n", "realtime.hold"),
    ] {
        let e = Scenario::from_yaml(&(base.clone() + bad), "bad.yaml")
            .err()
            .unwrap_or_else(|| panic!("{bad} accepted"))
            .to_string();
        assert!(e.contains(field), "{bad}: {e}");
    }
    let e = Scenario::from_yaml(&(base + "realtime:\n  rates: 5\n"), "bad.yaml").err().unwrap().to_string();
    assert!(e.contains("rates"), "an unknown field is named: {e}");
}

/// Example 1 (RISE) on simulated robots (`plant.external`) for `horizon` s at `rate` Hz.
fn robots_scenario(observer: &str, horizon: f64) -> Scenario {
    let text = with_field(&scenario_text(&format!("example1_{observer}_mujoco")), "horizon", &horizon.to_string());
    Scenario::from_yaml(&text, "robots").unwrap()
}

#[test]
fn example1_converges_on_simulated_robots() {
    // Measured (seed 1, clean loopback, 12 s), the worst over the last second: RISE 1.6e-2 (its
    // sgn term chatters on held poses), PI (σ = 50) 2.1e-14 (no disturbance is left once the robots
    // stand: their lag and saturation only act while they move). Tolerances about 3 times that,
    // or 1e-3; the start is 19.7 away.
    for (observer, tolerance) in [("rise", 0.05), ("pi", 1e-3)] {
        let (run, ended) = Sim::new(robots_scenario(observer, 12.0), 1, LOOPBACK).run(vec![]);
        let band = max_last(&run, 1.0);
        println!(
            "robots, {observer}: max over the last second {band:.3e}, ||x(0) - x*|| {:.1}",
            run.recorder.ne_errors[0]
        );
        assert!(run.failure.is_none(), "{observer}: {:?}", run.failure);
        assert!(band < tolerance, "{observer}: the robots end {band:.3e} from x* (tolerance {tolerance})");
        assert!(ended.iter().all(|o| matches!(o, Some(RealtimeOutcome::Done { .. }))), "{ended:?}");
        // No measurement was sent: each player measured its own robot.
        assert_eq!(run.summary.measurements_sent, 0);
        assert!(run.summary.age_measurement.count > 1000, "the players saw their poses");
    }
}

#[test]
fn a_robot_whose_poses_stop_is_named_and_fails_the_run() {
    let mut sim = Sim::new(robots_scenario("rise", 4.0), 2, LOOPBACK);
    sim.robots.as_mut().unwrap().stop = Some((2, 1.0));
    let (run, ended) = sim.run(vec![]);
    let f = run.failure.expect("a run whose robot stopped must fail");
    assert!(f.contains("player 3") && f.contains("silent"), "{f}");
    match &ended[2] {
        Some(RealtimeOutcome::PoseLost { topic, ever: true, .. }) => assert_eq!(topic, "/robot_3/pose"),
        o => panic!("player 3 ended with {o:?}"),
    }
    assert!(ended[2].as_ref().unwrap().to_string().contains("no valid pose of its robot on /robot_3/pose"));
    let t_end = run.recorder.ne_errors.len() as f64 * run.recorder.dt;
    assert!(t_end < 2.5, "the run went on to t = {t_end} without robot 3");
}

#[test]
fn bad_poses_are_refused_and_never_integrated() {
    let mut sim = Sim::new(robots_scenario("rise", 12.0), 3, LOOPBACK);
    let r = sim.robots.as_mut().unwrap();
    r.bad = vec![(1.0, 1, [f64::NAN, 0.0, 0.0]), (1.5, 1, [2000.0, 0.0, 0.0]), (2.0, 3, [0.0, f64::INFINITY, 0.0])];
    let (run, ended) = sim.run(vec![]);
    assert!(run.failure.is_none(), "{:?}", run.failure);
    assert!(ended.iter().all(|o| matches!(o, Some(RealtimeOutcome::Done { .. }))), "{ended:?}");
    // What the coordinator recorded is what the players measured: never a refused pose.
    let x = run.recorder.samples.iter().flat_map(|s| s.x.iter());
    assert!(
        x.clone().count() > 1000 && x.clone().all(|v| v.is_finite() && v.abs() < 50.0),
        "a refused pose reached the record"
    );
    assert!(max_last(&run, 1.0) < 0.05, "{}", max_last(&run, 1.0));
}

/// The observers' bandwidth against the robots' sensing delay (docs/robots.md, "Measured"):
/// Example 1 from its own start on the simulated robots, poses and estimates 2-10 ms late.
#[test]
#[ignore = "a measurement: cargo test --release -p nash-tests --test it delay_map -- --ignored --nocapture"]
fn delay_map() {
    for (observer, gains) in [
        ("pi", "  sigma: 200\n"),
        ("pi", "  sigma: 50\n"),
        ("pi", "  sigma: 20\n"),
        ("rise", "  ks: 50\n"),
        ("rise", "  ks: 20\n"),
    ] {
        for (min, max) in [(0.1e-3, 0.3e-3), (2e-3, 5e-3), (5e-3, 10e-3)] {
            let key = gains.trim().split(':').next().unwrap();
            let text = scenario_text(&format!("example1_{observer}_mujoco"));
            let line = text.lines().find(|l| l.trim_start().starts_with(&format!("{key}:"))).unwrap().to_string();
            let text = with_field(&text.replace(&format!("{line}\n"), gains), "horizon", "12");
            let s = Scenario::from_yaml(&text, "delay").unwrap();
            let (run, _) = Sim::new(s, 5, faults(0.0, min, max)).run(vec![]);
            println!(
                "{observer} {}: delay {:.1}-{:.1} ms: max over the last second {:.2e}",
                gains.trim(),
                min * 1e3,
                max * 1e3,
                max_last(&run, 1.0)
            );
        }
    }
}
