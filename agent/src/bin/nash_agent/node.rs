//! The players' ROS 2 nodes: a thin shell that moves messages between DDS and one
//! [`PlayerProtocol`] per hosted player, which makes every decision (joining, answering rounds,
//! retransmissions, refusals, timeouts). Each player is its own node (`<ns>/player_<i>`, its own
//! topics); players hosted by one process share its DDS participant, as ROS 2 composition does.
//! The shell publishes what each machine hands it, passes on what arrives with the participant
//! it came from, and ticks each machine at the instant it asks for.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tracing::{error, info, warn};

use nash_agent::protocol::{PlayerConfig, PlayerOutcome, PlayerProtocol, PlayerTransmit};
use nash_agent::scenario::PlayerSpec;
use nash_msgs::ros2_client::{self, Name};
use nash_msgs::{Control, Estimates, Join, Measurement, Names, Network, Peer, RunStatus, Traffic};
use nash_ros::{NodeArgs, ParameterServices, ParameterTable};

/// One hosted player: its spec (gains and θ as its parameters say), its node's ROS arguments,
/// its topic names, its parameters, and how it waits.
pub struct Hosted {
    pub spec: PlayerSpec,
    pub args: NodeArgs,
    pub names: Names,
    pub table: ParameterTable,
    pub timeout: Duration,
    pub startup_timeout: Duration,
    pub run_id: Option<String>,
}

pub struct Config {
    pub hosted: Vec<Hosted>,
    pub hash: String,
    pub domain: u16,
    pub network: Network,
    pub rosout: nash_ros::Rosout,
}

pub(crate) fn name(r: Result<Name, ros2_client::names::NameError>) -> Result<Name> {
    r.map_err(|e| anyhow!("topic name: {e}"))
}

/// One hosted player's endpoints.
struct Endpoints {
    est_topic: Name,
    ctl_topic: Name,
    join_topic: Name,
    pub_est: ros2_client::Publisher<Estimates>,
    pub_ctl: ros2_client::Publisher<Control>,
    pub_join: ros2_client::Publisher<Join>,
    sub_meas: ros2_client::Subscription<Measurement>,
    /// (zero-based neighbour, its estimates).
    sub_neigh: Vec<(usize, ros2_client::Subscription<Estimates>)>,
    params: ParameterServices,
}

