//! The players' ROS 2 nodes: one thin shell for both clocks, around one
//! [`Machine`](nash_agent::proto::Machine) per hosted player (lockstep or real time), which makes
//! every decision (joining, answering, retransmissions, refusals, timeouts). Each player is its
//! own node (`<ns>/player_<i>`, its own topics and parameters); players hosted by one process
//! share its DDS participant, as ROS 2 composition does. The shell publishes what each machine
//! hands it, passes on what arrives with the participant it came from, and ticks each machine
//! when it asks, on the timer of the machines' clock ([`nash_ros::timer::Timer`]: monotonic in
//! lockstep, the stamps' CLOCK_REALTIME in real time).
//!
//! The round traffic (measurements and neighbours' estimates) is handled where it arrives, on
//! the DDS thread that received it ([`nash_ros::arrival`]), and what the machine answers is
//! published from there: a round wakes no other thread of this process. The node's own thread
//! serves the rest (status, parameters, a robot's pose, timers, Ctrl-C) on the same shell,
//! behind one lock, and is woken by the round traffic only when it moves the next deadline
//! earlier or ends a machine.

use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::task::Context;
use std::time::Duration;

use anyhow::{anyhow, Result};
use futures::stream::{select_all, StreamExt};
use tokio::sync::Notify;
use tracing::{error, info, warn};

use nash_agent::proto::{Machine, Outcome, Transmit};
use nash_agent::robot::{MeasuredPose, PoseSource};
use nash_agent::scenario::PlayerSpec;
use nash_msgs::geometry::{Odometry, PoseStamped, Twist};
use nash_msgs::ros2_client::{self, Name};
use nash_msgs::{Control, Estimates, Join, Measurement, Names, Peer, Report, RunStatus, Traffic};
use nash_ros::arrival::{drain, lock, NodeThread, OnArrival, Outbox, Thread};
use nash_ros::dds::{self, Network};
use nash_ros::services::Request;
use nash_ros::timer::Clock;
use nash_ros::timer::Timer;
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
    /// The robot's topics, when the robots are the plant (`plant.external`).
    pub robot: Option<RobotTopics>,
    pub pose_topic: Option<String>,
}

/// A player's robot topics (after remapping): its pose in, its velocity command out.
#[derive(Debug, Clone)]
pub struct RobotTopics {
    pub source: PoseSource,
    pub pose: String,
    pub cmd_vel: String,
}

/// The reader of a robot's pose, of the message the scenario names.
enum PoseReader {
    Stamped(ros2_client::Subscription<PoseStamped>),
    Odometry(ros2_client::Subscription<Odometry>),
}

impl PoseReader {
    /// Its samples, as poses (an undecodable one as its error).
    fn stream(&self) -> futures::stream::BoxStream<'_, Result<MeasuredPose, String>> {
        match self {
            PoseReader::Stamped(s) => {
                s.async_stream().map(|r| r.map(|(m, _)| MeasuredPose::from(&m)).map_err(|e| format!("{e:?}"))).boxed()
            }
            PoseReader::Odometry(s) => {
                s.async_stream().map(|r| r.map(|(m, _)| MeasuredPose::from(&m)).map_err(|e| format!("{e:?}"))).boxed()
            }
        }
    }
}

/// What the shell needs: the hosted players and the process's DDS settings.
pub struct Config {
    pub hosted: Vec<Hosted>,
    pub domain: u16,
    pub network: Network,
    /// DDS Security for the participant (`nash_ros::security`).
    pub security: nash_ros::security::Security,
    pub rosout: nash_ros::Rosout,
}

/// What differs between the clocks, for the shell: the clock the machines run on, whether the
/// players publish reports, and how long the participant lingers after the run so that the
/// last reports reach the coordinator.
#[derive(Debug, Clone, Copy)]
pub struct Clocking {
    pub clock: Clock,
    pub reports: bool,
    pub linger: Duration,
}

