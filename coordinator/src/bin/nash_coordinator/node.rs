//! The coordinator's ROS 2 node: one thin shell for both clocks, around a
//! [`Machine`](nash_coordinator::proto::Machine) (lockstep or real time), which makes every
//! decision (admission, rounds, retransmission, refusals, timeouts, pacing, the plant's ticks).
//! The node publishes what the machine hands it, passes on what arrives with the participant it
//! came from, ticks the machine when it asks, on the timer of the machine's clock
//! ([`nash_ros::timer::Timer`]: monotonic in lockstep, the stamps' CLOCK_REALTIME in real time), serves the node's parameters (a set that
//! reaches the machine goes to it), records every topic to MCAP when asked, and draws the
//! progress line.

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tracing::{error, warn};

use nash_coordinator::proto::{Machine, Time, Transmit};
use nash_msgs::ros2_client::{self, Name};
use nash_msgs::{Clock, Control, Estimates, Join, Measurement, Names, Peer, Report, RunStatus, Traffic};
use nash_ros::dds::{self, Network};
use nash_ros::timer::Clock as MachineClock;
use nash_ros::timer::Timer;

/// What the node needs, whatever the clock.
pub struct Config {
    pub domain: u16,
    pub network: Network,
    /// DDS Security for the participant (`nash_ros::security`).
    pub security: nash_ros::security::Security,
    pub names: Names,
    /// The node's ROS arguments (its name, namespace and remaps).
    pub args: nash_ros::NodeArgs,
    /// Its parameters, served to rclpy and `ros2 param`.
    pub table: nash_ros::ParameterTable,
    pub rosout: nash_ros::Rosout,
    /// The machine's settings of both clocks, and the lockstep ones.
    pub protocol: nash_coordinator::proto::lockstep::Config,
    pub progress: crate::progress::Progress,
    /// Record every topic of the run to this MCAP file.
    pub record: Option<std::path::PathBuf>,
}

/// The MCAP file written, and how many messages it holds.
pub type Recording = Option<(std::path::PathBuf, u64)>;

fn name(r: Result<Name, ros2_client::names::NameError>) -> Result<Name> {
    r.map_err(|e| anyhow!("topic name: {e}"))
}

fn dds<T>(r: Result<T, String>) -> Result<T> {
    r.map_err(|e| anyhow!(e))
}

/// The MCAP recording, if any: it stops (with a warning) at its first error.
struct Bag {
    bag: Option<crate::bag::Bag>,
}

impl Bag {
    fn record<M: serde::Serialize>(&mut self, topic: &str, type_name: &'static str, msg: &M) {
        if let Some(b) = self.bag.as_mut() {
            if let Err(e) = b.record(topic, type_name, msg) {
                warn!("recording stopped: {e:#}");
                self.bag = None;
            }
        }
    }

    fn finish(self) -> Result<Recording> {
        self.bag.map(|b| (b.messages, b.finish())).map(|(n, p)| p.map(|p| (p, n))).transpose()
    }
}

/// The node's endpoints for the whole run (the event loop's streams borrow them).
struct Endpoints {
    meas_topics: Vec<String>,
    ctl_topics: Vec<String>,
    status_topic: String,
    join_topic: String,
    clock_topic: String,
    pub_meas: Vec<ros2_client::Publisher<Measurement>>,
    pub_status: ros2_client::Publisher<RunStatus>,
    pub_clock: ros2_client::Publisher<Clock>,
    sub_ctl: Vec<ros2_client::Subscription<Control>>,
    sub_join: ros2_client::Subscription<Join>,
    /// Real time: every player's reports.
    sub_rep: Vec<ros2_client::Subscription<Report>>,
}

/// What changes while the node runs: its node (readers are added to it), the readers of the
/// players' estimates, read only when the machine asks (a round overdue) or for a recording (a
/// reader on every estimates topic would cost every player a packet per round), the recording,
/// and the publish failures, reported once per topic.
struct Watch {
    node: ros2_client::Node,
    est_topics: Vec<Name>,
    sub_est: Vec<ros2_client::Subscription<Estimates>>,
    bag: Bag,
    pub_errors: dds::PublishErrors,
}