pub async fn run(cfg: Config) -> Result<ExitCode> {
    let ctx = nash_msgs::context(cfg.domain, &cfg.network).map_err(|e| anyhow!(e))?;
    let hosted_numbers: Vec<usize> = cfg.hosted.iter().map(|h| h.spec.index + 1).collect();
    let mut nodes = Vec::with_capacity(cfg.hosted.len());
    let mut ends = Vec::with_capacity(cfg.hosted.len());
    let mut machines = Vec::with_capacity(cfg.hosted.len());
    let mut tables = Vec::with_capacity(cfg.hosted.len());
    let mut sub_status = None;
    for h in cfg.hosted {
        let spec = h.spec;
        let i = spec.index;
        let a = &h.args;
        let fq_name = a.fqn();
        let mut node = nash_msgs::new_node(&ctx, &a.namespace, &a.name).map_err(|e| anyhow!(e))?;
        let RoundEndpoints { est_topic, ctl_topic, join_topic, pub_est, pub_ctl, pub_join, sub_meas, sub_neigh } =
            round_endpoints(&mut node, a, &h.names, i, &spec.neighbours, &mut sub_status)?;
        let neighbours: Vec<usize> = spec.neighbours.iter().map(|&(k, _)| k).collect();
        let params = ParameterServices::serve(&ctx, &mut node, a, &h.table, &cfg.rosout, Some(i as u32 + 1))
            .map_err(|e| anyhow!(e))?;
        info!(node = %fq_name, domain = cfg.domain, neighbours = ?neighbours.iter().map(|k| k + 1).collect::<Vec<_>>(), "player {} up; joining", i + 1);
        let pcfg = PlayerConfig {
            scenario_hash: cfg.hash.clone(),
            node_name: fq_name,
            run_id: h.run_id.clone(),
            timeout: h.timeout,
            startup_timeout: h.startup_timeout,
            join_interval: Duration::from_millis(200),
        };
        machines.push(PlayerProtocol::new(spec, pcfg, Instant::now()));
        ends.push(Endpoints {
            est_topic,
            ctl_topic,
            join_topic,
            pub_est,
            pub_ctl,
            pub_join,
            sub_meas,
            sub_neigh,
            params,
        });
        tables.push(h.table);
        nodes.push(node);
    }
    // No Spinner: ros2-client's Spinner declares /clock as builtin_interfaces/Time, which clashes
    // with the rosgraph_msgs/Clock we publish; the graph information rclpy shows is sent without it.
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
    let sleep = tokio::time::sleep_until(Instant::now().into());
    tokio::pin!(sleep);

    // Which hosted players read which player's estimates. RustDDS 0.15.1 does not deliver a
    // sample from a writer to a reader of the same participant (co-hosted neighbours never
    // received each other's estimates), so the shell hands them over itself, and still publishes
    // them on DDS for everybody else.
    let hosted: Vec<usize> = machines.iter().map(|m| m.player_number() as usize - 1).collect();
    let local_readers: Vec<Vec<usize>> = hosted
        .iter()
        .map(|&i| (0..ends.len()).filter(|&h| ends[h].sub_neigh.iter().any(|(k, _)| *k == i)).collect())
        .collect();
    let interrupted = loop {
        loop {
            let mut local: Vec<(usize, Estimates)> = Vec::new();
            for (h, (m, e)) in machines.iter_mut().zip(&ends).enumerate() {
                while let Some(t) = m.poll_transmit() {
                    let (topic, r) = match t {
                        PlayerTransmit::Estimates(x) => {
                            if !local_readers[h].is_empty() {
                                local.push((h, x.clone()));
                            }
                            (&e.est_topic, e.pub_est.publish(x).map_err(|e| e.to_string()))
                        }
                        PlayerTransmit::Control(x) => (&e.ctl_topic, e.pub_ctl.publish(x).map_err(|e| e.to_string())),
                        PlayerTransmit::Join(x) => (&e.join_topic, e.pub_join.publish(x).map_err(|e| e.to_string())),
                    };
                    if let Some(w) = pub_errors.check(&topic.to_string(), r) {
                        warn!("{w}");
                    }
                }
            }
            if local.is_empty() {
                break;
            }
            let now = Instant::now();
            for (h, x) in local {
                for &r in &local_readers[h] {
                    machines[r].handle_estimates(now, None, hosted[h], x.clone());
                }
            }
        }
        let Some(deadline) = machines.iter().filter_map(|m| m.poll_timeout()).min() else { break false };
        if sleep.deadline() != deadline.into() {
            sleep.as_mut().reset(deadline.into());
        }
        // A player waits for its neighbours' estimates only once it holds the round's
        // measurement; until then they are read when the measurement arrives (they travel one
        // hop against its two), so the process need not wake for each of them.
        let waiting = machines.iter().any(|m| m.waiting_for_neighbours());
        tokio::select! {
            biased;
            Some((h, r)) = meas_stream.next() => match r {
                Ok((msg, info)) => {
                    let now = Instant::now();
                    for (k, sub) in &ends[h].sub_neigh {
                        // Bounded: at most two rounds of a neighbour can be pending.
                        for _ in 0..2 * nash_msgs::ROUND_DEPTH {
                            match sub.take() {
                                Ok(Some((e, info))) => machines[h].handle_estimates(now, Some(Peer::of(&info)), *k, e),
                                Ok(None) => break,
                                Err(e) => machines[h].handle_malformed(&format!("player {}'s estimates", k + 1), &format!("{e:?}")),
                            }
                        }
                    }
                    machines[h].handle_measurement(now, Peer::of(&info), msg);
                }
                Err(e) => machines[h].handle_malformed("measured_action", &format!("{e:?}")),
            },
            Some((h, k, r)) = neigh_stream.next(), if waiting => match r {
                Ok((msg, info)) => machines[h].handle_estimates(Instant::now(), Some(Peer::of(&info)), k, msg),
                Err(e) => machines[h].handle_malformed(&format!("player {}'s estimates", k + 1), &format!("{e:?}")),
            },
            Some(r) = status_stream.next() => match r {
                Ok((msg, info)) => {
                    let now = Instant::now();
                    for m in &mut machines {
                        m.handle_status(now, Peer::of(&info), msg.clone());
                    }
                }
                Err(e) => machines.iter_mut().for_each(|m| m.handle_malformed("status", &format!("{e:?}"))),
            },
            Some((h, req)) = param_stream.next() => {
                for c in ends[h].params.answer_logged(&mut tables[h], req, &format!("player {}: ", hosted[h] + 1)) {
                    if c.name == "timeout" {
                        machines[h].set_timeout(Duration::from_secs_f64(tables[h].double("timeout")));
                    }
                }
            }
            _ = &mut ctrl_c => break true,
            _ = &mut sleep => {
                let now = Instant::now();
                for m in &mut machines {
                    if m.poll_timeout().is_some_and(|t| t <= now) {
                        m.handle_timeout(now);
                    }
                }
            }
        }
    };
    drop(nodes);
    if interrupted {
        warn!("players {hosted_numbers:?}: interrupted");
        return Ok(ExitCode::from(130));
    }
    let mut failures = Vec::new();
    for m in &machines {
        let me = m.player_number();
        match m.outcome() {
            Some(o @ PlayerOutcome::Done { .. }) => info!("player {me}: {o}; {} messages refused", m.counts.refused),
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

/// The endpoints of one hosted player's rounds, the same in lockstep and in real time.
pub(crate) struct RoundEndpoints {
    pub est_topic: Name,
    pub ctl_topic: Name,
    pub join_topic: Name,
    pub pub_est: ros2_client::Publisher<Estimates>,
    pub pub_ctl: ros2_client::Publisher<Control>,
    pub pub_join: ros2_client::Publisher<Join>,
    pub sub_meas: ros2_client::Subscription<Measurement>,
    /// (zero-based neighbour, its estimates).
    pub sub_neigh: Vec<(usize, ros2_client::Subscription<Estimates>)>,
}

/// Creates player `i`'s round endpoints on its node, under its remapped topic names (`args`),
/// and the process's reader of the run status if there is none yet: one reader for the whole
/// process, every hosted player gets each status.
pub(crate) fn round_endpoints(
    node: &mut ros2_client::Node,
    args: &NodeArgs,
    names: &Names,
    i: usize,
    neighbours: &[(usize, f64)],
    sub_status: &mut Option<ros2_client::Subscription<RunStatus>>,
) -> Result<RoundEndpoints> {
    let topic = |n| args.topic(&name(n)?).map_err(|e| anyhow!(e));
    let (est_topic, ctl_topic, join_topic) =
        (topic(names.estimates(i + 1))?, topic(names.control(i + 1))?, topic(names.join())?);
    let pub_est = nash_msgs::publisher::<Estimates>(node, &est_topic, Estimates::type_name(), Traffic::Round)
        .map_err(|e| anyhow!(e))?;
    let pub_ctl = nash_msgs::publisher::<Control>(node, &ctl_topic, Control::type_name(), Traffic::Round)
        .map_err(|e| anyhow!(e))?;
    let pub_join =
        nash_msgs::publisher::<Join>(node, &join_topic, Join::type_name(), Traffic::Join).map_err(|e| anyhow!(e))?;
    let meas_topic = topic(names.measured_action(i + 1))?;
    let sub_meas = nash_msgs::subscription::<Measurement>(node, &meas_topic, Measurement::type_name(), Traffic::Round)
        .map_err(|e| anyhow!(e))?;
    if sub_status.is_none() {
        let status_topic = topic(names.status())?;
        *sub_status = Some(
            nash_msgs::subscription::<RunStatus>(node, &status_topic, RunStatus::type_name(), Traffic::Status)
                .map_err(|e| anyhow!(e))?,
        );
    }
    let mut sub_neigh = Vec::with_capacity(neighbours.len());
    for &(k, _) in neighbours {
        let t = topic(names.estimates(k + 1))?;
        sub_neigh.push((
            k,
            nash_msgs::subscription::<Estimates>(node, &t, Estimates::type_name(), Traffic::Round)
                .map_err(|e| anyhow!(e))?,
        ));
    }
    Ok(RoundEndpoints { est_topic, ctl_topic, join_topic, pub_est, pub_ctl, pub_join, sub_meas, sub_neigh })
}
