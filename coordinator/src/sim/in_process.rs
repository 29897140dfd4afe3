//! The in-process simulator: N players and the plant in one loop, exchanging exactly the values
//! a distributed run exchanges, stage by stage, so that a lockstep distributed run reproduces it
//! bit for bit.

use std::time::Instant;

use nash_agent::player::{ControlInput, Estimates, Player};
use nash_agent::scenario::Scenario;

use crate::sim::rounds::{Lockstep, RunError};
use crate::summary::Summary;

/// A finished run: to its horizon, or to the round where it failed.
pub struct Finished {
    pub lockstep: Lockstep,
    pub wall_seconds: f64,
    /// Why the run stopped early (its records end there).
    pub failure: Option<RunError>,
}

impl Finished {
    /// The run's summary (`mode` `in_process`), with why it failed if it did.
    pub fn summary(&self, s: &Scenario, nash: &nash_agent::NashEquilibrium) -> Summary {
        let mut summary = self.lockstep.recorder.summary(s, "in_process", self.wall_seconds, nash);
        summary.failure = self.failure.as_ref().map(|e| e.to_string());
        summary
    }
}

/// Runs the scenario to its horizon, or until it fails. `progress` is called once per simulated
/// second with (t, ||x - x*||).
pub fn run(s: &Scenario, x_star: Vec<f64>, progress: impl FnMut(f64, f64)) -> Finished {
    let start = Instant::now();
    let mut ls = Lockstep::new(s, x_star);
    let failure = run_rounds(s, &mut ls, progress).err();
    Finished { lockstep: ls, wall_seconds: start.elapsed().as_secs_f64(), failure }
}

fn run_rounds(s: &Scenario, ls: &mut Lockstep, mut progress: impl FnMut(f64, f64)) -> Result<(), RunError> {
    let mut players: Vec<Player> = (0..s.players).map(|i| Player::new(s.player_spec(i))).collect();
    let n = s.dim;
    let every = (1.0 / s.integration.dt).round().max(1.0) as u64;
    // Every buffer of the loop, allocated once: what each player publishes (indexed by player)
    // and answers.
    let mut published: Vec<Estimates> =
        players.iter().map(|p| p.estimates(&s.initial_action[p.index() * n..(p.index() + 1) * n])).collect();
    let mut controls: Vec<ControlInput> =
        (0..s.players).map(|i| ControlInput { player: i, u: vec![0.0; n], z_hat: vec![0.0; n] }).collect();
    loop {
        let r = ls.round();
        let x = ls.measured();
        for ((p, e), x_i) in players.iter().zip(&mut published).zip(x.chunks_exact(n)) {
            p.estimates_into(x_i, e);
        }
        for ((p, c), x_i) in players.iter_mut().zip(&mut controls).zip(x.chunks_exact(n)) {
            p.evaluate_into(r.t, x_i, &published, c).map_err(|e| RunError::Round {
                step: r.step,
                stage: r.stage,
                message: e.to_string(),
            })?;
        }
        if !r.last {
            for p in &mut players {
                p.commit();
            }
        }
        if r.stage == 0 && r.step.is_multiple_of(every) {
            let e = crate::record::distance(x, &ls.recorder.x_star);
            progress(r.t, e);
        }
        if ls.complete(&controls, &published)? {
            break;
        }
    }
    Ok(())
}

/// Why a scenario could not be run in process.
#[derive(Debug, thiserror::Error)]
pub enum InProcessError {
    #[error(transparent)]
    Nash(#[from] nash_agent::game::NashError),
}

/// Solves for x*, runs the scenario in process and summarises it; a run that failed has its
/// `failure` in the summary.
pub fn run_scenario(s: &Scenario) -> Result<(Summary, Finished), InProcessError> {
    let game = nash_agent::Game { players: s.players, dim: s.dim, costs: &s.costs };
    let nash = game.solve_nash(&s.initial_action)?;
    let done = run(s, nash.x.clone(), |_, _| {});
    Ok((done.summary(s, &nash), done))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::grid_time;

    fn scenario(horizon: f64) -> Scenario {
        crate::fixtures::example1_rise(horizon)
    }

    #[test]
    fn a_run_shorter_than_one_period_has_no_last_period_maximum() {
        let s = scenario(4.0);
        let p = s.integration.period.expect("example 1 has a period");
        assert!(p > 4.0);
        let (summary, _) = run_scenario(&s).unwrap();
        assert_eq!(summary.ne_error_max_last_period, None);
        let json = serde_json::to_value(&summary).unwrap();
        assert!(json["ne_error_max_last_period"].is_null());
        assert!(summary.human().contains("no full period"), "{}", summary.human());
        // A run of one period and a bit has one.
        let s = scenario(7.0);
        let (summary, done) = run_scenario(&s).unwrap();
        let m = summary.ne_error_max_last_period.unwrap();
        let rec = &done.lockstep.recorder;
        let first = (7.0 - p) / s.integration.dt;
        let want =
            rec.ne_errors.iter().enumerate().filter(|(k, _)| *k as f64 >= first).map(|(_, &e)| e).fold(0.0, f64::max);
        assert_eq!(m, want);
        assert!(m < rec.ne_errors[0], "the start-up error is not in the last period");
    }

    #[test]
    fn the_summary_and_the_trajectory_have_no_float_noise_in_times() {
        let s = scenario(3.0);
        let (summary, done) = run_scenario(&s).unwrap();
        let json = serde_json::to_string(&summary).unwrap();
        for key in ["time_to_0_05", "time_to_0_01"] {
            let v = serde_json::to_value(&summary).unwrap()[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key} is reached in 3 s"));
            let text = format!("{v}");
            let decimals = text.split_once('.').map_or(0, |(_, d)| d.len());
            assert!(decimals <= 3, "{key} = {text} in {json}");
            let k = (v / s.integration.dt).round();
            assert_eq!(v, grid_time(k as u64, s.integration.dt), "{key} is on the grid");
        }
        let dir = std::env::temp_dir().join(format!("nash-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("trajectory.csv");
        done.lockstep.recorder.write_csv(&s, &csv).unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        let ts: Vec<&str> = text.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
        assert_eq!(ts.len(), 301);
        for (n, t) in ts.iter().enumerate() {
            let decimals = t.split_once('.').map_or(0, |(_, d)| d.len());
            assert!(decimals <= 2, "row {n}: t = {t}");
            assert_eq!(t.parse::<f64>().unwrap(), grid_time(n as u64 * 10, 0.001));
        }
        assert_eq!(ts[35], "0.35");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
