//! The summary of a distributed run (`summary.json`), from what the machine that ran it hands
//! back: the metrics of its records ([`Recorder::summary`](crate::record::Recorder)) and what that
//! kind of run adds. A lockstep run ([`distributed`]): its rounds, retransmissions, messages and
//! pacing; a real-time run ([`realtime`]): its messages, its real-time part and the comparison
//! with its lockstep reference. (An in-process run's is
//! [`Finished::summary`](crate::sim::in_process::Finished::summary), in the layer below.)

use nash_agent::{NashEquilibrium, Scenario};

use crate::proto::{lockstep, realtime};
use crate::run::reference::Reference;
use crate::summary::{PlayerGains, Summary};

/// The summary of a distributed lockstep run (`mode` `distributed`).
///
/// Summarised as the players ran it: with the gains they said when they joined.
pub fn distributed(s: &Scenario, nash: &NashEquilibrium, run: &lockstep::Run) -> Summary {
    let ran = run.as_ran(s);
    let mut summary = run.lockstep.recorder.summary(&ran, "distributed", run.wall_seconds, nash);
    summary.player_gains = PlayerGains::of(s, &ran);
    summary.messages = Some(run.messages.clone());
    summary.rounds = Some(run.rounds);
    summary.rounds_per_second = Some(run.rounds as f64 / run.wall_seconds.max(1e-9));
    summary.retransmissions = Some(run.retransmissions);
    summary.real_time_factor_achieved = Some(run.real_time_factor_achieved);
    summary.pacing = run.pacing.clone();
    summary.failure = run.failure.clone();
    summary
}

/// The summary of a real-time run (`mode` `realtime`), compared with its lockstep `reference`
/// if it has one. Its real-time factor is the plant's time over the wall time.
/// Summarised as the players ran it: with the gains they said when they joined (the reference
/// must have run the same ones: [`Reference::compare`] says when it did not).
pub fn realtime(s: &Scenario, nash: &NashEquilibrium, run: &realtime::Run, reference: Option<&Reference>) -> Summary {
    let ran = run.as_ran(s);
    let mut summary = run.recorder.summary(&ran, "realtime", run.wall_seconds, nash);
    summary.player_gains = PlayerGains::of(s, &ran);
    summary.messages = Some(run.messages.clone());
    summary.real_time_factor_achieved =
        Some(summary.steps_completed as f64 * s.integration.dt / run.wall_seconds.max(1e-9));
    summary.failure = run.failure.clone();
    summary.realtime = Some(run.summary.clone());
    summary.robots = s.plant.external.clone();
    summary.reference = reference.map(|r| r.compare(&summary));
    summary
}

#[cfg(test)]
pub(crate) mod tests {
    use nash_msgs::{Control, Peer};

    use super::*;
    use crate::proto::Machine;
    use crate::sim::in_process;
    use crate::summary::{MessageCounts, Pacing};

    /// Example 1 (RISE) to `horizon`, with x*.
    pub(crate) fn scenario(horizon: f64) -> (Scenario, NashEquilibrium) {
        let s = crate::fixtures::example1_rise(horizon);
        let nash = crate::fixtures::nash(&s);
        (s, nash)
    }

    /// A lockstep run as the machine hands it back at the end: the in-process run's records
    /// (bit-equal to a distributed run's), with a distributed run's counters and pacing.
    pub(crate) fn distributed_run(s: &Scenario, nash: &NashEquilibrium) -> lockstep::Run {
        let done = in_process::run(s, nash.x.clone(), |_, _| {});
        lockstep::Run {
            lockstep: done.lockstep,
            wall_seconds: 2.5,
            rounds: 4 * s.integration.steps + 1,
            retransmissions: 7,
            messages: MessageCounts {
                sent: 40_012,
                received: 40_010,
                refused: 2,
                refused_by_kind: [("control from an unpinned participant".to_string(), 2)].into(),
            },
            failure: None,
            interrupted: false,
            real_time_factor_achieved: 0.8,
            pacing: Some(Pacing { requested: 1.0, overruns: 3, max_lag_seconds: 0.25, warned: true }),
            gains: vec![None; s.players],
        }
    }

    /// A distributed run whose players never joined: the machine's own account of it, with no
    /// records at all.
    pub(crate) fn unjoined_run(s: &Scenario, nash: &NashEquilibrium) -> lockstep::Run {
        let t0 = 0.0;
        let mut m = lockstep::Coordinator::new(s, nash.x.clone(), lockstep::Config::new("r".into()), t0);
        // Every tick it asks for, to its start-up timeout (60 s) and the end.
        let mut now = t0;
        while let Some(t) = m.poll_timeout() {
            now = t;
            m.handle_timeout(now);
            while m.poll_transmit().is_some() {}
        }
        assert!(now - t0 >= 60.0);
        m.finish(now)
    }

