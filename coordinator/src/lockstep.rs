//! The coordinator's side of a lockstep run, the same whether the players are in this process
//! or across the network: one round of messages per integrator stage. At each round the
//! coordinator gives every player its measured action x_i, the players exchange estimates with
//! their neighbours and answer their control inputs, and the coordinator advances the plant.
//! The round after the last step is a final evaluation round (stage 0 at t = T) that records
//! the end state and does not integrate.

use nash_agent::integrator::Stepper;
use nash_agent::player::ControlInput;
use nash_agent::scenario::{Method, Scenario};

use crate::plant::Plant;
use crate::record::Recorder;

/// Which round comes next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Round {
    pub step: u64,
    pub stage: usize,
    pub t: f64,
    /// The evaluation round at t = T: players answer but do not integrate.
    pub last: bool,
}

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("the actions diverged (non-finite x) at step {step}, t = {t}")]
    Diverged { step: u64, t: f64 },
    #[error("round {step}.{stage}: {message}")]
    Round { step: u64, stage: usize, message: String },
}

/// The plant, the bookkeeping and the round counter.
pub struct Lockstep {
    pub plant: Plant,
    pub recorder: Recorder,
    method: Method,
    dt: f64,
    steps: u64,
    players: usize,
    dim: usize,
    step: u64,
    stage: usize,
    done: bool,
}

impl Lockstep {
    pub fn new(s: &Scenario, x_star: Vec<f64>) -> Lockstep {
        Lockstep {
            plant: Plant::new(s),
            recorder: Recorder::new(s, x_star),
            method: s.integration.method,
            dt: s.integration.dt,
            steps: s.integration.steps,
            players: s.players,
            dim: s.dim,
            step: 0,
            stage: 0,
            done: false,
        }
    }

    /// The integration step [s].
    pub fn dt(&self) -> f64 {
        self.dt
    }

    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The number of rounds of the whole run (stages × steps + the final evaluation round).
    pub fn total_rounds(&self) -> u64 {
        self.steps * Stepper::stages(self.method) as u64 + 1
    }

    pub fn round(&self) -> Round {
        Round {
            step: self.step,
            stage: self.stage,
            t: Stepper::stage_time(self.method, self.dt, self.step, self.stage),
            last: self.step == self.steps,
        }
    }

    /// x at this round: player i's measured action is `measured()[i*n..(i+1)*n]`.
    pub fn measured(&self) -> &[f64] {
        self.plant.state()
    }

    /// Completes the round with every player's control input (indexed by player) and published
    /// estimates. Returns true when the run is over.
    pub fn complete(&mut self, controls: &[ControlInput], estimates: &[&[f64]]) -> Result<bool, RunError> {
        let r = self.round();
        let n = self.dim;
        if controls.len() != self.players {
            return Err(RunError::Round { step: r.step, stage: r.stage, message: format!("{} control inputs for {} players", controls.len(), self.players) });
        }
        if r.stage == 0 {
            if self.plant.state().iter().any(|v| !v.is_finite()) {
                return Err(RunError::Diverged { step: r.step, t: r.t });
            }
            let z = self.plant.extended_state(r.t);
            let z_hat: Vec<f64> = controls.iter().flat_map(|c| c.z_hat.iter().copied()).collect();
            let x = self.plant.state().to_vec();
            self.recorder.record(r.step, r.last, &x, &z_hat, &z, estimates);
        }
        if r.last {
            self.done = true;
            return Ok(true);
        }
        let mut u = vec![0.0; self.players * n];
        for (i, c) in controls.iter().enumerate() {
            u[i * n..(i + 1) * n].copy_from_slice(&c.u);
        }
        self.plant.advance(r.t, &u);
        self.stage += 1;
        if self.stage == Stepper::stages(self.method) {
            self.stage = 0;
            self.step += 1;
        }
        Ok(false)
    }
}
