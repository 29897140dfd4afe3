//! Scenario files: the YAML description of a game and a run, loaded and validated once.
//!
//! A [`Scenario`] holds everything about a run: the players' costs, the communication graph and
//! its outage schedule, the strategy and its gains, the plant's unmodeled terms and disturbances,
//! and the integrator. A player process loads the file (it must confirm the file's hash) but
//! builds its [`crate::Player`] from [`Scenario::player_spec`], which hands over only what
//! player i may know: its own cost and gains, its neighbours, N and n.
//!
//! Every problem found while loading is a [`ScenarioError`] that names the file, the field and
//! what is wrong. Loading never panics, whatever the input.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::expr::{self, Expr};
use crate::game::Cost;
use crate::graph::Graph;
use crate::program::Program;

use crate::integrator::Method;
use crate::robot::ExternalPlant;

/// What is wrong with a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read the scenario: {error}")]
    Io { file: String, error: std::io::Error },
    #[error("{file}: not a valid scenario: {message}")]
    Syntax { file: String, message: String },
    #[error("{file}: field `{field}`: {message}")]
    Invalid { file: String, field: String, message: String },
    /// `--scenario NAME` that is neither a file nor a shipped scenario.
    #[error("--scenario {name}: no such file, and no shipped scenario of that name{}; the shipped scenarios are: {}",
        .nearest.as_ref().map_or(String::new(), |n| format!(" (did you mean {n}?)")), .shipped.join(", "))]
    Unknown { name: String, nearest: Option<String>, shipped: Vec<String> },
}

// ---------------------------------------------------------------------------------------------
// The file as written (serde). Field docs are the user documentation of the format.

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<String>,
    #[allow(dead_code)]
    description: Option<String>,
    players: i64,
    dim: i64,
    initial_action: Vec<f64>,
    /// y_ij(0): one list of N*n values per player (default: 0 for j != i, x_i(0) for j = i).
    initial_estimates: Option<Vec<Vec<f64>>>,
    costs: Vec<RawCost>,
    graph: RawGraph,
    #[serde(default)]
    plant: RawPlant,
    strategy: RawStrategy,
    #[serde(default)]
    communication: RawCommunication,
    integration: RawIntegration,
    #[serde(default)]
    self_estimate: SelfEstimate,
    /// Settings of a real-time run (`--mode realtime`); ignored by lockstep and in-process runs.
    #[serde(default)]
    realtime: RawRealtime,
}

/// The `realtime:` section: every field optional (docs/realtime.md, "The `realtime:` section").
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRealtime {
    /// Each player's timer rate [Hz]: one value, or one per player.
    rate: Option<PerPlayer>,
    /// How often the plant publishes each player's measurement [Hz].
    measurement_rate: Option<f64>,
    /// A neighbour's latest estimates older than this [s] count as a lost link for the tick.
    staleness: Option<f64>,
    /// A player silent this long [s] has its control input set to zero.
    hold: Option<f64>,
}

