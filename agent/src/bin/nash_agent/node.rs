//! The player's ROS 2 node: the lockstep protocol around a pure [`Player`].
//!
//! Per round (one integrator stage): Measurement from the coordinator -> publish Estimates ->
//! wait for the live neighbours' Estimates of the same round -> publish Control. Messages of
//! another run, another player or another round are refused (counted and logged), never mixed
//! in. When the coordinator retransmits a round (it does so when answers are late, for example
//! while DDS is still matching endpoints at start-up), the player re-publishes what it sent.

use std::collections::{BTreeMap, HashMap};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tracing::{debug, error, info, warn};

use nash_agent::integrator::Stepper;
use nash_agent::player::{Estimates as PlayerEstimates, Player};
use nash_agent::Scenario;
use nash_msgs::{phase, Control, Estimates, Join, Measurement, Names, Network, RunStatus};

pub struct Config {
    /// Zero-based player index.
    pub index: usize,
    pub domain: u16,
    pub network: Network,
    pub names: Names,
    pub node_name: String,
    pub run_id: Option<String>,
    pub timeout: Duration,
    pub startup_timeout: Duration,
}

type Round = (u64, u8);

struct Cached {
    round: Round,
    estimates: Estimates,
    control: Option<Control>,
}

pub async fn run(scenario: Scenario, cfg: Config) -> Result<ExitCode> {
    let i = cfg.index;
    let me = (i + 1) as u32;
    let spec = scenario.player_spec(i);
    let (n, nd) = (spec.dim, spec.players * spec.dim);
    let method = spec.method;
    let dt = spec.dt;
    let stages = Stepper::stages(method) as u8;
    let neighbours: Vec<usize> = spec.neighbours.iter().map(|&(k, _)| k).collect();
    let hash = scenario.hash.clone();
    // From here on the player uses only its own spec.
    drop(scenario);
    let mut player = Player::new(spec);

    let ctx = nash_msgs::context(cfg.domain, &cfg.network).map_err(|e| anyhow!(e))?;
    let mut node = nash_msgs::new_node(&ctx, &cfg.names.namespace, &cfg.node_name).map_err(|e| anyhow!(e))?;
    let fq_name = format!("{}/{}", cfg.names.namespace.trim_end_matches('/'), cfg.node_name);
    let nm = |r: Result<nash_msgs::ros2_client::Name, nash_msgs::ros2_client::names::NameError>| r.map_err(|e| anyhow!("topic name: {e}"));
    let pub_est = nash_msgs::publisher::<Estimates>(&mut node, &nm(cfg.names.estimates(i + 1))?, Estimates::type_name(), nash_msgs::ROUND_DEPTH).map_err(|e| anyhow!(e))?;
    let pub_ctl = nash_msgs::publisher::<Control>(&mut node, &nm(cfg.names.control(i + 1))?, Control::type_name(), nash_msgs::ROUND_DEPTH).map_err(|e| anyhow!(e))?;
    let pub_join = nash_msgs::publisher::<Join>(&mut node, &nm(cfg.names.join())?, Join::type_name(), nash_msgs::JOIN_DEPTH).map_err(|e| anyhow!(e))?;
    let sub_meas = nash_msgs::subscription::<Measurement>(&mut node, &nm(cfg.names.measured_action(i + 1))?, Measurement::type_name(), nash_msgs::ROUND_DEPTH).map_err(|e| anyhow!(e))?;
    let sub_status = nash_msgs::subscription::<RunStatus>(&mut node, &nm(cfg.names.status())?, RunStatus::type_name(), nash_msgs::STATUS_DEPTH).map_err(|e| anyhow!(e))?;
    let mut sub_neigh = Vec::new();
    for &k in &neighbours {
        sub_neigh.push((k, nash_msgs::subscription::<Estimates>(&mut node, &nm(cfg.names.estimates(k + 1))?, Estimates::type_name(), nash_msgs::ROUND_DEPTH).map_err(|e| anyhow!(e))?));
    }
    // No Spinner: ros2-client's Spinner declares /clock as builtin_interfaces/Time, which clashes
    // with the rosgraph_msgs/Clock we publish; the graph information rclpy shows is sent without it.
    info!(node = %fq_name, domain = cfg.domain, neighbours = ?neighbours.iter().map(|k| k + 1).collect::<Vec<_>>(), "player {me} up; joining");

    let mut meas_stream = sub_meas.async_stream().boxed();
    let mut status_stream = sub_status.async_stream().boxed();
    let mut neigh_stream = select_all(sub_neigh.iter().map(|(k, s)| s.async_stream().map(move |r| (*k, r)).boxed()));

    let mut run_id: Option<String> = cfg.run_id.clone();
    let mut other_runs: std::collections::BTreeSet<String> = Default::default();
    let mut admitted = false;
    let mut started = false;
    let mut expected: Round = (0, 0);
    let mut x_i: Option<Vec<f64>> = None;
    let mut last_flag = false;
    let mut buffer: BTreeMap<Round, HashMap<usize, PlayerEstimates>> = BTreeMap::new();
    let mut cached: Option<Cached> = None;
    let mut previous: Option<Cached> = None;
    let mut refused: u64 = 0;
    let mut pub_errors = nash_msgs::PublishErrors::default();
    let est_topic = cfg.names.estimates(i + 1).map(|n| n.to_string()).unwrap_or_default();
    let ctl_topic = cfg.names.control(i + 1).map(|n| n.to_string()).unwrap_or_default();
    let mut evaluated_last = false;
    let begin = Instant::now();
    let mut last_heard = Instant::now();
    let mut join_tick = tokio::time::interval(Duration::from_millis(200));
    let mut watchdog = tokio::time::interval(Duration::from_millis(250));
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);

    let next_round = |r: Round| if r.1 + 1 < stages { (r.0, r.1 + 1) } else { (r.0 + 1, 0) };

    let outcome: Result<ExitCode> = loop {
        tokio::select! {
            _ = &mut ctrl_c => {
                warn!("player {me}: interrupted");
                break Ok(ExitCode::from(130));
            }
            _ = join_tick.tick(), if !admitted => {
                // Join our run; before we know it, ask every waiting coordinator we have heard of
                // (one with another scenario then refuses us, and says so in its log).
                let targets: Vec<String> = match &run_id { Some(id) => vec![id.clone()], None => other_runs.iter().cloned().collect() };
                for id in targets {
                    let j = Join { run_id: id, player: me, scenario_hash: hash.clone(), node_name: fq_name.clone() };
                    if let Err(e) = pub_join.publish(j) {
                        debug!("join publish: {e:?}");
                    }
                }
            }
            _ = watchdog.tick() => {
                if !started && begin.elapsed() > cfg.startup_timeout {
                    break Err(anyhow!("player {me}: no coordinator admitted this player within {:?} (domain {}, namespace {}, scenario hash {}…)", cfg.startup_timeout, cfg.domain, cfg.names.namespace, &hash[..12]));
                }
                if started && last_heard.elapsed() > cfg.timeout {
                    break Err(anyhow!("player {me}: the coordinator has been silent for {:?} (waiting for round {}.{}); it is gone", cfg.timeout, expected.0, expected.1));
                }
            }
            Some(st) = status_stream.next() => {
                let st = match st {
                    Ok((st, _)) => st,
                    Err(e) => { refused += 1; warn!("player {me}: malformed status message refused: {e:?}"); continue; }
                };
                if st.scenario_hash != hash {
                    if run_id.is_none() && st.phase == phase::WAITING && other_runs.len() < 16 && other_runs.insert(st.run_id.clone()) {
                        warn!("player {me}: coordinator of run {} has scenario hash {}…, this player's file has {}…: not the same scenario file", st.run_id, &st.scenario_hash[..st.scenario_hash.len().min(12)], &hash[..12]);
                    }
                    continue;
                }
                match &run_id {
                    None => { info!("player {me}: joining run {}", st.run_id); run_id = Some(st.run_id.clone()); }
                    Some(id) if *id != st.run_id => { refused += 1; debug!("status of run {} refused (this player is in run {id})", st.run_id); continue; }
                    _ => {}
                }
                last_heard = Instant::now();
                match st.phase.as_str() {
                    phase::WAITING => {
                        let was = admitted;
                        admitted = !st.missing.contains(&me);
                        if admitted && !was { info!("player {me}: admitted; waiting for the others (missing: {:?})", st.missing); }
                    }
                    phase::RUNNING => { admitted = true; started = true; }
                    phase::DONE => {
                        info!("player {me}: run {} done at t = {} (||x - x*|| = {:.3e}); {refused} messages refused", st.run_id, st.t, st.ne_error);
                        break Ok(ExitCode::SUCCESS);
                    }
                    phase::FAILED => {
                        break Err(anyhow!("player {me}: the coordinator ended the run: {}", st.message));
                    }
                    other => { refused += 1; warn!("player {me}: status with unknown phase `{other}` refused"); }
                }
            }
            Some(m) = meas_stream.next() => {
                let m = match m {
                    Ok((m, _)) => m,
                    Err(e) => { refused += 1; warn!("player {me}: malformed measurement refused: {e:?}"); continue; }
                };
                if run_id.as_deref() != Some(m.run_id.as_str()) {
                    refused += 1; warn!("player {me}: measurement of run `{}` refused (this player is in run {:?})", m.run_id, run_id); continue;
                }
                if m.player != me || m.action.len() != n || m.stage >= stages {
                    refused += 1; warn!("player {me}: malformed measurement refused (player {}, {} values, stage {})", m.player, m.action.len(), m.stage); continue;
                }
                last_heard = Instant::now();
                started = true;
                admitted = true;
                let r = (m.step, m.stage);
                if r == expected && x_i.is_none() {
                    let t = Stepper::stage_time(method, dt, m.step, m.stage as usize);
                    if t.to_bits() != m.t.to_bits() { debug!("round {}.{}: coordinator time {} vs local {}", r.0, r.1, m.t, t); }
                    let e = player.estimates(&m.action);
                    let msg = Estimates { run_id: m.run_id.clone(), player: me, step: r.0, stage: r.1, action: e.action.clone(), estimates: e.estimates.clone() };
                    if let Some(m) = pub_errors.check(&est_topic, pub_est.publish(msg.clone())) { warn!("{m}"); }
                    cached = Some(Cached { round: r, estimates: msg, control: None });
                    x_i = Some(m.action);
                    last_flag = m.last;
                } else if cached.as_ref().is_some_and(|c| c.round == r) {
                    // Retransmission of the round in progress: publish our estimates again.
                    let c = cached.as_ref().unwrap();
                    if let Some(m) = pub_errors.check(&est_topic, pub_est.publish(c.estimates.clone())) { warn!("{m}"); }
                } else if let Some(p) = previous.as_ref().filter(|p| p.round == r) {
                    // Retransmission of the round we finished: somebody missed our messages.
                    if let Some(m) = pub_errors.check(&est_topic, pub_est.publish(p.estimates.clone())) { warn!("{m}"); }
                    if let Some(c) = &p.control { if let Some(m) = pub_errors.check(&ctl_topic, pub_ctl.publish(c.clone())) { warn!("{m}"); } }
                } else {
                    debug!("player {me}: measurement of round {}.{} ignored (expecting {}.{})", r.0, r.1, expected.0, expected.1);
                    continue;
                }
            }
            Some((k, e)) = neigh_stream.next() => {
                let e = match e {
                    Ok((e, _)) => e,
                    Err(err) => { refused += 1; warn!("player {me}: malformed estimates from player {} refused: {err:?}", k + 1); continue; }
                };
                if run_id.as_deref() != Some(e.run_id.as_str()) || e.player as usize != k + 1 || e.estimates.len() != nd || e.action.len() != n {
                    refused += 1; warn!("player {me}: estimates on player {}'s topic refused (run `{}`, player {}, {} estimates)", k + 1, e.run_id, e.player, e.estimates.len()); continue;
                }
                let r = (e.step, e.stage);
                if r < expected { continue; } // a retransmission of a round we are done with
                buffer.entry(r).or_default().insert(k, PlayerEstimates { player: k, action: e.action, estimates: e.estimates });
            }
        }
        // Complete the round if everything is here.
        if let Some(x) = &x_i {
            let t = Stepper::stage_time(method, dt, expected.0, expected.1 as usize);
            let have = buffer.get(&expected);
            let ready = player.live_neighbours(t).all(|k| have.is_some_and(|h| h.contains_key(&k)));
            if ready {
                let received: Vec<&PlayerEstimates> = have.map(|h| h.values().collect()).unwrap_or_default();
                let c = match player.evaluate(t, x, &received) {
                    Ok(c) => c,
                    Err(e) => break Err(anyhow!("round {}.{}: {e}", expected.0, expected.1)),
                };
                let est = if expected.1 == 0 { cached.as_ref().map(|c| c.estimates.estimates.clone()).unwrap_or_default() } else { Vec::new() };
                let msg = Control { run_id: run_id.clone().unwrap_or_default(), player: me, step: expected.0, stage: expected.1, u: c.u, z_hat: c.z_hat, estimates: est };
                if let Some(m) = pub_errors.check(&ctl_topic, pub_ctl.publish(msg.clone())) { warn!("{m}"); }
                if !last_flag {
                    player.commit();
                } else {
                    evaluated_last = true;
                }
                let mut done = cached.take().expect("round in progress has cached estimates");
                done.control = Some(msg);
                previous = Some(done);
                buffer = buffer.split_off(&next_round(expected));
                expected = next_round(expected);
                x_i = None;
            }
        }
    };
    if evaluated_last {
        debug!("player {me}: evaluated the final round");
    }
    match &outcome {
        Ok(_) => {}
        Err(e) => error!("{e:#}"),
    }
    outcome
}
