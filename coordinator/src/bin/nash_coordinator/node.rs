//! The coordinator's ROS 2 node: a thin shell that moves messages between DDS and a
//! [`CoordinatorProtocol`], which makes every decision (admission, rounds, retransmission,
//! refusals, timeouts, pacing). The node publishes what the machine hands it, passes on what
//! arrives with the participant it came from, ticks the machine at the instant it asks for,
//! records every topic to MCAP when asked, and draws the progress line.

use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tracing::warn;

use nash_agent::Scenario;
use nash_coordinator::proto::lockstep::{
    CoordinatorConfig, CoordinatorEvent, CoordinatorProtocol, CoordinatorRun, CoordinatorTransmit,
};
use nash_coordinator::record::distance;
use nash_msgs::ros2_client::{self, Name};
use nash_msgs::{Clock, Control, Estimates, Join, Measurement, Names, Network, Peer, RunStatus};

pub struct Config {
    pub domain: u16,
    pub network: Network,
    pub names: Names,
    /// The node's ROS arguments (its name, namespace and remaps).
    pub args: nash_ros::NodeArgs,
    /// Its parameters, served to rclpy and `ros2 param`.
    pub table: nash_ros::ParameterTable,
    pub rosout: nash_ros::Rosout,
    pub protocol: CoordinatorConfig,
    pub progress: crate::progress::Progress,
    /// Record every topic of the run to this MCAP file.
    pub record: Option<std::path::PathBuf>,
}

/// How a distributed run ended.
pub struct Outcome {
    pub run: CoordinatorRun,
    /// The MCAP file written, and how many messages it holds.
    pub recording: Option<(std::path::PathBuf, u64)>,
}

fn name(r: Result<Name, ros2_client::names::NameError>) -> Result<Name> {
    r.map_err(|e| anyhow!("topic name: {e}"))
}

/// The MCAP recording, if any: it stops (with a warning) at its first error.
struct Recording {
    bag: Option<crate::bag::Bag>,
}

impl Recording {
    fn record<M: serde::Serialize>(&mut self, topic: &Name, type_name: &'static str, msg: &M) {
        if let Some(b) = self.bag.as_mut() {
            if let Err(e) = b.record(&topic.to_string(), type_name, msg) {
                warn!("recording stopped: {e:#}");
                self.bag = None;
            }
        }
    }
}

