//! One player: its consensus estimator (eq9/eq12, first line), its extended state observer (PI,
//! eq9; RISE, eq12) and its control law (eq8 = eq11). It knows only its [`PlayerSpec`]: its own
//! cost and gains, its neighbours, N and n.
//!
//! A player's state is [y_i (N·n) | x̂_i (n) | ẑ_i (n)] (no observer part for the gradient
//! baseline). At every stage of the integrator it publishes its [`Estimates`], takes its
//! neighbours' ones and its measured action x_i, and answers a [`ControlInput`].

use std::borrow::Borrow;

use crate::expr::sgn;
use crate::integrator::Stepper;
use crate::program::Registers;
use crate::scenario::{ObserverGains, PlayerSpec, SelfEstimate};

/// What player j publishes to its neighbours at one stage: its action x_j and its estimates
/// y_j = (y_j1, ..., y_jN) of everybody's actions.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimates {
    pub player: usize,
    pub action: Vec<f64>,
    pub estimates: Vec<f64>,
}

impl Estimates {
    /// Neighbour k's [`Estimates`] at a round, as player i uses them, from the two halves that
    /// reach it separately in a distributed round: the consensus estimates y_k that k published
    /// for the round as soon as it had answered the previous one (they depend only on k's own
    /// state), and x_k at this round, which the plant measures and gives i. Under the default
    /// convention y_kk := x_k (what [`Player::estimates`] publishes in process); under
    /// `literal` y_kk is k's own state. The result equals k's [`Player::estimates`] bit for bit.
    pub fn assemble(
        player: usize,
        dim: usize,
        self_estimate: SelfEstimate,
        published: &[f64],
        x_k: &[f64],
    ) -> Estimates {
        let mut estimates = published.to_vec();
        if self_estimate == SelfEstimate::Measured {
            estimates[player * dim..(player + 1) * dim].copy_from_slice(x_k);
        }
        Estimates { player, action: x_k.to_vec(), estimates }
    }
}

/// The published consensus estimates y_j, as the coordinator's bookkeeping reads them.
impl AsRef<[f64]> for Estimates {
    fn as_ref(&self) -> &[f64] {
        &self.estimates
    }
}

/// What a player sends the plant at one stage: u_i and its observer's ẑ_i.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlInput {
    pub player: usize,
    pub u: Vec<f64>,
    pub z_hat: Vec<f64>,
}

/// Why a player could not compute a stage.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StageError {
    #[error("player {player}: no estimates from neighbour {neighbour} for this stage")]
    MissingNeighbour { player: usize, neighbour: usize },
    #[error("player {player}: estimates from {from} have the wrong length ({got}, expected {expected})")]
    WrongLength { player: usize, from: usize, got: usize, expected: usize },
}

/// eq9 / eq12, first line: the consensus estimate of player j's action kept by player i,
///   dy_ij/dt = -θ_ij ( Σ_k a_ik (y_ij - y_kj) + a_ij (y_ij - x_j) ),
/// per coordinate. `disagreement` is Σ_k a_ik (y_ij - y_kj) over the neighbours k whose link is
/// up; `direct` is a_ij (y_ij - x_j) (0 when j is not a live neighbour).
#[inline]
pub fn consensus_derivative(theta_ij: f64, disagreement: f64, direct: f64) -> f64 {
    -theta_ij * (disagreement + direct)
}

/// Player i's consensus estimator (eq9/eq12, first line): its estimates y_i = (y_i1, ..., y_iN)
/// of everybody's actions, driven by its live neighbours' estimates and actions.
#[derive(Debug, Clone, PartialEq)]
pub struct Consensus {
    /// Zero-based index of the player that owns it.
    pub player: usize,
    pub dim: usize,
    /// θ_ij = θ θ̄_ij for every j, repeated for each of the n coordinates of j (N·n values).
    theta: Vec<f64>,
    pub self_estimate: SelfEstimate,
}