/// Exactly one of the two.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCost {
    /// A formula over the action coordinates.
    formula: Option<String>,
    /// The connectivity game of eq16 (with eq14): x_iᵀ r_ii x_i + x_iᵀ r_i + b_i + Σ_j c_ij ||x_i - x_j||².
    connectivity: Option<RawConnectivity>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConnectivity {
    /// A scalar (r·I) or an n×n matrix.
    r_ii: ScalarOrMatrix,
    r_i: Vec<f64>,
    b_i: f64,
    #[serde(default)]
    coupling: Vec<RawCoupling>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum ScalarOrMatrix {
    Scalar(f64),
    Matrix(Vec<Vec<f64>>),
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCoupling {
    player: i64,
    c: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGraph {
    edges: Vec<RawEdge>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum RawEdge {
    Pair([i64; 2]),
    Weighted(RawWeightedEdge),
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWeightedEdge {
    between: [i64; 2],
    a: f64,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlant {
    /// g_i(x), one formula per coordinate (x11, x12, x21, ...). Absent: zero.
    unmodeled: Option<Vec<String>>,
    /// d_i(t), one formula per coordinate. Absent: zero.
    disturbance: Option<Vec<String>>,
    /// The robots are the plant (docs/robots.md): the players measure their actions from their
    /// robots' poses and send their control inputs as velocity commands; there are no formulas.
    external: Option<RawExternal>,
}

/// The `plant.external:` section: every field optional (docs/robots.md).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExternal {
    /// `pose_stamped` (geometry_msgs/PoseStamped on `~/pose`, the default) or `odometry`
    /// (nav_msgs/Odometry on `~/odom`).
    pose: Option<crate::robot::PoseSource>,
    /// The position axis of each action coordinate (default [x], [x, y] or [x, y, z] for n = 1-3).
    action: Option<Vec<crate::robot::Axis>>,
    /// No valid pose for this long ends a player's run [s].
    pose_timeout: Option<f64>,
    /// A pose farther than `max_jump + max_speed · Δt` from the last one accepted is refused [m].
    max_jump: Option<f64>,
    /// The fastest the robots move [m/s].
    max_speed: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStrategy {
    observer: ObserverKind,
    theta: Option<f64>,
    theta_bar: Option<Vec<Vec<f64>>>,
    sigma: Option<f64>,
    k1: Option<PerPlayer>,
    k2: Option<PerPlayer>,
    ks: Option<PerPlayer>,
    c: Option<PerPlayer>,
    beta: Option<PerPlayer>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum PerPlayer {
    Scalar(f64),
    List(Vec<f64>),
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCommunication {
    #[serde(default)]
    outages: Vec<RawOutage>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOutage {
    from: f64,
    to: f64,
    /// Absent: every link is down.
    links: Option<Vec<[i64; 2]>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawIntegration {
    method: Method,
    dt: f64,
    horizon: f64,
    output_every: Option<f64>,
    period: Option<f64>,
}

// ---------------------------------------------------------------------------------------------
// The validated scenario.

/// Which extended state observer the players run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObserverKind {
    /// The PI-based observer of eq9 (control law eq8).
    Pi,
    /// The RISE-based observer of eq12 (control law eq11).
    Rise,
    /// No observer (ẑ = 0): plain distributed gradient play, the baseline.
    Gradient,
}

impl ObserverKind {
    pub fn name(self) -> &'static str {
        match self {
            ObserverKind::Pi => "pi",
            ObserverKind::Rise => "rise",
            ObserverKind::Gradient => "gradient",
        }
    }
}

/// What y_ii, a player's estimate of its own action, is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelfEstimate {
    /// y_ii := x_i, the player's own measured action (default; docs/scenarios.md, "Defaults, and why").
    #[default]
    Measured,
    /// eq9/eq12 read literally: a_ii = 0, y_ii is a consensus state like the others.
    Literal,
}

/// One player's observer gains, as eq9 or eq12 uses them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum ObserverGains {
    /// k̄_i1 = σ k_i1, k̄_i2 = σ² k_i2 (eq9).
    Pi {
        sigma: f64,
        k1: f64,
        k2: f64,
    },
    /// k_i^s, c_i, β_i (eq12).
    Rise {
        ks: f64,
        c: f64,
        beta: f64,
    },
    Gradient,
}

impl ObserverGains {
    /// The observer's name (`pi`, `rise`, `gradient`), as the scenario's `strategy.observer`.
    pub fn observer(&self) -> &'static str {
        match self {
            ObserverGains::Pi { .. } => "pi",
            ObserverGains::Rise { .. } => "rise",
            ObserverGains::Gradient => "gradient",
        }
    }

    /// The gains by name, in the order a `Join` carries them: σ, k1, k2 (eq9); ks, c, β (eq12).
    pub fn named(&self) -> Vec<(&'static str, f64)> {
        match *self {
            ObserverGains::Pi { sigma, k1, k2 } => vec![("sigma", sigma), ("k1", k1), ("k2", k2)],
            ObserverGains::Rise { ks, c, beta } => vec![("ks", ks), ("c", c), ("beta", beta)],
            ObserverGains::Gradient => vec![],
        }
    }

    /// The gains of observer `observer` from their values in [`ObserverGains::named`]'s order,
    /// each finite and positive; None if they are not that.
    pub fn from_named(observer: &str, v: &[f64]) -> Option<ObserverGains> {
        if !v.iter().all(|g| g.is_finite() && *g > 0.0) {
            return None;
        }
        match (observer, v) {
            ("pi", &[sigma, k1, k2]) => Some(ObserverGains::Pi { sigma, k1, k2 }),
            ("rise", &[ks, c, beta]) => Some(ObserverGains::Rise { ks, c, beta }),
            ("gradient", &[]) => Some(ObserverGains::Gradient),
            _ => None,
        }
    }
}

/// A time window in which links are down (a_ij = 0 while `from < t < to`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outage {
    pub from: f64,
    pub to: f64,
    /// Zero-based player pairs; `None` means all links.
    pub links: Option<Vec<(usize, usize)>>,
}

/// The communication schedule.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Schedule {
    pub outages: Vec<Outage>,
}

impl Schedule {
    /// Is the undirected link between players `i` and `j` (zero-based) up at time `t`?
    pub fn link_up(&self, i: usize, j: usize, t: f64) -> bool {
        !self.outages.iter().any(|o| {
            o.from < t
                && t < o.to
                && o.links.as_ref().is_none_or(|l| l.iter().any(|&(a, b)| (a, b) == (i, j) || (a, b) == (j, i)))
        })
    }
}

/// Settings of a real-time run (docs/realtime.md, "The `realtime:` section"), validated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Realtime {
    /// Each player's timer rate [Hz].
    pub rate: Vec<f64>,
    /// The plant's measurement rate [Hz].
    pub measurement_rate: f64,
    /// Staleness limit of a neighbour's estimates [s].
    pub staleness: f64,
    /// Hold time of a silent player's control input [s].
    pub hold: f64,
}

/// The default player timer rate [Hz]. The PI observer's default gains place both its poles at
/// σ k1 / 2 = 200 rad/s (s² + σk1 s + σ²k2 = (s + 200)²); at 500 Hz a tick is 0.4 / 200 rad/s,
/// well inside the region where a zero-order hold barely moves those poles, while 200 Hz (1.0)
/// is at its edge (docs/realtime.md, "Measured: player rates, in virtual time").
pub const DEFAULT_RATE: f64 = 500.0;
/// The default measurement rate [Hz]: one per millisecond, the scenarios' dt.
pub const DEFAULT_MEASUREMENT_RATE: f64 = 1000.0;
/// The default staleness limit [s]: ten ticks at 200 Hz.
pub const DEFAULT_STALENESS: f64 = 0.05;
/// The default hold time [s].
pub const DEFAULT_HOLD: f64 = 0.5;
/// The timer and measurement rates a real-time run accepts [Hz], in the scenario, on the command
/// line (`nash_agent --rate`) and as ROS parameters (`realtime.rate`, `realtime.measurement_rate`).
pub const RATES: std::ops::RangeInclusive<f64> = 1.0..=100_000.0;
/// The real-time settings' ROS parameters (`realtime.*`) exist in real-time runs only: the
/// prefix, and what an override of one in a lockstep run is told (`nash_ros::warn_unused`).
pub const REALTIME_PARAMETERS: (&str, &str) =
    ("realtime.", "does not exist in lockstep: the real-time settings are parameters with --mode realtime only");

/// Integrator settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Integration {
    pub method: Method,
    pub dt: f64,
    pub horizon: f64,
    /// Number of integration steps.
    pub steps: u64,
    /// An output sample every this many steps.
    pub output_stride: u64,
    /// The period of the disturbances, for the `ne_error_max_last_period` metric.
    pub period: Option<f64>,
}

/// The plant's formulas, compiled. Variables: x coordinates 0..N*n, then t.
#[derive(Debug, Clone)]
pub struct PlantSpec {
    /// The unmodeled terms g_c then the disturbances d_c (2·N·n outputs), compiled together;
    /// t is the slow input.
    pub terms: Program,
    pub unmodeled_src: Vec<String>,
    pub disturbance_src: Vec<String>,
    /// The robots are the plant (`plant.external`): then the formulas are zero and unused.
    pub external: Option<ExternalPlant>,
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    /// The file it was loaded from, if any.
    pub file: Option<PathBuf>,
    /// SHA-256 of what the file means ([`meaning_hash`]), hex: the identity players confirm at
    /// start-up.
    pub hash: String,
    pub players: usize,
    pub dim: usize,
    pub initial_action: Vec<f64>,
    pub initial_estimates: Vec<Vec<f64>>,
    pub costs: Vec<Cost>,
    pub graph: Graph,
    pub plant: PlantSpec,
    pub observer: ObserverKind,
    pub theta: f64,
    /// θ̄_ij for every player i and every player j whose action it estimates (N×N).
    pub theta_bar: Vec<Vec<f64>>,
    pub gains: Vec<ObserverGains>,
    /// θ_ij of player i where it is not θ θ̄_ij: what a player said it ran with when it joined,
    /// after a parameter override ([`Scenario::as_ran`]); None (all, on load) is the file's.
    pub theta_overrides: Vec<Option<Vec<f64>>>,
    pub schedule: Schedule,
    pub integration: Integration,
    pub self_estimate: SelfEstimate,
    pub realtime: Realtime,
}

/// What player `index` may know: its own cost, gains and neighbours, N and n.
#[derive(Debug, Clone)]
pub struct PlayerSpec {
    /// Zero-based.
    pub index: usize,
    pub players: usize,
    pub dim: usize,
    pub cost: Cost,
    /// (neighbour, a_ij), zero-based, from the communication graph.
    pub neighbours: Vec<(usize, f64)>,
    /// θ_ij = θ θ̄_ij for every j.
    pub theta: Vec<f64>,
    pub gains: ObserverGains,
    pub initial_action: Vec<f64>,
    pub initial_estimates: Vec<f64>,
    pub self_estimate: SelfEstimate,
    pub schedule: Schedule,
    pub method: Method,
    pub dt: f64,
    /// The player's robot, when the robots are the plant (`plant.external`).
    pub external: Option<ExternalPlant>,
}

/// The memory a run may use for what it records and solves (docs/limits.md): a scenario that
/// would need more is refused on load, naming the field and the estimate.
pub const MEMORY_LIMIT: f64 = 2.0 * 1024.0 * 1024.0 * 1024.0;

/// A scenario file larger than this, or nested deeper than [`MAX_YAML_DEPTH`], is refused before
/// it is parsed (the YAML parser's time grows quadratically with nesting).
pub const MAX_YAML_BYTES: usize = 4 * 1024 * 1024;
pub const MAX_YAML_DEPTH: usize = 64;

fn bytes(b: f64) -> String {
    if b >= 1024.0 * 1024.0 * 1024.0 {
        format!("{:.1} GB", b / (1024.0 * 1024.0 * 1024.0))
    } else {
        format!("{:.0} MB", b / (1024.0 * 1024.0))
    }
}

/// The nesting depth of YAML text, over-estimated cheaply: flow brackets, plus block
/// indentation and `- ` markers (two columns a level). Quoted strings and comments are skipped.
fn yaml_depth(text: &str) -> usize {
    let mut worst = 0;
    let mut brackets: usize = 0;
    for line in text.lines() {
        let body = line.trim_start_matches(' ');
        let mut indent = line.len() - body.len();
        let mut rest = body;
        while let Some(r) = rest.strip_prefix("- ").or_else(|| rest.strip_prefix("-\t")) {
            indent += 2;
            rest = r.trim_start_matches(' ');
        }
        let mut quote: Option<char> = None;
        for c in rest.chars() {
            match (quote, c) {
                (Some(q), c) if c == q => quote = None,
                (Some(_), _) => {}
                (None, '"' | '\'') => quote = Some(c),
                (None, '#') => break,
                (None, '[' | '{') => {
                    brackets += 1;
                    worst = worst.max(indent / 2 + brackets);
                }
                (None, ']' | '}') => brackets = brackets.saturating_sub(1),
                _ => {}
            }
        }
        worst = worst.max(indent / 2 + brackets);
    }
    worst
}

/// The documented default gains (docs/scenarios.md, "Defaults, and why"), quoted in the error for a missing gain.
/// A scenario must state its gains; these are what the shipped paper scenarios use.
pub const DEFAULT_GAINS: &str = "theta: 20; pi: sigma: 200, k1: 2, k2: 1; rise: ks: 50, c: 50, beta: 30";

impl Scenario {
    /// Loads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|error| ScenarioError::Io { file: file.clone(), error })?;
        let text = String::from_utf8(bytes)
            .map_err(|e| ScenarioError::Syntax { file: file.clone(), message: format!("not UTF-8 text ({e})") })?;
        let mut s = Scenario::from_yaml(&text, &file)?;
        s.file = Some(path.to_path_buf());
        Ok(s)
    }

    /// Parses and validates scenario text; `file` names it in error messages.
    pub fn from_yaml(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        if text.len() > MAX_YAML_BYTES {
            return Err(ScenarioError::Syntax {
                file: file.to_string(),
                message: format!("{} bytes; a scenario file may have at most {MAX_YAML_BYTES}", text.len()),
            });
        }
        let depth = yaml_depth(text);
        if depth > MAX_YAML_DEPTH {
            return Err(ScenarioError::Syntax {
                file: file.to_string(),
                message: format!("nested {depth} levels deep; a scenario file may nest at most {MAX_YAML_DEPTH}"),
            });
        }
        let raw: RawScenario = serde_norway::from_str(text)
            .map_err(|e| ScenarioError::Syntax { file: file.to_string(), message: e.to_string() })?;
        Validator { file }.scenario(raw, meaning_hash(text))
    }

    /// The variable names of coordinate `c` (zero-based, player-major), canonical first.
    pub fn coordinate_name(&self, c: usize) -> String {
        coordinate_name(self.players, self.dim, c)
    }

    /// What player `index` (zero-based) may know.
    pub fn player_spec(&self, index: usize) -> PlayerSpec {
        PlayerSpec {
            index,
            players: self.players,
            dim: self.dim,
            cost: self.costs[index].clone(),
            neighbours: self.graph.neighbours(index).to_vec(),
            theta: self.theta_of(index),
            gains: self.gains[index],
            initial_action: self.initial_action[index * self.dim..(index + 1) * self.dim].to_vec(),
            initial_estimates: self.initial_estimates[index].clone(),
            self_estimate: self.self_estimate,
            schedule: self.schedule.clone(),
            method: self.integration.method,
            dt: self.integration.dt,
            external: self.plant.external.clone(),
        }
    }

    /// The Join of player `index` (zero-based) as a player of this scenario sends it: its
    /// observer, gains and θ_ij (for tests and tools that join as a player).
    pub fn join(&self, index: usize, run_id: &str, node_name: &str) -> nash_msgs::Join {
        nash_msgs::Join {
            run_id: run_id.to_string(),
            player: index as u32 + 1,
            scenario_hash: self.hash.clone(),
            node_name: node_name.to_string(),
            observer: self.gains[index].observer().to_string(),
            gains: self.gains[index].named().iter().map(|&(_, v)| v).collect(),
            theta: self.theta_of(index),
        }
    }

    /// θ_ij of player `index` (zero-based) for every j: θ θ̄_ij, or what overrides it.
    pub fn theta_of(&self, index: usize) -> Vec<f64> {
        match &self.theta_overrides[index] {
            Some(t) => t.clone(),
            None => self.theta_bar[index].iter().map(|tb| self.theta * tb).collect(),
        }
    }

    /// This scenario with the gains and θ_ij each player says it ran with (`gains[i]`,
    /// `theta[i]`, zero-based), where they differ from the file's: what a run that overrode them
    /// (`--ros-args -p gains.beta:=20`) is to be summarised, titled and compared as.
    pub fn as_ran(&self, gains: &[ObserverGains], theta: &[Vec<f64>]) -> Scenario {
        let mut s = self.clone();
        for i in 0..self.players {
            if let Some(g) = gains.get(i) {
                s.gains[i] = *g;
            }
            if let Some(t) = theta.get(i).filter(|t| **t != self.theta_of(i)) {
                s.theta_overrides[i] = Some(t.clone());
            }
        }
        s
    }

    /// A short description of the gains, for titles and summaries.
    pub fn gains_label(&self) -> String {
        let g = &self.gains[0];
        let uniform = self.gains.iter().all(|x| x == g);
        let body = match g {
            ObserverGains::Pi { sigma, k1, k2 } => format!("σ={sigma} k1={k1} k2={k2}"),
            ObserverGains::Rise { ks, c, beta } => format!("ks={ks} c={c} β={beta}"),
            ObserverGains::Gradient => "no observer".to_string(),
        };
        let body = if uniform { body } else { format!("{body} (player 1; gains differ per player)") };
        let theta = if self.theta_overrides.iter().all(Option::is_none) {
            format!("θ={}", self.theta)
        } else {
            format!("θ={} (overridden for players {:?})", self.theta, self.overridden_theta_players())
        };
        format!("{theta} {body}")
    }

    /// The 1-based players whose θ_ij is overridden.
    fn overridden_theta_players(&self) -> Vec<usize> {
        (0..self.players).filter(|&i| self.theta_overrides[i].is_some()).map(|i| i + 1).collect()
    }
}

