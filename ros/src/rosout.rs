//! Logs on `/rosout` as well as stderr: a `tracing` layer that publishes every event that
//! passes the log filter as an `rcl_interfaces/msg/Log`, from the node(s) of the process, with the
//! node's logger name (`nash.player_1` for `/nash/player_1`, as rcl names it). Until the nodes
//! exist (and with `--disable-rosout-logs`) it publishes nothing.

use std::fmt::Write as _;
use std::sync::{Arc, Mutex};

use ros2_client::{builtin_interfaces, Log};
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, Layer};

/// Where a process's logs go on `/rosout`: one publisher per node, with its logger name. A
/// message that names a hosted player (`player 3: ...`) goes out from that player's node; any
/// other from the first node.
#[derive(Clone, Default)]
pub struct Rosout {
    sinks: Arc<Mutex<Vec<Sink>>>,
}

struct Sink {
    logger: String,
    /// The player number whose messages this node publishes (None: the coordinator).
    player: Option<u32>,
    publisher: ros2_client::Publisher<Log>,
}

thread_local! {
    /// Set while a log is being published: what RustDDS logs then is not published again.
    static PUBLISHING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// rcl's logger name of a node: its fully qualified name with `.` for `/`.
pub fn logger_name(fqn: &str) -> String {
    fqn.trim_start_matches('/').replace('/', ".")
}

impl Rosout {
    /// Adds the `/rosout` publisher of a node (`fqn`), which publishes the logs of `player`
    /// (1-based) or, for `None`, of the process.
    pub fn add_node(
        &self,
        ctx: &ros2_client::Context,
        node: &mut ros2_client::Node,
        fqn: &str,
        player: Option<u32>,
    ) -> Result<(), String> {
        let topic = ctx.get_rosout_topic();
        let publisher =
            node.create_publisher::<Log>(&topic, None).map_err(|e| format!("publisher on /rosout: {e:?}"))?;
        self.sinks.lock().expect("rosout sinks").push(Sink { logger: logger_name(fqn), player, publisher });
        Ok(())
    }

    /// Stops publishing (before the nodes go).
    pub fn clear(&self) {
        self.sinks.lock().expect("rosout sinks").clear();
    }
}

#[derive(Default)]
struct Message {
    text: String,
    fields: String,
}

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.text, "{value:?}");
        } else if !field.name().starts_with("log.") {
            let _ = write!(self.fields, " {}={value:?}", field.name());
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.text.push_str(value);
        } else if !field.name().starts_with("log.") {
            let _ = write!(self.fields, " {}={value}", field.name());
        }
    }
}

/// The player a message is about: `player 3...` or `players [3, ...`.
fn player_of(text: &str) -> Option<u32> {
    let rest = text.strip_prefix("player ")?;
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    digits.parse().ok()
}

impl<S: Subscriber> Layer<S> for Rosout {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        if PUBLISHING.with(|p| p.get()) {
            return;
        }
        let Ok(sinks) = self.sinks.try_lock() else { return };
        if sinks.is_empty() {
            return;
        }
        let mut m = Message::default();
        event.record(&mut m);
        let meta = event.metadata();
        let level = match *meta.level() {
            Level::ERROR => Log::ERROR,
            Level::WARN => Log::WARN,
            Level::INFO => Log::INFO,
            _ => Log::DEBUG,
        };
        let player = player_of(&m.text);
        let sink = sinks.iter().find(|s| s.player.is_some() && s.player == player).unwrap_or(&sinks[0]);
        let log = Log {
            stamp: builtin_interfaces::Time::now(),
            level,
            name: sink.logger.clone(),
            msg: format!("{}{}", m.text, m.fields),
            file: meta.file().unwrap_or("").to_string(),
            function: meta.module_path().unwrap_or(meta.target()).to_string(),
            line: meta.line().unwrap_or(0),
        };
        PUBLISHING.with(|p| p.set(true));
        // A failed publish cannot be logged here (it would come back); stderr has the message.
        let _ = sink.publisher.publish(log);
        PUBLISHING.with(|p| p.set(false));
    }
}
