//! `nash_agent`: one player of the game as its own process and ROS 2 node (`<ns>/player_<i>`).
//!
//! It loads the scenario file (and confirms its hash to the coordinator), but builds its
//! [`Player`] only from what player i may know. Then, round after round, it takes its measured
//! action from the plant, publishes its action and estimates to its neighbours, waits for theirs
//! (dropping links the schedule says are down), and sends its control input to the coordinator.

mod node;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context as _, Result};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(name = "nash_agent", version, about = "One player of a distributed robust Nash equilibrium seeking run (a ROS 2 node)", after_help = nash_msgs::HELP_ROS_AND_ENVIRONMENT)]
pub struct Cli {
    /// The scenario file (YAML), or the name of a shipped one; must be the coordinator's (same bytes).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Which player this is (1-based).
    #[arg(long)]
    pub player: usize,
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
}

fn main() -> ExitCode {
    let (args, ros) = match nash_msgs::process_start("nash_agent") {
        Ok(x) => x,
        Err(code) => return code,
    };
    let cli = Cli::parse_from(args);
    match run(cli, ros) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("nash_agent: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli, ros: nash_msgs::RosArgs) -> Result<ExitCode> {
    let scenario = nash_agent::Scenario::load(&nash_agent::scenario::resolve_path(&cli.scenario))?;
    if cli.player < 1 || cli.player > scenario.players {
        // A bad command line: exit code 2, as for any other bad argument.
        eprintln!("nash_agent: error: --player {}: out of range (the scenario {} has players 1..={})", cli.player, cli.scenario.display(), scenario.players);
        return Ok(ExitCode::from(2));
    }
    for (name, v) in [("--timeout", cli.timeout), ("--startup-timeout", cli.startup_timeout)] {
        if !(v > 0.0 && v.is_finite()) {
            anyhow::bail!("{name}: must be a positive number of seconds, got {v}");
        }
    }
    let domain = nash_msgs::domain_id(cli.domain_id).map_err(anyhow::Error::msg)?;
    let network = nash_msgs::Network::parse(&cli.dds_network).map_err(|e| anyhow::anyhow!("--dds-network: {e}"))?;
    let namespace = ros.namespace.clone().unwrap_or_else(|| nash_msgs::DEFAULT_NAMESPACE.to_string());
    let names = nash_msgs::Names::new(&namespace).map_err(|e| anyhow::anyhow!("--ros-args __ns: {e}"))?;
    let node_name = ros.node_name.clone().unwrap_or_else(|| nash_msgs::Names::player_node(cli.player));
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let config = node::Config {
        index: cli.player - 1,
        domain,
        network,
        names,
        node_name,
        run_id: cli.run_id.clone(),
        timeout: Duration::from_secs_f64(cli.timeout),
        startup_timeout: Duration::from_secs_f64(cli.startup_timeout),
    };
    let outcome = rt.block_on(node::run(scenario, config))?;
    Ok(outcome)
}
