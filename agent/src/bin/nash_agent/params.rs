//! A player's ROS 2 parameters: what it was given (its player number, the scenario, its
//! observer, gains and θ_ij, its neighbours, the integration step), how it waits (timeouts,
//! run id) and, in a real-time run only, its timer (`realtime.rate`, `realtime.staleness`).
//! Gains, θ, timeouts, the run id and the timer take `-p`/`--params-file` overrides at start;
//! `timeout`, the timer's two (and `use_sim_time`) can also be set while it runs. Pure: the
//! node serves the table.

use std::time::Duration;

use nash_agent::scenario::{ObserverGains, PlayerSpec};
use nash_ros::{Declaration, ParameterTable, Range, Value};

/// The run-time settable timeouts' range [s]: at most a year (beyond, instants overflow).
pub const SECONDS: Range = Range::Double { from: 1e-3, to: 3.2e7 };

/// The timer rates a real-time player takes [Hz]: the scenario's range.
pub const RATE: Range =
    Range::Double { from: *nash_agent::scenario::RATES.start(), to: *nash_agent::scenario::RATES.end() };

/// The staleness limits a real-time player takes [s]: above 0 (1 µs, below any message's age,
/// makes every neighbour stale at every tick), at most a year.
pub const STALENESS: Range = Range::Double { from: 1e-6, to: 3.2e7 };

/// Declares the parameters of a real-time player (`--mode realtime`; a lockstep player has
/// none): its timer rate (`rate`: `--rate`, else the scenario's) and staleness limit, both
/// overridable at start and settable while it runs.
pub fn declare_realtime(t: &mut ParameterTable, rate: f64, staleness: f64) {
    t.declare(
        Declaration::new(
            "realtime.rate",
            Value::Double(rate),
            "the timer rate [Hz] (--mode realtime): from the scenario's realtime.rate, or --rate; a set takes effect from the next tick",
        )
        .settable()
        .range(RATE),
    );
    t.declare(
        Declaration::new(
            "realtime.staleness",
            Value::Double(staleness),
            "a neighbour's latest estimates older than this [s] are a lost link for the tick (--mode realtime); from the scenario",
        )
        .settable()
        .range(STALENESS),
    );
}

/// The parameters of player `spec` before overrides: who it is, its observer and gains, its
/// consensus, its integrator, how it waits, and `use_sim_time`, in that order.
pub fn declare(
    spec: &PlayerSpec,
    scenario: &str,
    hash: &str,
    timeout: f64,
    startup_timeout: f64,
    run_id: Option<&str>,
) -> ParameterTable {
    let mut t = ParameterTable::default();
    declare_identity(&mut t, spec, scenario, hash);
    declare_observer(&mut t, spec.gains);
    declare_consensus(&mut t, spec);
    declare_integration(&mut t, spec);
    declare_waits(&mut t, timeout, startup_timeout, run_id);
    t.declare(
        Declaration::new(
            "use_sim_time",
            Value::Bool(false),
            "accepted as by every ROS 2 node; a player keeps no ROS clock (simulated time arrives in each measurement), so it changes nothing",
        )
        .settable(),
    );
    t
}

/// Who the player is: `player`, `scenario` and `scenario_hash`, fixed.
fn declare_identity(t: &mut ParameterTable, spec: &PlayerSpec, scenario: &str, hash: &str) {
    t.declare(
        Declaration::new("player", Value::Integer(spec.index as i64 + 1), "this node's player i (1-based)").fixed(),
    );
    t.declare(
        Declaration::new(
            "scenario",
            Value::String(scenario.into()),
            "the scenario file (the coordinator's, or one that means the same: comments and layout do not count)",
        )
        .fixed(),
    );
    t.declare(
        Declaration::new(
            "scenario_hash",
            Value::String(hash.into()),
            "SHA-256 of what the scenario file means (parsed, keys sorted), confirmed to the coordinator",
        )
        .fixed(),
    );
}

/// The observer's name and its gains: (name, value, description) each.
fn observer_gains(gains: ObserverGains) -> (&'static str, Vec<(&'static str, f64, &'static str)>) {
    match gains {
        ObserverGains::Pi { sigma, k1, k2 } => (
            "pi",
            vec![
                ("sigma", sigma, "σ of the PI observer (eq9)"),
                ("k1", k1, "k_i1 (eq9: k̄_i1 = σ k_i1)"),
                ("k2", k2, "k_i2 (eq9: k̄_i2 = σ² k_i2)"),
            ],
        ),
        ObserverGains::Rise { ks, c, beta } => (
            "rise",
            vec![("ks", ks, "k_i^s of the RISE observer (eq12)"), ("c", c, "c_i (eq12)"), ("beta", beta, "β_i (eq12)")],
        ),
        ObserverGains::Gradient => ("gradient", vec![]),
    }
}