impl Consensus {
    /// Player `player`'s estimator, with θ_ij = `theta[j]` (N values) and actions of dimension `dim`.
    pub fn new(player: usize, dim: usize, theta: &[f64], self_estimate: SelfEstimate) -> Consensus {
        Consensus {
            player,
            dim,
            theta: theta.iter().flat_map(|&t| std::iter::repeat_n(t, dim)).collect(),
            self_estimate,
        }
    }

    /// dy_i/dt for every j and coordinate, into `out` (N·n values), given y_i and (a_ik,
    /// estimates of k) for the live neighbours k. Under the default convention y_ii := x_i is not
    /// a state: its derivative is 0, and y_ii is not used.
    ///
    /// The direct terms a_ij (y_ij - x_j) of the live neighbours j go first into `direct`
    /// (scratch, N·n values, zero on entry and on return). Then one pass per live neighbour over
    /// all N·n coordinates accumulates the disagreement Σ_k a_ik (y_ij - y_kj), in neighbour order
    /// and starting from 0, so the sum is the same, bit for bit, as coordinate by coordinate; the
    /// pass of the last neighbour also applies [`consensus_derivative`].
    pub fn derivative<'a>(
        &self,
        y_i: &[f64],
        live: impl ExactSizeIterator<Item = (f64, &'a Estimates)> + Clone,
        direct: &mut [f64],
        out: &mut [f64],
    ) {
        let (i, n, nd) = (self.player, self.dim, self.theta.len());
        let (y_i, out, direct, theta) = (&y_i[..nd], &mut out[..nd], &mut direct[..nd], &self.theta[..nd]);
        // a_ij (y_ij - x_j): a neighbour's action is directly accessible.
        for (a_ik, msg) in live.clone() {
            let j = msg.player * n;
            for (a, &x_j) in msg.action[..n].iter().enumerate() {
                direct[j + a] = a_ik * (y_i[j + a] - x_j);
            }
        }
        let count = live.len();
        if count == 0 {
            for (o, &theta_ij) in out.iter_mut().zip(theta) {
                *o = consensus_derivative(theta_ij, 0.0, 0.0);
            }
        }
        for (m, (a_ik, msg)) in live.enumerate() {
            let y_k = &msg.estimates[..nd];
            let terms = y_i.iter().zip(y_k).map(|(&y_ij, &y_kj)| a_ik * (y_ij - y_kj));
            match (m == 0, m + 1 == count) {
                (true, false) => {
                    for (o, t) in out.iter_mut().zip(terms) {
                        *o = 0.0 + t;
                    }
                }
                (false, false) => {
                    for (o, t) in out.iter_mut().zip(terms) {
                        *o += t;
                    }
                }
                // The last neighbour: the sum is complete; the direct terms are used and cleared.
                (true, true) => {
                    for (((o, t), &theta_ij), d) in out.iter_mut().zip(terms).zip(theta).zip(direct.iter_mut()) {
                        *o = consensus_derivative(theta_ij, 0.0 + t, *d);
                        *d = 0.0;
                    }
                }
                (false, true) => {
                    for (((o, t), &theta_ij), d) in out.iter_mut().zip(terms).zip(theta).zip(direct.iter_mut()) {
                        *o = consensus_derivative(theta_ij, *o + t, *d);
                        *d = 0.0;
                    }
                }
            }
        }
        if self.self_estimate == SelfEstimate::Measured {
            for o in &mut out[i * n..(i + 1) * n] {
                *o = 0.0;
            }
        }
    }
}

/// eq8 = eq11: u_i = -∂f_i/∂x_i (y_i) - ẑ_i, per coordinate.
#[inline]
pub fn control_law(gradient_at_estimate: f64, z_hat: f64) -> f64 {
    -gradient_at_estimate - z_hat
}

/// The PI-based extended state observer of eq9, with k̄_i1 = σ k_i1 and k̄_i2 = σ² k_i2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiObserver {
    pub k1_bar: f64,
    pub k2_bar: f64,
}

