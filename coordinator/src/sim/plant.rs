//! The plant of eq15 / fis_un: dx_i/dt = u_i + g_i(x) + d_i(t), with the unmodeled terms g_i and
//! disturbances d_i that the players never see. ς is folded into the scenario: a scenario
//! without `plant.unmodeled` is the ς = 0 case.

use nash_agent::integrator::Stepper;
use nash_agent::program::Registers;
use nash_agent::scenario::{PlantSpec, Scenario};

/// eq15: the rate of one action coordinate, u + g + d.
#[inline]
pub fn action_rate(u: f64, g: f64, d: f64) -> f64 {
    u + g + d
}

/// The physical system the players act on.
#[derive(Debug, Clone)]
pub struct Plant {
    spec: PlantSpec,
    stepper: Stepper,
    /// N·n.
    coordinates: usize,
    /// g(x) then d(t) (2·N·n values) at the current stage, for the time in `terms_at`.
    terms: Vec<f64>,
    terms_at: Option<u64>,
    regs: Registers,
}

impl Plant {
    pub fn new(s: &Scenario) -> Plant {
        let nd = s.players * s.dim;
        Plant {
            stepper: Stepper::new(s.integration.method, s.integration.dt, s.initial_action.clone()),
            coordinates: nd,
            terms: vec![0.0; 2 * nd],
            terms_at: None,
            regs: s.plant.terms.registers(),
            spec: s.plant.clone(),
        }
    }

    /// x at the current stage: what the players measure.
    pub fn state(&self) -> &[f64] {
        self.stepper.state()
    }

    /// Evaluates g_c(x) and d_c(t) at the current stage and time `t`, once per stage.
    fn evaluate_terms(&mut self, t: f64) {
        if self.terms_at == Some(t.to_bits()) {
            return;
        }
        // Variables: x, then t.
        let x = self.stepper.state();
        self.spec.terms.eval_patched(x, x.len(), &[t], &mut self.regs, &mut self.terms);
        self.terms_at = Some(t.to_bits());
    }

    /// The extended state z_i = g_i(x) + d_i(t) that the observers estimate (Section IV), at the
    /// current stage and time `t`, into `out` (N·n values).
    pub fn extended_state(&mut self, t: f64, out: &mut [f64]) {
        self.evaluate_terms(t);
        let (g, d) = self.terms.split_at(self.coordinates);
        for ((o, g), d) in out.iter_mut().zip(g).zip(d) {
            *o = g + d;
        }
    }

    /// Integrates one stage with the players' inputs `u` (player-major, N·n values) at time `t`.
    pub fn advance(&mut self, t: f64, u: &[f64]) {
        self.evaluate_terms(t);
        let (g, d) = self.terms.split_at(self.coordinates);
        let (_, rate) = self.stepper.stage_and_derivative();
        for (((r, &u), &g), &d) in rate.iter_mut().zip(u).zip(g).zip(d) {
            *r = action_rate(u, g, d);
        }
        self.stepper.advance();
        // x has moved: the terms must be evaluated again.
        self.terms_at = None;
    }
}
