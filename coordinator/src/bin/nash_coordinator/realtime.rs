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
    // The gains the players ran with (their overrides), for the reference, the figures and the
    // summary alike.
    let ran = run.as_ran(s);
    let reference = match reference {
        ReferenceRun::None => None,
        ReferenceRun::Read(r) => Some(r),
        ReferenceRun::InProcessAfter => Some(Reference::in_process(&ran, nash)),
    };
    let mut summary = summarise::realtime(s, nash, &run, reference.as_ref());
    summary.security = crate::outputs::secured(&cfg.security);
    out.write(&ran, &run.recorder, reference.as_ref(), &summary)?;
    if !out.quiet {
        println!("{}", run.summary.human());
    }
    Ok(crate::outputs::exit_code(run.failure.as_deref(), run.interrupted))
}
