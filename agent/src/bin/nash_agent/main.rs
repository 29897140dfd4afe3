//! `nash_agent`: one player of the game as its own process and ROS 2 node (`<ns>/player_<i>`),
//! or several (`--player 1-10`), each its own node on the process's one DDS participant.
//!
//! It loads the scenario file (and confirms its hash to the coordinator), but builds each
//! player only from what player i may know. Then, round after round, it takes its measured
//! action from the plant, publishes its action and estimates to its neighbours, waits for theirs
//! (dropping links the schedule says are down), and sends its control input to the coordinator.

mod node;
mod params;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context as _, Result};
use clap::Parser;
use nash_agent::proto;
use nash_ros::Usage;

use nash_agent::Scenario;

#[derive(Debug, Parser)]
#[command(name = "nash_agent", version, about = "One player of a distributed robust Nash equilibrium seeking run (a ROS 2 node)", after_help = nash_ros::HELP_ROS_AND_ENVIRONMENT)]
pub struct Cli {
    /// The scenario file (YAML), or the name of a shipped one; must be the coordinator's (same bytes).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Which player this is (1-based), or which players this process hosts, each its own node
    /// on one DDS participant (as ROS 2 composition does): `3`, `1-10`, `1,4,7` or `1-3,8`.
    #[arg(long, value_parser = parse_players)]
    pub player: Players,
    /// DDS domain id (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Join only the run with this id (default: the coordinator's run of this scenario).
    #[arg(long)]
    pub run_id: Option<String>,
    /// Give up if the coordinator is silent this long during a run [s].
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
    /// Give up if no coordinator admits this player within this time [s].
    #[arg(long, default_value_t = 60.0)]
    pub startup_timeout: f64,
    /// Network interfaces DDS may use: `loopback` (default) or a comma-separated address list.
    #[arg(long, default_value = "loopback")]
    pub dds_network: String,
    /// `lockstep` (default: every stage a round, bit-equal to an in-process run) or `realtime`
    /// (each player on its own timer; the coordinator must run `--mode realtime` too).
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// Real time: the hosted players' timer rate [Hz] (default: the scenario's `realtime.rate`, else 500);
    /// the starting value of parameter `realtime.rate`, which an override must not contradict.
    #[arg(long)]
    pub rate: Option<f64>,
}

/// How a distributed run advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Lockstep,
    Realtime,
}

/// The players a process hosts (1-based, in order, without repeats).
#[derive(Debug, Clone)]
pub struct Players(pub Vec<usize>);

/// `3`, `1-10`, `1,4,7`, `1-3,8`: 1-based player numbers, in order, without repeats.
fn parse_players(s: &str) -> Result<Players, String> {
    let mut out: Vec<usize> = Vec::new();
    for part in s.split(',') {
        let num = |x: &str| {
            x.trim().parse::<usize>().map_err(|_| format!("`{x}` is not a player number (use 3, 1-10 or 1,4,7)"))
        };
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => (num(part)?, num(part)?),
        };
        if a > b || b - a > 10_000 {
            return Err(format!("`{part}` is not a range of players"));
        }
        for p in a..=b {
            if out.contains(&p) {
                return Err(format!("player {p} is named twice"));
            }
            out.push(p);
        }
    }
    Ok(Players(out))
}

fn main() -> ExitCode {
    let (args, ros) = match nash_ros::command_line("nash_agent") {
        Ok(x) => x,
        Err(code) => return code,
    };
    let cli = Cli::parse_from(args);
    nash_ros::exit_code("nash_agent", run(cli, ros))
}