impl Endpoints {
    fn create(mut node: ros2_client::Node, cfg: &Config, players: usize, reports: bool) -> Result<(Endpoints, Watch)> {
        let (args, names) = (&cfg.args, &cfg.names);
        let topic = |n| args.topic(&name(n)?).map_err(|e| anyhow!(e));
        let each = |f: &dyn Fn(usize) -> Result<Name, ros2_client::names::NameError>| {
            (1..=players).map(|p| topic(f(p))).collect::<Result<Vec<Name>>>()
        };
        let (meas, ctl, est, rep) = (
            each(&|p| names.measured_action(p))?,
            each(&|p| names.control(p))?,
            each(&|p| names.estimates(p))?,
            each(&|p| names.report(p))?,
        );
        let (status, join, clock) = (topic(names.status())?, topic(names.join())?, topic(Names::clock())?);
        let mut pub_meas = Vec::with_capacity(players);
        let mut sub_ctl = Vec::with_capacity(players);
        for p in 0..players {
            pub_meas.push(dds(dds::publisher(&mut node, &meas[p], Measurement::type_name(), Traffic::Round))?);
            sub_ctl.push(dds(dds::subscription(&mut node, &ctl[p], Control::type_name(), Traffic::Round))?);
        }
        let mut sub_rep = Vec::new();
        for t in rep.iter().filter(|_| reports) {
            sub_rep.push(dds(dds::subscription(&mut node, t, Report::type_name(), Traffic::Status))?);
        }
        let pub_status = dds(dds::publisher(&mut node, &status, RunStatus::type_name(), Traffic::Status))?;
        let pub_clock = dds(dds::publisher(&mut node, &clock, Clock::type_name(), Traffic::Clock))?;
        let sub_join = dds(dds::subscription(&mut node, &join, Join::type_name(), Traffic::Join))?;
        let strings = |v: &[Name]| v.iter().map(|t| t.to_string()).collect::<Vec<_>>();
        let ends = Endpoints {
            meas_topics: strings(&meas),
            ctl_topics: strings(&ctl),
            status_topic: status.to_string(),
            join_topic: join.to_string(),
            clock_topic: clock.to_string(),
            pub_meas,
            pub_status,
            pub_clock,
            sub_ctl,
            sub_join,
            sub_rep,
        };
        let bag = Bag { bag: cfg.record.as_deref().map(crate::bag::Bag::create).transpose()? };
        let pub_errors = dds::PublishErrors::default();
        Ok((ends, Watch { node, est_topics: est, sub_est: Vec::new(), bag, pub_errors }))
    }
}

impl Watch {
    /// Reads every player's estimates topic from now on.
    fn watch_estimates(&mut self) -> Result<()> {
        for t in &self.est_topics {
            let sub = dds(dds::subscription(&mut self.node, t, Estimates::type_name(), Traffic::Round))?;
            self.sub_est.push(sub);
        }
        Ok(())
    }
}

/// Runs the node until the machine `make` builds (at the time it is given) has finished: the
/// machine, for its account of the run, and the recording. `reports`: the players publish
/// real-time reports.
pub async fn run<M: Machine>(
    cfg: &mut Config,
    clock: MachineClock,
    reports: bool,
    make: impl FnOnce(Time) -> M,
) -> Result<(M, Recording)> {
    let players = cfg.table.integer("players") as usize;
    let ctx = dds(dds::context(cfg.domain, &cfg.network, &mut cfg.security))?;
    let mut node = dds(dds::new_node(&ctx, &cfg.args.namespace, &cfg.args.name))?;
    let params = dds(nash_ros::ParameterServices::serve(&ctx, &mut node, &cfg.args, &cfg.table, &cfg.rosout, None))?;
    // No Spinner: ros2-client's Spinner declares /clock as builtin_interfaces/Time, which clashes
    // with the rosgraph_msgs/Clock we publish; the graph information rclpy shows is sent without it.
    let (ends, mut watch) = Endpoints::create(node, cfg, players, reports)?;
    if watch.bag.bag.is_some() {
        // A recording holds every topic, the players' estimates included.
        watch.watch_estimates()?;
    }
    let up = if reports { "coordinator up (real time)" } else { "coordinator up" };
    tracing::info!(run_id = %cfg.protocol.common.run_id, domain = cfg.domain, namespace = %cfg.names.namespace, "{up}");
    let mut m = make(clock.now());
    drive(&mut m, &ends, &mut watch, &params, cfg, clock).await?;
    cfg.progress.finish();
    Ok((m, watch.bag.finish()?))
}

