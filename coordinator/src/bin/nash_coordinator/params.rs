//! The coordinator's ROS 2 parameters: what the run is (scenario, players, integration), how
//! it is driven (timeouts, retransmission, pacing, run id) and, in a real-time run only, the
//! plant's real-time settings (`realtime.measurement_rate`, `realtime.hold`). The driving ones
//! take `-p`/`--params-file` overrides at start; `timeout`, `realtime.hold` (and `use_sim_time`)
//! can also be set while it runs. Pure: the node serves the table.

use nash_agent::scenario::{Realtime, Scenario, RATES};
use nash_ros::{Declaration, ParameterTable, Range, Value};

/// Timeouts [s]: at most a year (beyond, instants overflow).
const SECONDS: Range = Range::Double { from: 1e-3, to: 3.2e7 };

/// The command-line values the parameters start from.
pub struct Start<'a> {
    pub scenario: &'a str,
    pub run_id: &'a str,
    pub timeout: f64,
    pub startup_timeout: f64,
    pub retransmit_ms: u64,
    pub real_time_factor: Option<f64>,
}

/// Declares the plant's real-time parameters (`--mode realtime`; a lockstep coordinator has none),
/// from the scenario's `realtime:` section: the measurement rate, overridable at start, and the
/// hold time, settable while the run goes too.
pub fn declare_realtime(t: &mut ParameterTable, rt: &Realtime) {
    t.declare(
        Declaration::new(
            "realtime.measurement_rate",
            Value::Double(rt.measurement_rate),
            "how often the plant publishes each player's measurement [Hz] (--mode realtime); from the scenario",
        )
        .range(Range::Double { from: *RATES.start(), to: *RATES.end() })
        .constraints("overridable at start only"),
    );
    t.declare(
        Declaration::new(
            "realtime.hold",
            Value::Double(rt.hold),
            "a player silent this long [s] gets u = 0 (--mode realtime); from the scenario",
        )
        .settable()
        .range(Range::Double { from: 1e-6, to: 3.2e7 }),
    );
}

pub fn declare(s: &Scenario, start: &Start) -> ParameterTable {
    let mut t = ParameterTable::default();
    t.declare(Declaration::new("scenario", Value::String(start.scenario.into()), "the scenario file").fixed());
    t.declare(
        Declaration::new(
            "scenario_hash",
            Value::String(s.hash.clone()),
            "SHA-256 of the scenario file; players must have the same",
        )
        .fixed(),
    );
    t.declare(Declaration::new("players", Value::Integer(s.players as i64), "N, the number of players").fixed());
    t.declare(Declaration::new("dim", Value::Integer(s.dim as i64), "n, the dimension of each action").fixed());
    t.declare(Declaration::new("integration.dt", Value::Double(s.integration.dt), "the integration step [s]").fixed());
    t.declare(
        Declaration::new("integration.horizon", Value::Double(s.integration.horizon), "T, the end of the run [s]")
            .fixed(),
    );
    t.declare(
        Declaration::new("integration.method", Value::String(s.integration.method.name().into()), "euler or rk4")
            .fixed(),
    );
    t.declare(Declaration::new("run_id", Value::String(start.run_id.into()), "the run id every message carries"));
    t.declare(
        Declaration::new(
            "timeout",
            Value::Double(start.timeout),
            "end the run if a round stays unanswered this long [s]",
        )
        .settable()
        .range(SECONDS),
    );
    t.declare(
        Declaration::new(
            "startup_timeout",
            Value::Double(start.startup_timeout),
            "end the run if the players have not all joined within this time [s]",
        )
        .range(SECONDS),
    );
    t.declare(
        Declaration::new(
            "retransmit_ms",
            Value::Integer(start.retransmit_ms as i64),
            "the longest retransmission timeout of a late round [ms]",
        )
        .range(Range::Integer { from: 1, to: 3_600_000 }),
    );
    t.declare(
        Declaration::new(
            "real_time_factor",
            Value::Double(start.real_time_factor.unwrap_or(0.0)),
            "pace simulated time at this multiple of the wall clock; 0: as fast as possible",
        )
        .range(Range::Double { from: 0.0, to: 1e6 })
        .constraints("0, or between 1e-6 and 1e6"),
    );
    t.declare(
        Declaration::new("use_sim_time", Value::Bool(false), "accepted as by every ROS 2 node; the coordinator is the run's clock (it publishes /clock), so it changes nothing")
            .settable(),
    );
    t
}

/// The pacing: None for 0 (as fast as possible), else the factor (checked against its range).
pub fn real_time_factor(t: &ParameterTable) -> Result<Option<f64>, String> {
    match t.double("real_time_factor") {
        0.0 => Ok(None),
        r if (1e-6..=1e6).contains(&r) => Ok(Some(r)),
        r => Err(format!("parameter `real_time_factor` must be 0 or between 1e-6 and 1e6, got {r}")),
    }
}