/// An extended state observer of player i: the derivatives of its two states x̂_i and ẑ_i, per
/// coordinate, given u_i and the measured x_i.
pub trait ExtendedStateObserver {
    /// (dx̂_i/dt, dẑ_i/dt) at u_i = `u`, x_i = `x`, x̂_i = `x_hat`, ẑ_i = `z_hat`.
    fn derivative(&self, u: f64, x: f64, x_hat: f64, z_hat: f64) -> (f64, f64);
}

impl PiObserver {
    pub fn new(sigma: f64, k1: f64, k2: f64) -> PiObserver {
        PiObserver { k1_bar: sigma * k1, k2_bar: sigma * sigma * k2 }
    }
}

impl ExtendedStateObserver for PiObserver {
    /// eq9, lines 2-3: dx̂_i/dt = u_i + ẑ_i + k̄_i1 (x_i - x̂_i), dẑ_i/dt = k̄_i2 (x_i - x̂_i).
    #[inline]
    fn derivative(&self, u: f64, x: f64, x_hat: f64, z_hat: f64) -> (f64, f64) {
        let e = x - x_hat;
        (u + z_hat + self.k1_bar * e, self.k2_bar * e)
    }
}

/// The RISE-based extended state observer of eq12.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RiseObserver {
    pub ks: f64,
    pub c: f64,
    pub beta: f64,
}