/// The event loop, until the machine has finished.
async fn drive<M: Machine>(
    m: &mut M,
    ends: &Endpoints,
    watch: &mut Watch,
    params: &nash_ros::ParameterServices,
    cfg: &mut Config,
    clock: MachineClock,
) -> Result<()> {
    let timer_error = |e| anyhow!("the machine's timer: {e}");
    let mut timer = Timer::for_clock(clock).map_err(timer_error)?;
    let mut param_stream = params.requests();
    let mut ctl_stream =
        select_all(ends.sub_ctl.iter().enumerate().map(|(i, s)| s.async_stream().map(move |r| (i, r)).boxed()));
    let mut join_stream = ends.sub_join.async_stream().boxed();
    let mut rep_stream =
        select_all(ends.sub_rep.iter().enumerate().map(|(i, s)| s.async_stream().map(move |r| (i, r)).boxed()));
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut interrupted = false;
    loop {
        flush(m, ends, &mut watch.bag, &mut watch.pub_errors);
        if m.is_finished() {
            return Ok(());
        }
        if m.watching_estimates() && watch.sub_est.is_empty() {
            watch.watch_estimates()?;
        }
        // The estimates topics are drained at every turn (they only inform a diagnosis or the
        // recording, so they need no wake-up of their own).
        for (i, sub) in watch.sub_est.iter().enumerate() {
            while let Ok(Some((e, info))) = sub.take() {
                watch.bag.record(&watch.est_topics[i].to_string(), "nash_msgs/msg/Estimates", &e);
                m.handle_estimates(clock.now(), i, Peer::of(&info), e);
            }
        }
        if let Some(p) = m.progress(clock.now()) {
            cfg.progress.update(&p, ends.pub_meas.len());
        }
        timer.set(m.poll_timeout().unwrap_or_else(|| clock.now() + 0.1)).map_err(timer_error)?;
        tokio::select! {
            biased;
            Some((i, c)) = ctl_stream.next() => match c {
                Ok((c, info)) => {
                    watch.bag.record(&ends.ctl_topics[i], "nash_msgs/msg/Control", &c);
                    m.handle_control(clock.now(), i, Peer::of(&info), c);
                }
                Err(e) => m.handle_malformed(&ends.ctl_topics[i], &format!("{e:?}")),
            },
            Some(j) = join_stream.next() => match j {
                Ok((j, info)) => {
                    watch.bag.record(&ends.join_topic, "nash_msgs/msg/Join", &j);
                    m.handle_join(clock.now(), Peer::of(&info), j);
                }
                Err(e) => m.handle_malformed(&ends.join_topic, &format!("{e:?}")),
            },
            Some((i, r)) = rep_stream.next() => match r {
                Ok((r, info)) => m.handle_report(clock.now(), i, Peer::of(&info), r),
                Err(e) => m.handle_malformed(&format!("player {}'s report", i + 1), &format!("{e:?}")),
            },
            Some(req) = param_stream.next() => {
                for c in params.answer_logged(&mut cfg.table, req, "") {
                    // The table checked the type and the range.
                    if let nash_ros::Value::Double(v) = c.value {
                        if let Err(e) = m.set_parameter(&c.name, v) {
                            error!("parameter {}: {e}", c.name);
                        }
                    }
                }
            }
            _ = &mut ctrl_c, if !interrupted => {
                interrupted = true;
                m.handle_interrupt(clock.now());
            }
            r = timer.expired() => {
                r.map_err(timer_error)?;
                m.handle_timeout(clock.now());
            }
        }
    }
}

/// Publishes (and records) what the machine hands over.
fn flush<M: Machine>(m: &mut M, ends: &Endpoints, bag: &mut Bag, errors: &mut dds::PublishErrors) {
    while let Some(t) = m.poll_transmit() {
        let (topic, r) = match t {
            Transmit::Measurement(i, msg) => {
                bag.record(&ends.meas_topics[i], "nash_msgs/msg/Measurement", &msg);
                (&ends.meas_topics[i], ends.pub_meas[i].publish(msg).map_err(|e| e.to_string()))
            }
            Transmit::Status(msg) => {
                bag.record(&ends.status_topic, "nash_msgs/msg/RunStatus", &msg);
                (&ends.status_topic, ends.pub_status.publish(msg).map_err(|e| e.to_string()))
            }
            Transmit::Clock(msg) => {
                bag.record(&ends.clock_topic, "rosgraph_msgs/msg/Clock", &msg);
                (&ends.clock_topic, ends.pub_clock.publish(msg).map_err(|e| e.to_string()))
            }
        };
        if let Some(w) = errors.check(topic, r) {
            warn!("{w}");
        }
    }
}
