//! The in-process simulator: N players and the plant in one loop, exchanging exactly the values
//! a distributed run exchanges, stage by stage, so that a lockstep distributed run reproduces it
//! bit for bit.

use std::time::Instant;

use nash_agent::player::{ControlInput, Estimates, Player};
use nash_agent::scenario::Scenario;

use crate::sim::rounds::{Lockstep, RunError};

/// A finished run: to its horizon, or to the round where it failed.
pub struct Finished {
    pub lockstep: Lockstep,
    pub wall_seconds: f64,
    /// Why the run stopped early (its records end there).
    pub failure: Option<RunError>,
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
pub fn run_scenario(s: &Scenario) -> Result<(crate::Summary, Finished), InProcessError> {
    let game = nash_agent::Game { players: s.players, dim: s.dim, costs: &s.costs };
    let nash = game.solve_nash(&s.initial_action)?;
    let done = run(s, nash.x.clone(), |_, _| {});
    let mut summary = done.lockstep.recorder.summary(s, "in_process", done.wall_seconds, &nash);
    summary.failure = done.failure.as_ref().map(|e| e.to_string());
    Ok((summary, done))
}
