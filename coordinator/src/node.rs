//! The coordinator's ROS 2 node: the start-up barrier and the lockstep rounds around a pure
//! [`Lockstep`].
//!
//! Waiting: it publishes the run status (with the players still missing) until every player has
//! joined with the same scenario hash; a player with another scenario, or another run id, is
//! refused and logged. Running: each round it gives every player its measured action, collects
//! every player's control input (which carries, at stage 0, its estimates for the consensus
//! error) and
//! advances the plant; it never advances without all of them. Late answers make it retransmit
//! the round; a round that stays incomplete for `timeout` ends the run with the names of the
//! players that did not answer.

use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tracing::{debug, info, warn};

use nash_agent::player::ControlInput;
use nash_agent::Scenario;
use nash_coordinator::record::{distance as dist, MessageCounts};
use nash_coordinator::Lockstep;
use nash_msgs::{phase, Clock, Control, Estimates, Join, Measurement, Names, Network, RunStatus};

pub struct Config {
    pub domain: u16,
    pub network: Network,
    pub names: Names,
    pub node_name: String,
    pub run_id: String,
    pub timeout: Duration,
    pub startup_timeout: Duration,
    pub retransmit: Duration,
    pub real_time_factor: Option<f64>,
    pub progress: crate::progress::Progress,
    /// Record every topic of the run to this MCAP file.
    pub record: Option<std::path::PathBuf>,
}

/// How a distributed run ended.
pub struct Outcome {
    pub lockstep: Lockstep,
    pub wall_seconds: f64,
    pub rounds: u64,
    pub messages: MessageCounts,
    /// Why the run ended early, if it did.
    pub failure: Option<String>,
    pub interrupted: bool,
    /// The MCAP file written, and how many messages it holds.
    pub recording: Option<(std::path::PathBuf, u64)>,
}