    /// A real-time run in virtual time to its horizon `s` (short of example 1's divergence at
    /// 1.726 s without control), every player joined at 0 and sending u = 0 every 10 ms until
    /// `silent_from` [s].
    pub(crate) fn realtime_run(s: &Scenario, nash: &NashEquilibrium, silent_from: f64) -> realtime::Run {
        let mut m = crate::proto::realtime::tests::started_with(s, nash.x.clone(), realtime::Config::new("r".into()));
        let (np, n) = (s.players, s.dim);
        let mut k = 1;
        while let Some(t) = m.poll_timeout() {
            while m.poll_transmit().is_some() {}
            let next_control = k as f64 * 0.01;
            if next_control < t.min(silent_from) {
                for p in 1..=np {
                    let c = Control {
                        run_id: "r".into(),
                        player: p as u32,
                        step: 0,
                        stage: 0,
                        u: vec![0.0; n],
                        z_hat: vec![0.0; n],
                        estimates: s.initial_action.clone(),
                        stamp: next_control,
                    };
                    m.handle_control(next_control, p - 1, Peer([p as u8; 12]), c);
                }
                k += 1;
            } else {
                m.handle_timeout(t);
            }
        }
        let end = m.horizon() + 1.0;
        m.finish(end)
    }

    #[test]
    fn a_distributed_runs_summary_has_its_records_counters_and_pacing() {
        let (s, nash) = scenario(0.5);
        let run = distributed_run(&s, &nash);
        let summary = distributed(&s, &nash, &run);
        let (in_process, _) = in_process::run_scenario(&s).unwrap();
        assert_eq!(summary.mode, "distributed");
        // The records' metrics, as the in-process run has them.
        assert_eq!(summary.final_action, in_process.final_action);
        assert_eq!(summary.ne_error_max_last_10pct, in_process.ne_error_max_last_10pct);
        assert_eq!((summary.steps, summary.steps_completed), (500, 500));
        assert_eq!(summary.wall_seconds, 2.5);
        assert_eq!(summary.rounds, Some(2001));
        assert_eq!(summary.rounds_per_second, Some(2001.0 / 2.5));
        assert_eq!(summary.retransmissions, Some(7));
        assert_eq!(summary.real_time_factor_achieved, Some(0.8));
        let m = summary.messages.as_ref().unwrap();
        assert_eq!((m.sent, m.received, m.refused), (40_012, 40_010, 2));
        assert_eq!(m.refused_by_kind, run.messages.refused_by_kind);
        assert_eq!(summary.pacing, run.pacing);
        assert!(summary.realtime.is_none() && summary.reference.is_none() && summary.failure.is_none());
        let human = summary.human();
        assert!(human.contains("2001 lockstep rounds (800 rounds/s, 7 retransmitted)"), "{human}");
        assert!(human.contains("(asked 1; 3 steps late, at most 0.250 s behind)"), "{human}");
        assert!(
            human.contains("messages: 40012 sent, 40010 received, 2 refused (control from an unpinned participant: 2)"),
            "{human}"
        );
    }

