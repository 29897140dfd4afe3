//! The coordinator's ROS 2 node: one thin shell for both clocks, around a
//! [`Machine`](nash_coordinator::proto::Machine) (lockstep or real time), which makes every
//! decision (admission, rounds, retransmission, refusals, timeouts, pacing, the plant's ticks).
//! The node publishes what the machine hands it, passes on what arrives with the participant it
//! came from, ticks the machine when it asks, on the timer of the machine's clock
//! ([`nash_ros::timer::Timer`]: monotonic in lockstep, the stamps' CLOCK_REALTIME in real time), serves the node's parameters (a set that
//! reaches the machine goes to it), records every topic to MCAP when asked, and draws the
//! progress line.
//!
//! The players' controls (and their estimates, when watched) are handled where they arrive, on
//! the DDS thread that received them ([`nash_ros::arrival`]), and what the machine answers (the
//! next round's measurements) is published from there: a round wakes no other thread of this
//! process. The node's own thread serves the rest (joins, reports, parameters, timers, Ctrl-C,
//! the progress line) on the same machine, behind one lock, and is woken by the round traffic
//! only when the machine must act before its timer fires, or has finished.

use std::sync::{Arc, Mutex};
use std::task::Context;

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tokio::sync::Notify;
use tracing::{error, warn};

use nash_coordinator::proto::{Machine, Time, Transmit};
use nash_msgs::ros2_client::{self, Name};
use nash_msgs::{Clock, Control, Estimates, Join, Measurement, Names, Peer, Report, RunStatus, Traffic};
use nash_ros::arrival::{drain, lock, NodeThread, OnArrival, Outbox, Thread};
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

/// What the machine publishes: the measurements, the status and `/clock`.
struct Outputs {
    meas_topics: Vec<String>,
    status_topic: String,
    clock_topic: String,
    pub_meas: Vec<ros2_client::Publisher<Measurement>>,
    pub_status: ros2_client::Publisher<RunStatus>,
    pub_clock: ros2_client::Publisher<Clock>,
}

/// The readers the node's own thread serves: joins and, in real time, every player's reports.
struct Inputs {
    join_topic: String,
    sub_join: ros2_client::Subscription<Join>,
    sub_rep: Vec<ros2_client::Subscription<Report>>,
}

/// The players' estimates topics, read only when the machine asks (a round overdue) or for a
/// recording (a reader on every estimates topic would cost every player a packet per round):
/// the node, to add their readers to, and their names.
struct Watch {
    node: ros2_client::Node,
    est_topics: Vec<Name>,
}

/// What the DDS thread and the node's thread share, behind one lock: the machine, what it
/// publishes, the recording and the publish failures (reported once per topic), and the readers
/// handled where their samples arrive (the players' controls; their estimates, once watched).
struct Shared<M> {
    m: M,
    out: Outputs,
    bag: Bag,
    pub_errors: dds::PublishErrors,
    ctl_topics: Vec<String>,
    sub_ctl: Vec<ros2_client::Subscription<Control>>,
    est_topics: Vec<String>,
    sub_est: Vec<ros2_client::Subscription<Estimates>>,
    node: NodeThread,
    clock: MachineClock,
    /// False once the machine has finished: what arrives later is left unread.
    open: bool,
    /// The machine's transmits, with those the DDS thread left for the node's thread (the
    /// status is reliable: its write may wait for the event loop's acknowledgements).
    outbox: Outbox<Transmit>,
}

/// The endpoints, made on `node`: the machine's (`Shared` takes them), the node thread's, and
/// what it needs to watch the estimates.
struct Endpoints {
    out: Outputs,
    inputs: Inputs,
    ctl_topics: Vec<String>,
    sub_ctl: Vec<ros2_client::Subscription<Control>>,
    watch: Watch,
    bag: Bag,
}

impl Endpoints {
    fn create(mut node: ros2_client::Node, cfg: &Config, players: usize, reports: bool) -> Result<Endpoints> {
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
        let out = Outputs {
            meas_topics: strings(&meas),
            status_topic: status.to_string(),
            clock_topic: clock.to_string(),
            pub_meas,
            pub_status,
            pub_clock,
        };
        let inputs = Inputs { join_topic: join.to_string(), sub_join, sub_rep };
        let bag = Bag { bag: cfg.record.as_deref().map(crate::bag::Bag::create).transpose()? };
        let watch = Watch { node, est_topics: est };
        Ok(Endpoints { out, inputs, ctl_topics: strings(&ctl), sub_ctl, watch, bag })
    }
}

impl Watch {
    /// A reader on every player's estimates topic.
    fn estimates(&mut self) -> Result<Vec<ros2_client::Subscription<Estimates>>> {
        let mut subs = Vec::with_capacity(self.est_topics.len());
        for t in &self.est_topics {
            subs.push(dds(dds::subscription(&mut self.node, t, Estimates::type_name(), Traffic::Round))?);
        }
        Ok(subs)
    }
}

