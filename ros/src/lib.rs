//! What makes our processes ROS 2 citizens, shared by both binaries: the rcl command line
//! ([`args`]: `--ros-args` blocks with remaps, parameter rules, params files, log levels and the
//! logging switches), parameter values and files ([`params`]), each node's parameter table
//! ([`parameters`]) and the services that serve it ([`services`]), logs on `/rosout`
//! ([`rosout`]), the precise wall-clock timer of real-time nodes ([`timer`]), and samples handled
//! on the DDS thread that received them ([`arrival`]). The message contract stays in `nash_msgs`.

pub mod args;
pub mod arrival;
pub mod dds;
pub mod parameters;
pub mod params;
pub mod rosout;
pub mod security;
pub mod services;
pub mod timer;

use std::process::ExitCode;

pub use args::{LogLevel, NameKind, NodeArgs, RosArgs};
pub use parameters::{Declaration, ParameterTable, Range};
pub use params::Value;
pub use rosout::Rosout;
pub use services::ParameterServices;
pub use timer::WallTimer;

/// Our crates: what `--log-level LEVEL` and a node's logger name set the level of.
const OUR_TARGETS: [&str; 5] = ["nash_agent", "nash_coordinator", "nash_foxglove", "nash_msgs", "nash_ros"];
/// Quiet unless asked for by name (or by RUST_LOG).
const QUIET_TARGETS: &str = "rustdds=error,ros2_client=error";

/// The command line's ROS arguments, split off the program's own. A bad ROS argument is
/// printed (naming it) and is exit code 2.
pub fn command_line(program: &str) -> Result<(Vec<String>, RosArgs), ExitCode> {
    args::split_ros_args(std::env::args().collect(), &|p| std::fs::read_to_string(p)).map_err(|e| {
        eprintln!("{program}: error: {e}");
        ExitCode::from(2)
    })
}

/// A bad command line (options, ROS arguments, parameter overrides): exit code 2, as rcl's own
/// programs exit on one.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Usage(pub String);

