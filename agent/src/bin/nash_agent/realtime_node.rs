//! The players' ROS 2 nodes in a real-time run (`--mode realtime`): a thin shell around one
//! [`RealtimePlayer`] per hosted player, which makes every decision. The shell reads the wall
//! clock (CLOCK_REALTIME, the clock the stamps are on; on one host every process shares it),
//! publishes what each machine hands it, passes on what arrives with the participant it came
//! from, and ticks each machine when it asks, on a [`nash_ros::WallTimer`] (tokio's own timer
//! is a millisecond or two late, which is most of a 500 Hz period). Each player's node serves
//! its parameters as in lockstep, with `realtime.rate` and `realtime.staleness` besides; a set
//! of one of them (or of `timeout`) goes to that player's machine.

use std::process::ExitCode;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tracing::{error, info, warn};

use nash_agent::realtime::{RealtimeOutcome, RealtimePlayer, RealtimePlayerConfig, RealtimeTransmit};
use nash_msgs::ros2_client::{self, Name};
use nash_msgs::{Control, Estimates, Join, Measurement, Peer, Report, Traffic};
use nash_ros::ParameterServices;

use crate::node::{name, round_endpoints, Config, RoundEndpoints};

/// The shared clock: seconds since the UNIX epoch.
pub fn wall() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

struct Endpoints {
    est_topic: Name,
    ctl_topic: Name,
    join_topic: Name,
    pub_est: ros2_client::Publisher<Estimates>,
    pub_ctl: ros2_client::Publisher<Control>,
    pub_join: ros2_client::Publisher<Join>,
    pub_report: ros2_client::Publisher<Report>,
    sub_meas: ros2_client::Subscription<Measurement>,
    sub_neigh: Vec<(usize, ros2_client::Subscription<Estimates>)>,
    params: ParameterServices,
}