/// The observer (`observer`, fixed) and its gains (`gains.*`, overridable at start).
fn declare_observer(t: &mut ParameterTable, gains: ObserverGains) {
    let (observer, gains) = observer_gains(gains);
    t.declare(
        Declaration::new(
            "observer",
            Value::String(observer.into()),
            "pi (eq8-9), rise (eq11-12) or gradient (no observer)",
        )
        .fixed(),
    );
    for (name, v, what) in gains {
        t.declare(
            Declaration::new(&format!("gains.{name}"), Value::Double(v), what)
                .range(Range::Double { from: 0.0, to: 1e12 })
                .constraints("overridable at start only"),
        );
    }
}

/// The consensus estimator's θ_ij (`theta`, overridable at start) and the graph (`neighbours`).
fn declare_consensus(t: &mut ParameterTable, spec: &PlayerSpec) {
    t.declare(
        Declaration::new(
            "theta",
            Value::DoubleArray(spec.theta.clone()),
            "θ_ij = θ θ̄_ij of the consensus estimator (eq9/eq12), one per player j",
        )
        .constraints("N positive values; overridable at start only"),
    );
    t.declare(
        Declaration::new(
            "neighbours",
            Value::IntegerArray(spec.neighbours.iter().map(|&(k, _)| k as i64 + 1).collect()),
            "the players whose estimates i reads (the graph)",
        )
        .fixed(),
    );
}

/// The integrator: `integration.dt` and `integration.method`, fixed.
fn declare_integration(t: &mut ParameterTable, spec: &PlayerSpec) {
    t.declare(
        Declaration::new(
            "integration.dt",
            Value::Double(spec.dt),
            "the integration step [s]: one round per stage, so the round rate is stages/dt in simulated time",
        )
        .fixed(),
    );
    t.declare(
        Declaration::new(
            "integration.method",
            Value::String(spec.method.name().into()),
            "euler or rk4 (stages per step)",
        )
        .fixed(),
    );
}

/// How the player waits: `timeout` (settable), `startup_timeout` and `run_id`.
fn declare_waits(t: &mut ParameterTable, timeout: f64, startup_timeout: f64, run_id: Option<&str>) {
    t.declare(
        Declaration::new(
            "timeout",
            Value::Double(timeout),
            "give up if the coordinator is silent this long during a run [s]",
        )
        .settable()
        .range(SECONDS),
    );
    t.declare(
        Declaration::new(
            "startup_timeout",
            Value::Double(startup_timeout),
            "give up if no coordinator admits this player within this time [s]",
        )
        .range(SECONDS),
    );
    t.declare(Declaration::new(
        "run_id",
        Value::String(run_id.unwrap_or("").into()),
        "join only the run with this id (empty: the coordinator's run of this scenario)",
    ));
}

/// Puts the (overridden) gains and θ back into the spec.
pub fn apply_to_spec(t: &ParameterTable, spec: &mut PlayerSpec) -> Result<(), String> {
    spec.gains = match spec.gains {
        ObserverGains::Pi { .. } => {
            ObserverGains::Pi { sigma: t.double("gains.sigma"), k1: t.double("gains.k1"), k2: t.double("gains.k2") }
        }
        ObserverGains::Rise { .. } => {
            ObserverGains::Rise { ks: t.double("gains.ks"), c: t.double("gains.c"), beta: t.double("gains.beta") }
        }
        ObserverGains::Gradient => ObserverGains::Gradient,
    };
    let Some(Value::DoubleArray(theta)) = t.get("theta") else { unreachable!("theta is declared a double array") };
    if theta.len() != spec.players || !theta.iter().all(|v| v.is_finite() && *v > 0.0) {
        return Err(format!(
            "parameter `theta` must be {} positive numbers (one per player), got {theta:?}",
            spec.players
        ));
    }
    spec.theta = theta.clone();
    Ok(())
}

/// The timeouts and run id the protocol uses.
pub fn waits(t: &ParameterTable) -> (Duration, Duration, Option<String>) {
    let run_id = Some(t.string("run_id").to_string()).filter(|s| !s.is_empty());
    (Duration::from_secs_f64(t.double("timeout")), Duration::from_secs_f64(t.double("startup_timeout")), run_id)
}
