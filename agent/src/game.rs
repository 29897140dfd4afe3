//! The game: each player's cost f_i, its gradient with respect to its own action (what the
//! control law eq8/eq11 needs), the pseudo-gradient Υ(x) = [∂f_i/∂x_i]_vec of Assumption 2, its
//! exact Jacobian, and the Nash equilibrium x* (Definition 1) as the root of Υ.

use nalgebra::{DMatrix, DVector};

use crate::expr::{Expr, Tape};
use crate::program::{Program, Registers};

/// One player's cost, with exact derivatives compiled for the loop.
#[derive(Debug, Clone)]
pub struct Cost {
    player: usize,
    dim: usize,
    /// The formula as written (or a description of the shortcut it came from).
    pub source: String,
    value: Tape,
    /// ∂f_i/∂x_ia for each own coordinate a, compiled together (outputs in the order of a).
    gradient: Program,
    /// ∂²f_i/∂x_ia∂x_v, nonzero entries only: (a, v, tape).
    jacobian: Vec<(usize, usize, Tape)>,
}

impl Cost {
    /// Differentiates `f` exactly. Fails when f is not smooth in the variables it uses.
    pub fn new(player: usize, dim: usize, players: usize, source: String, f: Expr) -> Result<Cost, String> {
        let mut gradient = Vec::with_capacity(dim);
        let mut jacobian = Vec::new();
        // Variables: everybody's actions (the player evaluates at its estimates y_i).
        for a in 0..dim {
            let g = f.derivative(player * dim + a).map_err(|e| format!("formula `{source}`: {e}"))?;
            for v in 0..players * dim {
                let h = g.derivative(v).map_err(|e| format!("formula `{source}`: {e}"))?;
                if h != Expr::c(0.0) {
                    jacobian.push((a, v, h.compile()));
                }
            }
            gradient.push(g);
        }
        let gradient = Program::compile(&gradient.iter().collect::<Vec<_>>(), None);
        Ok(Cost { player, dim, source, value: f.compile(), gradient, jacobian })
    }

    /// f_i(x).
    pub fn value(&self, x: &[f64]) -> f64 {
        self.value.eval(x)
    }

    /// ∂f_i/∂x_i (x): the gradient with respect to the player's own action, into `out` (length n).
    pub fn own_gradient(&self, x: &[f64], out: &mut [f64]) {
        self.gradient.eval(x, &mut self.gradient.registers(), out);
    }

    /// [`Cost::own_gradient`] at `x` with the player's own action replaced by `own` (the control
    /// law evaluates at y_i with y_ii := x_i), with a register file of
    /// [`Cost::gradient_registers`] reused from call to call: no copy, no allocation.
    #[inline]
    pub fn own_gradient_with(&self, x: &[f64], own: &[f64], regs: &mut Registers, out: &mut [f64]) {
        self.gradient.eval_patched(x, self.player * self.dim, own, regs, out);
    }

    /// A register file for [`Cost::own_gradient_with`].
    pub fn gradient_registers(&self) -> Registers {
        self.gradient.registers()
    }

    /// Adds this player's rows of the pseudo-gradient Jacobian at `x` into `jac`.
    fn jacobian_rows(&self, x: &[f64], jac: &mut DMatrix<f64>) {
        for (a, v, h) in &self.jacobian {
            jac[(self.player * self.dim + a, *v)] = h.eval(x);
        }
    }
}

/// All costs together: what only the coordinator (which reports distance to x*) and the
/// equilibrium solver see.
#[derive(Debug, Clone)]
pub struct Game<'a> {
    pub players: usize,
    pub dim: usize,
    pub costs: &'a [Cost],
}

/// The equilibrium and how it was found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NashEquilibrium {
    pub x: Vec<f64>,
    /// ||Υ(x*)||.
    pub residual: f64,
    pub iterations: usize,
    /// The smallest eigenvalue of the symmetric part of ∂Υ/∂x, minimised over x* and points on
    /// the segment from x* to x(0): a local estimate of the monotonicity constant m of
    /// Assumption 2 (positive = strongly monotone there).
    pub monotonicity: f64,
    pub strongly_monotone: bool,
}