impl<M: Machine> Shared<M> {
    /// After traffic was handled on the DDS thread: publishes what the machine answered, and
    /// wakes the node's thread if the machine must act before its timer fires, or has finished.
    fn after_arrival(&mut self) {
        self.flush(Thread::Dds);
        // Finished: nothing that arrives later is read, as the node's thread reads nothing more.
        self.open &= !self.m.is_finished();
        let next = match self.m.is_finished() || self.outbox.holds() {
            true => None,
            false => Some(self.m.poll_timeout().unwrap_or(f64::INFINITY)),
        };
        self.node.wake_if_needed(next);
    }

    /// Publishes (and records) what the machine hands over that may be sent on thread `on`
    /// ([`Outbox`]).
    fn flush(&mut self, on: Thread) {
        while let Some(t) = self.outbox.next(on, || self.m.poll_transmit(), |t| traffic(t).is_reliable()) {
            publish(t, &self.out, &mut self.bag, &mut self.pub_errors);
        }
    }
}

/// Hands player `i`'s controls to the machine where they arrive ([`OnArrival`]).
fn arm_controls<M: Machine + Send + 'static>(shared: &Arc<Mutex<Shared<M>>>, notify: &Arc<Notify>, players: usize) {
    for i in 0..players {
        OnArrival::arm(shared, notify, move |s: &mut Shared<M>, cx: &mut Context<'_>| {
            let Shared { m, bag, ctl_topics, sub_ctl, clock, open, .. } = s;
            if !*open || m.is_finished() {
                return;
            }
            drain(cx, sub_ctl[i].async_stream(), |c| match c {
                Ok((c, info)) => {
                    bag.record(&ctl_topics[i], "nash_msgs/msg/Control", &c);
                    m.handle_control(clock.now(), i, Peer::of(&info), c);
                }
                Err(e) => m.handle_malformed(&ctl_topics[i], &format!("{e:?}")),
            });
            s.after_arrival();
        });
    }
}

/// Hands every player's estimates to the machine (and the recording) where they arrive; they
/// only inform a diagnosis or the recording, and an undecodable one is skipped.
fn arm_estimates<M: Machine + Send + 'static>(shared: &Arc<Mutex<Shared<M>>>, notify: &Arc<Notify>, players: usize) {
    for i in 0..players {
        OnArrival::arm(shared, notify, move |s: &mut Shared<M>, cx: &mut Context<'_>| {
            let Shared { m, bag, est_topics, sub_est, clock, open, .. } = s;
            if !*open || m.is_finished() {
                return;
            }
            drain(cx, sub_est[i].async_stream(), |e| {
                if let Ok((e, info)) = e {
                    bag.record(&est_topics[i], "nash_msgs/msg/Estimates", &e);
                    m.handle_estimates(clock.now(), i, Peer::of(&info), e);
                }
            });
            s.after_arrival();
        });
    }
}

/// Starts reading every player's estimates, where they arrive.
fn watch_estimates<M: Machine + Send + 'static>(
    shared: &Arc<Mutex<Shared<M>>>,
    notify: &Arc<Notify>,
    watch: &mut Watch,
) -> Result<()> {
    let subs = watch.estimates()?;
    let players = subs.len();
    lock(shared)?.sub_est = subs;
    arm_estimates(shared, notify, players);
    Ok(())
}

/// Runs the node until the machine `make` builds (at the time it is given) has finished: the
/// machine, for its account of the run, and the recording. `reports`: the players publish
/// real-time reports.
pub async fn run<M: Machine + Send + 'static>(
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
    let Endpoints { out, inputs, ctl_topics, sub_ctl, mut watch, bag } =
        Endpoints::create(node, cfg, players, reports)?;
    let recording = bag.bag.is_some();
    let up = if reports { "coordinator up (real time)" } else { "coordinator up" };
    tracing::info!(run_id = %cfg.protocol.common.run_id, domain = cfg.domain, namespace = %cfg.names.namespace, "{up}");
    let m = make(clock.now());
    let (thread, notify) = NodeThread::new();
    let est_topics = watch.est_topics.iter().map(|t| t.to_string()).collect();
    let shared = Shared {
        m,
        out,
        bag,
        pub_errors: dds::PublishErrors::default(),
        ctl_topics,
        sub_ctl,
        est_topics,
        sub_est: Vec::new(),
        node: thread,
        clock,
        open: true,
        outbox: Outbox::default(),
    };
    let shared = Arc::new(Mutex::new(shared));
    if recording {
        // A recording holds every topic, the players' estimates included.
        watch_estimates(&shared, &notify, &mut watch)?;
    }
    arm_controls(&shared, &notify, players);
    drive(&shared, &notify, &inputs, &mut watch, &params, cfg).await?;
    cfg.progress.finish();
    // The readers (and the wakers they hold) go before the machine is taken out.
    drop((inputs, watch));
    let Shared { m, bag, .. } = nash_ros::arrival::into_inner(shared).await?;
    Ok((m, bag.finish()?))
}

