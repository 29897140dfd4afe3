//! The coordinator's ROS 2 node in a real-time run (`--mode realtime`): a thin shell around a
//! [`RealtimePlant`], which makes every decision. The shell reads the wall clock
//! (CLOCK_REALTIME, the clock the stamps are on), publishes what the machine hands it, passes on
//! what arrives with the participant it came from, ticks the machine when it asks (on a
//! [`nash_ros::WallTimer`], precise to tens of µs), serves the node's parameters as in lockstep
//! (with `realtime.measurement_rate` and `realtime.hold` besides; a set of `realtime.hold` or
//! `timeout` goes to the machine), and writes the outputs as a lockstep run does, with the
//! `realtime` part of `summary.json` and the lockstep reference drawn beside the run and
//! compared in `reference` (reference.rs: read before the run, or run in process after it).

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use futures::stream::{select_all, StreamExt};
use tracing::warn;

use nash_agent::{NashEquilibrium, Scenario};
use nash_coordinator::proto::realtime::{PlantTransmit, RealtimePlant, RealtimePlantConfig, RealtimeRun};
use nash_coordinator::run::reference::Reference;
use nash_coordinator::run::summarise;
use nash_msgs::ros2_client::{self, Name};
use nash_msgs::{Clock, Control, Join, Measurement, Names, Peer, Report, RunStatus, Traffic};

use crate::outputs::Outputs;
use crate::progress::Rate;

/// The shared clock: seconds since the UNIX epoch.
fn wall() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

fn name(r: Result<Name, ros2_client::names::NameError>) -> Result<Name> {
    r.map_err(|e| anyhow!("topic name: {e}"))
}