/// Makes a hosted player's machine: its spec and settings, this process's participant, the time.
pub type MakeMachine<'a, M> = &'a dyn Fn(&Hosted, PlayerSpec, Peer, f64) -> M;

fn name(r: Result<Name, ros2_client::names::NameError>) -> Result<Name> {
    r.map_err(|e| anyhow!("topic name: {e}"))
}

/// One hosted player's endpoints: its round traffic, used under the shell's lock from any
/// thread, and what only the node's own thread serves.
struct Endpoints {
    round: RoundIo,
    node: NodeIo,
}

/// What a hosted player publishes, and the readers of its round traffic.
struct RoundIo {
    topics: [String; 5],
    pub_est: ros2_client::Publisher<Estimates>,
    pub_ctl: ros2_client::Publisher<Control>,
    pub_join: ros2_client::Publisher<Join>,
    pub_report: Option<ros2_client::Publisher<Report>>,
    /// The robot's velocity command writer (`plant.external`).
    pub_cmd: Option<ros2_client::Publisher<Twist>>,
    sub_meas: ros2_client::Subscription<Measurement>,
    /// (zero-based neighbour, its estimates).
    sub_neigh: Vec<(usize, ros2_client::Subscription<Estimates>)>,
}

/// A hosted player's parameter services and its robot's pose reader (`plant.external`).
struct NodeIo {
    params: ParameterServices,
    sub_pose: Option<PoseReader>,
}

/// What the DDS thread and the node's thread share, behind one lock: the shell and the round
/// traffic's endpoints of every hosted player.
struct Shared<M> {
    shell: Shell<M>,
    round: Vec<RoundIo>,
    /// False once the shell is done driving: what arrives later is left unread.
    open: bool,
    node: NodeThread,
}

/// Runs the hosted players until every machine has ended (or Ctrl-C): exit 0 when every one
/// ended well, 130 when interrupted, an error naming each player that failed.
pub async fn run<M: Machine + Send + 'static>(
    mut cfg: Config,
    clocking: Clocking,
    make: MakeMachine<'_, M>,
) -> Result<ExitCode> {
    let ctx = dds::context(cfg.domain, &cfg.network, &mut cfg.security).map_err(|e| anyhow!(e))?;
    let mut nodes = Vec::with_capacity(cfg.hosted.len());
    let (mut round, mut node_io) = (Vec::with_capacity(cfg.hosted.len()), Vec::with_capacity(cfg.hosted.len()));
    let mut shell = Shell::<M>::new(clocking.clock);
    let mut sub_status = None;
    for h in cfg.hosted {
        let mut node = dds::new_node(&ctx, &h.args.namespace, &h.args.name).map_err(|e| anyhow!(e))?;
        let e = endpoints(&ctx, &mut node, &h, clocking.reports, &cfg.rosout, &mut sub_status)?;
        // Our participant, as the coordinator will list it: the GUID prefix of our writers.
        let mut me = [0u8; 12];
        me.copy_from_slice(&e.round.pub_ctl.guid().to_bytes()[..12]);
        let neighbours: Vec<usize> = h.spec.neighbours.iter().map(|&(k, _)| k + 1).collect();
        let m = make(&h, h.spec.clone(), Peer(me), clocking.clock.now());
        info!(node = %h.args.fqn(), domain = cfg.domain, ?neighbours, "player {} up{}; joining", h.spec.index + 1, m.up_note());
        shell.machines.push(m);
        shell.tables.push(h.table);
        round.push(e.round);
        node_io.push(e.node);
        nodes.push(node);
    }
    // No Spinner: ros2-client's Spinner declares /clock as builtin_interfaces/Time, which clashes
    // with the rosgraph_msgs/Clock we publish; the graph information rclpy shows is sent without it.
    let sub_status = sub_status.expect("at least one player");
    shell.find_local_readers(&round);
    let neighbours: Vec<usize> = round.iter().map(|r| r.sub_neigh.len()).collect();
    let (node, notify) = NodeThread::new();
    let shared = Arc::new(Mutex::new(Shared { shell, round, open: true, node }));
    arm_round_traffic(&shared, &notify, &neighbours);
    let interrupted = drive(&shared, &notify, &node_io, &sub_status, clocking.clock).await?;
    // The last messages (a real-time player's final report) go out before the participant closes.
    {
        let mut s = lock(&shared)?;
        s.open = false;
        let Shared { shell, round, .. } = &mut *s;
        shell.flush(round, Thread::Node);
    }
    tokio::time::sleep(clocking.linger).await;
    drop(nodes);
    let Shared { shell, .. } = nash_ros::arrival::into_inner(shared).await?;
    shell.finish(interrupted)
}