/// SHA-256 (hex) of what scenario text means: its YAML parsed and written again as JSON with
/// the keys of every mapping sorted. Comments, blank lines, indentation, quoting and the order
/// of keys change nothing; a changed value does (so does `30` for `30.0`: an integer and a
/// float parse differently). The bytes' hash if the YAML does not map to JSON (a mapping with
/// keys that are not strings, which no valid scenario has).
pub fn meaning_hash(text: &str) -> String {
    /// JSON text of `v` with sorted keys (whatever order serde_json's map keeps).
    fn canonical(v: &serde_json::Value, out: &mut String) {
        match v {
            serde_json::Value::Object(m) => {
                let mut keys: Vec<&String> = m.keys().collect();
                keys.sort();
                out.push('{');
                for (k, key) in keys.into_iter().enumerate() {
                    if k > 0 {
                        out.push(',');
                    }
                    out.push_str(&serde_json::Value::String(key.clone()).to_string());
                    out.push(':');
                    canonical(&m[key], out);
                }
                out.push('}');
            }
            serde_json::Value::Array(a) => {
                out.push('[');
                for (k, v) in a.iter().enumerate() {
                    if k > 0 {
                        out.push(',');
                    }
                    canonical(v, out);
                }
                out.push(']');
            }
            v => out.push_str(&v.to_string()),
        }
    }
    match serde_norway::from_str::<serde_json::Value>(text) {
        Ok(v) => {
            let mut s = String::new();
            canonical(&v, &mut s);
            hex(&Sha256::digest(s.as_bytes()))
        }
        Err(_) => hex(&Sha256::digest(text.as_bytes())),
    }
}

