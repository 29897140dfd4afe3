//! Generated games for scale work that anyone can reproduce: the scenario text of N players on a
//! ring, a seeded random connected graph or a grid, with a chosen action dimension, cost family
//! and observer; the same family at every N. Used by `nash_generate`, `nash_bench` and the
//! scale tests. The text goes through the ordinary scenario loader like any file.
//!
//! Every player i has r_ii = 1 + (i mod 5), r_i = 1, b_i = 0 and is coupled (c = 1) to each of
//! its graph neighbours, so the pseudo-gradient's Jacobian is 2(R + L) (+ a positive diagonal for
//! the exponential family) with L the graph's Laplacian: strongly monotone (Assumption 2) on any
//! connected graph. The plant adds 0.1 x_(i+1) (unmodeled, eq15) and sin((1 + i mod 5) t) to
//! every coordinate of player i.

use std::fmt;

/// The communication graph (undirected, a_ij = 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topology {
    /// 1-2-...-N-1.
    Ring,
    /// A random spanning tree (each player i > 1 attached to a random earlier one) plus random
    /// extra edges until there are `edges`, all drawn from `seed`.
    Random { edges: usize, seed: u64 },
    /// Players row by row, `width` to a row (the last row may be short), each joined to its
    /// right and lower neighbour.
    Grid { width: usize },
}

/// Which cost every player has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CostFamily {
    /// The connectivity game of eq16 (quadratic, as the paper's Example 1).
    Connectivity,
    /// eq16 plus exp(x_i1 / 2), written as a formula (non-quadratic, as player 1 of Example 2).
    Exponential,
}

/// The observer the players run, with the default gains of docs/scenarios.md.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObserverKind {
    /// eq8-9: θ = 20, σ = 200, k1 = 2, k2 = 1.
    Pi,
    /// eq11-12: θ = 20, k^s = c = 50, β = 30.
    Rise,
}

/// A member of the generated family.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GameSpec {
    pub players: usize,
    pub dim: usize,
    pub topology: Topology,
    pub cost: CostFamily,
    pub observer: ObserverKind,
    /// T [s]; RK4 at dt = 1 ms, so a whole number of milliseconds.
    pub horizon: f64,
}

/// Arguments that describe no game of the family.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    #[error("players: {players}: a ring needs at least 3 players, the other graphs at least 2")]
    Players { players: usize },
    #[error("dim: must be at least 1")]
    Dim,
    #[error("edges: {edges}: a connected graph of {players} players has between {} and {} edges", players - 1, players * (players - 1) / 2)]
    Edges { edges: usize, players: usize },
    #[error("width: {width}: a grid row holds between 1 and {players} players")]
    Width { width: usize, players: usize },
    #[error("horizon: {horizon}: must be a positive whole number of 1 ms steps")]
    Horizon { horizon: f64 },
}

impl fmt::Display for Topology {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Topology::Ring => write!(f, "ring"),
            Topology::Random { seed, .. } => write!(f, "random_s{seed}_"),
            Topology::Grid { width } => write!(f, "grid_w{width}_"),
        }
    }
}

impl GameSpec {
    /// The ring game of N players in the plane with the connectivity cost and RISE.
    pub fn ring(players: usize, horizon: f64) -> GameSpec {
        GameSpec {
            players,
            dim: 2,
            topology: Topology::Ring,
            cost: CostFamily::Connectivity,
            observer: ObserverKind::Rise,
            horizon,
        }
    }

    /// The scenario's name: the graph and N, then whatever differs from the ring game's
    /// defaults (dim 2, connectivity, RISE): `ring20`, `random_s7_50_d1_exponential_pi`.
    pub fn name(&self) -> String {
        let mut s = format!("{}{}", self.topology, self.players);
        if self.dim != 2 {
            s += &format!("_d{}", self.dim);
        }
        if self.cost == CostFamily::Exponential {
            s += "_exponential";
        }
        if self.observer == ObserverKind::Pi {
            s += "_pi";
        }
        s
    }

    fn check(&self) -> Result<(), SpecError> {
        let n = self.players;
        if n < 2 || (self.topology == Topology::Ring && n < 3) {
            return Err(SpecError::Players { players: n });
        }
        if self.dim == 0 {
            return Err(SpecError::Dim);
        }
        match self.topology {
            Topology::Random { edges, .. } if edges < n - 1 || edges > n * (n - 1) / 2 => {
                return Err(SpecError::Edges { edges, players: n })
            }
            Topology::Grid { width } if width == 0 || width > n => return Err(SpecError::Width { width, players: n }),
            _ => {}
        }
        let steps = self.horizon * 1000.0;
        if !(steps >= 1.0 && (steps - steps.round()).abs() < 1e-9 && steps < 1e12) {
            return Err(SpecError::Horizon { horizon: self.horizon });
        }
        Ok(())
    }