impl ExtendedStateObserver for RiseObserver {
    /// eq12, lines 2-3: dx̂_i/dt = u_i + ẑ_i + (k_i^s + c_i)(x_i - x̂_i),
    /// dẑ_i/dt = k_i^s c_i (x_i - x̂_i) + β_i sgn(x_i - x̂_i), with sgn(0) = 0.
    #[inline]
    fn derivative(&self, u: f64, x: f64, x_hat: f64, z_hat: f64) -> (f64, f64) {
        let e = x - x_hat;
        (u + z_hat + (self.ks + self.c) * e, self.ks * self.c * e + self.beta * sgn(e))
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Observer {
    Pi(PiObserver),
    Rise(RiseObserver),
    None,
}

/// The control law (eq8/eq11) and an observer's derivative (eq9 or eq12, lines 2-3) for each of
/// the n coordinates: `observer` = (x̂_i, ẑ_i) followed by their derivatives' slots in `rates`.
#[inline]
fn observe(
    eso: &impl ExtendedStateObserver,
    x_i: &[f64],
    gradient: &[f64],
    observer: &[f64],
    rates: &mut [f64],
    control: &mut ControlInput,
) {
    let n = x_i.len();
    let (x_hat, z_hat) = (&observer[..n], &observer[n..2 * n]);
    let (dx_hat, dz_hat) = rates[..2 * n].split_at_mut(n);
    for a in 0..n {
        let (xh, zh) = (x_hat[a], z_hat[a]);
        let u = control_law(gradient[a], zh);
        (control.u[a], control.z_hat[a]) = (u, zh);
        (dx_hat[a], dz_hat[a]) = eso.derivative(u, x_i[a], xh, zh);
    }
}

/// One player of the game.
#[derive(Debug, Clone)]
pub struct Player {
    spec: PlayerSpec,
    consensus: Consensus,
    observer: Observer,
    stepper: Stepper,
    /// Scratch: the direct terms a_ij (y_ij - x_j) of the consensus.
    direct: Vec<f64>,
    /// Scratch: (a_ik, index in the received messages) of the live neighbours, in neighbour order.
    live: Vec<(f64, usize)>,
    gradient: Vec<f64>,
    /// Scratch: the register file of the gradient formulas.
    gradient_regs: Registers,
}

impl Player {
    pub fn new(spec: PlayerSpec) -> Player {
        let nd = spec.players * spec.dim;
        let observer = match spec.gains {
            ObserverGains::Pi { sigma, k1, k2 } => Observer::Pi(PiObserver::new(sigma, k1, k2)),
            ObserverGains::Rise { ks, c, beta } => Observer::Rise(RiseObserver { ks, c, beta }),
            ObserverGains::Gradient => Observer::None,
        };
        // Initial values (docs, "Defaults"): y_ij(0) from the scenario, x̂_i(0) = x_i(0), ẑ_i(0) = 0.
        let mut state = spec.initial_estimates.clone();
        if observer != Observer::None {
            state.extend_from_slice(&spec.initial_action);
            state.extend(std::iter::repeat_n(0.0, spec.dim));
        }
        Player {
            stepper: Stepper::new(spec.method, spec.dt, state),
            consensus: Consensus::new(spec.index, spec.dim, &spec.theta, spec.self_estimate),
            observer,
            direct: vec![0.0; nd],
            live: Vec::with_capacity(spec.neighbours.len()),
            gradient: vec![0.0; spec.dim],
            gradient_regs: spec.cost.gradient_registers(),
            spec,
        }
    }

    pub fn spec(&self) -> &PlayerSpec {
        &self.spec
    }

    pub fn index(&self) -> usize {
        self.spec.index
    }

    /// The neighbours whose estimates this player uses at time t: those whose link is up. A
    /// message from a neighbour whose link is down is dropped.
    pub fn live_neighbours(&self, t: f64) -> impl Iterator<Item = usize> + '_ {
        self.spec.neighbours.iter().map(|&(k, _)| k).filter(move |&k| self.spec.schedule.link_up(self.spec.index, k, t))
    }

    /// What the player publishes at the current stage, given its measured action x_i: x_i and
    /// y_i (with y_ii := x_i under the default convention).
    pub fn estimates(&self, x_i: &[f64]) -> Estimates {
        let mut e = Estimates { player: self.spec.index, action: Vec::new(), estimates: Vec::new() };
        self.estimates_into(x_i, &mut e);
        e
    }

    /// [`Player::estimates`] into `out`, reusing its buffers.
    #[inline]
    pub fn estimates_into(&self, x_i: &[f64], out: &mut Estimates) {
        let (i, n, nd) = (self.spec.index, self.spec.dim, self.spec.players * self.spec.dim);
        out.player = i;
        if out.action.len() != n || out.estimates.len() != nd {
            out.action = vec![0.0; n];
            out.estimates = vec![0.0; nd];
        }
        out.estimates.copy_from_slice(&self.stepper.state()[..nd]);
        // x_i, and y_ii := x_i under the default convention, in one loop (cheaper than two copy
        // calls at the sizes of an action).
        let x_i = &x_i[..n];
        if self.spec.self_estimate == SelfEstimate::Measured {
            let own = &mut out.estimates[i * n..(i + 1) * n];
            for ((a, y), &x) in out.action.iter_mut().zip(own).zip(x_i) {
                (*a, *y) = (x, x);
            }
        } else {
            out.action.copy_from_slice(x_i);
        }
    }

    /// ẑ_i at the current stage (zero for the gradient baseline).
    pub fn z_hat(&self) -> Vec<f64> {
        let (nd, n) = (self.spec.players * self.spec.dim, self.spec.dim);
        match self.observer {
            Observer::None => vec![0.0; n],
            _ => self.stepper.state()[nd + n..nd + 2 * n].to_vec(),
        }
    }

    /// Computes the stage: the derivative of the player's whole state and its control input,
    /// from its measured action x_i and the estimates received from its live neighbours (any
    /// others in `received` are ignored). Call [`Player::commit`] to advance the integrator.
    pub fn evaluate<E: Borrow<Estimates>>(
        &mut self,
        t: f64,
        x_i: &[f64],
        received: &[E],
    ) -> Result<ControlInput, StageError> {
        let mut c = ControlInput { player: self.spec.index, u: Vec::new(), z_hat: Vec::new() };
        self.evaluate_into(t, x_i, received, &mut c)?;
        Ok(c)
    }

    /// [`Player::evaluate`] into `control`, reusing its buffers: no allocation once they have
    /// their size.
    pub fn evaluate_into<E: Borrow<Estimates>>(
        &mut self,
        t: f64,
        x_i: &[f64],
        received: &[E],
        control: &mut ControlInput,
    ) -> Result<(), StageError> {
        let (i, n, np) = (self.spec.index, self.spec.dim, self.spec.players);
        let nd = np * n;
        // The neighbour messages this stage uses, in neighbour order (received[k] is k's message
        // when every player's is there, as in process).
        self.live.clear();
        for &(k, a_ik) in &self.spec.neighbours {
            if !self.spec.schedule.link_up(i, k, t) {
                continue;
            }
            let found = match received.get(k) {
                Some(m) if m.borrow().player == k => Some(k),
                _ => received.iter().position(|m| m.borrow().player == k),
            };
            let Some(slot) = found else {
                return Err(StageError::MissingNeighbour { player: i + 1, neighbour: k + 1 });
            };
            let msg = received[slot].borrow();
            if msg.estimates.len() != nd || msg.action.len() != n {
                return Err(StageError::WrongLength {
                    player: i + 1,
                    from: k + 1,
                    got: msg.estimates.len(),
                    expected: nd,
                });
            }
            self.live.push((a_ik, slot));
        }
        // The derivative is written where the integrator keeps it for this stage.
        let (state, derivative) = self.stepper.stage_and_derivative();
        // y_i as the control law sees it: the state, with y_ii := x_i under the default
        // convention (the consensus ignores y_ii then).
        let own: &[f64] = if self.spec.self_estimate == SelfEstimate::Measured { x_i } else { &[] };
        // Consensus (eq9/eq12, first line), for every j and coordinate.
        let live = self.live.iter().map(|&(a_ik, slot)| (a_ik, received[slot].borrow()));
        self.consensus.derivative(&state[..nd], live, &mut self.direct, &mut derivative[..nd]);
        // Control law (eq8/eq11) at the estimate y_i.
        self.spec.cost.own_gradient_with(&state[..nd], own, &mut self.gradient_regs, &mut self.gradient);
        control.player = i;
        control.u.resize(n, 0.0);
        control.z_hat.resize(n, 0.0);
        let (x_i, gradient) = (&x_i[..n], &self.gradient[..n]);
        match self.observer {
            Observer::None => {
                for ((u, zh), &g) in control.u.iter_mut().zip(&mut control.z_hat).zip(gradient) {
                    (*u, *zh) = (control_law(g, 0.0), 0.0);
                }
            }
            Observer::Pi(o) => observe(&o, x_i, gradient, &state[nd..], &mut derivative[nd..], control),
            Observer::Rise(o) => observe(&o, x_i, gradient, &state[nd..], &mut derivative[nd..], control),
        }
        Ok(())
    }

    /// Advances the integrator with the derivative of the last [`Player::evaluate`].
    #[inline]
    pub fn commit(&mut self) {
        self.stepper.advance();
    }

    /// The integrator stage this player expects next.
    pub fn stage(&self) -> usize {
        self.stepper.stage()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pi_observer_is_eq9() {
        let o = PiObserver::new(10.0, 2.0, 3.0);
        assert_eq!((o.k1_bar, o.k2_bar), (20.0, 300.0));
        let (dx, dz) = o.derivative(1.0, 0.5, 0.25, -2.0);
        assert_eq!(dx, 1.0 - 2.0 + 20.0 * 0.25);
        assert_eq!(dz, 300.0 * 0.25);
    }

    #[test]
    fn rise_observer_is_eq12() {
        let o = RiseObserver { ks: 5.0, c: 4.0, beta: 3.0 };
        let (dx, dz) = o.derivative(1.0, 0.5, 0.75, 2.0);
        assert_eq!(dx, 1.0 + 2.0 + 9.0 * -0.25);
        assert_eq!(dz, 20.0 * -0.25 - 3.0);
        assert_eq!(o.derivative(0.0, 1.0, 1.0, 0.0).1, 0.0, "sgn(0) = 0");
    }

    #[test]
    fn consensus_is_eq9_first_line() {
        // Player 0 of 3 (n = 1), neighbour 1 with a_01 = 2; θ_0j = 10.
        let c = Consensus::new(0, 1, &[10.0; 3], SelfEstimate::Measured);
        let nb = Estimates { player: 1, action: vec![0.5], estimates: vec![1.0, 0.5, -1.0] };
        let y = [3.0, 2.0, 1.0]; // y_00 = x_0 = 3
        let mut out = [9.0; 3];
        c.derivative(&y, [(2.0, &nb)].into_iter(), &mut [0.0; 3], &mut out);
        assert_eq!(out[0], 0.0, "y_ii := x_i is not a state");
        // j = 1 (the neighbour): -10 (2 (2 - 0.5) + 2 (2 - 0.5))
        assert_eq!(out[1], -10.0 * (2.0 * 1.5 + 2.0 * 1.5));
        // j = 2 (not a neighbour): -10 (2 (1 - (-1)))
        assert_eq!(out[2], -10.0 * (2.0 * 2.0));
        let literal = Consensus { self_estimate: SelfEstimate::Literal, ..c };
        literal.derivative(&y, [(2.0, &nb)].into_iter(), &mut [0.0; 3], &mut out);
        assert_eq!(out[0], -10.0 * (2.0 * (3.0 - 1.0)), "literal: a_ii = 0, only the disagreement");
    }

    /// The passes over neighbours give, bit for bit, eq9 evaluated coordinate by coordinate with
    /// the neighbours summed in order, for 0 to 3 live neighbours and both conventions.
    #[test]
    fn consensus_passes_equal_the_coordinatewise_sum() {
        let (np, n) = (5, 2);
        let mut seed = 7u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 6.0 - 3.0
        };
        let theta: Vec<f64> = (0..np).map(|_| next().abs() + 0.5).collect();
        for self_estimate in [SelfEstimate::Measured, SelfEstimate::Literal] {
            let c = Consensus::new(0, n, &theta, self_estimate);
            for count in 0..=3 {
                let y: Vec<f64> = (0..np * n).map(|_| next()).collect();
                let msgs: Vec<(f64, Estimates)> = (1..=count)
                    .map(|k| {
                        (
                            next().abs(),
                            Estimates {
                                player: k,
                                action: (0..n).map(|_| next()).collect(),
                                estimates: (0..np * n).map(|_| next()).collect(),
                            },
                        )
                    })
                    .collect();
                let mut out = vec![f64::NAN; np * n];
                let mut direct = vec![0.0; np * n];
                c.derivative(&y, msgs.iter().map(|(a, m)| (*a, m)), &mut direct, &mut out);
                assert!(direct.iter().all(|&d| d == 0.0), "scratch left clean");
                for (j, &theta_j) in theta.iter().enumerate() {
                    for a in 0..n {
                        let k = j * n + a;
                        let want = if j == 0 && self_estimate == SelfEstimate::Measured {
                            0.0
                        } else {
                            let mut disagreement = 0.0;
                            let mut d = 0.0;
                            for (a_ik, m) in &msgs {
                                disagreement += a_ik * (y[k] - m.estimates[k]);
                                if m.player == j {
                                    d = a_ik * (y[k] - m.action[a]);
                                }
                            }
                            consensus_derivative(theta_j, disagreement, d)
                        };
                        assert_eq!(
                            out[k].to_bits(),
                            want.to_bits(),
                            "{self_estimate:?}, {count} neighbours, j = {j}, a = {a}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn control_law_is_eq8() {
        assert_eq!(control_law(2.0, 0.5), -2.5);
    }
}