/// Hands the round traffic of every hosted player (with `neighbours[h]` neighbours) to the shell
/// where it arrives ([`OnArrival`]): its measurements and each neighbour's estimates.
fn arm_round_traffic<M: Machine + Send + 'static>(
    shared: &Arc<Mutex<Shared<M>>>,
    node: &Arc<Notify>,
    neighbours: &[usize],
) {
    for (h, &neighbours) in neighbours.iter().enumerate() {
        OnArrival::arm(shared, node, move |s: &mut Shared<M>, cx: &mut Context<'_>| {
            let Shared { shell, round, open, node } = s;
            if *open {
                drain(cx, round[h].sub_meas.async_stream(), |r| shell.on_measurement(h, r));
                *open = shell.after_arrival(round, node);
            }
        });
        for j in 0..neighbours {
            OnArrival::arm(shared, node, move |s: &mut Shared<M>, cx: &mut Context<'_>| {
                let Shared { shell, round, open, node } = s;
                if *open {
                    let (k, sub) = &round[h].sub_neigh[j];
                    drain(cx, sub.async_stream(), |r| shell.on_estimates(h, *k, r));
                    *open = shell.after_arrival(round, node);
                }
            });
        }
    }
}

/// The node's thread: until every machine has ended (false) or Ctrl-C (true).
async fn drive<M: Machine + Send + 'static>(
    shared: &Arc<Mutex<Shared<M>>>,
    notify: &Arc<Notify>,
    node_io: &[NodeIo],
    sub_status: &ros2_client::Subscription<RunStatus>,
    clock: Clock,
) -> Result<bool> {
    let mut status_stream = sub_status.async_stream().boxed();
    let mut pose_stream = select_all(
        node_io.iter().enumerate().filter_map(|(h, e)| e.sub_pose.as_ref().map(|p| p.stream().map(move |r| (h, r)))),
    );
    let mut param_stream =
        select_all(node_io.iter().enumerate().map(|(h, e)| e.params.requests().map(move |r| (h, r)).boxed()));
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let timer_error = |e| anyhow!("the machines' timer: {e}");
    let mut timer = Timer::for_clock(clock).map_err(timer_error)?;
    loop {
        let deadline = {
            let mut s = lock(shared)?;
            let Shared { shell, round, node, .. } = &mut *s;
            shell.flush(round, Thread::Node);
            let Some(d) = shell.deadline() else { return Ok(false) };
            node.armed(d);
            d
        };
        timer.set(deadline).map_err(timer_error)?;
        tokio::select! {
            biased;
            Some((h, r)) = pose_stream.next() => lock(shared)?.shell.on_pose(node_io, h, r),
            Some(r) = status_stream.next() => lock(shared)?.shell.on_status(r),
            Some((h, req)) = param_stream.next() => lock(shared)?.shell.on_parameters(node_io, h, req),
            _ = notify.notified() => {}
            _ = &mut ctrl_c => return Ok(true),
            r = timer.expired() => {
                r.map_err(timer_error)?;
                lock(shared)?.shell.on_timer();
            }
        }
    }
}