async fn drive(
    s: &Scenario,
    x_star: Vec<f64>,
    cfg: &crate::node::Config,
    mut pcfg: RealtimePlantConfig,
) -> Result<RealtimeRun> {
    let np = s.players;
    let ctx = nash_msgs::context(cfg.domain, &cfg.network).map_err(|e| anyhow!(e))?;
    let mut node = nash_msgs::new_node(&ctx, &cfg.args.namespace, &cfg.args.name).map_err(|e| anyhow!(e))?;
    let args = &cfg.args;
    let topic = |n| args.topic(&name(n)?).map_err(|e| anyhow!(e));
    let (mut pub_meas, mut sub_ctl, mut sub_rep) = (Vec::new(), Vec::new(), Vec::new());
    for p in 1..=np {
        pub_meas.push(
            nash_msgs::publisher::<Measurement>(
                &mut node,
                &topic(cfg.names.measured_action(p))?,
                Measurement::type_name(),
                Traffic::Round,
            )
            .map_err(|e| anyhow!(e))?,
        );
        sub_ctl.push(
            nash_msgs::subscription::<Control>(
                &mut node,
                &topic(cfg.names.control(p))?,
                Control::type_name(),
                Traffic::Round,
            )
            .map_err(|e| anyhow!(e))?,
        );
        sub_rep.push(
            nash_msgs::subscription::<Report>(
                &mut node,
                &topic(cfg.names.report(p))?,
                Report::type_name(),
                Traffic::Status,
            )
            .map_err(|e| anyhow!(e))?,
        );
    }
    let pub_status = nash_msgs::publisher::<RunStatus>(
        &mut node,
        &topic(cfg.names.status())?,
        RunStatus::type_name(),
        Traffic::Status,
    )
    .map_err(|e| anyhow!(e))?;
    let pub_clock =
        nash_msgs::publisher::<Clock>(&mut node, &topic(Names::clock())?, Clock::type_name(), Traffic::Clock)
            .map_err(|e| anyhow!(e))?;
    let sub_join =
        nash_msgs::subscription::<Join>(&mut node, &topic(cfg.names.join())?, Join::type_name(), Traffic::Join)
            .map_err(|e| anyhow!(e))?;
    let mut table = cfg.table.clone();
    let params = nash_ros::ParameterServices::serve(&ctx, &mut node, &cfg.args, &table, &cfg.rosout, None)
        .map_err(|e| anyhow!(e))?;
    let mut param_stream = params.requests();
    pcfg.measurement_rate = Some(table.double("realtime.measurement_rate"));
    pcfg.hold = Some(table.double("realtime.hold"));
    let mut join_stream = sub_join.async_stream().boxed();
    let mut ctl_stream =
        select_all(sub_ctl.iter().enumerate().map(|(i, s)| s.async_stream().map(move |r| (i, r)).boxed()));
    let mut rep_stream =
        select_all(sub_rep.iter().enumerate().map(|(i, s)| s.async_stream().map(move |r| (i, r)).boxed()));
    let mut pub_errors = nash_msgs::PublishErrors::default();
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    tracing::info!(run_id = %pcfg.run_id, domain = cfg.domain, namespace = %cfg.names.namespace, "coordinator up (real time)");
    let mut m = RealtimePlant::new(s, x_star, pcfg, wall());
    let mut timer = nash_ros::WallTimer::new().map_err(|e| anyhow!("the plant's timer (timerfd): {e}"))?;
    let (mut last_progress, mut interrupted) = (Instant::now(), false);
    // When the machine was first seen running: the start of the plant's time.
    let mut running_since: Option<Instant> = None;
    loop {
        while let Some(t) = m.poll_transmit() {
            let (topic, r) = match t {
                PlantTransmit::Measurement(i, msg) => {
                    ("measured_action", pub_meas[i].publish(msg).map_err(|e| e.to_string()))
                }
                PlantTransmit::Status(msg) => ("status", pub_status.publish(msg).map_err(|e| e.to_string())),
                PlantTransmit::Clock(msg) => ("/clock", pub_clock.publish(msg).map_err(|e| e.to_string())),
            };
            if let Some(w) = pub_errors.check(topic, r) {
                warn!("{w}");
            }
        }
        if m.is_finished() {
            break;
        }
        if m.is_running() {
            let since = *running_since.get_or_insert_with(Instant::now);
            if last_progress.elapsed() >= Duration::from_millis(200) {
                last_progress = Instant::now();
                let (t, e) = m.progress();
                cfg.progress.update(t, m.horizon(), Rate::real_time(t, since.elapsed()), e, np);
            }
        }
        let deadline = m.poll_timeout().unwrap_or_else(|| wall() + 0.1);
        timer.set(deadline).map_err(|e| anyhow!("the plant's timer (timerfd): {e}"))?;
        tokio::select! {
            biased;
            Some((i, c)) = ctl_stream.next() => match c {
                Ok((c, info)) => m.handle_control(wall(), i, Peer::of(&info), c),
                Err(e) => m.handle_malformed(&format!("player {}'s control", i + 1), &format!("{e:?}")),
            },
            Some(j) = join_stream.next() => match j {
                Ok((j, info)) => m.handle_join(wall(), Peer::of(&info), j),
                Err(e) => m.handle_malformed("join", &format!("{e:?}")),
            },
            Some((i, r)) = rep_stream.next() => match r {
                Ok((r, info)) => m.handle_report(wall(), i, Peer::of(&info), r),
                Err(e) => m.handle_malformed(&format!("player {}'s report", i + 1), &format!("{e:?}")),
            },
            Some(req) = param_stream.next() => {
                for c in params.answer_logged(&mut table, req, "") {
                    // The table checked the range.
                    let r = match c.name.as_str() {
                        "realtime.hold" => m.set_hold(table.double(&c.name)),
                        "timeout" => m.set_timeout(table.double(&c.name)),
                        _ => Ok(()),
                    };
                    if let Err(e) = r {
                        tracing::error!("parameter {}: {e}", c.name);
                    }
                }
            }
            _ = &mut ctrl_c, if !interrupted => {
                interrupted = true;
                m.handle_interrupt(wall());
            }
            r = timer.expired() => {
                r.map_err(|e| anyhow!("the plant's timer (timerfd): {e}"))?;
                m.handle_timeout(wall());
            }
        }
    }
    cfg.progress.finish();
    Ok(m.finish(wall()))
}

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
    let mut pcfg = RealtimePlantConfig::new(cfg.protocol.run_id.clone());
    pcfg.timeout = cfg.protocol.timeout.as_secs_f64();
    pcfg.startup_timeout = cfg.protocol.startup_timeout.as_secs_f64();
    let rt =
        tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let run = rt.block_on(drive(s, nash.x.clone(), &cfg, pcfg))?;
    let reference = match reference {
        ReferenceRun::None => None,
        ReferenceRun::Read(r) => Some(r),
        ReferenceRun::InProcessAfter => Some(Reference::in_process(s, nash)),
    };
    let summary = summarise::realtime(s, nash, &run, reference.as_ref());
    out.write(s, &run.recorder, reference.as_ref(), &summary)?;
    if !out.quiet {
        println!("{}", run.summary.human());
    }
    Ok(crate::outputs::exit_code(run.failure.as_deref(), run.interrupted))
}