/// Where the shipped scenarios live, relative to the repository root.
pub const SHIPPED_DIR: &str = "launch_scripts/scenarios";

/// Resolves a `--scenario` argument against the shipped scenarios in `dirs`: an existing path
/// as it is; otherwise a bare name such as `example1_rise` is looked up as `<dir>/<name>.yaml`.
/// Also whether it was a bare name.
fn resolve_in(arg: &Path, dirs: &[PathBuf]) -> (PathBuf, bool) {
    if arg.exists() || arg.components().count() > 1 || arg.extension().is_some() {
        return (arg.to_path_buf(), false);
    }
    let file = format!("{}.yaml", arg.display());
    (dirs.iter().map(|d| d.join(&file)).find(|p| p.exists()).unwrap_or_else(|| arg.to_path_buf()), true)
}

/// The directories where shipped scenarios are looked up: under the current directory and
/// under the repository the running binary was built in (target/<profile>/..).
fn shipped_dirs() -> Vec<PathBuf> {
    let mut roots = vec![PathBuf::from(".")];
    if let Ok(exe) = std::env::current_exe() {
        if let Some(repo) = exe.parent().and_then(|d| d.parent()).and_then(|d| d.parent()) {
            roots.push(repo.to_path_buf());
        }
    }
    roots.into_iter().map(|r| r.join(SHIPPED_DIR)).collect()
}

/// The shipped scenarios' names (sorted, each once).
pub fn shipped_names() -> Vec<String> {
    names_in(&shipped_dirs())
}

/// The names of the scenario files in `dirs` (sorted, each once).
fn names_in(dirs: &[PathBuf]) -> Vec<String> {
    let mut names: Vec<String> = dirs
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .filter_map(|e| {
            let p = e.ok()?.path();
            (p.extension()? == "yaml").then(|| p.file_stem()?.to_str().map(str::to_string))?
        })
        .collect();
    names.sort();
    names.dedup();
    names
}

/// Loads `--scenario ARG`: a file, or the name of a shipped scenario, looked up under the
/// current directory and under the repository the running binary was built in. A bare
/// name that is neither is [`ScenarioError::Unknown`], with the shipped names and the nearest.
pub fn load_named(arg: &Path) -> Result<Scenario, ScenarioError> {
    load_named_from(arg, &shipped_dirs())
}

/// [`load_named`] with the shipped scenarios in `dirs`.
fn load_named_from(arg: &Path, dirs: &[PathBuf]) -> Result<Scenario, ScenarioError> {
    let (path, bare) = resolve_in(arg, dirs);
    if bare && !path.exists() {
        let name = arg.display().to_string();
        let shipped = names_in(dirs);
        let nearest = shipped
            .iter()
            .map(|s| (edit_distance(&name, s), s))
            .filter(|(d, s)| *d <= s.len().max(name.len()) / 3)
            .min()
            .map(|(_, s)| s.clone());
        return Err(ScenarioError::Unknown { name, nearest, shipped });
    }
    Scenario::load(&path)
}

/// The Levenshtein distance between `a` and `b` (characters).
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for j in 0..b.len() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != b[j])).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// The canonical name of coordinate `c`: `x{i}_{k}`, or `x{i}` when n = 1.
pub fn coordinate_name(players: usize, dim: usize, c: usize) -> String {
    let _ = players;
    let (i, k) = (c / dim + 1, c % dim + 1);
    if dim == 1 {
        format!("x{i}")
    } else {
        format!("x{i}_{k}")
    }
}

/// Resolves a variable name to a coordinate index: `x{i}_{k}` always; `x{i}{k}` when N ≤ 9 and
/// n ≤ 9 (the paper's x11, x12, ...); `x{i}` when n = 1; `t` when `with_time`.
pub fn resolve_variable(players: usize, dim: usize, with_time: bool, name: &str) -> Result<usize, String> {
    let hint = || {
        let mut h = format!("variables are x<i>_<k> with player i in 1..={players} and coordinate k in 1..={dim}");
        if dim == 1 {
            h.push_str(", or x<i>");
        } else if players <= 9 && dim <= 9 {
            h.push_str(", or x<i><k> such as x12");
        }
        if with_time {
            h.push_str(", and t");
        } else {
            h.push_str("; a cost may not use t");
        }
        h
    };
    if name == "t" {
        return if with_time { Ok(players * dim) } else { Err(hint()) };
    }
    let Some(rest) = name.strip_prefix('x') else { return Err(hint()) };
    let (i, k): (usize, usize) = if let Some((a, b)) = rest.split_once('_') {
        match (a.parse(), b.parse()) {
            (Ok(a), Ok(b)) => (a, b),
            _ => return Err(hint()),
        }
    } else if dim == 1 {
        match rest.parse() {
            Ok(a) => (a, 1),
            Err(_) => return Err(hint()),
        }
    } else if players <= 9 && dim <= 9 && rest.len() == 2 && rest.chars().all(|c| c.is_ascii_digit()) {
        let b = rest.as_bytes();
        ((b[0] - b'0') as usize, (b[1] - b'0') as usize)
    } else {
        return Err(hint());
    };
    if i == 0 || i > players || k == 0 || k > dim {
        return Err(hint());
    }
    Ok((i - 1) * dim + (k - 1))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

struct Validator<'a> {
    file: &'a str,
}