fn run(cli: Cli, ros: nash_ros::RosArgs) -> Result<ExitCode> {
    if cli.player.0.len() > 1 && ros.renames_every_node() {
        bail!(Usage(format!(
            "--ros-args -r __node:= names one node, but --player hosts {} players (each is its own node player_<i>; use -r player_<i>:__node:=NAME)",
            cli.player.0.len()
        )));
    }
    // The nodes' names follow from the command line alone; logging needs them (their logger names).
    let node_args: Vec<nash_ros::NodeArgs> = cli
        .player
        .0
        .iter()
        .map(|&p| ros.for_node(nash_msgs::DEFAULT_NAMESPACE, &nash_msgs::Names::player_node(p)))
        .collect();
    let loggers: Vec<String> = node_args.iter().map(|n| nash_ros::rosout::logger_name(&n.fqn())).collect();
    let rosout = nash_ros::init_logging(&ros, &loggers);

    let scenario = nash_agent::scenario::load_named(&cli.scenario)?;
    check_options(&cli, &scenario)?;
    let domain = nash_ros::dds::domain_id(cli.domain_id).map_err(anyhow::Error::msg)?;
    let network = nash_ros::dds::Network::parse(&cli.dds_network).map_err(|e| anyhow::anyhow!("--dds-network: {e}"))?;
    // The real-time parameters exist in real-time runs only; an override of one in lockstep says so.
    let elsewhere: &[(&str, &str)] = match cli.mode {
        Mode::Lockstep => &[nash_agent::scenario::REALTIME_PARAMETERS],
        Mode::Realtime => &[],
    };
    let hosted = cli
        .player
        .0
        .iter()
        .zip(node_args)
        .map(|(&p, args)| host(&cli, &ros, &scenario, p, args, elsewhere))
        .collect::<Result<Vec<_>>>()?;
    let hash = scenario.hash.clone();
    // From here on each player uses only its own spec (and, in real time, its parameters).
    drop(scenario);

    let rt =
        tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let security = nash_ros::security::Security::from_process_env(ros.enclave.as_deref())?;
    let config = node::Config { hosted, domain, network, security, rosout };
    let outcome = match cli.mode {
        Mode::Lockstep => rt.block_on(node::run(config, LOCKSTEP, &|h, spec, _, now| {
            proto::lockstep::Player::new(spec, machine_config(h, &hash), now)
        }))?,
        Mode::Realtime => rt.block_on(node::run(config, REALTIME, &|h, spec, me, now| {
            let settings = proto::realtime::Settings {
                me,
                rate: h.table.double("realtime.rate"),
                staleness: h.table.double("realtime.staleness"),
                report_interval: REPORT_INTERVAL,
                pose_topic: h.pose_topic.clone().unwrap_or_default(),
            };
            proto::realtime::Player::new(spec, machine_config(h, &hash), settings, now)
        }))?,
    };
    Ok(outcome)
}

/// A lockstep node: its machines on the monotonic clock, no reports, no lingering.
const LOCKSTEP: node::Clocking =
    node::Clocking { clock: nash_ros::timer::Clock::Monotonic, reports: false, linger: std::time::Duration::ZERO };
/// A real-time node: its machines on the stamps' clock, reports, and 100 ms for the last ones
/// to reach the coordinator before the participant closes.
const REALTIME: node::Clocking = node::Clocking {
    clock: nash_ros::timer::Clock::Realtime,
    reports: true,
    linger: std::time::Duration::from_millis(100),
};
/// How often a real-time player reports its counters to the coordinator [s].
const REPORT_INTERVAL: f64 = 0.25;
/// How often a player repeats its Join until admitted [s].
const JOIN_INTERVAL: f64 = 0.2;

/// A hosted player's machine configuration, whatever the clock.
fn machine_config(h: &node::Hosted, hash: &str) -> proto::Config {
    proto::Config {
        scenario_hash: hash.to_string(),
        node_name: h.args.fqn(),
        run_id: h.run_id.clone(),
        timeout: h.timeout.as_secs_f64(),
        startup_timeout: h.startup_timeout.as_secs_f64(),
        join_interval: JOIN_INTERVAL,
    }
}