/// The exit code of a binary's run: its own code, or an error printed (`{program}: error: ...`)
/// and exit code 2 for a [`Usage`] error, 1 for any other.
pub fn exit_code(program: &str, result: Result<ExitCode, anyhow::Error>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{program}: error: {e:#}");
            if e.is::<Usage>() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// The `tracing` filter: `RUST_LOG` if set (else `info` with RustDDS and ros2-client quiet),
/// then `--log-level LEVEL` for the default level, then each `--log-level logger:=LEVEL`: the
/// logger name of one of this process's nodes (`loggers`, e.g. `nash.player_1`) sets the level
/// of our crates; any other names a `tracing` target (`rustdds`, `nash_coordinator.protocol`).
pub fn log_filter(rust_log: Option<&str>, ros: &RosArgs, loggers: &[String]) -> String {
    let mut d: Vec<String> =
        match (ros.log_level.and_then(LogLevel::directive), rust_log.filter(|s| !s.trim().is_empty())) {
            (Some(l), _) => vec![l.to_string(), QUIET_TARGETS.to_string()],
            (None, Some(r)) => vec![r.to_string()],
            (None, None) => vec!["info".to_string(), QUIET_TARGETS.to_string()],
        };
    for (logger, level) in &ros.logger_levels {
        let Some(l) = level.directive() else { continue };
        if loggers.iter().any(|n| n == logger) {
            d.extend(OUR_TARGETS.iter().map(|t| format!("{t}={l}")));
        } else {
            d.push(format!("{}={l}", logger.replace('.', "::")));
        }
    }
    d.join(",")
}

/// Events a binary does not log whatever the filter: those of `target` (exactly) at `level`.
#[derive(Debug, Clone, Copy)]
pub struct Muted {
    pub target: &'static str,
    pub level: tracing::Level,
    /// Why, for the reader of the code.
    pub because: &'static str,
}

/// Whether `muted` silences an event of `target` at `level`.
pub fn is_muted(muted: &[Muted], target: &str, level: &tracing::Level) -> bool {
    muted.iter().any(|m| m.target == target && m.level == *level)
}

/// Starts logging: to stderr (unless `--disable-stdout-logs`; colours only on a terminal) and,
/// once nodes are added to the returned [`Rosout`], to `/rosout` (unless
/// `--disable-rosout-logs`). Says what the accepted-but-inert arguments do.
pub fn init_logging(ros: &RosArgs, loggers: &[String]) -> Rosout {
    init_logging_muting(ros, loggers, &[])
}

/// [`init_logging`], without the events `muted` names.
pub fn init_logging_muting(ros: &RosArgs, loggers: &[String], muted: &'static [Muted]) -> Rosout {
    use tracing_subscriber::prelude::*;
    let filter = log_filter(std::env::var("RUST_LOG").ok().as_deref(), ros, loggers);
    let filter = tracing_subscriber::EnvFilter::try_new(&filter).unwrap_or_else(|e| {
        eprintln!("warning: log filter `{filter}`: {e}; using info");
        tracing_subscriber::EnvFilter::new("info")
    });
    let stderr = ros.stdout_logs.then(|| {
        tracing_subscriber::fmt::layer()
            .with_writer(std::io::stderr)
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
    });
    let rosout = Rosout::default();
    let layer = ros.rosout_logs.then(|| rosout.clone());
    let mute = tracing_subscriber::filter::filter_fn(move |m| !is_muted(muted, m.target(), m.level()));
    let _ = tracing_subscriber::registry().with(filter).with(mute).with(stderr).with(layer).try_init();
    if ros.log_config_file.is_some() || ros.log_file_name.is_some() || !ros.external_lib_logs {
        tracing::info!("--log-config-file, --log-file-name and --enable/--disable-external-lib-logs configure rcl's log files; these nodes write none, so they are accepted and have no effect");
    }
    rosout
}

/// Warns about the overrides that reached node `fqn` and match none of its parameters (`unused`,
/// as [`ParameterTable::apply_overrides`] returns them; rclcpp ignores them silently): those whose
/// key names the node (a wildcard key, `/**` from a plain `-p`, is meant for many nodes) and,
/// whatever their key, those under a prefix of `elsewhere`, with its reason (parameters that
/// exist in another mode, say).
pub fn warn_unused(fqn: &str, unused: &[(String, String)], elsewhere: &[(&str, &str)]) {
    for (name, key) in unused {
        match elsewhere.iter().find(|(prefix, _)| name.starts_with(prefix)) {
            Some((_, why)) => {
                tracing::warn!("node {fqn}: parameter `{name}` {why} (override from `{key}` ignored)")
            }
            None if !key.contains('*') => {
                tracing::warn!(
                    "node {fqn}: no parameter `{name}` (override from `{key}` ignored, as rclcpp ignores it)"
                )
            }
            None => {}
        }
    }
}

/// The end of both binaries' `--help`: the ROS arguments and the environment they read.
pub const HELP_ROS_AND_ENVIRONMENT: &str = "ROS arguments (rcl's syntax; any number of blocks, each ended by -- or the end):
  --ros-args
    -r, --remap [NODE:]FROM:=TO       __ns:=/NAMESPACE (default /nash), __node:=NAME, or a topic/service name
                                      (relative, absolute or ~/...; rostopic:// or rosservice:// to limit it)
    -p, --param [NODE:]NAME:=VALUE     a parameter override; VALUE is YAML, typed as rcl types it (2.0 double, 2 integer)
    --params-file FILE                 a ros__parameters YAML file (node keys, /** and * wildcards)
    --log-level [LOGGER:=]LEVEL        debug|info|warn|error|fatal; LOGGER: a node's (nash.player_1) or a crate (rustdds)
    --enable-rosout-logs | --disable-rosout-logs   logs on /rosout (default on)
    --enable-stdout-logs | --disable-stdout-logs   logs on stderr (default on)
    -e, --enclave ENCLAVE              the SROS2 enclave (with ROS_SECURITY_ENABLE=true; default /)
    --log-config-file F, --log-file-name N, --enable/--disable-external-lib-logs   accepted; no effect (no log files)
  Parameters (list, get, set from rclpy / ros2 param): see docs/ros2.md, \"ROS arguments and parameters\"; an override wins over the option (--rate and realtime.rate must agree).
Environment:
  ROS_DOMAIN_ID                   the DDS domain when --domain-id is not given (default 0)
  RUST_LOG                        log filter for stderr and /rosout (default: info, RustDDS and ros2-client at error); --log-level wins
  NASH_ROUND_QOS=reliable         round topics reliable instead of best effort (a benchmark knob; set it for every process of a run)
  ROS_SECURITY_ENABLE=true        DDS Security (SROS2) with the enclave's files from ROS_SECURITY_KEYSTORE (docs/security.md)
  ROS_SECURITY_KEYSTORE           the keystore (launch_scripts/keystore.sh makes one); enclaves/<enclave>/ holds a node's files
  ROS_SECURITY_STRATEGY=Enforce   a missing or invalid enclave is an error (otherwise Permissive: unsecured, with a warning)
  ROS_SECURITY_ENCLAVE_OVERRIDE   the enclave, whatever --enclave says
  ROS_AUTOMATIC_DISCOVERY_RANGE   read by rclpy tools only; our nodes bind DDS to 127.0.0.1 unless --dds-network says otherwise";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn muted_events_are_one_target_at_one_level() {
        let muted =
            [Muted { target: "foxglove::websocket::x", level: tracing::Level::ERROR, because: "a client's business" }];
        assert!(is_muted(&muted, "foxglove::websocket::x", &tracing::Level::ERROR));
        assert!(!is_muted(&muted, "foxglove::websocket::x", &tracing::Level::INFO));
        assert!(!is_muted(&muted, "foxglove::websocket", &tracing::Level::ERROR));
        assert!(!is_muted(&[], "foxglove::websocket::x", &tracing::Level::ERROR));
    }

    #[test]
    fn log_filters() {
        let none = |s: &str| {
            args::split_ros_args(s.split_whitespace().map(String::from).collect(), &|_| Ok(String::new())).unwrap().1
        };
        let loggers = vec!["nash.player_1".to_string()];
        assert_eq!(log_filter(None, &none("x"), &loggers), "info,rustdds=error,ros2_client=error");
        assert_eq!(log_filter(Some("debug"), &none("x"), &loggers), "debug");
        assert_eq!(
            log_filter(Some("debug"), &none("x --ros-args --log-level WARN"), &loggers),
            "warn,rustdds=error,ros2_client=error"
        );
        assert_eq!(
            log_filter(None, &none("x --ros-args --log-level nash.player_1:=debug --log-level rustdds:=info --log-level nash_coordinator.protocol:=fatal"), &loggers),
            "info,rustdds=error,ros2_client=error,nash_agent=debug,nash_coordinator=debug,nash_foxglove=debug,nash_msgs=debug,nash_ros=debug,rustdds=info,nash_coordinator::protocol=error"
        );
    }
}