/// Runs the hosted players in real time, each with the timer its parameters say
/// (`realtime.rate`, `realtime.staleness`: the scenario's, `--rate`, or an override).
pub async fn run(cfg: Config) -> Result<ExitCode> {
    let ctx = nash_msgs::context(cfg.domain, &cfg.network).map_err(|e| anyhow!(e))?;
    let hosted_numbers: Vec<usize> = cfg.hosted.iter().map(|h| h.spec.index + 1).collect();
    let (mut nodes, mut ends, mut machines, mut tables) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut sub_status = None;
    for h in cfg.hosted {
        let spec = h.spec;
        let i = spec.index;
        let a = &h.args;
        let fq_name = a.fqn();
        let topic = |n| a.topic(&name(n)?).map_err(|e| anyhow!(e));
        let mut node = nash_msgs::new_node(&ctx, &a.namespace, &a.name).map_err(|e| anyhow!(e))?;
        let RoundEndpoints { est_topic, ctl_topic, join_topic, pub_est, pub_ctl, pub_join, sub_meas, sub_neigh } =
            round_endpoints(&mut node, a, &h.names, i, &spec.neighbours, &mut sub_status)?;
        let pub_report = nash_msgs::publisher::<Report>(
            &mut node,
            &topic(h.names.report(i + 1))?,
            Report::type_name(),
            Traffic::Status,
        )
        .map_err(|e| anyhow!(e))?;
        // Our participant, as the coordinator will list it: the GUID prefix of our writers.
        let mut me = [0u8; 12];
        me.copy_from_slice(&pub_ctl.guid().to_bytes()[..12]);
        let params = ParameterServices::serve(&ctx, &mut node, a, &h.table, &cfg.rosout, Some(i as u32 + 1))
            .map_err(|e| anyhow!(e))?;
        let r = h.table.double("realtime.rate");
        info!(node = %fq_name, domain = cfg.domain, "player {} up (real time, {r} Hz); joining", i + 1);
        let pcfg = RealtimePlayerConfig {
            scenario_hash: cfg.hash.clone(),
            node_name: fq_name,
            run_id: h.run_id.clone(),
            me: Peer(me),
            rate: r,
            staleness: h.table.double("realtime.staleness"),
            timeout: h.timeout.as_secs_f64(),
            startup_timeout: h.startup_timeout.as_secs_f64(),
            join_interval: 0.2,
            report_interval: 0.25,
        };
        machines.push(RealtimePlayer::new(spec, pcfg, wall()));
        ends.push(Endpoints {
            est_topic,
            ctl_topic,
            join_topic,
            pub_est,
            pub_ctl,
            pub_join,
            pub_report,
            sub_meas,
            sub_neigh,
            params,
        });
        tables.push(h.table);
        nodes.push(node);
    }
    let sub_status = sub_status.expect("at least one player");
    let mut meas_stream =
        select_all(ends.iter().enumerate().map(|(h, e)| e.sub_meas.async_stream().map(move |r| (h, r)).boxed()));
    let mut status_stream = sub_status.async_stream().boxed();
    let mut neigh_stream =
        select_all(ends.iter().enumerate().flat_map(|(h, e)| {
            e.sub_neigh.iter().map(move |(k, s)| s.async_stream().map(move |r| (h, *k, r)).boxed())
        }));
    let mut param_stream =
        select_all(ends.iter().enumerate().map(|(h, e)| e.params.requests().map(move |r| (h, r)).boxed()));
    let mut pub_errors = nash_msgs::PublishErrors::default();
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut timer = nash_ros::WallTimer::new().map_err(|e| anyhow!("the tick timer (timerfd): {e}"))?;
    // Co-hosted neighbours get each other's estimates from the shell (RustDDS does not deliver
    // within a participant).
    let hosted: Vec<usize> = machines.iter().map(|m| m.player_number() as usize - 1).collect();
    let local_readers: Vec<Vec<usize>> = hosted
        .iter()
        .map(|&i| (0..ends.len()).filter(|&h| ends[h].sub_neigh.iter().any(|(k, _)| *k == i)).collect())
        .collect();
    let interrupted = loop {
        let mut local: Vec<(usize, Estimates)> = Vec::new();
        for (h, (m, e)) in machines.iter_mut().zip(&ends).enumerate() {
            while let Some(t) = m.poll_transmit() {
                let (topic, r) = match t {
                    RealtimeTransmit::Estimates(x) => {
                        if !local_readers[h].is_empty() {
                            local.push((h, x.clone()));
                        }
                        (e.est_topic.to_string(), e.pub_est.publish(x).map_err(|e| e.to_string()))
                    }
                    RealtimeTransmit::Control(x) => {
                        (e.ctl_topic.to_string(), e.pub_ctl.publish(x).map_err(|e| e.to_string()))
                    }
                    RealtimeTransmit::Join(x) => {
                        (e.join_topic.to_string(), e.pub_join.publish(x).map_err(|e| e.to_string()))
                    }
                    RealtimeTransmit::Report(x) => {
                        ("report".to_string(), e.pub_report.publish(x).map_err(|e| e.to_string()))
                    }
                };
                if let Some(w) = pub_errors.check(&topic, r) {
                    warn!("{w}");
                }
            }
        }
        if !local.is_empty() {
            let now = wall();
            for (h, x) in local {
                for &r in &local_readers[h] {
                    machines[r].handle_estimates(now, None, hosted[h], x.clone());
                }
            }
            continue;
        }
        let Some(deadline) = machines.iter().filter_map(|m| m.poll_timeout()).min_by(f64::total_cmp) else {
            break false;
        };
        timer.set(deadline).map_err(|e| anyhow!("the tick timer (timerfd): {e}"))?;
        tokio::select! {
            biased;
            Some((h, r)) = meas_stream.next() => match r {
                Ok((msg, info)) => machines[h].handle_measurement(wall(), Peer::of(&info), msg),
                Err(e) => machines[h].handle_malformed("measured_action", &format!("{e:?}")),
            },
            Some((h, k, r)) = neigh_stream.next() => match r {
                Ok((msg, info)) => machines[h].handle_estimates(wall(), Some(Peer::of(&info)), k, msg),
                Err(e) => machines[h].handle_malformed(&format!("player {}'s estimates", k + 1), &format!("{e:?}")),
            },
            Some(r) = status_stream.next() => match r {
                Ok((msg, info)) => {
                    let now = wall();
                    for m in &mut machines {
                        m.handle_status(now, Peer::of(&info), msg.clone());
                    }
                }
                Err(e) => machines.iter_mut().for_each(|m| m.handle_malformed("status", &format!("{e:?}"))),
            },
            Some((h, req)) = param_stream.next() => {
                let (m, t) = (&mut machines[h], &mut tables[h]);
                for c in ends[h].params.answer_logged(t, req, &format!("player {}: ", hosted[h] + 1)) {
                    // The table checked the range; the machine takes the value from its next tick.
                    let r = match c.name.as_str() {
                        "realtime.rate" => m.set_rate(wall(), t.double(&c.name)),
                        "realtime.staleness" => m.set_staleness(t.double(&c.name)),
                        "timeout" => m.set_timeout(t.double(&c.name)),
                        _ => Ok(()),
                    };
                    if let Err(e) = r {
                        error!("player {}: parameter {}: {e}", hosted[h] + 1, c.name);
                    }
                }
            }
            _ = &mut ctrl_c => break true,
            r = timer.expired() => {
                r.map_err(|e| anyhow!("the tick timer (timerfd): {e}"))?;
                let now = wall();
                for m in &mut machines {
                    if m.poll_timeout().is_some_and(|t| t <= now) {
                        m.handle_timeout(now);
                    }
                }
            }
        }
    };
    // The last reports go out before the participant closes.
    for (m, e) in machines.iter_mut().zip(&ends) {
        while let Some(t) = m.poll_transmit() {
            if let RealtimeTransmit::Report(x) = t {
                let _ = e.pub_report.publish(x);
            }
        }
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    drop(nodes);
    if interrupted {
        warn!("players {hosted_numbers:?}: interrupted");
        return Ok(ExitCode::from(130));
    }
    let mut failures = Vec::new();
    for m in &machines {
        let me = m.player_number();
        let c = &m.counts;
        match m.outcome() {
            Some(o @ RealtimeOutcome::Done { .. }) => {
                info!(
                    "player {me}: {o}; {} ticks, {} overruns, {} stale neighbour ticks, {} messages refused",
                    c.ticks, c.overruns, c.stale_neighbour_ticks, c.refused
                )
            }
            Some(o) => {
                error!("player {me}: {o}");
                failures.push(format!("player {me}: {o}"));
            }
            None => failures.push(format!("player {me}: ended without an outcome")),
        }
    }
    if failures.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        Err(anyhow!(failures.join("; ")))
    }
}