/// Creates player `h`'s endpoints on its node, under its remapped topic names, its parameter
/// services, and the process's reader of the run status if there is none yet: one reader for
/// the whole process, every hosted player gets each status.
fn endpoints(
    ctx: &ros2_client::Context,
    node: &mut ros2_client::Node,
    h: &Hosted,
    reports: bool,
    rosout: &nash_ros::Rosout,
    sub_status: &mut Option<ros2_client::Subscription<RunStatus>>,
) -> Result<Endpoints> {
    let (a, names, i) = (&h.args, &h.names, h.spec.index);
    let topic = |n| a.topic(&name(n)?).map_err(|e| anyhow!(e));
    let (est, ctl, join, report) = (
        topic(names.estimates(i + 1))?,
        topic(names.control(i + 1))?,
        topic(names.join())?,
        topic(names.report(i + 1))?,
    );
    let pub_est = dds::publisher(node, &est, Estimates::type_name(), Traffic::Round).map_err(|e| anyhow!(e))?;
    let pub_ctl = dds::publisher(node, &ctl, Control::type_name(), Traffic::Round).map_err(|e| anyhow!(e))?;
    let pub_join = dds::publisher(node, &join, Join::type_name(), Traffic::Join).map_err(|e| anyhow!(e))?;
    let pub_report = match reports {
        true => Some(dds::publisher(node, &report, Report::type_name(), Traffic::Status).map_err(|e| anyhow!(e))?),
        false => None,
    };
    let meas = topic(names.measured_action(i + 1))?;
    let sub_meas = dds::subscription(node, &meas, Measurement::type_name(), Traffic::Round).map_err(|e| anyhow!(e))?;
    if sub_status.is_none() {
        let status = topic(names.status())?;
        *sub_status =
            Some(dds::subscription(node, &status, RunStatus::type_name(), Traffic::Status).map_err(|e| anyhow!(e))?);
    }
    let mut sub_neigh = Vec::with_capacity(h.spec.neighbours.len());
    for &(k, _) in &h.spec.neighbours {
        let t = topic(names.estimates(k + 1))?;
        let sub = dds::subscription(node, &t, Estimates::type_name(), Traffic::Round).map_err(|e| anyhow!(e))?;
        sub_neigh.push((k, sub));
    }
    let params =
        ParameterServices::serve(ctx, node, a, &h.table, rosout, Some(i as u32 + 1)).map_err(|e| anyhow!(e))?;
    let (mut sub_pose, mut pub_cmd, mut cmd_topic) = (None, None, String::new());
    if let Some(r) = &h.robot {
        let parse = |t: &str| Name::parse(t).map_err(|e| anyhow!("topic {t}: {e:?}"));
        let (pose, cmd) = (parse(&r.pose)?, parse(&r.cmd_vel)?);
        let state = Traffic::RobotState;
        sub_pose = Some(match r.source {
            PoseSource::PoseStamped => PoseReader::Stamped(
                dds::subscription(node, &pose, PoseStamped::type_name(), state).map_err(|e| anyhow!(e))?,
            ),
            PoseSource::Odometry => PoseReader::Odometry(
                dds::subscription(node, &pose, Odometry::type_name(), state).map_err(|e| anyhow!(e))?,
            ),
        });
        pub_cmd = Some(dds::publisher(node, &cmd, Twist::type_name(), Traffic::RobotCommand).map_err(|e| anyhow!(e))?);
        cmd_topic = r.cmd_vel.clone();
    }
    let topics = [est.to_string(), ctl.to_string(), join.to_string(), report.to_string(), cmd_topic];
    Ok(Endpoints {
        round: RoundIo { topics, pub_est, pub_ctl, pub_join, pub_report, pub_cmd, sub_meas, sub_neigh },
        node: NodeIo { params, sub_pose },
    })
}

/// The hosted players' machines and parameters, and what the shell needs to move their messages.
struct Shell<M> {
    clock: Clock,
    machines: Vec<M>,
    tables: Vec<ParameterTable>,
    /// Zero-based player of each hosted machine.
    hosted: Vec<usize>,
    /// Which hosted machines read each hosted player's estimates. RustDDS 0.15.1 does not
    /// deliver a sample from a writer to a reader of the same participant (co-hosted neighbours
    /// never received each other's estimates), so the shell hands them over itself, and still
    /// publishes them on DDS for everybody else.
    local_readers: Vec<Vec<usize>>,
    pub_errors: dds::PublishErrors,
    /// Each hosted machine's transmits, with those the DDS thread left for the node's thread.
    outboxes: Vec<Outbox<Transmit>>,
}

