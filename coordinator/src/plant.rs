//! The plant of eq15 / fis_un: dx_i/dt = u_i + g_i(x) + d_i(t), with the unmodeled terms g_i and
//! disturbances d_i that the players never see. ς is folded into the scenario: a scenario
//! without `plant.unmodeled` is the ς = 0 case.

use nash_agent::integrator::Stepper;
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
    /// Scratch for formula evaluation: x then t.
    vars: Vec<f64>,
    rate: Vec<f64>,
}

impl Plant {
    pub fn new(s: &Scenario) -> Plant {
        let nd = s.players * s.dim;
        Plant { spec: s.plant.clone(), stepper: Stepper::new(s.integration.method, s.integration.dt, s.initial_action.clone()), vars: vec![0.0; nd + 1], rate: vec![0.0; nd] }
    }

    /// x at the current stage: what the players measure.
    pub fn state(&self) -> &[f64] {
        self.stepper.state()
    }

    fn load_vars(&mut self, t: f64) {
        let nd = self.rate.len();
        self.vars[..nd].copy_from_slice(self.stepper.state());
        self.vars[nd] = t;
    }

    /// The extended state z_i = g_i(x) + d_i(t) that the observers estimate (Section IV), at the
    /// current stage and time `t`.
    pub fn extended_state(&mut self, t: f64) -> Vec<f64> {
        self.load_vars(t);
        self.spec.unmodeled.iter().zip(&self.spec.disturbance).map(|(g, d)| g.eval(&self.vars) + d.eval(&self.vars)).collect()
    }

    /// Integrates one stage with the players' inputs `u` (player-major, N·n values) at time `t`.
    pub fn advance(&mut self, t: f64, u: &[f64]) {
        self.load_vars(t);
        for (c, r) in self.rate.iter_mut().enumerate() {
            *r = action_rate(u[c], self.spec.unmodeled[c].eval(&self.vars), self.spec.disturbance[c].eval(&self.vars));
        }
        self.stepper.feed(&self.rate);
    }
}