pub async fn run(s: &Scenario, x_star: Vec<f64>, cfg: Config) -> Result<Outcome> {
    let np = s.players;
    let n = s.dim;
    let nd = np * n;
    let ctx = nash_msgs::context(cfg.domain, &cfg.network).map_err(|e| anyhow!(e))?;
    let mut node = nash_msgs::new_node(&ctx, &cfg.names.namespace, &cfg.node_name).map_err(|e| anyhow!(e))?;
    let nm = |r: Result<nash_msgs::ros2_client::Name, nash_msgs::ros2_client::names::NameError>| r.map_err(|e| anyhow!("topic name: {e}"));
    let mut pub_meas = Vec::with_capacity(np);
    let mut sub_ctl = Vec::with_capacity(np);
    for p in 1..=np {
        pub_meas.push(nash_msgs::publisher::<Measurement>(&mut node, &nm(cfg.names.measured_action(p))?, Measurement::type_name(), nash_msgs::ROUND_DEPTH).map_err(|e| anyhow!(e))?);
        sub_ctl.push(nash_msgs::subscription::<Control>(&mut node, &nm(cfg.names.control(p))?, Control::type_name(), nash_msgs::ROUND_DEPTH).map_err(|e| anyhow!(e))?);
    }
    let pub_status = nash_msgs::publisher::<RunStatus>(&mut node, &nm(cfg.names.status())?, RunStatus::type_name(), nash_msgs::STATUS_DEPTH).map_err(|e| anyhow!(e))?;
    let pub_clock = nash_msgs::publisher::<Clock>(&mut node, &nm(Names::clock())?, Clock::type_name(), nash_msgs::ROUND_DEPTH).map_err(|e| anyhow!(e))?;
    let sub_join = nash_msgs::subscription::<Join>(&mut node, &nm(cfg.names.join())?, Join::type_name(), nash_msgs::JOIN_DEPTH).map_err(|e| anyhow!(e))?;
    // No Spinner: ros2-client's Spinner declares /clock as builtin_interfaces/Time, which clashes
    // with the rosgraph_msgs/Clock we publish; the graph information rclpy shows is sent without it.

    let mut join_stream = sub_join.async_stream().boxed();
    let mut ctl_stream = select_all(sub_ctl.iter().enumerate().map(|(i, s)| s.async_stream().map(move |r| (i, r)).boxed()));

    let mut counts = MessageCounts::default();
    let mut pub_errors = nash_msgs::PublishErrors::default();
    let topic = |r: Result<nash_msgs::ros2_client::Name, nash_msgs::ros2_client::names::NameError>| r.map(|n| n.to_string()).map_err(|e| anyhow!("topic name: {e}"));
    let meas_topic: Vec<String> = (1..=np).map(|p| topic(cfg.names.measured_action(p))).collect::<Result<_>>()?;
    let ctl_topic: Vec<String> = (1..=np).map(|p| topic(cfg.names.control(p))).collect::<Result<_>>()?;
    let est_topic: Vec<String> = (1..=np).map(|p| topic(cfg.names.estimates(p))).collect::<Result<_>>()?;
    let status_topic = topic(cfg.names.status())?;
    let join_topic = topic(cfg.names.join())?;
    let clock_topic = topic(Names::clock())?;
    let mut bag = match &cfg.record {
        Some(p) => Some(crate::bag::Bag::create(p)?),
        None => None,
    };
    macro_rules! rec {
        ($topic:expr, $ty:expr, $msg:expr) => {
            if let Some(b) = bag.as_mut() {
                if let Err(e) = b.record($topic, $ty, $msg) {
                    warn!("recording stopped: {e:#}");
                    bag = None;
                }
            }
        };
    }
    macro_rules! publish_status {
        ($st:expr) => {{
            let st = $st;
            rec!(&status_topic, "nash_msgs/msg/RunStatus", &st);
            if let Some(m) = pub_errors.check(&status_topic, pub_status.publish(st)) { warn!("{m}"); }
            counts.sent += 1;
        }};
    }
    // The players' estimates topics are subscribed to only when a round is overdue, to tell which
    // player went silent and which were waiting for it (every live player re-publishes its
    // estimates when the round is retransmitted). In steady state this costs nothing.
    let mut est_stream = select_all(Vec::<futures::stream::BoxStream<'static, (usize, nash_msgs::ros2_client::ReadResult<(Estimates, nash_msgs::ros2_client::MessageInfo)>)>>::new());
    let mut watching = false;
    macro_rules! watch_estimates {
        () => {{
            watching = true;
            let mut subs = Vec::with_capacity(np);
            for p in 1..=np {
                subs.push(nash_msgs::subscription::<Estimates>(&mut node, &nm(cfg.names.estimates(p))?, Estimates::type_name(), nash_msgs::ROUND_DEPTH).map_err(|e| anyhow!(e))?);
            }
            // Lives until the process ends (at most once per run).
            let subs: &'static [nash_msgs::ros2_client::Subscription<Estimates>] = Box::leak(subs.into_boxed_slice());
            for (i, s) in subs.iter().enumerate() {
                est_stream.push(s.async_stream().map(move |r| (i, r)).boxed());
            }
        }};
    }
    if bag.is_some() {
        // A recording holds every topic, the players' estimates included.
        watch_estimates!();
    }
    let status = |phase: &str, step: u64, t: f64, e: f64, missing: Vec<u32>, message: String| RunStatus {
        run_id: cfg.run_id.clone(),
        scenario_hash: s.hash.clone(),
        phase: phase.to_string(),
        step,
        t,
        ne_error: e,
        missing,
        message,
    };
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut ls = Lockstep::new(s, x_star.clone());
    let begin = Instant::now();

    // ---- Start-up barrier.
    let mut present = vec![false; np];
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    let mut last_log = Instant::now();
    info!(run_id = %cfg.run_id, domain = cfg.domain, namespace = %cfg.names.namespace, "waiting for {np} players");
    let mut failure: Option<String> = None;
    let mut interrupted = false;
    loop {
        let missing: Vec<u32> = (0..np).filter(|&i| !present[i]).map(|i| (i + 1) as u32).collect();
        if missing.is_empty() {
            break;
        }
        tokio::select! {
            _ = &mut ctrl_c => { interrupted = true; failure = Some("interrupted (Ctrl-C) while waiting for players".into()); break; }
            _ = tick.tick() => {
                publish_status!(status(phase::WAITING, 0, 0.0, f64::NAN, missing.clone(), format!("waiting for players {missing:?}")));
                if begin.elapsed() > cfg.startup_timeout {
                    failure = Some(format!("players {missing:?} did not join within {:?}", cfg.startup_timeout));
                    break;
                }
                if last_log.elapsed() > Duration::from_secs(2) {
                    info!("still waiting for players {missing:?}");
                    last_log = Instant::now();
                }
            }
            Some(j) = join_stream.next() => {
                let j = match j { Ok((j, _)) => j, Err(e) => { counts.refused += 1; warn!("malformed join message refused: {e:?}"); continue; } };
                let p = j.player as usize;
                if p < 1 || p > np {
                    counts.refused += 1; warn!("join from `{}` refused: player {} is out of range 1..={np}", j.node_name, j.player); continue;
                }
                if j.run_id != cfg.run_id {
                    counts.refused += 1; warn!("join of player {p} (`{}`) refused: run id `{}` is not this run's `{}`", j.node_name, j.run_id, cfg.run_id); continue;
                }
                if j.scenario_hash != s.hash {
                    counts.refused += 1;
                    warn!("join of player {p} (`{}`) refused: its scenario has hash {}, this run's is {} — it was started with another scenario file", j.node_name, j.scenario_hash, s.hash);
                    continue;
                }
                counts.received += 1;
                rec!(&join_topic, "nash_msgs/msg/Join", &j);
                if !present[p - 1] {
                    present[p - 1] = true;
                    info!("player {p} joined (`{}`)", j.node_name);
                }
            }
        }
    }

    // ---- Lockstep rounds.
    let mut rounds: u64 = 0;
    let mut wall_start = Instant::now();
    if failure.is_none() {
        publish_status!(status(phase::RUNNING, 0, 0.0, dist(ls.measured(), &x_star), vec![], "running".into()));
        info!("all {np} players present; running {} rounds", ls.total_rounds());
        wall_start = Instant::now();
        let mut controls: Vec<Option<ControlInput>> = vec![None; np];
        let mut estimates: Vec<Option<Vec<f64>>> = vec![None; np];
        // The latest round each player published estimates for.
        let mut published: Vec<Option<(u64, usize)>> = vec![None; np];
        let mut round_started = Instant::now();
        let mut last_resend = Instant::now();
        let mut status_tick = tokio::time::interval(Duration::from_millis(200));
        let mut check = tokio::time::interval(cfg.retransmit.min(Duration::from_millis(50)));
        let send_round = |ls: &Lockstep| {
            let r = ls.round();
            let x = ls.measured();
            (0..np)
                .map(|i| Measurement { run_id: cfg.run_id.clone(), player: (i + 1) as u32, step: r.step, stage: r.stage as u8, last: r.last, t: r.t, action: x[i * n..(i + 1) * n].to_vec() })
                .collect::<Vec<_>>()
        };
        for (i, m) in send_round(&ls).into_iter().enumerate() {
            rec!(&meas_topic[i], "nash_msgs/msg/Measurement", &m);
            if let Some(m) = pub_errors.check(&meas_topic[i], pub_meas[i].publish(m)) { warn!("{m}"); }
            counts.sent += 1;
        }
        loop {
            let r = ls.round();
            tokio::select! {
                _ = &mut ctrl_c => { interrupted = true; failure = Some(format!("interrupted (Ctrl-C) at step {}, t = {}", r.step, r.t)); break; }
                _ = status_tick.tick() => {
                    let e = dist(ls.measured(), &x_star);
                    publish_status!(status(phase::RUNNING, r.step, r.t, e, vec![], String::new()));
                    cfg.progress.update(r.t, s.integration.horizon, rounds as f64 / wall_start.elapsed().as_secs_f64().max(1e-9), e, np);
                }
                _ = check.tick() => {
                    let waiting: Vec<usize> = (0..np).filter(|&i| controls[i].is_none() || (r.stage == 0 && estimates[i].is_none())).map(|i| i + 1).collect();
                    if round_started.elapsed() > cfg.timeout {
                        // A player that did not even publish its estimates is the one that went
                        // silent; the others that did not answer were waiting for it.
                        let silent: Vec<usize> = waiting.iter().copied().filter(|&p| published[p - 1] != Some((r.step, r.stage))).collect();
                        let blocked: Vec<usize> = waiting.iter().copied().filter(|p| !silent.contains(p)).collect();
                        let list = |v: &[usize]| v.iter().map(|p| format!("player {p}")).collect::<Vec<_>>().join(", ");
                        let culprits = if silent.is_empty() { &waiting } else { &silent };
                        let mut m = format!("{} stopped answering: no answer to round step {} stage {} (t = {} s) within {:?}", list(culprits), r.step, r.stage, r.t, cfg.timeout);
                        if !silent.is_empty() && !blocked.is_empty() {
                            m += &format!(" ({} waited for it)", list(&blocked));
                        }
                        failure = Some(m);
                        publish_status!(status(phase::FAILED, r.step, r.t, dist(ls.measured(), &x_star), waiting.iter().map(|&p| p as u32).collect(), failure.clone().unwrap()));
                        break;
                    }
                    if !watching && round_started.elapsed() > (cfg.timeout / 4).max(cfg.retransmit) {
                        watch_estimates!();
                    }
                    if round_started.elapsed() > cfg.retransmit && last_resend.elapsed() > cfg.retransmit {
                        debug!("round {}.{}: waiting for players {waiting:?}; retransmitting", r.step, r.stage);
                        for (i, m) in send_round(&ls).into_iter().enumerate() {
                            rec!(&meas_topic[i], "nash_msgs/msg/Measurement", &m);
                            if let Some(m) = pub_errors.check(&meas_topic[i], pub_meas[i].publish(m)) { warn!("{m}"); }
                            counts.sent += 1;
                        }
                        last_resend = Instant::now();
                    }
                    continue;
                }
                Some((i, c)) = ctl_stream.next() => {
                    let c = match c { Ok((c, _)) => c, Err(e) => { counts.refused += 1; warn!("malformed control input on player {}'s topic refused: {e:?}", i + 1); continue; } };
                    if c.run_id != cfg.run_id || c.player as usize != i + 1 || c.u.len() != n || c.z_hat.len() != n || (c.stage == 0 && c.estimates.len() != nd) {
                        counts.refused += 1; warn!("control input on player {}'s topic refused (run `{}`, player {}, {} values)", i + 1, c.run_id, c.player, c.u.len()); continue;
                    }
                    counts.received += 1;
                    rec!(&ctl_topic[i], "nash_msgs/msg/Control", &c);
                    if (c.step, c.stage as usize) != (r.step, r.stage) { continue; } // a retransmission
                    if c.stage == 0 {
                        estimates[i] = Some(c.estimates);
                    }
                    controls[i] = Some(ControlInput { player: i, u: c.u, z_hat: c.z_hat });
                }
                Some((i, e)) = est_stream.next() => {
                    match e {
                        Ok((e, _)) if e.run_id == cfg.run_id && e.player as usize == i + 1 => {
                            published[i] = Some((e.step, e.stage as usize));
                            rec!(&est_topic[i], "nash_msgs/msg/Estimates", &e);
                        }
                        Ok(_) => counts.refused += 1,
                        Err(err) => { counts.refused += 1; warn!("malformed estimates on player {}'s topic refused: {err:?}", i + 1); }
                    }
                    continue;
                }
            }
            let complete = controls.iter().all(Option::is_some) && (r.stage != 0 || estimates.iter().all(Option::is_some));
            if !complete {
                continue;
            }
            let cs: Vec<ControlInput> = controls.iter_mut().map(|c| c.take().unwrap()).collect();
            let es: Vec<Vec<f64>> = if r.stage == 0 { estimates.iter_mut().map(|e| e.take().unwrap()).collect() } else { Vec::new() };
            let refs: Vec<&[f64]> = es.iter().map(|e| e.as_slice()).collect();
            rounds += 1;
            match ls.complete(&cs, &refs) {
                Ok(true) => break,
                Ok(false) => {}
                Err(e) => {
                    failure = Some(e.to_string());
                    publish_status!(status(phase::FAILED, r.step, r.t, f64::NAN, vec![], e.to_string()));
                    break;
                }
            }
            let next = ls.round();
            if next.stage == 0 && next.step % s.integration.output_stride == 0 {
                let clock = Clock::from_seconds(next.t);
                rec!(&clock_topic, "rosgraph_msgs/msg/Clock", &clock);
                if let Some(m) = pub_errors.check(&clock_topic, pub_clock.publish(clock)) { warn!("{m}"); }
                counts.sent += 1;
            }
            if let (Some(rtf), 0) = (cfg.real_time_factor, next.stage) {
                let target = wall_start + Duration::from_secs_f64(next.t / rtf);
                tokio::time::sleep_until(target.into()).await;
            }
            for (i, m) in send_round(&ls).into_iter().enumerate() {
                rec!(&meas_topic[i], "nash_msgs/msg/Measurement", &m);
                if let Some(m) = pub_errors.check(&meas_topic[i], pub_meas[i].publish(m)) { warn!("{m}"); }
                counts.sent += 1;
            }
            round_started = Instant::now();
            last_resend = round_started;
        }
    }
    let wall_seconds = wall_start.elapsed().as_secs_f64();
    cfg.progress.finish();
    let r = ls.round();
    let e = dist(ls.measured(), &x_star);
    let (ph, msg) = match &failure {
        None => (phase::DONE, "done".to_string()),
        Some(f) => (phase::FAILED, f.clone()),
    };
    // Tell the players, a few times, and give DDS a moment to send before the process ends.
    for _ in 0..3 {
        publish_status!(status(ph, r.step, r.t, e, vec![], msg.clone()));
        tokio::time::sleep(Duration::from_millis(60)).await;
    }
    let recording = match bag {
        Some(b) => {
            let n = b.messages;
            Some((b.finish()?, n))
        }
        None => None,
    };
    Ok(Outcome { lockstep: ls, wall_seconds, rounds, messages: counts, failure, interrupted, recording })
}
