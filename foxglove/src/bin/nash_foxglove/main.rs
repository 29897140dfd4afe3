//! `nash_foxglove`: a live view of a run in Foxglove. A node (`<ns>/foxglove_bridge`) with
//! best-effort readers of the run's topics serves each as a channel of the Foxglove WebSocket
//! protocol (the SDK's server, on 127.0.0.1:8765 unless asked), at most `--rate` samples a
//! second per channel, the latest one. It learns the players from the run's status.
//!
//! Every channel is advertised as soon as its topic is known, but its DDS reader exists only
//! while some client subscribes to it (the server's subscribe and unsubscribe events, through
//! [`Demand`]); the status is read all along, by the bridge itself.
//!
//! The readers are polled (every [`POLL`] and at the rate limit's deadline), not woken per
//! sample: between two polls DDS keeps the last few samples of each topic (the depth of its
//! traffic), older ones are overwritten, as the rate limit would drop them anyway.

use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context as _, Result};
use clap::Parser;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer};
use nash_foxglove::demand::{Change, Demand, Subscriber};
use nash_foxglove::topics::{self, Kind};
use nash_foxglove::Limiter;
use nash_msgs::ros2_client::dds::rustdds::Topic;
use nash_msgs::ros2_client::{self, qos::Reliability, MessageTypeName, Name, QosProfile, ROSTime, Subscription};
use nash_msgs::{Clock, Control, Estimates, Measurement, Names, Report, RunStatus};
use nash_ros::dds;
use nash_ros::Usage;
use tracing::{info, warn};

/// The node's name (in the run's namespace, `/nash` unless remapped).
const NODE: &str = "foxglove_bridge";
/// The longest the readers go unread [s].
const POLL: f64 = 0.002;

/// The SDK logs at ERROR what a client does to its own connection: going away without a close
/// frame ("Error receiving from client ...: Connection reset without closing handshake"), and
/// the sends to its socket that then fail. Neither is an error of the bridge, which goes on
/// serving the others; the SDK's `Connection closed by client ...` (INFO, same target) stays.
const MUTED: &[nash_ros::Muted] = &[nash_ros::Muted {
    target: "foxglove::websocket::connected_client::poller",
    level: tracing::Level::ERROR,
    because: "a client's own connection",
}];

#[derive(Debug, Parser)]
#[command(name = "nash_foxglove", version, about = "A live view of a run in Foxglove: the run's topics over the Foxglove WebSocket protocol, rate-limited (a ROS 2 node)", after_help = nash_ros::HELP_ROS_AND_ENVIRONMENT)]
struct Cli {
    /// Where the WebSocket server listens (loopback unless asked; port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:8765")]
    address: SocketAddr,
    /// DDS domain id (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// At most this many samples per second on each channel, the latest [Hz].
    #[arg(long, default_value_t = 60.0)]
    rate: f64,
    /// Each client's queue of messages not yet written to its socket: beyond it the oldest are
    /// dropped (the SDK's policy), so a slow client holds at most this many.
    #[arg(long, default_value_t = 1024)]
    backlog: usize,
}

fn main() -> ExitCode {
    let (args, ros) = match nash_ros::command_line("nash_foxglove") {
        Ok(x) => x,
        Err(code) => return code,
    };
    let cli = Cli::parse_from(args);
    nash_ros::exit_code("nash_foxglove", run(cli, ros))
}

/// A sample as read, encoded only when it is sent.
enum Sample {
    Status(RunStatus),
    Clock(Clock),
    Measurement(Measurement),
    Estimates(Estimates),
    Control(Control),
    Report(Report),
}

impl Sample {
    fn cdr(&self) -> Result<Vec<u8>, String> {
        match self {
            Sample::Status(m) => nash_msgs::cdr(m),
            Sample::Clock(m) => nash_msgs::cdr(m),
            Sample::Measurement(m) => nash_msgs::cdr(m),
            Sample::Estimates(m) => nash_msgs::cdr(m),
            Sample::Control(m) => nash_msgs::cdr(m),
            Sample::Report(m) => nash_msgs::cdr(m),
        }
    }
}

/// A best-effort reader of one topic.
enum Reader {
    Status(Subscription<RunStatus>),
    Clock(Subscription<Clock>),
    Measurement(Subscription<Measurement>),
    Estimates(Subscription<Estimates>),
    Control(Subscription<Control>),
    Report(Subscription<Report>),
}