/// The traffic a transmit is published as.
fn traffic(t: &Transmit) -> Traffic {
    match t {
        Transmit::Estimates(_) | Transmit::Control(_) => Traffic::Round,
        Transmit::Join(_) => Traffic::Join,
        Transmit::Report(_) => Traffic::Status,
        Transmit::Command(_) => Traffic::RobotCommand,
    }
}

impl<M: Machine> Shell<M> {
    fn new(clock: Clock) -> Shell<M> {
        let pub_errors = dds::PublishErrors::default();
        Shell {
            clock,
            machines: Vec::new(),
            tables: Vec::new(),
            hosted: Vec::new(),
            local_readers: Vec::new(),
            pub_errors,
            outboxes: Vec::new(),
        }
    }

    fn find_local_readers(&mut self, ends: &[RoundIo]) {
        self.hosted = self.machines.iter().map(|m| m.player_number() as usize - 1).collect();
        self.outboxes = self.machines.iter().map(|_| Outbox::default()).collect();
        self.local_readers = self
            .hosted
            .iter()
            .map(|&i| (0..ends.len()).filter(|&h| ends[h].sub_neigh.iter().any(|(k, _)| *k == i)).collect())
            .collect();
    }

    /// The earliest deadline of any machine (None: every machine ended).
    fn deadline(&self) -> Option<f64> {
        self.machines.iter().filter_map(|m| m.poll_timeout()).min_by(f64::total_cmp)
    }

    /// After round traffic was handled on the DDS thread: publishes what the machines answered,
    /// and wakes the node's thread if its timer is now set too late (or every machine ended).
    /// False once every machine has ended: nothing that arrives later is read, as the node's
    /// thread reads nothing more.
    fn after_arrival(&mut self, ends: &[RoundIo], node: &NodeThread) -> bool {
        self.flush(ends, Thread::Dds);
        let deadline = self.deadline();
        match self.outboxes.iter().any(Outbox::holds) {
            true => node.wake(),
            false => node.wake_if_needed(deadline),
        }
        deadline.is_some()
    }

    /// Publishes what every machine hands over, and hands co-hosted neighbours their estimates,
    /// until no machine has anything more to send.
    fn flush(&mut self, ends: &[RoundIo], on: Thread) {
        loop {
            let mut local: Vec<(usize, Estimates)> = Vec::new();
            for (h, (m, e)) in self.machines.iter_mut().zip(ends).enumerate() {
                let outbox = &mut self.outboxes[h];
                while let Some(t) = outbox.next(on, || m.poll_transmit(), |t| traffic(t).is_reliable()) {
                    let (topic, r) = match t {
                        Transmit::Estimates(x) => {
                            if !self.local_readers[h].is_empty() {
                                local.push((h, x.clone()));
                            }
                            (0, e.pub_est.publish(x).map_err(|e| e.to_string()))
                        }
                        Transmit::Control(x) => (1, e.pub_ctl.publish(x).map_err(|e| e.to_string())),
                        Transmit::Join(x) => (2, e.pub_join.publish(x).map_err(|e| e.to_string())),
                        Transmit::Report(x) => match &e.pub_report {
                            Some(p) => (3, p.publish(x).map_err(|e| e.to_string())),
                            None => (3, Err("a report without a report publisher".to_string())),
                        },
                        Transmit::Command(x) => match &e.pub_cmd {
                            Some(p) => (4, p.publish(x).map_err(|e| e.to_string())),
                            None => (4, Err("a velocity command without a robot".to_string())),
                        },
                    };
                    if let Some(w) = self.pub_errors.check(&e.topics[topic], r) {
                        warn!("{w}");
                    }
                }
            }
            if local.is_empty() {
                return;
            }
            let now = self.clock.now();
            for (h, x) in local {
                for &r in &self.local_readers[h] {
                    self.machines[r].handle_estimates(now, None, self.hosted[h], x.clone());
                }
            }
        }
    }