/// Checks the options against the scenario before any node is made: the hosted players are
/// its players, the timeouts are in range, and `--rate` is a timer rate for a real-time run.
fn check_options(cli: &Cli, scenario: &Scenario) -> Result<()> {
    if let Some(&p) = cli.player.0.iter().find(|&&p| p < 1 || p > scenario.players) {
        bail!(Usage(format!(
            "--player {p}: out of range (the scenario {} has players 1..={})",
            cli.scenario.display(),
            scenario.players
        )));
    }
    for (name, v) in [("--timeout", cli.timeout), ("--startup-timeout", cli.startup_timeout)] {
        // At most a year: beyond, instants overflow.
        if !(v > 0.0 && v <= 3.2e7) {
            bail!("{name}: must be a positive number of seconds, at most 3.2e7 (a year), got {v}");
        }
    }
    if scenario.plant.external.is_some() && cli.mode != Mode::Realtime {
        bail!(Usage(format!(
            "{}: the robots are the plant (plant.external): run with --mode realtime (a robot does not wait for a lockstep round)",
            cli.scenario.display()
        )));
    }
    if let Some(r) = cli.rate {
        let rates = nash_agent::scenario::RATES;
        if !rates.contains(&r) || cli.mode != Mode::Realtime {
            bail!(Usage(format!(
                "--rate {r}: a timer rate of {} to {} Hz, with --mode realtime",
                rates.start(),
                rates.end()
            )));
        }
    }
    Ok(())
}

/// Player `p` as its node will run it: its parameters, declared from the scenario and the
/// options, with the overrides that reach node `args` applied (an unused one is warned about,
/// unless it is one of `elsewhere`), and its spec with the gains and θ they set.
fn host(
    cli: &Cli,
    ros: &nash_ros::RosArgs,
    scenario: &Scenario,
    p: usize,
    args: nash_ros::NodeArgs,
    elsewhere: &[(&str, &str)],
) -> Result<node::Hosted> {
    let fqn = args.fqn();
    let names = nash_msgs::Names::new(&args.namespace).map_err(|e| anyhow::anyhow!("--ros-args __ns: {e}"))?;
    let mut spec = scenario.player_spec(p - 1);
    let mut table = params::declare(
        &spec,
        &cli.scenario.display().to_string(),
        &scenario.hash,
        cli.timeout,
        cli.startup_timeout,
        cli.run_id.as_deref(),
    );
    if cli.mode == Mode::Realtime {
        let rate = cli.rate.unwrap_or(scenario.realtime.rate[p - 1]);
        params::declare_realtime(&mut table, rate, scenario.realtime.staleness);
    }
    match table.apply_overrides(&fqn, &ros.overrides) {
        Err(e) => bail!(Usage(e.to_string())),
        Ok(unused) => nash_ros::warn_unused(&fqn, &unused, elsewhere),
    }
    // `-p realtime.rate` is the ROS way, `--rate` a shorthand for its starting value: two
    // different values would leave one silently unused, so they are an error naming both.
    if let Some(r) = cli.rate.filter(|&r| table.double("realtime.rate") != r) {
        let key = ros.overrides.for_node(&fqn).into_iter().find(|(n, _, _)| n == "realtime.rate").map(|x| x.2);
        bail!(Usage(format!(
            "node {fqn}: --rate {r} and the override realtime.rate:={:?} (from `{}`) disagree; give one of them",
            table.double("realtime.rate"),
            key.unwrap_or_default()
        )));
    }
    if let Err(e) = params::apply_to_spec(&table, &mut spec) {
        bail!(Usage(format!("node {fqn}: {e}")));
    }
    let (timeout, startup_timeout, run_id) = params::waits(&table);
    // The robot's topics (`~/pose` or `~/odom`, `~/cmd_vel`) under their remapped names.
    let robot = match &spec.external {
        None => None,
        Some(e) => {
            let topic = |n: Result<nash_msgs::ros2_client::Name, _>| -> Result<String> {
                let n = n.map_err(|e| anyhow::anyhow!("topic name: {e:?}"))?;
                args.topic(&n).map(|t| t.to_string()).map_err(anyhow::Error::msg)
            };
            let pose = match e.source {
                nash_agent::robot::PoseSource::PoseStamped => topic(names.pose(p))?,
                nash_agent::robot::PoseSource::Odometry => topic(names.odom(p))?,
            };
            Some(node::RobotTopics { source: e.source, pose, cmd_vel: topic(names.cmd_vel(p))? })
        }
    };
    let pose_topic = robot.as_ref().map(|r| r.pose.clone());
    Ok(node::Hosted { spec, args, names, table, timeout, startup_timeout, run_id, robot, pose_topic })
}