    /// The undirected edges, 1-based, each once (a < b except the ring's closing [N, 1]).
    pub fn edges(&self) -> Result<Vec<(usize, usize)>, SpecError> {
        self.check()?;
        let n = self.players;
        Ok(match self.topology {
            Topology::Ring => (1..=n).map(|i| (i, if i == n { 1 } else { i + 1 })).collect(),
            Topology::Grid { width } => {
                let mut e = Vec::new();
                for p in 0..n {
                    if p % width + 1 < width && p + 1 < n {
                        e.push((p + 1, p + 2));
                    }
                    if p + width < n {
                        e.push((p + 1, p + width + 1));
                    }
                }
                e
            }
            Topology::Random { edges, seed } => {
                let mut rng = SplitMix64(seed);
                let mut present = vec![vec![false; n + 1]; n + 1];
                let mut e = Vec::with_capacity(edges);
                let mut add = |a: usize, b: usize, e: &mut Vec<(usize, usize)>| {
                    let (a, b) = (a.min(b), a.max(b));
                    if a != b && !present[a][b] {
                        present[a][b] = true;
                        e.push((a, b));
                    }
                };
                for i in 2..=n {
                    add(1 + rng.below(i - 1), i, &mut e);
                }
                while e.len() < edges {
                    add(1 + rng.below(n), 1 + rng.below(n), &mut e);
                }
                e.sort_unstable();
                e
            }
        })
    }

    /// The scenario YAML.
    pub fn scenario_yaml(&self) -> Result<String, SpecError> {
        let edges = self.edges()?;
        let (n, dim) = (self.players, self.dim);
        let mut neighbours = vec![Vec::new(); n + 1];
        for &(a, b) in &edges {
            neighbours[a].push(b);
            neighbours[b].push(a);
        }
        if self.topology == Topology::Ring {
            // Previous, then next (the ring game's order since it was first written).
            neighbours[1].reverse();
        }
        let x = |i: usize, k: usize| format!("x{i}_{k}");
        let mut y = format!("name: {}\nplayers: {n}\ndim: {dim}\ninitial_action: [", self.name());
        y += &(0..dim * n).map(|c| format!("{}", (c % 7) as f64 - 3.0)).collect::<Vec<_>>().join(", ");
        y += "]\ncosts:\n";
        for (i, around) in neighbours.iter().enumerate().skip(1) {
            let r = 1 + i % 5;
            match self.cost {
                CostFamily::Connectivity => {
                    let coupling =
                        around.iter().map(|j| format!("{{player: {j}, c: 1}}")).collect::<Vec<_>>().join(", ");
                    let r_i = vec!["1"; dim].join(", ");
                    y += &format!("  - connectivity: {{r_ii: {r}, r_i: [{r_i}], b_i: 0, coupling: [{coupling}]}}\n");
                }
                CostFamily::Exponential => {
                    let mut f: Vec<String> = (1..=dim).map(|k| format!("{r}*{0}^2 + {0}", x(i, k))).collect();
                    f.push(format!("exp({} / 2)", x(i, 1)));
                    for &j in around {
                        f.extend((1..=dim).map(|k| format!("({} - {})^2", x(i, k), x(j, k))));
                    }
                    y += &format!("  - formula: \"{}\"\n", f.join(" + "));
                }
            }
        }
        y += "graph:\n  edges: [";
        y += &edges.iter().map(|(a, b)| format!("[{a}, {b}]")).collect::<Vec<_>>().join(", ");
        y += "]\nplant:\n  unmodeled: [";
        y += &(1..=n)
            .flat_map(|i| (1..=dim).map(move |k| format!("\"0.1*{}\"", x(i % n + 1, k))))
            .collect::<Vec<_>>()
            .join(", ");
        y += "]\n  disturbance: [";
        y += &(1..=n)
            .flat_map(|i| (1..=dim).map(move |_| format!("\"sin({} * t)\"", 1 + i % 5)))
            .collect::<Vec<_>>()
            .join(", ");
        let strategy = match self.observer {
            ObserverKind::Rise => "{observer: rise, theta: 20, ks: 50, c: 50, beta: 30}",
            ObserverKind::Pi => "{observer: pi, theta: 20, sigma: 200, k1: 2, k2: 1}",
        };
        // The disturbances' common period 2π, for the PI band metric, when the run is that long.
        let period = if self.horizon >= std::f64::consts::TAU {
            format!(", period: {}", std::f64::consts::TAU)
        } else {
            String::new()
        };
        y += &format!("]\nstrategy: {strategy}\nintegration: {{method: rk4, dt: 0.001, horizon: {}, output_every: 0.01{period}}}\n", self.horizon);
        Ok(y)
    }
}