/// The node's thread, until the machine has finished.
async fn drive<M: Machine + Send + 'static>(
    shared: &Arc<Mutex<Shared<M>>>,
    notify: &Arc<Notify>,
    inputs: &Inputs,
    watch: &mut Watch,
    params: &nash_ros::ParameterServices,
    cfg: &mut Config,
) -> Result<()> {
    let (clock, players) = {
        let s = lock(shared)?;
        (s.clock, s.out.pub_meas.len())
    };
    let timer_error = |e| anyhow!("the machine's timer: {e}");
    let mut timer = Timer::for_clock(clock).map_err(timer_error)?;
    let mut param_stream = params.requests();
    let mut join_stream = inputs.sub_join.async_stream().boxed();
    let mut rep_stream =
        select_all(inputs.sub_rep.iter().enumerate().map(|(i, s)| s.async_stream().map(move |r| (i, r)).boxed()));
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut interrupted = false;
    loop {
        let (deadline, watching, progress) = {
            let mut s = lock(shared)?;
            s.flush(Thread::Node);
            if s.m.is_finished() {
                s.open = false;
                return Ok(());
            }
            let now = clock.now();
            let deadline = s.m.poll_timeout().unwrap_or(now + 0.1);
            s.node.armed(deadline);
            (deadline, s.m.watching_estimates() && s.sub_est.is_empty(), s.m.progress(now))
        };
        // Drawn with the lock released: a terminal write must not hold up the round traffic.
        if let Some(p) = progress {
            cfg.progress.update(&p, players);
        }
        if watching {
            watch_estimates(shared, notify, watch)?;
        }
        timer.set(deadline).map_err(timer_error)?;
        tokio::select! {
            biased;
            Some(j) = join_stream.next() => {
                let mut s = lock(shared)?;
                let Shared { m, bag, .. } = &mut *s;
                match j {
                    Ok((j, info)) => {
                        bag.record(&inputs.join_topic, "nash_msgs/msg/Join", &j);
                        m.handle_join(clock.now(), Peer::of(&info), j);
                    }
                    Err(e) => m.handle_malformed(&inputs.join_topic, &format!("{e:?}")),
                }
            },
            Some((i, r)) = rep_stream.next() => {
                let m = &mut lock(shared)?.m;
                match r {
                    Ok((r, info)) => m.handle_report(clock.now(), i, Peer::of(&info), r),
                    Err(e) => m.handle_malformed(&format!("player {}'s report", i + 1), &format!("{e:?}")),
                }
            },
            Some(req) = param_stream.next() => {
                let m = &mut lock(shared)?.m;
                for c in params.answer_logged(&mut cfg.table, req, "") {
                    // The table checked the type and the range.
                    if let nash_ros::Value::Double(v) = c.value {
                        if let Err(e) = m.set_parameter(&c.name, v) {
                            error!("parameter {}: {e}", c.name);
                        }
                    }
                }
            }
            _ = notify.notified() => {}
            _ = &mut ctrl_c, if !interrupted => {
                interrupted = true;
                lock(shared)?.m.handle_interrupt(clock.now());
            }
            r = timer.expired() => {
                r.map_err(timer_error)?;
                lock(shared)?.m.handle_timeout(clock.now());
            }
        }
    }
}

/// The traffic a transmit is published as.
fn traffic(t: &Transmit) -> Traffic {
    match t {
        Transmit::Measurement(..) => Traffic::Round,
        Transmit::Status(_) => Traffic::Status,
        Transmit::Clock(_) => Traffic::Clock,
    }
}

/// Publishes (and records) one transmit of the machine.
fn publish(t: Transmit, out: &Outputs, bag: &mut Bag, errors: &mut dds::PublishErrors) {
    let (topic, r) = match t {
        Transmit::Measurement(i, msg) => {
            bag.record(&out.meas_topics[i], "nash_msgs/msg/Measurement", &msg);
            (&out.meas_topics[i], out.pub_meas[i].publish(msg).map_err(|e| e.to_string()))
        }
        Transmit::Status(msg) => {
            bag.record(&out.status_topic, "nash_msgs/msg/RunStatus", &msg);
            (&out.status_topic, out.pub_status.publish(msg).map_err(|e| e.to_string()))
        }
        Transmit::Clock(msg) => {
            bag.record(&out.clock_topic, "rosgraph_msgs/msg/Clock", &msg);
            (&out.clock_topic, out.pub_clock.publish(msg).map_err(|e| e.to_string()))
        }
    };
    if let Some(w) = errors.check(topic, r) {
        warn!("{w}");
    }
}
