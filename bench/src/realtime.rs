//! `nash_bench realtime`: real-time runs of real processes (the coordinator and five
//! `nash_agent`s, `--mode realtime`), each inside a network namespace of its own (`unshare -n`:
//! only its own loopback, so runs neither hear nor disturb anybody), measured and drawn:
//! - **rates**: each case at player rates of 1000, 500, 200 and 100 Hz beside its lockstep run
//!   (in process, which a distributed lockstep run equals bit for bit);
//! - **faults**: one case at 500 Hz under packet loss (iptables on the namespace's loopback) and
//!   delay with jitter (`nash_netem`, an NFQUEUE program: this kernel has no netem), a map of
//!   the final error, the band and the time to 0.05 per cell;
//! - **restart**: player 3 killed at t = 5 s and started again at t = 7 s with the same command.
//!
//! Numbers, not assertions: the machine is shared, so each table comes from one run of the
//! command, and the figures (`--figures DIR`) from the same runs. Needs root (namespaces,
//! iptables).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{bail, ensure, Context, Result};

use nash_agent::scenario::Scenario;
use nash_agent::Game;
use nash_coordinator::output::realtime_plot::{write_error_curves, write_fault_map, Curve, FaultCell};
use nash_coordinator::record::{read_csv, Sample};
use nash_coordinator::run::reference::Reference;
use nash_harness::namespace::{self, Faults, Shell};

use crate::inputs::scratch;

/// What the study needs from one run: its error over time and its summary.
struct Outcome {
    summary: serde_json::Value,
    /// ||x - x*|| at every output sample.
    error: Vec<f64>,
    /// The output sample interval [s].
    every: f64,
}

impl Outcome {
    fn of(summary: serde_json::Value, samples: &[Sample]) -> Outcome {
        let every = samples.get(1).map_or(f64::NAN, |b| b.t - samples[0].t);
        Outcome { summary, error: samples.iter().map(|x| x.ne_error).collect(), every }
    }
    fn f(&self, key: &str) -> f64 {
        self.summary[key].as_f64().unwrap_or(f64::NAN)
    }
    fn t05(&self) -> String {
        self.summary["time_to_0_05"].as_f64().map_or("never".into(), |t| format!("{t:.2} s"))
    }
    fn age(&self, class: &str) -> String {
        let a = &self.summary["realtime"][class];
        let ms = |k: &str| a[k].as_f64().map_or(f64::NAN, |v| v * 1e3);
        format!("{:.2}/{:.1}", ms("p50"), ms("p99"))
    }
    fn ticks(&self, player: usize) -> String {
        let p = &self.summary["realtime"]["players"][player];
        format!("{}/{}", p["timer_overruns"], p["ticks"])
    }
    /// A real-time run's columns of the tables: final, band, t0.05, ages, overruns, and why it
    /// failed if it did.
    fn columns(&self) -> String {
        format!(
            "{:>10.2e} {:>10.2e} {:>9} {:>12} {:>12} {:>12}{}",
            self.f("ne_error_final"),
            self.f("ne_error_max_last_10pct"),
            self.t05(),
            self.age("age_measurement"),
            self.age("age_estimates"),
            self.ticks(0),
            self.failure().map_or(String::new(), |f| format!("  FAILED: {f}"))
        )
    }
    /// Why the run failed, if it did.
    fn failure(&self) -> Option<String> {
        self.summary["failure"].as_str().map(str::to_string)
    }
}

/// A run's outcome from its output directory (`trajectory.csv` read as the recorder wrote it).
fn outcome(out: &Path, case: &Case) -> Result<Outcome> {
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json"))
            .with_context(|| format!("{}/summary.json", out.display()))?,
    )?;
    let csv = out.join("trajectory.csv");
    let text = std::fs::read_to_string(&csv).with_context(|| format!("reading {}", csv.display()))?;
    let samples = read_csv(&case.scenario, &text).map_err(|e| anyhow::anyhow!("{}: {e}", csv.display()))?;
    Ok(Outcome::of(summary, &samples))
}