/// The samples the readers skipped.
#[derive(Debug, Default)]
struct Skipped {
    /// Those that did not decode.
    malformed: u64,
    /// Those sent before their reader existed (see [`Open`]).
    older: u64,
}

/// A reader, and when it was created. RustDDS keeps the samples of a topic in a cache of the
/// participant's, which outlives a reader: a reader created again for a topic would first get
/// the samples its predecessor left there, from seconds (or a run) ago. A sample whose source
/// timestamp (the writer's clock, the same host's: DDS is loopback only) is before the reader's
/// creation was not sent to it, and is skipped.
struct Open {
    reader: Reader,
    since: ROSTime,
}

impl Open {
    fn new(reader: Reader) -> Open {
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        Open { reader, since: ROSTime::from_nanos(i64::try_from(now.as_nanos()).unwrap_or(i64::MAX)) }
    }

    /// The next sample (None: none now), skipping and counting those that do not decode and
    /// those sent before the reader existed.
    fn take(&self, skipped: &mut Skipped) -> Option<Sample> {
        fn next<M: serde::de::DeserializeOwned + 'static>(
            s: &Subscription<M>,
            since: ROSTime,
            skipped: &mut Skipped,
        ) -> Option<M> {
            loop {
                match s.take() {
                    Ok(Some((_, info))) if info.source_timestamp().is_some_and(|t| t < since) => skipped.older += 1,
                    Ok(Some((m, _))) => return Some(m),
                    Ok(None) => return None,
                    Err(_) => skipped.malformed += 1,
                }
            }
        }
        let (since, sk) = (self.since, skipped);
        Some(match &self.reader {
            Reader::Status(s) => Sample::Status(next(s, since, sk)?),
            Reader::Clock(s) => Sample::Clock(next(s, since, sk)?),
            Reader::Measurement(s) => Sample::Measurement(next(s, since, sk)?),
            Reader::Estimates(s) => Sample::Estimates(next(s, since, sk)?),
            Reader::Control(s) => Sample::Control(next(s, since, sk)?),
            Reader::Report(s) => Sample::Report(next(s, since, sk)?),
        })
    }
}

/// One watched topic: its Foxglove channel, and its reader while someone subscribes to it.
struct Watched {
    kind: Kind,
    topic: Topic,
    reader: Option<Open>,
    channel: Arc<RawChannel>,
}

/// The QoS of the bridge's readers: best effort (it matches reliable and best-effort writers
/// alike, and never holds a writer back), keeping the depth of the topic's traffic.
fn reader_qos(kind: Kind) -> QosProfile {
    nash_msgs::qos(kind.traffic()).reliability(Reliability::BestEffort)
}

/// A reader of `topic`.
fn subscription<M: 'static>(node: &mut ros2_client::Node, topic: &Topic, kind: Kind) -> Result<Subscription<M>> {
    node.create_subscription(topic, Some(reader_qos(kind))).map_err(|e| anyhow!("{e:?}"))
}

/// A client's subscription or unsubscription of a channel (by their ids), as the server reports it.
#[derive(Debug)]
enum Event {
    Subscribe(u32, u64),
    Unsubscribe(u32, u64),
}

/// The server's listener: it only passes the events on to the bridge's loop (its callbacks must
/// not block; the readers are the loop's, with the node).
struct Listener(tokio::sync::mpsc::UnboundedSender<Event>);

impl ServerListener for Listener {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        // The receiver goes only when the bridge ends.
        let _ = self.0.send(Event::Subscribe(client.id().into(), channel.id().into()));
    }

    fn on_unsubscribe(&self, client: Client, channel: ChannelView) {
        let _ = self.0.send(Event::Unsubscribe(client.id().into(), channel.id().into()));
    }
}

struct Bridge {
    node: ros2_client::Node,
    args: nash_ros::NodeArgs,
    names: Names,
    foxglove: Arc<foxglove::Context>,
    metadata: std::collections::BTreeMap<String, String>,
    watched: Vec<Watched>,
    /// The index in `watched` of each Foxglove channel id.
    by_channel: std::collections::HashMap<u64, usize>,
    /// Who subscribes to each of `watched`.
    demand: Demand<usize>,
    players: usize,
}