/// Why the equilibrium solver failed.
#[derive(Debug, thiserror::Error)]
pub enum NashError {
    #[error("Newton on the pseudo-gradient did not converge in {iterations} iterations (||Υ|| = {residual:e}); the game may have no equilibrium, or violate Assumption 2")]
    NoConvergence { iterations: usize, residual: f64 },
    #[error("the pseudo-gradient is not finite at x = {0:?}")]
    NotFinite(Vec<f64>),
}

impl Game<'_> {
    /// Υ(x) = [∂f_i/∂x_i (x)]_vec (Assumption 2).
    pub fn pseudo_gradient(&self, x: &[f64]) -> DVector<f64> {
        let mut out = DVector::zeros(self.players * self.dim);
        for (i, c) in self.costs.iter().enumerate() {
            c.own_gradient(x, &mut out.as_mut_slice()[i * self.dim..(i + 1) * self.dim]);
        }
        out
    }

    /// ∂Υ/∂x (x), exact.
    pub fn pseudo_jacobian(&self, x: &[f64]) -> DMatrix<f64> {
        let nd = self.players * self.dim;
        let mut jac = DMatrix::zeros(nd, nd);
        for c in self.costs {
            c.jacobian_rows(x, &mut jac);
        }
        jac
    }

    /// The smallest eigenvalue of the symmetric part of ∂Υ/∂x at x.
    pub fn monotonicity_at(&self, x: &[f64]) -> f64 {
        let j = self.pseudo_jacobian(x);
        let sym = (&j + j.transpose()) * 0.5;
        sym.symmetric_eigenvalues().min()
    }

    /// Solves Υ(x) = 0 by Newton's method with the exact Jacobian, globalised by a backtracking
    /// (Armijo) line search on ½||Υ||²; where the Jacobian is singular it steps along -Υ
    /// (gradient play). Starts from `x0`.
    pub fn solve_nash(&self, x0: &[f64]) -> Result<NashEquilibrium, NashError> {
        const MAX_ITER: usize = 200;
        let tol = 1e-12;
        let mut x = DVector::from_column_slice(x0);
        let mut f = self.pseudo_gradient(x.as_slice());
        let mut iterations = 0;
        while iterations < MAX_ITER {
            let norm = f.norm();
            if !norm.is_finite() {
                return Err(NashError::NotFinite(x.as_slice().to_vec()));
            }
            if norm <= tol * (1.0 + x.norm()) {
                break;
            }
            iterations += 1;
            let jac = self.pseudo_jacobian(x.as_slice());
            let dir = jac.clone().lu().solve(&(-&f)).filter(|d| d.iter().all(|v| v.is_finite())).unwrap_or_else(|| -&f);
            let phi = 0.5 * norm * norm;
            // Directional derivative of ½||Υ||² along dir: Υᵀ J dir.
            let slope = f.dot(&(&jac * &dir));
            let mut step = 1.0;
            loop {
                let trial = &x + &dir * step;
                let ft = self.pseudo_gradient(trial.as_slice());
                let phit = 0.5 * ft.norm_squared();
                if phit.is_finite() && (phit <= phi + 1e-4 * step * slope.min(0.0) || step < 1e-12) {
                    x = trial;
                    f = ft;
                    break;
                }
                step *= 0.5;
            }
        }
        let residual = f.norm();
        if residual > 1e-9 * (1.0 + x.norm()) {
            return Err(NashError::NoConvergence { iterations, residual });
        }
        let mut m = self.monotonicity_at(x.as_slice());
        for k in 1..=10 {
            let s = k as f64 / 10.0;
            let p: Vec<f64> = x.iter().zip(x0).map(|(a, b)| a + s * (b - a)).collect();
            m = m.min(self.monotonicity_at(&p));
        }
        Ok(NashEquilibrium {
            x: x.as_slice().to_vec(),
            residual,
            iterations,
            monotonicity: m,
            strongly_monotone: m > 0.0,
        })
    }
}