/// The ring game of N ≥ 3 players in the plane: the connectivity cost of eq16 coupled to both
/// ring neighbours, RISE observer ([`GameSpec::ring`]).
pub fn ring_game(n: usize, horizon: f64) -> String {
    GameSpec::ring(n, horizon)
        .scenario_yaml()
        .expect("a ring game needs at least 3 players and a horizon of whole milliseconds")
}

/// SplitMix64 (Steele, Lea, Flood 2014): a few lines, so the same seed gives the same graph on
/// every machine and with every version of every crate.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in 0..k (k ≥ 1), by rejection.
    fn below(&mut self, k: usize) -> usize {
        let k = k as u64;
        let zone = u64::MAX - u64::MAX % k;
        loop {
            let v = self.next();
            if v < zone {
                return (v % k) as usize;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nash_agent::scenario::Scenario;

    fn kinds(n: usize) -> Vec<Topology> {
        vec![Topology::Ring, Topology::Random { edges: 2 * n, seed: 7 }, Topology::Grid { width: 4 }]
    }

    #[test]
    fn every_kind_loads_with_the_edges_it_was_given() {
        for n in [3, 7, 12] {
            for topology in kinds(n) {
                for (dim, cost, observer) in [
                    (1, CostFamily::Exponential, ObserverKind::Pi),
                    (2, CostFamily::Connectivity, ObserverKind::Rise),
                    (3, CostFamily::Exponential, ObserverKind::Rise),
                ] {
                    let spec = GameSpec {
                        players: n,
                        dim,
                        topology: match topology {
                            Topology::Grid { .. } => Topology::Grid { width: 4.min(n) },
                            t => t,
                        },
                        cost,
                        observer,
                        horizon: 0.5,
                    };
                    let Ok(yaml) = spec.scenario_yaml() else {
                        // A random graph of 3 players has at most 3 edges.
                        assert!(matches!(spec.topology, Topology::Random { .. }) && n == 3);
                        continue;
                    };
                    let s = Scenario::from_yaml(&yaml, &spec.name())
                        .unwrap_or_else(|e| panic!("{}: {e}\n{yaml}", spec.name()));
                    assert_eq!((s.players, s.dim), (n, dim));
                    let degree: usize = (0..n).map(|i| s.graph.neighbours(i).len()).sum();
                    assert_eq!(degree, 2 * spec.edges().unwrap().len(), "{}", spec.name());
                }
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_graph_and_another_seed_another() {
        let g = |seed| {
            GameSpec { topology: Topology::Random { edges: 40, seed }, ..GameSpec::ring(20, 1.0) }.edges().unwrap()
        };
        assert_eq!(g(3), g(3));
        assert_ne!(g(3), g(4));
        assert_eq!(g(3).len(), 40);
    }

    #[test]
    fn a_grid_joins_rows_and_columns() {
        let e = GameSpec { topology: Topology::Grid { width: 3 }, ..GameSpec::ring(7, 1.0) }.edges().unwrap();
        // 1 2 3 / 4 5 6 / 7
        assert_eq!(e, vec![(1, 2), (1, 4), (2, 3), (2, 5), (3, 6), (4, 5), (4, 7), (5, 6)]);
    }

    #[test]
    fn arguments_outside_the_family_are_named() {
        let ring = GameSpec::ring(5, 1.0);
        assert_eq!(GameSpec { players: 2, ..ring }.edges(), Err(SpecError::Players { players: 2 }));
        assert_eq!(GameSpec { dim: 0, ..ring }.edges(), Err(SpecError::Dim));
        assert_eq!(
            GameSpec { topology: Topology::Random { edges: 11, seed: 1 }, ..ring }.edges(),
            Err(SpecError::Edges { edges: 11, players: 5 })
        );
        assert_eq!(
            GameSpec { topology: Topology::Grid { width: 6 }, ..ring }.edges(),
            Err(SpecError::Width { width: 6, players: 5 })
        );
        assert_eq!(GameSpec { horizon: 0.0005, ..ring }.edges(), Err(SpecError::Horizon { horizon: 0.0005 }));
        assert!(SpecError::Edges { edges: 11, players: 5 }.to_string().contains("between 4 and 10 edges"));
    }
}
