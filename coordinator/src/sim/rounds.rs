//! The coordinator's side of a lockstep run, the same whether the players are in this process
//! or across the network: one round of messages per integrator stage. At each round the
//! coordinator gives every player its measured action x_i, the players exchange estimates with
//! their neighbours and answer their control inputs, and the coordinator advances the plant.
//! The round after the last step is a final evaluation round (stage 0 at t = T) that records
//! the end state and does not integrate.

use nash_agent::integrator::Method;
use nash_agent::integrator::Stepper;
use nash_agent::player::ControlInput;
use nash_agent::scenario::Scenario;

use crate::record::Recorder;
use crate::sim::plant::Plant;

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
    #[error("the run diverged at step {step} (t = {t} s): {what} (every value must stay finite and within ±{DIVERGENCE_BOUND:e}; docs/protocol.md, \"The round protocol\")")]
    Diverged { step: u64, t: f64, what: String },
    #[error("round {step}.{stage}: {message}")]
    Round { step: u64, stage: usize, message: String },
}

/// Every value of a run (x, u, ẑ, the published estimates) must stay within ±this: beyond it the
/// closed loop has diverged (the paper's examples stay below 100; a value of 1e12 has lost every
/// digit of a unit-scale perturbation, and squaring it would overflow soon after).
pub const DIVERGENCE_BOUND: f64 = 1e12;

/// Are all values of `v` finite and within the bound? (Branch-free: NaN fails the comparison.)
#[inline]
fn within_bounds(v: &[f64]) -> bool {
    v.iter().fold(true, |ok, x| ok & (x.abs() <= DIVERGENCE_BOUND))
}

/// The first value of `v` that is not finite or is beyond the bound.
fn out_of_bounds(v: &[f64]) -> Option<(usize, f64)> {
    v.iter().copied().enumerate().find(|&(_, x)| !x.is_finite() || x.abs() > DIVERGENCE_BOUND)
}

/// The divergence of the state `x` at step `step` (time `t`, kept to the nanosecond for a
/// readable message): its first value that is not finite or is beyond the bound. The one check
/// of both clocks (a lockstep round, a real-time plant step).
pub fn diverged_state(step: u64, t: f64, x: &[f64]) -> Option<RunError> {
    let (c, v) = out_of_bounds(x)?;
    Some(RunError::Diverged { step, t: (t * 1e9).round() / 1e9, what: format!("x[{c}] = {v:e}") })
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
    /// Scratch, reused every round: u, ẑ and z (N·n values each).
    u: Vec<f64>,
    z_hat: Vec<f64>,
    z: Vec<f64>,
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
            u: vec![0.0; s.players * s.dim],
            z_hat: vec![0.0; s.players * s.dim],
            z: vec![0.0; s.players * s.dim],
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
    /// estimates y_i (indexed by player). Returns true when the run is over.
    pub fn complete<E: AsRef<[f64]>>(&mut self, controls: &[ControlInput], estimates: &[E]) -> Result<bool, RunError> {
        let r = self.round();
        let n = self.dim;
        if controls.len() != self.players {
            return Err(RunError::Round {
                step: r.step,
                stage: r.stage,
                message: format!("{} control inputs for {} players", controls.len(), self.players),
            });
        }
        // t to the nanosecond, for a readable message.
        let diverged = |what: String| Err(RunError::Diverged { step: r.step, t: (r.t * 1e9).round() / 1e9, what });
        // One pass over every value; the search for the culprit only when it fails. The estimates
        // (N·N·n values) are checked at stage 0, where a distributed run carries them (a value
        // that diverges inside a step reaches x and u at once, and the next stage 0).
        let estimates = if r.stage == 0 { estimates } else { &estimates[..0] };
        let within = within_bounds(self.plant.state())
            & controls.iter().fold(true, |ok, c| ok & within_bounds(&c.u) & within_bounds(&c.z_hat))
            & estimates.iter().fold(true, |ok, e| ok & within_bounds(e.as_ref()));
        if let Some(e) = diverged_state(r.step, r.t, self.plant.state()).filter(|_| !within) {
            return Err(e);
        }
        for c in controls.iter().filter(|_| !within) {
            if let Some((a, v)) = out_of_bounds(&c.u) {
                return diverged(format!("player {}'s control input u[{a}] = {v:e}", c.player + 1));
            }
            if let Some((a, v)) = out_of_bounds(&c.z_hat) {
                return diverged(format!("player {}'s observer estimate ẑ[{a}] = {v:e}", c.player + 1));
            }
        }
        for (i, e) in estimates.iter().enumerate().filter(|_| !within) {
            if let Some((a, v)) = out_of_bounds(e.as_ref()) {
                return diverged(format!("player {}'s consensus estimate y[{a}] = {v:e}", i + 1));
            }
        }
        if r.stage == 0 {
            self.plant.extended_state(r.t, &mut self.z);
            for (zh, &v) in self.z_hat.iter_mut().zip(controls.iter().flat_map(|c| &c.z_hat[..n])) {
                *zh = v;
            }
            self.recorder.record(r.step, r.last, self.plant.state(), &self.z_hat, &self.z, estimates);
        }
        if r.last {
            self.done = true;
            return Ok(true);
        }
        // Value by value: a copy call per player costs more than the copy.
        for (u, &v) in self.u.iter_mut().zip(controls.iter().flat_map(|c| &c.u[..n])) {
            *u = v;
        }
        self.plant.advance(r.t, &self.u);
        self.stage += 1;
        if self.stage == Stepper::stages(self.method) {
            self.stage = 0;
            self.step += 1;
        }
        Ok(false)
    }
}
