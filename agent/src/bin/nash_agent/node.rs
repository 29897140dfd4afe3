//! The player's ROS 2 node: a thin shell that moves messages between DDS and a
//! [`PlayerProtocol`], which makes every decision (joining, answering rounds, retransmissions,
//! refusals, timeouts). The node publishes what the machine hands it, passes on what arrives with
//! the participant it came from, and ticks the machine at the instant it asks for.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tracing::{error, info, warn};

use nash_agent::protocol::{PlayerConfig, PlayerOutcome, PlayerProtocol, PlayerTransmit};
use nash_agent::Scenario;
use nash_msgs::ros2_client::{self, Name};
use nash_msgs::{Control, Estimates, Join, Measurement, Names, Network, Peer, RunStatus, Traffic};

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

fn name(r: Result<Name, ros2_client::names::NameError>) -> Result<Name> {
    r.map_err(|e| anyhow!("topic name: {e}"))
}

pub async fn run(scenario: Scenario, cfg: Config) -> Result<ExitCode> {
    let i = cfg.index;
    let spec = scenario.player_spec(i);
    let neighbours: Vec<usize> = spec.neighbours.iter().map(|&(k, _)| k).collect();
    let hash = scenario.hash.clone();
    // From here on the player uses only its own spec.
    drop(scenario);
    let fq_name = format!("{}/{}", cfg.names.namespace.trim_end_matches('/'), cfg.node_name);

    let ctx = nash_msgs::context(cfg.domain, &cfg.network).map_err(|e| anyhow!(e))?;
    let mut node = nash_msgs::new_node(&ctx, &cfg.names.namespace, &cfg.node_name).map_err(|e| anyhow!(e))?;
    let (est_topic, ctl_topic, join_topic) = (name(cfg.names.estimates(i + 1))?, name(cfg.names.control(i + 1))?, name(cfg.names.join())?);
    let pub_est = nash_msgs::publisher::<Estimates>(&mut node, &est_topic, Estimates::type_name(), Traffic::Round).map_err(|e| anyhow!(e))?;
    let pub_ctl = nash_msgs::publisher::<Control>(&mut node, &ctl_topic, Control::type_name(), Traffic::Round).map_err(|e| anyhow!(e))?;
    let pub_join = nash_msgs::publisher::<Join>(&mut node, &join_topic, Join::type_name(), Traffic::Join).map_err(|e| anyhow!(e))?;
    let sub_meas = nash_msgs::subscription::<Measurement>(&mut node, &name(cfg.names.measured_action(i + 1))?, Measurement::type_name(), Traffic::Round).map_err(|e| anyhow!(e))?;
    let sub_status = nash_msgs::subscription::<RunStatus>(&mut node, &name(cfg.names.status())?, RunStatus::type_name(), Traffic::Status).map_err(|e| anyhow!(e))?;
    let mut sub_neigh = Vec::new();
    for &k in &neighbours {
        sub_neigh.push((k, nash_msgs::subscription::<Estimates>(&mut node, &name(cfg.names.estimates(k + 1))?, Estimates::type_name(), Traffic::Round).map_err(|e| anyhow!(e))?));
    }
    // No Spinner: ros2-client's Spinner declares /clock as builtin_interfaces/Time, which clashes
    // with the rosgraph_msgs/Clock we publish; the graph information rclpy shows is sent without it.
    info!(node = %fq_name, domain = cfg.domain, neighbours = ?neighbours.iter().map(|k| k + 1).collect::<Vec<_>>(), "player {} up; joining", i + 1);

    let pcfg = PlayerConfig {
        scenario_hash: hash,
        node_name: fq_name,
        run_id: cfg.run_id.clone(),
        timeout: cfg.timeout,
        startup_timeout: cfg.startup_timeout,
        join_interval: Duration::from_millis(200),
    };
    let mut m = PlayerProtocol::new(spec, pcfg, Instant::now());
    let me = m.player_number();
    let mut meas_stream = sub_meas.async_stream().boxed();
    let mut status_stream = sub_status.async_stream().boxed();
    let mut neigh_stream = select_all(sub_neigh.iter().map(|(k, s)| s.async_stream().map(move |r| (*k, r)).boxed()));
    let mut pub_errors = nash_msgs::PublishErrors::default();
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let sleep = tokio::time::sleep_until(Instant::now().into());
    tokio::pin!(sleep);

    let interrupted = loop {
        while let Some(t) = m.poll_transmit() {
            let (topic, r) = match t {
                PlayerTransmit::Estimates(e) => (&est_topic, pub_est.publish(e).map_err(|e| e.to_string())),
                PlayerTransmit::Control(c) => (&ctl_topic, pub_ctl.publish(c).map_err(|e| e.to_string())),
                PlayerTransmit::Join(j) => (&join_topic, pub_join.publish(j).map_err(|e| e.to_string())),
            };
            if let Some(w) = pub_errors.check(&topic.to_string(), r) {
                warn!("{w}");
            }
        }
        let Some(deadline) = m.poll_timeout() else { break false };
        if sleep.deadline() != deadline.into() {
            sleep.as_mut().reset(deadline.into());
        }
        tokio::select! {
            biased;
            Some(r) = meas_stream.next() => match r {
                Ok((msg, info)) => {
                    // The neighbours' estimates for this round are usually here already: take
                    // them first, without having been woken for each of them.
                    let now = Instant::now();
                    for (k, sub) in &sub_neigh {
                        // Bounded: at most two rounds of a neighbour can be pending.
                        for _ in 0..2 * nash_msgs::ROUND_DEPTH {
                            match sub.take() {
                                Ok(Some((e, _))) => m.handle_estimates(now, *k, e),
                                Ok(None) => break,
                                Err(e) => m.handle_malformed(&format!("player {}'s estimates", k + 1), &format!("{e:?}")),
                            }
                        }
                    }
                    m.handle_measurement(now, Peer::of(&info), msg);
                }
                Err(e) => m.handle_malformed("measured_action", &format!("{e:?}")),
            },
            Some((k, r)) = neigh_stream.next(), if m.waiting_for_neighbours() => match r {
                Ok((msg, _info)) => m.handle_estimates(Instant::now(), k, msg),
                Err(e) => m.handle_malformed(&format!("player {}'s estimates", k + 1), &format!("{e:?}")),
            },
            Some(r) = status_stream.next() => match r {
                Ok((msg, info)) => m.handle_status(Instant::now(), Peer::of(&info), msg),
                Err(e) => m.handle_malformed("status", &format!("{e:?}")),
            },
            _ = &mut ctrl_c => break true,
            _ = &mut sleep => m.handle_timeout(Instant::now()),
        }
    };
    if interrupted {
        warn!("player {me}: interrupted");
        return Ok(ExitCode::from(130));
    }
    let refused = m.counts.refused;
    match m.outcome() {
        Some(o @ PlayerOutcome::Done { .. }) => {
            info!("player {me}: {o}; {refused} messages refused");
            Ok(ExitCode::SUCCESS)
        }
        Some(o) => {
            error!("player {me}: {o}");
            Err(anyhow!("player {me}: {o}"))
        }
        None => Err(anyhow!("player {me}: ended without an outcome")),
    }
}
