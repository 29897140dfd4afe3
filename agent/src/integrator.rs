//! Fixed-step integration of one block of the closed loop, one stage at a time.
//!
//! The closed loop is split in blocks (each player's state, and the plant's x) that live in
//! different processes in a distributed run. A [`Stepper`] advances one block; the blocks
//! exchange values at every stage, so RK4 is over the whole closed loop and no value is held
//! constant for a whole step. Because every block does exactly the same floating-point
//! operations wherever it runs, a lockstep distributed run reproduces the in-process run bit for
//! bit.

use serde::{Deserialize, Serialize};

/// The integrator of the closed loop (fixed step): explicit Euler or classical RK4. A scenario
/// names it in `integration.method` (`euler`, `rk4`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    Euler,
    Rk4,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Euler => "euler",
            Method::Rk4 => "rk4",
        }
    }
}

/// Advances one block of the state through the stages of explicit Euler or classical RK4.
#[derive(Debug, Clone)]
pub struct Stepper {
    method: Method,
    dt: f64,
    /// The state at the start of the step.
    start: Vec<f64>,
    /// The state at the current stage.
    stage_state: Vec<f64>,
    /// Stage derivatives k1..k4.
    k: [Vec<f64>; 4],
    stage: usize,
}

impl Stepper {
    pub fn new(method: Method, dt: f64, initial: Vec<f64>) -> Stepper {
        let len = initial.len();
        Stepper {
            method,
            dt,
            stage_state: initial.clone(),
            start: initial,
            k: std::array::from_fn(|_| vec![0.0; len]),
            stage: 0,
        }
    }

    /// Number of stages per step: 1 (Euler) or 4 (RK4).
    pub fn stages(method: Method) -> usize {
        match method {
            Method::Euler => 1,
            Method::Rk4 => 4,
        }
    }

    /// The time of stage `s` of the step that starts at step index `step`: t_k + c_s dt, with
    /// t_k = k dt (not accumulated, so every process computes the same value).
    pub fn stage_time(method: Method, dt: f64, step: u64, s: usize) -> f64 {
        let t = step as f64 * dt;
        match (method, s) {
            (Method::Rk4, 1) | (Method::Rk4, 2) => t + 0.5 * dt,
            (Method::Rk4, 3) => t + dt,
            _ => t,
        }
    }

    /// The stage currently expected (0-based).
    pub fn stage(&self) -> usize {
        self.stage
    }

    /// The state at the current stage.
    #[inline]
    pub fn state(&self) -> &[f64] {
        &self.stage_state
    }

    /// The state at the start of the current step.
    pub fn step_start(&self) -> &[f64] {
        &self.start
    }

    /// Feeds the derivative at the current stage and moves to the next stage (or finishes the
    /// step: RK4 x+ = x + dt/6 (k1 + 2 k2 + 2 k3 + k4); Euler x+ = x + dt k1).
    #[inline]
    pub fn feed(&mut self, derivative: &[f64]) {
        self.k[self.stage].copy_from_slice(derivative);
        self.advance();
    }

    /// The state at the current stage, and where its derivative goes: for a block that computes
    /// the derivative in place, then calls [`Stepper::advance`] (what [`Stepper::feed`] does
    /// without the copy).
    #[inline]
    pub fn stage_and_derivative(&mut self) -> (&[f64], &mut [f64]) {
        (&self.stage_state, &mut self.k[self.stage])
    }

    /// Moves to the next stage with the derivative written through [`Stepper::stage_and_derivative`].
    #[inline]
    pub fn advance(&mut self) {
        let s = self.stage;
        let dt = self.dt;
        match self.method {
            Method::Euler => {
                for ((x, y), k) in self.start.iter_mut().zip(&mut self.stage_state).zip(&self.k[0]) {
                    *x += dt * k;
                    *y = *x;
                }
                self.stage = 0;
            }
            Method::Rk4 => {
                if s < 3 {
                    let c = if s < 2 { 0.5 * dt } else { dt };
                    for ((y, x), k) in self.stage_state.iter_mut().zip(&self.start).zip(&self.k[s]) {
                        *y = x + c * k;
                    }
                    self.stage = s + 1;
                } else {
                    let h = dt / 6.0;
                    let len = self.start.len();
                    let (x, y) = (&mut self.start[..len], &mut self.stage_state[..len]);
                    let [k0, k1, k2, k3] = &self.k;
                    let (k0, k1, k2, k3) = (&k0[..len], &k1[..len], &k2[..len], &k3[..len]);
                    for (c, (x, y)) in x.iter_mut().zip(y.iter_mut()).enumerate() {
                        *x += h * (k0[c] + 2.0 * k1[c] + 2.0 * k2[c] + k3[c]);
                        *y = *x;
                    }
                    self.stage = 0;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn integrate(method: Method, dt: f64, steps: u64) -> f64 {
        // dx/dt = -x + t, x(0) = 1: x(t) = t - 1 + 2 e^{-t}
        let mut s = Stepper::new(method, dt, vec![1.0]);
        for step in 0..steps {
            for st in 0..Stepper::stages(method) {
                let t = Stepper::stage_time(method, dt, step, st);
                let d = [-s.state()[0] + t];
                s.feed(&d);
            }
        }
        s.state()[0]
    }

    #[test]
    fn orders_of_accuracy() {
        let exact = 1.0 - 1.0 + 2.0 * (-1.0f64).exp();
        let e1 = (integrate(Method::Euler, 0.01, 100) - exact).abs();
        let e2 = (integrate(Method::Euler, 0.005, 200) - exact).abs();
        assert!((e1 / e2 - 2.0).abs() < 0.1, "Euler is first order: ratio {}", e1 / e2);
        let r1 = (integrate(Method::Rk4, 0.1, 10) - exact).abs();
        let r2 = (integrate(Method::Rk4, 0.05, 20) - exact).abs();
        assert!((r1 / r2 - 16.0).abs() < 1.5, "RK4 is fourth order: ratio {}", r1 / r2);
    }
}
