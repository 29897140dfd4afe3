//! The plant when the robots are the plant (`plant.external`): nothing is integrated here. The
//! state x is each player's latest measured action, as its estimates carry it (its robot's
//! pose), held between samples; before a player's first sample, its initial action. The
//! extended state z_i = dx_i/dt - u_i (what a robot does beyond eq15's dx_i/dt = u_i: inertia,
//! friction, saturation, wind) is estimated from the samples, as the difference quotient of x_i
//! over the last [`WINDOW`] minus the mean of the control input applied meanwhile. It is what
//! the observer error of a robot run is measured against: an estimate, not a truth.

use std::collections::VecDeque;

use nash_agent::scenario::Scenario;

/// The span of the difference quotient [s]: several pose periods of a robot (100-200 Hz), so
/// that a pose held over a few of the player's ticks does not read as a stop and a jump.
pub const WINDOW: f64 = 0.05;

/// One sample of a player's action: its stamp, its action, the control input held at it.
#[derive(Debug, Clone)]
struct Sample {
    stamp: f64,
    x: Vec<f64>,
    u: Vec<f64>,
}

/// The robots as the coordinator sees them.
#[derive(Debug, Clone)]
pub struct Robots {
    dim: usize,
    x: Vec<f64>,
    z: Vec<f64>,
    /// Each player's samples of the last [`WINDOW`] (and the one before it).
    samples: Vec<VecDeque<Sample>>,
}

impl Robots {
    pub fn new(s: &Scenario) -> Robots {
        Robots {
            dim: s.dim,
            x: s.initial_action.clone(),
            z: vec![0.0; s.players * s.dim],
            samples: vec![VecDeque::new(); s.players],
        }
    }

    /// x as last measured: what the record and ||x - x*|| use.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The estimated extended state (N·n values) into `out`.
    pub fn extended_state(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.z);
    }

    /// Player `i`'s action `x` measured at `stamp`, with control input `u` held then. A sample
    /// older than the latest is ignored; one with the latest's stamp replaces nothing.
    pub fn observe(&mut self, i: usize, x: &[f64], stamp: f64, u: &[f64]) {
        let n = self.dim;
        let q = &mut self.samples[i];
        if q.back().is_some_and(|b| stamp <= b.stamp) {
            return;
        }
        self.x[i * n..(i + 1) * n].copy_from_slice(x);
        q.push_back(Sample { stamp, x: x.to_vec(), u: u.to_vec() });
        // Keep one sample at least WINDOW old, the oldest of the quotient.
        while q.len() > 2 && q[1].stamp <= stamp - WINDOW {
            q.pop_front();
        }
        let (first, last) = (&q[0], q.back().expect("pushed"));
        let span = last.stamp - first.stamp;
        if span < WINDOW / 2.0 {
            return;
        }
        let m = q.len() as f64;
        for j in 0..n {
            let mean_u = q.iter().map(|s| s.u[j]).sum::<f64>() / m;
            self.z[i * n + j] = (last.x[j] - first.x[j]) / span - mean_u;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_players() -> Robots {
        Robots { dim: 2, x: vec![0.0; 4], z: vec![0.0; 4], samples: vec![VecDeque::new(); 2] }
    }

    /// A robot moving at (1, -2) m/s under u = (3, 0): z = (-2, -2), read once the window fills.
    #[test]
    fn the_extended_state_is_the_velocity_minus_the_input() {
        let mut r = two_players();
        for k in 0..=20 {
            let t = 100.0 + k as f64 * 0.005;
            let s = t - 100.0;
            r.observe(1, &[s, -2.0 * s], t, &[3.0, 0.0]);
        }
        let x = r.state();
        assert!((x[2] - 0.1).abs() < 1e-9 && (x[3] + 0.2).abs() < 1e-9, "{x:?}");
        let mut z = vec![0.0; 4];
        r.extended_state(&mut z);
        assert!((z[2] + 2.0).abs() < 1e-9 && (z[3] + 2.0).abs() < 1e-9, "{z:?}");
        assert_eq!(&z[..2], &[0.0, 0.0], "player 1 not measured yet");
    }

    #[test]
    fn older_samples_are_ignored() {
        let mut r = two_players();
        r.observe(0, &[1.0, 1.0], 10.0, &[0.0, 0.0]);
        r.observe(0, &[5.0, 5.0], 9.0, &[0.0, 0.0]);
        assert_eq!(&r.state()[..2], &[1.0, 1.0]);
    }
}