/// One real-time run in a namespace of its own.
struct Run<'a> {
    case: &'a Case,
    out: PathBuf,
    rate: f64,
    /// Packet loss, delay and jitter on the namespace's loopback.
    faults: Faults,
    /// Kill player 3 at this plant time and start it again this much later [s].
    restart: Option<(f64, f64)>,
}

impl<'a> Run<'a> {
    /// At `rate`, on a clean loopback.
    fn clean(case: &'a Case, out: PathBuf, rate: f64) -> Run<'a> {
        Run { case, out, rate, faults: Faults::default(), restart: None }
    }

    fn script(&self) -> Result<String> {
        let shell = Shell::new(&self.case.path, &self.out, 0)?;
        let o = self.out.display();
        let agent =
            |p: usize, log: &str| shell.agent(&p.to_string(), &format!("--mode realtime --rate {}", self.rate), log);
        let mut players = String::new();
        for p in 1..=5 {
            players += &format!("{} &\nP{p}=$!\n", agent(p, &format!("agent{p}")));
        }
        let restart = match self.restart {
            None => String::new(),
            Some((at, after)) => format!(
                "for i in $(seq 3000); do grep -q 'running in real time' \"{o}.coordinator.log\" && break; sleep 0.01; done\nsleep {at}\n{{ kill -9 $P3; wait $P3 || true; }} 2>/dev/null\nsleep {after}\n{} &\nR3=$!\n",
                agent(3, "agent3.restarted")
            ),
        };
        Ok(format!(
            "{}{} &\nC=$!\n{players}{restart}set +e\nwait $C\nCODE=$?\nfor p in $P1 $P2 $P3 $P4 $P5 ${{R3:-}}; do wait $p 2>/dev/null; done\nexit $CODE\n",
            self.faults.setup(&self.out)?,
            shell.coordinator("--mode realtime")
        ))
    }

    fn go(&self, limit: Duration) -> Result<Outcome> {
        let _ = std::fs::remove_dir_all(&self.out);
        let script = self.script()?;
        let mut child = namespace::command(&script)
            .stdout(std::process::Stdio::null())
            .spawn()
            .context("unshare -n (util-linux; run as root)")?;
        let Some(status) = namespace::wait(&mut child, limit, Duration::from_millis(50)) else {
            bail!("{}: no end after {} s; logs beside it", self.out.display(), limit.as_secs());
        };
        let o = outcome(&self.out, self.case).with_context(|| {
            format!(
                "{} (exit {status}); coordinator log: {}",
                self.out.display(),
                std::fs::read_to_string(self.out.with_extension("coordinator.log")).unwrap_or_default()
            )
        })?;
        Ok(o)
    }
}

/// A case of the study: its scenario shortened to the study's horizon, as a file and loaded.
struct Case {
    path: PathBuf,
    scenario: Scenario,
}

/// The scenario shortened to `horizon`, written into `dir`.
fn shortened(scenarios: &Path, case: &str, horizon: f64, dir: &Path) -> Result<Case> {
    let short =
        nash_harness::Shortened::new(&scenarios.join(format!("{case}.yaml")), horizon).map_err(anyhow::Error::msg)?;
    let path = short.write(dir)?;
    let scenario = Scenario::load(&path).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(Case { path, scenario })
}

/// The lockstep run of the same scenario, in process (what a real-time run compares itself
/// with: `nash_coordinator::run::reference`).
fn lockstep(case: &Case) -> Result<Outcome> {
    let s = &case.scenario;
    let nash = Game { players: s.players, dim: s.dim, costs: &s.costs }
        .solve_nash(&s.initial_action)
        .map_err(|e| anyhow::anyhow!("{}: {e}", case.path.display()))?;
    let r = Reference::in_process(s, &nash);
    let summary = serde_json::json!({
        "ne_error_final": r.ne_error_final,
        "ne_error_max_last_10pct": r.ne_error_max_last_10pct,
        "time_to_0_05": r.time_to_0_05,
        "failure": r.failure,
    });
    Ok(Outcome::of(summary, &r.samples))
}

pub struct Study {
    pub scenarios: PathBuf,
    pub cases: Vec<String>,
    pub rates: Vec<f64>,
    pub horizon: f64,
    pub fault_case: String,
    pub losses: Vec<f64>,
    /// (delay, jitter) [ms].
    pub delays: Vec<(f64, f64)>,
    pub parts: Vec<String>,
    pub figures: Option<PathBuf>,
}

/// The part `rates`: each case at each player rate beside its lockstep run. Failed runs are
/// added to `failed`.
fn rates(st: &Study, tmp: &Path, limit: Duration, failed: &mut Vec<String>) -> Result<()> {
    println!("\n== player rates (measurements at the scenario's rate, default 1 kHz)");
    println!(
        "{:<16} {:>9} {:>10} {:>10} {:>9} {:>12} {:>12} {:>12}",
        "case", "rate", "final", "band", "t0.05", "meas age", "est age", "overruns"
    );
    for case in &st.cases {
        let sc = shortened(&st.scenarios, case, st.horizon, tmp)?;
        let reference = lockstep(&sc)?;
        println!(
            "{case:<16} {:>9} {:>10.2e} {:>10.2e} {:>9}",
            "lockstep",
            reference.f("ne_error_final"),
            reference.f("ne_error_max_last_10pct"),
            reference.t05()
        );
        let mut runs = Vec::new();
        for &rate in &st.rates {
            let r = Run::clean(&sc, tmp.join(format!("{case}_{rate}")), rate);
            let o = r.go(limit)?;
            println!("{case:<16} {:>9} {}", format!("{rate} Hz"), o.columns());
            if let Some(f) = o.failure() {
                failed.push(format!("{case} at {rate} Hz: {f}"));
            }
            runs.push((format!("{rate} Hz"), o));
        }
        if let Some(dir) = &st.figures {
            let mut curves = vec![Curve { label: "lockstep".into(), dt: reference.every, error: &reference.error }];
            curves.extend(runs.iter().map(|(l, o)| Curve { label: l.clone(), dt: o.every, error: &o.error }));
            write_error_curves(
                dir,
                &format!("real_rates_{case}"),
                &format!("{case}: real processes at player rates, and the lockstep run"),
                &curves,
            )?;
        }
    }
    Ok(())
}

/// The part `faults`: the fault case at 500 Hz for each loss × delay, and its map.
fn faults(st: &Study, tmp: &Path, limit: Duration) -> Result<()> {
    let case = &st.fault_case;
    let sc = shortened(&st.scenarios, case, st.horizon, tmp)?;
    println!("\n== network faults on the namespace's loopback ({case}, 500 Hz): loss by iptables, delay ± jitter (uniform) by nash_netem, on every datagram");
    println!(
        "{:<7} {:>12} {:>10} {:>10} {:>9} {:>12} {:>12} {:>12}",
        "loss", "delay", "final", "band", "t0.05", "meas age", "est age", "overruns"
    );
    let mut cells = Vec::new();
    for &loss in &st.losses {
        let mut row = Vec::new();
        for &(delay_ms, jitter_ms) in &st.delays {
            let r = Run {
                faults: Faults { loss, delay_ms, jitter_ms },
                ..Run::clean(&sc, tmp.join(format!("{case}_loss{loss}_delay{delay_ms}")), 500.0)
            };
            let o = r.go(limit)?;
            println!(
                "{:<7} {:>12} {}",
                format!("{} %", loss * 100.0),
                format!("{delay_ms} ± {jitter_ms} ms"),
                o.columns()
            );
            row.push(FaultCell {
                band: o.f("ne_error_max_last_10pct"),
                final_error: o.f("ne_error_final"),
                time_to_0_05: o.summary["time_to_0_05"].as_f64(),
                failed: o.failure().is_some(),
            });
        }
        cells.push(row);
    }
    if let Some(dir) = &st.figures {
        let rows: Vec<String> = st.losses.iter().map(|l| format!("{} % loss", l * 100.0)).collect();
        let cols: Vec<String> = st.delays.iter().map(|(d, j)| format!("{d} ± {j} ms")).collect();
        write_fault_map(
            dir,
            &format!("real_faults_{case}"),
            &format!("{case}, real processes at 500 Hz: band over the last 10 % (final error, time to 0.05)"),
            &rows,
            &cols,
            &cells,
        )?;
    }
    Ok(())
}

/// The part `restart`: player 3 killed at t = 5 s and started again 2 s later.
fn restart(st: &Study, tmp: &Path, failed: &mut Vec<String>) -> Result<()> {
    let case = &st.fault_case;
    let horizon = st.horizon.max(14.0);
    let sc = shortened(&st.scenarios, case, horizon, tmp)?;
    let reference = lockstep(&sc)?;
    let r = Run { restart: Some((5.0, 2.0)), ..Run::clean(&sc, tmp.join(format!("{case}_restart")), 500.0) };
    let o = r.go(Duration::from_secs_f64(horizon + 90.0))?;
    let silences = &o.summary["realtime"]["silences"];
    // When the run is back within 0.05 for good after the restart.
    let back = silences[0]["back_at"].as_f64();
    let settled = back.and_then(|b| {
        let last_above = o.error.iter().rposition(|e| *e > 0.05)?;
        let t = (last_above + 1) as f64 * o.every;
        (t >= b).then_some(t)
    });
    println!("\n== player 3 killed at t = 5 s (plant time, after the start) and started again 2 s later ({case}, 500 Hz, T = {horizon} s)");
    println!(
        "silences {silences}; max ||x - x*|| {:.3}; back within 0.05 for good at {}{}; final {:.2e}, band {:.2e} (lockstep: {:.2e}){}",
        o.error.iter().copied().fold(0.0, f64::max),
        settled.map_or("never".into(), |t| format!("t = {t:.2} s")),
        match (settled, back) {
            (Some(t), Some(b)) => format!(", {:.2} s after it was heard again", t - b),
            _ => String::new(),
        },
        o.f("ne_error_final"),
        o.f("ne_error_max_last_10pct"),
        reference.f("ne_error_max_last_10pct"),
        o.failure().map_or(String::new(), |f| format!("  FAILED: {f}"))
    );
    if let Some(f) = o.failure() {
        failed.push(format!("restart: {f}"));
    }
    if let Some(dir) = &st.figures {
        write_error_curves(
            dir,
            &format!("real_restart_{case}"),
            &format!("{case}, real processes: player 3 killed at t = 5 s, restarted at 7 s"),
            &[
                Curve { label: "lockstep".into(), dt: reference.every, error: &reference.error },
                Curve { label: "kill and restart".into(), dt: o.every, error: &o.error },
            ],
        )?;
    }
    Ok(())
}

pub fn study(st: &Study) -> Result<()> {
    // SAFETY: geteuid has no preconditions.
    ensure!(unsafe { libc::geteuid() } == 0, "nash_bench realtime needs root (network namespaces, iptables)");
    ensure!(
        Command::new("iptables").arg("--version").output().is_ok_and(|o| o.status.success()),
        "iptables is needed (apt-get install iptables)"
    );
    let tmp = scratch("-realtime")?;
    if let Some(f) = &st.figures {
        std::fs::create_dir_all(f).with_context(|| format!("--figures {}", f.display()))?;
    }
    let limit = Duration::from_secs_f64(st.horizon + 90.0);
    println!("real processes, --mode realtime: the coordinator and five nash_agent processes, each run in a network namespace of its own; T = {} s", st.horizon);
    println!("final: ||x(T) - x*||; band: its max over the last 10 %; t0.05: last time it enters 0.05 for good; ages p50/p99 [ms]; overruns/ticks of player 1");
    let part = |p: &str| st.parts.iter().any(|x| x == p || x == "all");
    let mut failed = Vec::new();
    if part("rates") {
        rates(st, &tmp, limit, &mut failed)?;
    }
    if part("faults") {
        faults(st, &tmp, limit)?;
    }
    if part("restart") {
        restart(st, &tmp, &mut failed)?;
    }
    let _ = std::fs::remove_dir_all(&tmp);
    if !failed.is_empty() {
        println!("\nfailed runs: {}", failed.join("; "));
    }
    Ok(())
}