impl Bridge {
    /// Advertises the channel of topic `name`; its reader waits for a subscriber (the status's
    /// is the bridge itself).
    fn watch(&mut self, kind: Kind, name: &Name) -> Result<()> {
        let name = self.args.topic(name).map_err(|e| anyhow!(e))?;
        let (package, ty) = kind.type_name().split_once("/msg/").expect("package/msg/Type");
        let topic = self
            .node
            .create_topic(&name, MessageTypeName::new(package, ty), &reader_qos(kind))
            .map_err(|e| anyhow!("topic {name}: {e:?}"))?;
        let text = nash_msgs::ros2msg_schema(kind.type_name()).expect("every kind has a schema");
        let channel = ChannelBuilder::new(name.to_string())
            .message_encoding("cdr")
            .schema(Schema::new(kind.type_name(), "ros2msg", text.as_bytes()))
            .metadata(self.metadata.clone())
            .context(&self.foxglove)
            .build_raw()
            .with_context(|| format!("the Foxglove channel of {name}"))?;
        let k = self.watched.len();
        self.by_channel.insert(channel.id().into(), k);
        self.watched.push(Watched { kind, topic, reader: None, channel });
        if kind == Kind::Status {
            let change = self.demand.subscribe(Subscriber::Bridge, k);
            self.apply(change)?;
        }
        Ok(())
    }

    /// A client's event: opens or closes a reader if it was the channel's first or last.
    fn handle(&mut self, event: Event) -> Result<()> {
        let (client, channel, subscribe) = match event {
            Event::Subscribe(c, ch) => (c, ch, true),
            Event::Unsubscribe(c, ch) => (c, ch, false),
        };
        let Some(&k) = self.by_channel.get(&channel) else {
            // Every channel of the server is one of ours, registered before it is advertised.
            warn!("client {client}: an event for channel {channel}, not one of ours; ignored");
            return Ok(());
        };
        let who = Subscriber::Client(client);
        let change = if subscribe { self.demand.subscribe(who, k) } else { self.demand.unsubscribe(who, k) };
        self.apply(change)
    }

    fn apply(&mut self, change: Option<Change<usize>>) -> Result<()> {
        match change {
            None => {}
            Some(Change::Open(k)) => {
                let w = &self.watched[k];
                let (node, topic, kind) = (&mut self.node, &w.topic, w.kind);
                let reader = match kind {
                    Kind::Status => subscription(node, topic, kind).map(Reader::Status),
                    Kind::Clock => subscription(node, topic, kind).map(Reader::Clock),
                    Kind::MeasuredAction => subscription(node, topic, kind).map(Reader::Measurement),
                    Kind::Estimates => subscription(node, topic, kind).map(Reader::Estimates),
                    Kind::Control => subscription(node, topic, kind).map(Reader::Control),
                    Kind::Report => subscription(node, topic, kind).map(Reader::Report),
                }
                .with_context(|| format!("a reader of {}", w.channel.topic()))?;
                self.watched[k].reader = Some(Open::new(reader));
                info!("reading {}", self.watched[k].channel.topic());
            }
            Some(Change::Close(k)) => {
                self.watched[k].reader = None;
                info!("no longer reading {}: no client subscribes to it", self.watched[k].channel.topic());
            }
        }
        Ok(())
    }

    /// Watches the players up to `n` not watched yet.
    fn grow(&mut self, n: usize) -> Result<()> {
        while self.players < n {
            let p = self.players + 1;
            for (kind, name) in topics::player_topics(&self.names, p)? {
                self.watch(kind, &name)?;
            }
            self.players = p;
            info!("watching player {p}'s topics");
        }
        Ok(())
    }
}