    #[test]
    fn a_distributed_run_nobody_joined_is_summarised_with_its_failure_and_no_records() {
        let (s, nash) = scenario(0.5);
        let summary = distributed(&s, &nash, &unjoined_run(&s, &nash));
        let failure = summary.failure.as_deref().unwrap();
        assert!(failure.contains("did not join"), "{failure}");
        assert_eq!((summary.steps_completed, summary.wall_seconds, summary.rounds), (0, 0.0, Some(0)));
        assert!(summary.ne_error_final.is_nan() && summary.consensus_error_final.is_nan());
        // No figure of merit that looks settled: null, and said first that it failed.
        assert_eq!((summary.time_to_0_05, summary.time_to_0_01), (None, None));
        assert!(summary.ne_error_max_last_10pct.is_nan() && summary.observer_error_max_last_10pct.is_nan());
        let human = summary.human();
        assert!(human.starts_with("FAILED: players [1, 2, 3, 4, 5] did not join"), "{human}");
        assert!(failure.contains("start each missing player: nash_agent --scenario"), "{failure}");
        assert!(human.contains("no step integrated") && !human.contains("settles"), "{human}");
        // And no figure: none drawn, and an earlier run's in the directory removed.
        let dir = std::env::temp_dir().join(format!("nash-unjoined-figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("ne_error.png"), b"an earlier run's").unwrap();
        let run = unjoined_run(&s, &nash);
        let figures = crate::output::plot::write_figures(&s, &run.lockstep.recorder, None, &dir).unwrap();
        assert!(figures.is_empty() && std::fs::read_dir(&dir).unwrap().next().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_realtime_runs_summary_has_its_real_time_part_and_its_reference() {
        let (s, nash) = scenario(0.5);
        let run = realtime_run(&s, &nash, f64::INFINITY);
        assert!(run.failure.is_none(), "{:?}", run.failure);
        let reference = Reference::in_process(&s, &nash);
        let summary = realtime(&s, &nash, &run, Some(&reference));
        assert_eq!(summary.mode, "realtime");
        assert_eq!(summary.steps_completed, 500);
        assert_eq!(summary.wall_seconds, run.wall_seconds);
        assert_eq!(summary.real_time_factor_achieved, Some(500.0 * 0.001 / run.wall_seconds));
        assert!((summary.real_time_factor_achieved.unwrap() - 1.0).abs() < 1e-9, "{summary:?}");
        assert_eq!(summary.realtime.as_ref(), Some(&run.summary));
        assert!(run.summary.controls_applied >= 5 * 49, "{:?}", run.summary);
        let m = summary.messages.as_ref().unwrap();
        assert_eq!((m.sent, m.received, m.refused), (run.messages.sent, run.messages.received, 0));
        assert!(summary.rounds.is_none() && summary.pacing.is_none());
        let c = summary.reference.as_ref().unwrap();
        assert_eq!(c.source, crate::run::reference::IN_PROCESS);
        assert_eq!(c.ne_error_max_last_10pct, reference.ne_error_max_last_10pct);
        assert_eq!(c.band_ratio, summary.ne_error_max_last_10pct / reference.ne_error_max_last_10pct);
        assert!(summary.human().contains("lockstep reference (in-process lockstep)"), "{}", summary.human());
        // Without a reference (`--no-reference`), none.
        assert!(realtime(&s, &nash, &run, None).reference.is_none());
    }

    #[test]
    fn a_realtime_run_with_players_silent_at_the_end_is_summarised_with_its_failure() {
        // Silent from 0.1 s, longer than the hold (0.5 s) before the end at 1 s.
        let (s, nash) = scenario(1.0);
        let run = realtime_run(&s, &nash, 0.1);
        let summary = realtime(&s, &nash, &run, None);
        let failure = summary.failure.as_deref().unwrap_or_default();
        assert!(failure.contains("silent at the end of the run"), "{failure}");
        assert_eq!(summary.realtime.as_ref().unwrap().silences.len(), 5, "{:?}", summary.realtime);
        assert_eq!(summary.steps_completed, 1000);
        assert!(summary.human().contains("FAILED: player 1, player 2"), "{}", summary.human());
    }

    /// A diverging lockstep run: example 1 (PI) with Euler steps of 0.1 s and σ = 1000.
    fn diverging() -> (Scenario, NashEquilibrium) {
        let text = include_str!("../../../launch_scripts/scenarios/example1_pi.yaml")
            .replace("  method: rk4", "  method: euler")
            .replace("  dt: 0.001", "  dt: 0.1")
            .replace("  sigma: 200", "  sigma: 1000")
            .replace("  output_every: 0.01", "  output_every: 0.1");
        let s = Scenario::from_yaml(&text, "example1_pi diverging (test)").unwrap();
        let nash =
            nash_agent::Game { players: s.players, dim: s.dim, costs: &s.costs }.solve_nash(&s.initial_action).unwrap();
        (s, nash)
    }

    /// Every key of `summary.json` as a path: `messages.sent`, `realtime.players[].ticks`. The
    /// keys of `refused_by_kind` are data (kinds of refusal), not fields.
    pub(crate) fn key_paths(v: &serde_json::Value, prefix: &str, out: &mut std::collections::BTreeSet<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                    out.insert(path.clone());
                    if k != "refused_by_kind" {
                        key_paths(v, &path, out);
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|v| key_paths(v, &format!("{prefix}[]"), out)),
            _ => {}
        }
    }

    /// The keys of `summary.json` that docs/outputs.md does not name (each must appear there in
    /// backquotes, as its path: `messages.sent`).
    pub(crate) fn undocumented(summary: &Summary) -> Vec<String> {
        let docs = include_str!("../../../docs/outputs.md");
        let mut keys = std::collections::BTreeSet::new();
        key_paths(&serde_json::to_value(summary).unwrap(), "", &mut keys);
        keys.into_iter().filter(|k| !docs.contains(&format!("`{k}`"))).collect()
    }

    #[test]
    fn every_key_of_every_kind_of_summary_json_is_in_the_docs() {
        let (s, nash) = scenario(0.5);
        let reference = Reference::in_process(&s, &nash);
        let mut rt = realtime(&s, &nash, &realtime_run(&s, &nash, 0.1), Some(&reference));
        let secured = Some(crate::summary::Secured { enclave: "/nash/coordinator".into(), strategy: "Enforce".into() });
        rt.security = secured.clone();
        let robots = Scenario::from_yaml(
            include_str!("../../../launch_scripts/scenarios/example1_pi_mujoco.yaml"),
            "example1_pi_mujoco (test)",
        )
        .unwrap();
        rt.robots = robots.plant.external.clone();
        let rs = rt.realtime.as_mut().unwrap();
        rs.silences.push(crate::summary::Silence { player: 2, zeroed_at: 0.2, back_at: Some(0.3) });
        rs.suspensions.push(crate::summary::Suspension { at: 0.1, seconds: 1.5 });
        let mut missing = std::collections::BTreeSet::new();
        for summary in [
            in_process::run_scenario(&s).unwrap().0,
            distributed(&s, &nash, &distributed_run(&s, &nash)),
            distributed(&s, &nash, &unjoined_run(&s, &nash)),
            rt,
        ] {
            missing.extend(undocumented(&summary));
        }
        assert!(missing.is_empty(), "summary.json keys that docs/outputs.md does not describe: {missing:?}");
    }

    #[test]
    fn every_kind_of_summary_json_reads_back_as_written() {
        let (s, nash) = scenario(0.5);
        let (s1, nash1) = scenario(1.0);
        let (s2, nash2) = scenario(2.0);
        let (sd, nashd) = diverging();
        let reference = Reference::in_process(&s, &nash);
        let diverged = in_process::run(&sd, nashd.x.clone(), |_, _| {});
        // What JSON cannot write (null), where a run can have it: a diverged state, a metric of no
        // records, a band ratio of 0/0.
        let mut unwritable = realtime(&s, &nash, &realtime_run(&s, &nash, f64::INFINITY), Some(&reference));
        unwritable.final_action[3] = f64::INFINITY;
        unwritable.nash_equilibrium[0] = f64::NAN;
        unwritable.ne_error_final = f64::NEG_INFINITY;
        unwritable.reference.as_mut().unwrap().band_ratio = f64::NAN;
        unwritable.realtime.as_mut().unwrap().age_control.max = f64::INFINITY;
        let kinds = [
            ("in process", in_process::run_scenario(&s).unwrap().0),
            ("in process, diverged", diverged.summary(&sd, &nashd)),
            ("distributed, paced", distributed(&s, &nash, &distributed_run(&s, &nash))),
            ("distributed, nobody joined", distributed(&s, &nash, &unjoined_run(&s, &nash))),
            (
                "real time, with its reference",
                realtime(&s, &nash, &realtime_run(&s, &nash, f64::INFINITY), Some(&reference)),
            ),
            ("real time, players silent", realtime(&s1, &nash1, &realtime_run(&s1, &nash1, 0.1), None)),
            ("real time, diverged", realtime(&s2, &nash2, &realtime_run(&s2, &nash2, 0.0), None)),
            ("numbers JSON cannot write", unwritable),
        ];
        let dir = std::env::temp_dir().join(format!("nash-summaries-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (k, (kind, summary)) in kinds.iter().enumerate() {
            // As the binary writes it.
            let text = serde_json::to_string_pretty(summary).unwrap() + "\n";
            let sp = dir.join(format!("summary{k}.json"));
            std::fs::write(&sp, &text).unwrap();
            let read = Summary::read(&sp).unwrap_or_else(|e| panic!("{kind}: {e}"));
            assert_eq!(serde_json::to_string_pretty(&read).unwrap() + "\n", text, "{kind}");
            assert_eq!(
                (&read.mode, &read.failure, read.steps_completed),
                (&summary.mode, &summary.failure, summary.steps_completed),
                "{kind}"
            );
            assert_eq!(read.final_action.len(), summary.final_action.len(), "{kind}");
            for (a, b) in read.final_action.iter().zip(&summary.final_action) {
                assert!(a == b || (a.is_nan() && !b.is_finite()), "{kind}: {a} read for {b}");
            }
        }
        // The failed kinds are what they say, and have what JSON cannot write.
        assert!(kinds[1].1.failure.as_deref().unwrap().contains("diverged"), "{:?}", kinds[1].1.failure);
        assert!(kinds[3].1.ne_error_final.is_nan() && kinds[3].1.consensus_error_final.is_nan());
        let rt = &kinds[6].1;
        assert!(rt.failure.as_deref().unwrap().contains("diverged"), "{:?}", rt.failure);
        let read = Summary::read(&dir.join("summary7.json")).unwrap();
        assert!(read.final_action[3].is_nan() && read.nash_equilibrium[0].is_nan() && read.ne_error_final.is_nan());
        assert!(read.reference.unwrap().band_ratio.is_nan() && read.realtime.unwrap().age_control.max.is_nan());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