    /// A measurement for hosted player `h`.
    fn on_measurement<E: std::fmt::Debug>(&mut self, h: usize, r: Result<(Measurement, ros2_client::MessageInfo), E>) {
        match r {
            Ok((msg, info)) => self.machines[h].handle_measurement(self.clock.now(), Peer::of(&info), msg),
            Err(e) => self.machines[h].handle_malformed("measured_action", &format!("{e:?}")),
        }
    }

    /// A pose of hosted player `h`'s robot (or why it could not be decoded).
    fn on_pose(&mut self, ends: &[NodeIo], h: usize, r: Result<MeasuredPose, String>) {
        let now = self.clock.now();
        match r {
            Ok(p) => self.machines[h].handle_pose(now, &p),
            Err(e) => {
                let topic = match &ends[h].sub_pose {
                    Some(PoseReader::Stamped(_)) => "its robot's pose",
                    _ => "its robot's odometry",
                };
                self.machines[h].handle_malformed(topic, &e)
            }
        }
    }

    /// Neighbour `k`'s estimates, for hosted player `h`.
    fn on_estimates<E: std::fmt::Debug>(
        &mut self,
        h: usize,
        k: usize,
        r: Result<(Estimates, ros2_client::MessageInfo), E>,
    ) {
        match r {
            Ok((msg, info)) => self.machines[h].handle_estimates(self.clock.now(), Some(Peer::of(&info)), k, msg),
            Err(e) => self.machines[h].handle_malformed(&format!("player {}'s estimates", k + 1), &format!("{e:?}")),
        }
    }

    /// A status, for every hosted player.
    fn on_status<E: std::fmt::Debug>(&mut self, r: Result<(RunStatus, ros2_client::MessageInfo), E>) {
        match r {
            Ok((msg, info)) => {
                let now = self.clock.now();
                for m in &mut self.machines {
                    m.handle_status(now, Peer::of(&info), msg.clone());
                }
            }
            Err(e) => self.machines.iter_mut().for_each(|m| m.handle_malformed("status", &format!("{e:?}"))),
        }
    }

    /// A parameter request to hosted player `h`'s node: the table answers it (checking types and
    /// ranges); a double it changed goes to the machine, which takes it from its next tick.
    fn on_parameters(&mut self, ends: &[NodeIo], h: usize, req: Request) {
        let who = format!("player {}: ", self.hosted[h] + 1);
        let (m, t) = (&mut self.machines[h], &mut self.tables[h]);
        for c in ends[h].params.answer_logged(t, req, &who) {
            if let nash_ros::Value::Double(v) = c.value {
                if let Err(e) = m.set_parameter(self.clock.now(), &c.name, v) {
                    error!("{who}parameter {}: {e}", c.name);
                }
            }
        }
    }

    fn on_timer(&mut self) {
        let now = self.clock.now();
        for m in &mut self.machines {
            if m.poll_timeout().is_some_and(|t| t <= now) {
                m.handle_timeout(now);
            }
        }
    }

    /// The exit code: 130 when interrupted, 0 when every player ended well, else an error naming
    /// each player that failed (and how).
    fn finish(self, interrupted: bool) -> Result<ExitCode> {
        if interrupted {
            let numbers: Vec<usize> = self.hosted.iter().map(|i| i + 1).collect();
            warn!("players {numbers:?}: interrupted");
            return Ok(ExitCode::from(130));
        }
        let mut failures = Vec::new();
        for m in &self.machines {
            let me = m.player_number();
            match m.outcome() {
                Some(o @ Outcome::Done { .. }) => info!("player {me}: {o}; {}", m.done_note()),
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
}