fn run(cli: Cli, ros: nash_ros::RosArgs) -> Result<ExitCode> {
    if !(cli.rate.is_finite() && cli.rate > 0.0 && cli.rate <= 10_000.0) {
        bail!(Usage(format!("--rate: must be a number of Hz in (0, 10000], got {}", cli.rate)));
    }
    if cli.backlog == 0 {
        bail!(Usage("--backlog: must be at least 1".into()));
    }
    let args = ros.for_node(nash_msgs::DEFAULT_NAMESPACE, NODE);
    let fqn = args.fqn();
    let rosout = nash_ros::init_logging_muting(&ros, &[nash_ros::rosout::logger_name(&fqn)], MUTED);
    let names = Names::new(&args.namespace).map_err(|e| anyhow!(Usage(e)))?;
    let domain = dds::domain_id(cli.domain_id).map_err(anyhow::Error::msg)?;
    let ctx = dds::context(domain, &dds::Network::Loopback, &mut nash_ros::security::Security::Off)
        .map_err(anyhow::Error::msg)?;
    let mut node = dds::new_node(&ctx, &args.namespace, &args.name).map_err(anyhow::Error::msg)?;
    rosout.add_node(&ctx, &mut node, &fqn, None).map_err(anyhow::Error::msg)?;

    let rt =
        tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    // The Foxglove SDK's own context (its channels and server), not a DDS participant: that one is
    // `ctx` above, loopback-only by nash_ros::dds::context.
    let foxglove = foxglove::Context::new();
    let (events_tx, mut events) = tokio::sync::mpsc::unbounded_channel();
    let server = rt
        .block_on(
            WebSocketServer::new()
                .name("nash_foxglove")
                .bind(cli.address.ip().to_string(), cli.address.port())
                .message_backlog_size(cli.backlog)
                .listener(Arc::new(Listener(events_tx)))
                .context(&foxglove)
                .start(),
        )
        .with_context(|| format!("starting the WebSocket server on {}", cli.address))?;
    let url = format!("ws://{}:{}", cli.address.ip(), server.port());
    // On stdout, for scripts: where to connect.
    println!("nash_foxglove: {fqn} serving {} on {url}", names.namespace);
    info!("Foxglove: Open connection, Foxglove WebSocket, {url}; {} Hz per channel, latest sample; backlog {} messages per client", cli.rate, cli.backlog);

    let mut bridge = Bridge {
        node,
        args,
        names: names.clone(),
        foxglove,
        metadata: topics::channel_metadata(cli.rate),
        watched: Vec::new(),
        by_channel: Default::default(),
        demand: Demand::default(),
        players: 0,
    };
    for (kind, name) in topics::run_topics(&names)? {
        bridge.watch(kind, &name)?;
    }
    let outcome = rt.block_on(serve(&mut bridge, &mut events, cli.rate));
    let counts = outcome?;
    info!(
        "{} samples read, {} sent, {} replaced by a later one (rate limit), {} malformed, {} older than their reader (skipped)",
        counts.0.offered, counts.0.sent, counts.0.replaced, counts.1.malformed, counts.1.older
    );
    rosout.clear();
    drop(server.stop());
    Ok(ExitCode::from(130))
}

/// Moves samples from the readers through the rate limit to the channels until interrupted.
async fn serve(
    bridge: &mut Bridge,
    events: &mut tokio::sync::mpsc::UnboundedReceiver<Event>,
    rate: f64,
) -> Result<(nash_foxglove::limiter::Counts, Skipped)> {
    let start = Instant::now();
    let now = || start.elapsed().as_secs_f64();
    // A message's log time is when the limiter let it go, on the monotonic clock from the
    // wall-clock time of the start: two of a channel are never closer than the period, whatever
    // the scheduler or the wall clock do between the decision and the send.
    let epoch_ns =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    let mut limiter: Limiter<usize, Sample> = Limiter::new(rate);
    let mut skipped = Skipped::default();
    let mut encode_errors = 0u64;
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    loop {
        while let Ok(e) = events.try_recv() {
            bridge.handle(e)?;
        }
        let mut players = bridge.players;
        for (k, w) in bridge.watched.iter().enumerate() {
            let Some(reader) = &w.reader else { continue };
            while let Some(s) = reader.take(&mut skipped) {
                if let Sample::Status(st) = &s {
                    players = players.max(topics::players_of(st));
                }
                limiter.offer(now(), k, s);
            }
        }
        bridge.grow(players)?;
        let t = now();
        let log_time = PartialMetadata { log_time: Some(epoch_ns + (t * 1e9) as u64) };
        for (k, s) in limiter.due(t) {
            let channel = &bridge.watched[k].channel;
            if !channel.has_sinks() {
                continue;
            }
            match s.cdr() {
                Ok(bytes) => channel.log_with_meta(&bytes, log_time),
                Err(e) => {
                    encode_errors += 1;
                    if encode_errors == 1 {
                        warn!("{}: {e}", channel.topic());
                    }
                }
            }
        }
        let t = now();
        let wake = limiter.deadline().map_or(t + POLL, |d| d.min(t + POLL)).max(t);
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_secs_f64(wake - t)) => {}
            // A first subscription opens its reader at once, not at the next poll.
            Some(e) = events.recv() => bridge.handle(e)?,
            _ = &mut ctrl_c => return Ok((limiter.counts(), skipped)),
        }
    }
}