impl Validator<'_> {
    /// The error for `field` of this file.
    fn err(&self, field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid { file: self.file.to_string(), field: field.into(), message: message.into() }
    }

    /// A 1-based player number, zero-based, if it is one of the N players.
    fn player(&self, field: &str, p: i64, n: usize) -> Result<usize, ScenarioError> {
        if p < 1 || p as usize > n {
            return Err(self.err(field, format!("player {p} is out of range (players are 1..={n})")));
        }
        Ok(p as usize - 1)
    }

    /// `v`, if it is a finite number.
    fn finite(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if !v.is_finite() {
            return Err(self.err(field, format!("{v} is not a finite number")));
        }
        Ok(v)
    }

    /// `v`, if it is a positive finite number.
    fn positive(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if !(v > 0.0 && v.is_finite()) {
            return Err(self.err(field, format!("must be a positive number, got {v}")));
        }
        Ok(v)
    }

    /// A gain the observer needs: present and positive.
    fn required(&self, field: &str, v: Option<f64>) -> Result<f64, ScenarioError> {
        match v {
            None => {
                Err(self.err(field, format!("missing; the observer needs it (documented defaults: {DEFAULT_GAINS})")))
            }
            Some(x) => self.positive(field, x),
        }
    }

    /// A value per player (`field`): one for all, or a list of N; each positive.
    fn per_player(&self, field: &str, v: Option<&PerPlayer>, n: usize) -> Result<Vec<f64>, ScenarioError> {
        let values = match v {
            None => return Err(self.err(field, format!("missing; the observer needs it, as one value or one per player (documented defaults: {DEFAULT_GAINS})"))),
            Some(PerPlayer::Scalar(x)) => vec![*x; n],
            Some(PerPlayer::List(xs)) => {
                if xs.len() != n {
                    return Err(self.err(field, format!("has {} values, expected one per player ({n})", xs.len())));
                }
                xs.clone()
            }
        };
        for (i, &x) in values.iter().enumerate() {
            let f = if matches!(v, Some(PerPlayer::List(_))) { format!("{field}[{i}]") } else { field.to_string() };
            self.positive(&f, x)?;
        }
        Ok(values)
    }

    /// A formula over the actions (and t when `with_time`).
    fn formula(&self, field: &str, src: &str, n: usize, dim: usize, with_time: bool) -> Result<Expr, ScenarioError> {
        expr::parse(src, &|name| resolve_variable(n, dim, with_time, name))
            .map_err(|e| self.err(field, format!("formula `{src}`: {e}")))
    }

    /// The whole scenario, part by part in the order of the file's fields, so that of several
    /// problems the first in that order is the one reported.
    fn scenario(&self, raw: RawScenario, hash: String) -> Result<Scenario, ScenarioError> {
        let (n, dim) = self.size(raw.players, raw.dim)?;
        self.initial_action(&raw.initial_action, n, dim)?;
        let initial_estimates =
            self.initial_estimates(raw.initial_estimates.as_deref(), &raw.initial_action, n, dim)?;
        let costs = self.costs(&raw.costs, n, dim)?;
        let graph = self.graph(&raw.graph, n)?;
        let plant = self.plant(&raw.plant, n, dim)?;
        let st = &raw.strategy;
        let theta = self.required("strategy.theta", st.theta)?;
        let theta_bar = self.theta_bar(st.theta_bar.as_deref(), n)?;
        let gains = self.gains(st, n)?;
        let schedule = self.schedule(&raw.communication, &graph, n)?;
        let integration = self.integration(&raw.integration, n, dim)?;
        let realtime = self.realtime(&raw.realtime, n)?;
        Ok(Scenario {
            name: raw.name.clone().unwrap_or_else(|| {
                Path::new(self.file)
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "scenario".into())
            }),
            file: None,
            hash,
            players: n,
            dim,
            initial_action: raw.initial_action.clone(),
            initial_estimates,
            costs,
            graph,
            plant,
            observer: st.observer,
            theta,
            theta_bar,
            gains,
            theta_overrides: vec![None; n],
            schedule,
            integration,
            self_estimate: raw.self_estimate,
            realtime,
        })
    }

    /// N and n (`players`, `dim`), and whether a run of that size fits: every player estimates
    /// every action (N·N·n numbers), and the equilibrium solver's Jacobian is dense ((N·n)²).
    fn size(&self, players: i64, dim: i64) -> Result<(usize, usize), ScenarioError> {
        if players < 2 {
            return Err(self.err("players", format!("must be at least 2, got {players}")));
        }
        if dim < 1 {
            return Err(self.err("dim", format!("must be at least 1, got {dim}")));
        }
        let (n, dim) = (players as usize, dim as usize);
        // Every player estimates every action: the state is N·N·n numbers.
        if n > 1000 || dim > 100 || n * n * dim > 20_000_000 {
            return Err(self.err("players", format!("{n} players of dimension {dim} is too large (at most 1000 players, and N·N·n ≤ 2e7: each player estimates all N·n actions)")));
        }
        // The equilibrium solver's Jacobian is dense, (N·n)² numbers.
        let jacobian = (n * dim) as f64 * (n * dim) as f64 * 8.0;
        if jacobian > MEMORY_LIMIT {
            return Err(self.err(
                "players",
                format!("{n} players of dimension {dim} need a {} equilibrium Jacobian ((N·n)² numbers), more than the {} a run may use", bytes(jacobian), bytes(MEMORY_LIMIT)),
            ));
        }
        Ok((n, dim))
    }

    /// x(0) (`initial_action`): N·n finite numbers.
    fn initial_action(&self, x0: &[f64], n: usize, dim: usize) -> Result<(), ScenarioError> {
        let nd = n * dim;
        if x0.len() != nd {
            return Err(self.err(
                "initial_action",
                format!("has {} values, expected players × dim = {n} × {dim} = {nd}", x0.len()),
            ));
        }
        for (c, &v) in x0.iter().enumerate() {
            self.finite(&format!("initial_action[{c}]"), v)?;
        }
        Ok(())
    }

    /// y_ij(0) (`initial_estimates`): a row of N·n finite numbers per player; absent, 0 for
    /// j != i and x_i(0) for j = i.
    fn initial_estimates(
        &self,
        rows: Option<&[Vec<f64>]>,
        x0: &[f64],
        n: usize,
        dim: usize,
    ) -> Result<Vec<Vec<f64>>, ScenarioError> {
        let nd = n * dim;
        let Some(rows) = rows else {
            return Ok((0..n)
                .map(|i| {
                    let mut y = vec![0.0; nd];
                    y[i * dim..(i + 1) * dim].copy_from_slice(&x0[i * dim..(i + 1) * dim]);
                    y
                })
                .collect());
        };
        if rows.len() != n {
            return Err(
                self.err("initial_estimates", format!("has {} rows, expected one per player ({n})", rows.len()))
            );
        }
        for (i, r) in rows.iter().enumerate() {
            if r.len() != nd {
                return Err(
                    self.err(format!("initial_estimates[{i}]"), format!("has {} values, expected {nd}", r.len()))
                );
            }
            for (c, &v) in r.iter().enumerate() {
                self.finite(&format!("initial_estimates[{i}][{c}]"), v)?;
            }
        }
        Ok(rows.to_vec())
    }

    /// The players' costs f_i (`costs`): one per player.
    fn costs(&self, raw: &[RawCost], n: usize, dim: usize) -> Result<Vec<Cost>, ScenarioError> {
        if raw.len() != n {
            return Err(self.err("costs", format!("has {} entries, expected one per player ({n})", raw.len())));
        }
        raw.iter().enumerate().map(|(i, rc)| self.cost(i, rc, n, dim)).collect()
    }

    /// Player i's cost (`costs[i]`): exactly one of a formula over the actions and the
    /// connectivity game of eq16.
    fn cost(&self, i: usize, rc: &RawCost, n: usize, dim: usize) -> Result<Cost, ScenarioError> {
        let (field, e, src) = match (&rc.formula, &rc.connectivity) {
            (Some(_), Some(_)) | (None, None) => {
                return Err(self.err(format!("costs[{i}]"), "give exactly one of `formula` and `connectivity`"));
            }
            (Some(src), None) => {
                let field = format!("costs[{i}].formula");
                let e = self.formula(&field, src, n, dim, false)?;
                (field, e, src.clone())
            }
            (None, Some(c)) => {
                let field = format!("costs[{i}].connectivity");
                let e = self.connectivity(&field, c, i, n, dim)?;
                (field, e, format!("connectivity game (eq16) of player {}", i + 1))
            }
        };
        Cost::new(i, dim, n, src, e).map_err(|m| self.err(&field, m))
    }

    /// The communication graph (`graph.edges`, Assumption 3): edges between two different
    /// players, with positive weights a_ij, that connect every player.
    fn graph(&self, raw: &RawGraph, n: usize) -> Result<Graph, ScenarioError> {
        let mut edges = Vec::new();
        for (e, re) in raw.edges.iter().enumerate() {
            let field = format!("graph.edges[{e}]");
            let (pair, a) = match re {
                RawEdge::Pair(p) => (*p, 1.0),
                RawEdge::Weighted(w) => (w.between, w.a),
            };
            let i = self.player(&field, pair[0], n)?;
            let j = self.player(&field, pair[1], n)?;
            if i == j {
                return Err(self.err(&field, format!("a self-loop on player {} (a_ii = 0 in the paper)", i + 1)));
            }
            let a = self.positive(&format!("{field}.a"), a)?;
            edges.push((i, j, a));
        }
        let graph = Graph::new(n, &edges).map_err(|m| self.err("graph.edges", m))?;
        if let Some(missing) = graph.unreachable_from_first() {
            return Err(self.err("graph.edges", format!("the communication graph is not connected (Assumption 3): player {} cannot be reached from player 1", missing + 1)));
        }
        Ok(graph)
    }

    /// The plant's unmodeled terms g_i(x) and disturbances d_i(t) (`plant`), compiled together.
    fn plant(&self, raw: &RawPlant, n: usize, dim: usize) -> Result<PlantSpec, ScenarioError> {
        let (unmodeled, unmodeled_src) = self.plant_formulas("plant.unmodeled", raw.unmodeled.as_deref(), n, dim)?;
        let (disturbance, disturbance_src) =
            self.plant_formulas("plant.disturbance", raw.disturbance.as_deref(), n, dim)?;
        // Variables: x (N·n), then t.
        let terms = Program::compile(&unmodeled.iter().chain(&disturbance).collect::<Vec<_>>(), Some(n * dim));
        let external = match &raw.external {
            None => None,
            Some(e) => {
                for (field, given) in
                    [("plant.unmodeled", raw.unmodeled.is_some()), ("plant.disturbance", raw.disturbance.is_some())]
                {
                    if given {
                        return Err(self.err(field, "has no meaning with plant.external: the robots are the plant, and what they do that dx/dt = u does not say is theirs"));
                    }
                }
                Some(self.external(e, dim)?)
            }
        };
        Ok(PlantSpec { terms, unmodeled_src, disturbance_src, external })
    }

    /// The robots as the plant (`plant.external`): one distinct position axis per coordinate of
    /// the action (a position has three), a positive pose timeout and jump limit.
    fn external(&self, e: &RawExternal, dim: usize) -> Result<ExternalPlant, ScenarioError> {
        use crate::robot::{Axis, PoseSource, DEFAULT_MAX_JUMP, DEFAULT_MAX_SPEED, DEFAULT_POSE_TIMEOUT};
        let all = [Axis::X, Axis::Y, Axis::Z];
        let axes = match &e.action {
            Some(a) => a.clone(),
            None if dim <= 3 => all[..dim].to_vec(),
            None => {
                return Err(self.err(
                    "plant.external.action",
                    format!(
                    "dim = {dim}: a robot's position has 3 coordinates, so a robot can carry an action of at most 3"
                ),
                ))
            }
        };
        if axes.len() != dim {
            return Err(self.err(
                "plant.external.action",
                format!("has {} axes, expected one per coordinate of the action (dim = {dim})", axes.len()),
            ));
        }
        for (j, a) in axes.iter().enumerate() {
            if axes[..j].contains(a) {
                return Err(self.err("plant.external.action", format!("axis {a:?} is given twice")));
            }
        }
        Ok(ExternalPlant {
            source: e.pose.unwrap_or(PoseSource::PoseStamped),
            axes,
            pose_timeout: self
                .positive("plant.external.pose_timeout", e.pose_timeout.unwrap_or(DEFAULT_POSE_TIMEOUT))?,
            max_jump: self.positive("plant.external.max_jump", e.max_jump.unwrap_or(DEFAULT_MAX_JUMP))?,
            max_speed: self.positive("plant.external.max_speed", e.max_speed.unwrap_or(DEFAULT_MAX_SPEED))?,
        })
    }

    /// One of the plant's lists (`field`): a formula over x and t per coordinate; absent, zero.
    fn plant_formulas(
        &self,
        field: &str,
        v: Option<&[String]>,
        n: usize,
        dim: usize,
    ) -> Result<(Vec<Expr>, Vec<String>), ScenarioError> {
        let nd = n * dim;
        let Some(v) = v else { return Ok((vec![Expr::c(0.0); nd], vec!["0".into(); nd])) };
        if v.len() != nd {
            return Err(self.err(
                field,
                format!("has {} formulas, expected one per coordinate ({nd}: x11, x12, ..., player-major)", v.len()),
            ));
        }
        let mut exprs = Vec::with_capacity(nd);
        for (c, src) in v.iter().enumerate() {
            exprs.push(self.formula(&format!("{field}[{c}]"), src, n, dim, true)?);
        }
        Ok((exprs, v.to_vec()))
    }

    /// θ̄_ij (`strategy.theta_bar`): an N×N matrix of positive numbers; absent, all 1.
    fn theta_bar(&self, rows: Option<&[Vec<f64>]>, n: usize) -> Result<Vec<Vec<f64>>, ScenarioError> {
        let Some(rows) = rows else { return Ok(vec![vec![1.0; n]; n]) };
        if rows.len() != n || rows.iter().any(|r| r.len() != n) {
            return Err(self.err("strategy.theta_bar", format!("must be an N×N matrix ({n}×{n}), one row per player")));
        }
        for (i, r) in rows.iter().enumerate() {
            for (j, &v) in r.iter().enumerate() {
                self.positive(&format!("strategy.theta_bar[{i}][{j}]"), v)?;
            }
        }
        Ok(rows.to_vec())
    }

    /// Each player's observer gains (`strategy`): every gain of the chosen observer, positive,
    /// and none of another's.
    fn gains(&self, st: &RawStrategy, n: usize) -> Result<Vec<ObserverGains>, ScenarioError> {
        Ok(match st.observer {
            ObserverKind::Pi => {
                self.refuse(&[("ks", st.ks.is_some()), ("c", st.c.is_some()), ("beta", st.beta.is_some())], "pi")?;
                let sigma = self.required("strategy.sigma", st.sigma)?;
                let k1 = self.per_player("strategy.k1", st.k1.as_ref(), n)?;
                let k2 = self.per_player("strategy.k2", st.k2.as_ref(), n)?;
                (0..n).map(|i| ObserverGains::Pi { sigma, k1: k1[i], k2: k2[i] }).collect()
            }
            ObserverKind::Rise => {
                self.refuse(
                    &[("sigma", st.sigma.is_some()), ("k1", st.k1.is_some()), ("k2", st.k2.is_some())],
                    "rise",
                )?;
                let ks = self.per_player("strategy.ks", st.ks.as_ref(), n)?;
                let c = self.per_player("strategy.c", st.c.as_ref(), n)?;
                let beta = self.per_player("strategy.beta", st.beta.as_ref(), n)?;
                (0..n).map(|i| ObserverGains::Rise { ks: ks[i], c: c[i], beta: beta[i] }).collect()
            }
            ObserverKind::Gradient => {
                self.refuse(
                    &[
                        ("sigma", st.sigma.is_some()),
                        ("k1", st.k1.is_some()),
                        ("k2", st.k2.is_some()),
                        ("ks", st.ks.is_some()),
                        ("c", st.c.is_some()),
                        ("beta", st.beta.is_some()),
                    ],
                    "gradient",
                )?;
                vec![ObserverGains::Gradient; n]
            }
        })
    }

    /// Refuses the first of `names` (a gain, and whether the file gives it) that is given: it is
    /// not a gain of the `kind` observer.
    fn refuse(&self, names: &[(&str, bool)], kind: &str) -> Result<(), ScenarioError> {
        for (name, present) in names {
            if *present {
                return Err(self.err(format!("strategy.{name}"), format!("is not a gain of the `{kind}` observer")));
            }
        }
        Ok(())
    }

    /// The outage schedule (`communication.outages`): windows from < t < to of finite times,
    /// each for every link or for links of the graph.
    fn schedule(&self, raw: &RawCommunication, graph: &Graph, n: usize) -> Result<Schedule, ScenarioError> {
        let mut outages = Vec::new();
        for (k, o) in raw.outages.iter().enumerate() {
            let field = format!("communication.outages[{k}]");
            self.finite(&format!("{field}.from"), o.from)?;
            self.finite(&format!("{field}.to"), o.to)?;
            if o.to <= o.from {
                return Err(self.err(&field, format!("`to` ({}) must be after `from` ({})", o.to, o.from)));
            }
            let links = match &o.links {
                None => None,
                Some(ls) => Some(self.outage_links(&field, ls, graph, n)?),
            };
            outages.push(Outage { from: o.from, to: o.to, links });
        }
        Ok(Schedule { outages })
    }

    /// The links an outage (`field`) takes down: pairs of players linked in the graph.
    fn outage_links(
        &self,
        field: &str,
        links: &[[i64; 2]],
        graph: &Graph,
        n: usize,
    ) -> Result<Vec<(usize, usize)>, ScenarioError> {
        let mut v = Vec::new();
        for (l, p) in links.iter().enumerate() {
            let f = format!("{field}.links[{l}]");
            let i = self.player(&f, p[0], n)?;
            let j = self.player(&f, p[1], n)?;
            if graph.weight(i, j) == 0.0 {
                return Err(self.err(&f, format!("players {} and {} are not linked in the graph", i + 1, j + 1)));
            }
            v.push((i, j));
        }
        Ok(v)
    }

    /// The integrator (`integration`): a horizon and an output interval that are whole numbers
    /// of steps dt, and a record of the run that fits in [`MEMORY_LIMIT`].
    fn integration(&self, it: &RawIntegration, n: usize, dim: usize) -> Result<Integration, ScenarioError> {
        let dt = self.positive("integration.dt", it.dt)?;
        let horizon = self.positive("integration.horizon", it.horizon)?;
        let steps_f = (horizon / dt).round();
        if (steps_f * dt - horizon).abs() > 1e-9 * horizon.max(1.0) {
            return Err(
                self.err("integration.horizon", format!("{horizon} is not a whole number of steps of dt = {dt}"))
            );
        }
        if steps_f > 1e10 {
            return Err(self.err("integration.dt", format!("{steps_f} steps is too many")));
        }
        let steps = steps_f as u64;
        let output_every = self.positive("integration.output_every", it.output_every.unwrap_or(dt))?;
        let stride_f = (output_every / dt).round();
        if stride_f < 1.0 || (stride_f * dt - output_every).abs() > 1e-9 * output_every.max(1.0) {
            return Err(self.err(
                "integration.output_every",
                format!("{output_every} is not a whole number of steps of dt = {dt}"),
            ));
        }
        let period = match it.period {
            None => None,
            Some(p) => Some(self.positive("integration.period", p)?),
        };
        // What the run records: ||x - x*|| and ||z - ẑ|| at every step, and a trajectory sample
        // (t, x, ẑ, z, errors: 3 N n + 3 numbers) every output_every.
        let record = (steps_f + 1.0) * 16.0 + (steps_f / stride_f + 1.0) * (3 * n * dim + 3) as f64 * 8.0 * 1.5;
        if record > MEMORY_LIMIT {
            return Err(self.err(
                "integration.horizon",
                format!(
                    "{horizon} s at dt = {dt} is {steps_f} steps; recording them takes about {}, more than the {} a run may use (shorten the horizon, or raise output_every)",
                    bytes(record),
                    bytes(MEMORY_LIMIT)
                ),
            ));
        }
        Ok(Integration { method: it.method, dt, horizon, steps, output_stride: stride_f as u64, period })
    }

    /// The settings of a real-time run (`realtime`): timer and measurement rates within
    /// [`RATES`], a positive staleness limit and hold time; absent, the defaults.
    fn realtime(&self, rt: &RawRealtime, n: usize) -> Result<Realtime, ScenarioError> {
        let rate = match &rt.rate {
            None => vec![DEFAULT_RATE; n],
            Some(_) => self.per_player("realtime.rate", rt.rate.as_ref(), n)?,
        };
        for (i, &r) in rate.iter().enumerate() {
            if !RATES.contains(&r) {
                return Err(self.err(
                    "realtime.rate",
                    format!("player {}: {r} Hz is not a timer rate ({} to {} Hz)", i + 1, RATES.start(), RATES.end()),
                ));
            }
        }
        let measurement_rate = rt.measurement_rate.unwrap_or(DEFAULT_MEASUREMENT_RATE);
        if !RATES.contains(&measurement_rate) {
            return Err(self.err(
                "realtime.measurement_rate",
                format!("{measurement_rate} Hz is not a rate ({} to {} Hz)", RATES.start(), RATES.end()),
            ));
        }
        let staleness = self.positive("realtime.staleness", rt.staleness.unwrap_or(DEFAULT_STALENESS))?;
        let hold = self.positive("realtime.hold", rt.hold.unwrap_or(DEFAULT_HOLD))?;
        Ok(Realtime { rate, measurement_rate, staleness, hold })
    }

    /// Builds the eq16 cost x_iᵀ r_ii x_i + x_iᵀ r_i + b_i + Σ_j c_ij ||x_i - x_j||² as a formula.
    fn connectivity(
        &self,
        field: &str,
        c: &RawConnectivity,
        i: usize,
        n: usize,
        dim: usize,
    ) -> Result<Expr, ScenarioError> {
        let r_ii: Vec<Vec<f64>> = match &c.r_ii {
            ScalarOrMatrix::Scalar(r) => {
                (0..dim).map(|a| (0..dim).map(|b| if a == b { *r } else { 0.0 }).collect()).collect()
            }
            ScalarOrMatrix::Matrix(m) => {
                if m.len() != dim || m.iter().any(|r| r.len() != dim) {
                    return Err(self.err(format!("{field}.r_ii"), format!("must be a scalar or a {dim}×{dim} matrix")));
                }
                m.clone()
            }
        };
        for row in &r_ii {
            for &v in row {
                self.finite(&format!("{field}.r_ii"), v)?;
            }
        }
        if c.r_i.len() != dim {
            return Err(self.err(format!("{field}.r_i"), format!("has {} values, expected dim = {dim}", c.r_i.len())));
        }
        self.finite(&format!("{field}.b_i"), c.b_i)?;
        let x = |p: usize, k: usize| Expr::var(p * dim + k);
        let mut f = Expr::c(c.b_i);
        for (a, row) in r_ii.iter().enumerate().take(dim) {
            for (b, &r) in row.iter().enumerate().take(dim) {
                f = Expr::add(f, Expr::mul(Expr::c(r), Expr::mul(x(i, a), x(i, b))));
            }
            f = Expr::add(f, Expr::mul(Expr::c(self.finite(&format!("{field}.r_i"), c.r_i[a])?), x(i, a)));
        }
        let mut seen = BTreeMap::new();
        for (k, cp) in c.coupling.iter().enumerate() {
            let cf = format!("{field}.coupling[{k}]");
            let j = self.player(&format!("{cf}.player"), cp.player, n)?;
            if j == i {
                return Err(self.err(format!("{cf}.player"), "a player cannot be coupled to itself"));
            }
            if seen.insert(j, ()).is_some() {
                return Err(self.err(format!("{cf}.player"), format!("player {} is listed twice", j + 1)));
            }
            let w = self.positive(&format!("{cf}.c"), cp.c)?;
            for a in 0..dim {
                f = Expr::add(f, Expr::mul(Expr::c(w), Expr::pow(Expr::sub(x(i, a), x(j, a)), Expr::c(2.0))));
            }
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_misspelled_scenario_name_lists_the_shipped_ones_and_the_nearest() {
        let dirs = [Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(SHIPPED_DIR)];
        let load_named = |name: &str| load_named_from(Path::new(name), &dirs);
        let e = load_named("example1_rsie").unwrap_err().to_string();
        assert!(e.starts_with("--scenario example1_rsie: no such file"), "{e}");
        assert!(e.contains("(did you mean example1_rise?)") && e.contains("example2_pi_loss"), "{e}");
        let e = load_named("nothing_like_it_at_all").unwrap_err().to_string();
        assert!(!e.contains("did you mean") && e.contains("example1_rise"), "{e}");
        assert!(load_named("example1_rise").is_ok());
    }

    #[test]
    fn the_hash_is_of_what_the_file_means_not_of_its_bytes() {
        let text = include_str!("../../launch_scripts/scenarios/example1_rise.yaml");
        let hash = |t: &str| Scenario::from_yaml(t, "example1_rise (test)").unwrap().hash;
        let h = hash(text);
        // Comments, blank lines and a quoted string mean the same.
        assert_eq!(hash(&format!("# a comment\n\n{text}\n# another\n")), h);
        assert_eq!(hash(&text.replace("method: rk4", "method: \"rk4\"")), h);
        // A changed value does not.
        assert_ne!(hash(&text.replace("beta: 30", "beta: 31")), h);
        assert_eq!(h.len(), 64);
    }

    #[test]
    fn variable_names() {
        assert_eq!(resolve_variable(5, 2, false, "x11"), Ok(0));
        assert_eq!(resolve_variable(5, 2, false, "x52"), Ok(9));
        assert_eq!(resolve_variable(5, 2, false, "x3_1"), Ok(4));
        assert_eq!(resolve_variable(5, 2, true, "t"), Ok(10));
        assert!(resolve_variable(5, 2, false, "t").is_err());
        assert!(resolve_variable(5, 2, false, "x61").is_err());
        assert!(resolve_variable(5, 2, false, "x13").is_err());
        assert!(resolve_variable(5, 2, false, "x1").is_err());
        assert_eq!(resolve_variable(12, 1, false, "x12"), Ok(11));
        assert!(resolve_variable(12, 2, false, "x11").is_err(), "ambiguous compact form is refused");
        assert_eq!(resolve_variable(12, 2, false, "x11_2"), Ok(21));
        assert_eq!(coordinate_name(5, 2, 3), "x2_2");
    }

    #[test]
    fn schedule_windows_are_open_intervals() {
        let s = Schedule {
            outages: vec![
                Outage { from: 0.01, to: 2.0, links: None },
                Outage { from: 5.0, to: 6.0, links: Some(vec![(0, 1)]) },
            ],
        };
        assert!(s.link_up(0, 1, 0.01));
        assert!(!s.link_up(0, 1, 0.011));
        assert!(!s.link_up(3, 4, 1.99));
        assert!(s.link_up(3, 4, 2.0));
        assert!(!s.link_up(1, 0, 5.5));
        assert!(s.link_up(1, 2, 5.5));
    }
}
