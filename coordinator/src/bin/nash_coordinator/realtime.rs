//! `nash_coordinator --mode realtime`: the node (the same shell as in lockstep, around the
//! real-time machine, on CLOCK_REALTIME, the clock the stamps are on, with the players'
//! reports and the parameters `realtime.measurement_rate` and `realtime.hold` besides), then the
//! outputs as a lockstep run writes them, with the `realtime` part of `summary.json` and the
//! lockstep reference drawn beside the run and compared in `reference` (read before the run, or
//! run in process after it).

use std::process::ExitCode;

use anyhow::{Context, Result};

use nash_agent::{NashEquilibrium, Scenario};
use nash_coordinator::proto::realtime;
use nash_coordinator::run::reference::Reference;
use nash_coordinator::run::summarise;
use nash_coordinator::summary::RealtimeSummary;
use nash_ros::timer::Clock;

use crate::outputs::Outputs;

/// A real-time run's lockstep reference.
pub enum ReferenceRun {
    /// `--no-reference`.
    None,
    /// `--reference DIR`'s, read before the run.
    Read(Reference),
    /// The scenario run in lockstep, in process, after the real-time run (the default).
    InProcessAfter,
}

/// `nash_coordinator --mode realtime`: the run, its outputs and its exit code.
pub fn run(
    out: &Outputs,
    s: &Scenario,
    nash: &NashEquilibrium,
    cfg: crate::node::Config,
    reference: ReferenceRun,
) -> Result<ExitCode> {
    let mut cfg = cfg;
    let pcfg = realtime::Config {
        common: cfg.protocol.common.clone(),
        measurement_rate: Some(cfg.table.double("realtime.measurement_rate")),
        hold: Some(cfg.table.double("realtime.hold")),
    };
    let rt =
        tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let make = |now| realtime::Coordinator::new(s, nash.x.clone(), pcfg, now);
    let (m, _) = rt.block_on(crate::node::run(&mut cfg, Clock::Realtime, true, make))?;
    let run = m.finish(Clock::Realtime.now());
    let reference = match reference {
        ReferenceRun::None => None,
        ReferenceRun::Read(r) => Some(r),
        ReferenceRun::InProcessAfter => Some(Reference::in_process(s, nash)),
    };
    let summary = summarise::realtime(s, nash, &run, reference.as_ref());
    out.write(s, &run.recorder, reference.as_ref(), &summary)?;
    if !out.quiet {
        print_realtime(&run.summary);
    }
    Ok(crate::outputs::exit_code(run.failure.as_deref(), run.interrupted))
}

/// The console lines of a real-time run's own part of the summary: message ages, timer
/// overruns, stale neighbours, the plant's suspensions and the players' silences.
fn print_realtime(r: &RealtimeSummary) {
    let age = |a: &nash_coordinator::summary::AgeStats| {
        format!(
            "p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            a.p50.unwrap_or(0.0) * 1e3,
            a.p99.unwrap_or(0.0) * 1e3,
            a.max * 1e3
        )
    };
    println!(
        "  ages: measurement {}; estimates {}; control {}",
        age(&r.age_measurement),
        age(&r.age_estimates),
        age(&r.age_control)
    );
    let overruns: Vec<u64> = r.players.iter().map(|p| p.timer_overruns).collect();
    let stale: Vec<u64> = r.players.iter().map(|p| p.stale_neighbour_ticks).collect();
    println!("  timer overruns per player {overruns:?}; stale neighbour ticks {stale:?}");
    for x in &r.suspensions {
        println!(
            "  this process (the plant) was suspended for {:.3} s from t = {:.3} s: no player blamed",
            x.seconds, x.at
        );
    }
    for x in &r.silences {
        println!(
            "  player {} silent: control input zero from t = {:.3} s{}",
            x.player,
            x.zeroed_at,
            x.back_at.map_or(" to the end".to_string(), |b| format!(", back at t = {b:.3} s"))
        );
    }
}