pub async fn run(s: &Scenario, x_star: Vec<f64>, mut cfg: Config) -> Result<Outcome> {
    let np = s.players;
    let ctx = nash_msgs::context(cfg.domain, &cfg.network).map_err(|e| anyhow!(e))?;
    let mut node = nash_msgs::new_node(&ctx, &cfg.args.namespace, &cfg.args.name).map_err(|e| anyhow!(e))?;
    let args = &cfg.args;
    let topic = |n| args.topic(&name(n)?).map_err(|e| anyhow!(e));
    let meas_topics: Vec<Name> = (1..=np).map(|p| topic(cfg.names.measured_action(p))).collect::<Result<_>>()?;
    let ctl_topics: Vec<Name> = (1..=np).map(|p| topic(cfg.names.control(p))).collect::<Result<_>>()?;
    let est_topics: Vec<Name> = (1..=np).map(|p| topic(cfg.names.estimates(p))).collect::<Result<_>>()?;
    let (status_topic, join_topic, clock_topic) =
        (topic(cfg.names.status())?, topic(cfg.names.join())?, topic(Names::clock())?);
    let params = nash_ros::ParameterServices::serve(&ctx, &mut node, &cfg.args, &cfg.table, &cfg.rosout, None)
        .map_err(|e| anyhow!(e))?;
    let mut param_stream = params.requests();
    let mut pub_meas = Vec::with_capacity(np);
    let mut sub_ctl = Vec::with_capacity(np);
    for p in 0..np {
        pub_meas.push(
            nash_msgs::publisher::<Measurement>(
                &mut node,
                &meas_topics[p],
                Measurement::type_name(),
                nash_msgs::Traffic::Round,
            )
            .map_err(|e| anyhow!(e))?,
        );
        sub_ctl.push(
            nash_msgs::subscription::<Control>(
                &mut node,
                &ctl_topics[p],
                Control::type_name(),
                nash_msgs::Traffic::Round,
            )
            .map_err(|e| anyhow!(e))?,
        );
    }
    let pub_status =
        nash_msgs::publisher::<RunStatus>(&mut node, &status_topic, RunStatus::type_name(), nash_msgs::Traffic::Status)
            .map_err(|e| anyhow!(e))?;
    let pub_clock =
        nash_msgs::publisher::<Clock>(&mut node, &clock_topic, Clock::type_name(), nash_msgs::Traffic::Clock)
            .map_err(|e| anyhow!(e))?;
    let sub_join = nash_msgs::subscription::<Join>(&mut node, &join_topic, Join::type_name(), nash_msgs::Traffic::Join)
        .map_err(|e| anyhow!(e))?;
    // The players' estimates are read only when the machine asks (a round overdue) or for a
    // recording: a reader on every estimates topic would cost every player a packet per round.
    let mut sub_est: Vec<ros2_client::Subscription<Estimates>> = Vec::new();
    // No Spinner: ros2-client's Spinner declares /clock as builtin_interfaces/Time, which clashes
    // with the rosgraph_msgs/Clock we publish; the graph information rclpy shows is sent without it.

    let mut rec = Recording { bag: cfg.record.as_deref().map(crate::bag::Bag::create).transpose()? };
    let mut join_stream = sub_join.async_stream().boxed();
    let mut ctl_stream =
        select_all(sub_ctl.iter().enumerate().map(|(i, s)| s.async_stream().map(move |r| (i, r)).boxed()));
    let mut pub_errors = nash_msgs::PublishErrors::default();
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);

    tracing::info!(run_id = %cfg.protocol.run_id, domain = cfg.domain, namespace = %cfg.names.namespace, "coordinator up");
    let mut m = CoordinatorProtocol::new(s, x_star, cfg.protocol.clone(), Instant::now());
    if rec.bag.is_some() {
        // A recording holds every topic, the players' estimates included.
        for t in &est_topics {
            sub_est.push(
                nash_msgs::subscription::<Estimates>(&mut node, t, Estimates::type_name(), nash_msgs::Traffic::Round)
                    .map_err(|e| anyhow!(e))?,
            );
        }
    }
    let sleep = tokio::time::sleep_until(Instant::now().into());
    tokio::pin!(sleep);
    let mut last_progress = Instant::now();
    let mut interrupted = false;
    loop {
        while let Some(t) = m.poll_transmit() {
            let (topic, r) = match t {
                CoordinatorTransmit::Measurement(i, msg) => {
                    rec.record(&meas_topics[i], "nash_msgs/msg/Measurement", &msg);
                    (&meas_topics[i], pub_meas[i].publish(msg).map_err(|e| e.to_string()))
                }
                CoordinatorTransmit::Status(msg) => {
                    rec.record(&status_topic, "nash_msgs/msg/RunStatus", &msg);
                    (&status_topic, pub_status.publish(msg).map_err(|e| e.to_string()))
                }
                CoordinatorTransmit::Clock(msg) => {
                    rec.record(&clock_topic, "rosgraph_msgs/msg/Clock", &msg);
                    (&clock_topic, pub_clock.publish(msg).map_err(|e| e.to_string()))
                }
            };
            if let Some(w) = pub_errors.check(&topic.to_string(), r) {
                warn!("{w}");
            }
        }
        while let Some(ev) = m.poll_event() {
            match ev {
                CoordinatorEvent::WatchEstimates if sub_est.is_empty() => {
                    for t in &est_topics {
                        sub_est.push(
                            nash_msgs::subscription::<Estimates>(
                                &mut node,
                                t,
                                Estimates::type_name(),
                                nash_msgs::Traffic::Round,
                            )
                            .map_err(|e| anyhow!(e))?,
                        );
                    }
                }
                CoordinatorEvent::WatchEstimates | CoordinatorEvent::Started => {}
            }
        }
        if m.is_finished() {
            break;
        }
        // The estimates topics are drained at every turn (they only inform a diagnosis or the
        // recording, so they need no wake-up of their own).
        for (i, sub) in sub_est.iter().enumerate() {
            while let Ok(Some((e, info))) = sub.take() {
                rec.record(&est_topics[i], "nash_msgs/msg/Estimates", &e);
                m.handle_estimates(Instant::now(), i, Peer::of(&info), e);
            }
        }
        if m.is_running() && last_progress.elapsed() >= Duration::from_millis(200) {
            last_progress = Instant::now();
            let ls = m.lockstep();
            cfg.progress.update(
                ls.round().t,
                m.horizon(),
                crate::progress::Rate::RoundsPerSecond(m.rounds_per_second(last_progress)),
                distance(ls.measured(), &ls.recorder.x_star),
                np,
            );
        }
        let deadline = m.poll_timeout().unwrap_or_else(|| Instant::now() + Duration::from_millis(100));
        if sleep.deadline() != deadline.into() {
            sleep.as_mut().reset(deadline.into());
        }
        tokio::select! {
            biased;
            Some((i, c)) = ctl_stream.next() => match c {
                Ok((c, info)) => {
                    rec.record(&ctl_topics[i], "nash_msgs/msg/Control", &c);
                    m.handle_control(Instant::now(), i, Peer::of(&info), c);
                }
                Err(e) => m.handle_malformed(&ctl_topics[i].to_string(), &format!("{e:?}")),
            },
            Some(j) = join_stream.next() => match j {
                Ok((j, info)) => {
                    rec.record(&join_topic, "nash_msgs/msg/Join", &j);
                    m.handle_join(Instant::now(), Peer::of(&info), j);
                }
                Err(e) => m.handle_malformed(&join_topic.to_string(), &format!("{e:?}")),
            },
            Some(req) = param_stream.next() => {
                for c in params.answer_logged(&mut cfg.table, req, "") {
                    if c.name == "timeout" {
                        m.set_timeout(Duration::from_secs_f64(cfg.table.double("timeout")));
                    }
                }
            }
            _ = &mut ctrl_c, if !interrupted => {
                interrupted = true;
                m.handle_interrupt(Instant::now());
            }
            _ = &mut sleep => m.handle_timeout(Instant::now()),
        }
    }
    cfg.progress.finish();
    let run = m.finish(Instant::now());
    let recording = match rec.bag {
        Some(b) => {
            let n = b.messages;
            Some((b.finish()?, n))
        }
        None => None,
    };
    Ok(Outcome { run, recording })
}
