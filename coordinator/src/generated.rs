//! Generated games for scale work that anyone can reproduce: scenario text for N players, the
//! same family at every N, used by `nash_bench` and the scale tests.

/// A ring game of N players in the plane: the connectivity cost of eq16 with r_ii = 1 + (i mod
/// 5), coupled to both ring neighbours, RISE observer, disturbances i sin(t) + unmodeled x_i+1.
pub fn ring_game(n: usize, horizon: f64) -> String {
    let mut y = format!("name: ring{n}\nplayers: {n}\ndim: 2\ninitial_action: [");
    y += &(0..2 * n).map(|c| format!("{}", (c % 7) as f64 - 3.0)).collect::<Vec<_>>().join(", ");
    y += "]\ncosts:\n";
    for i in 1..=n {
        let r = 1 + i % 5;
        let (a, b) = (if i == 1 { n } else { i - 1 }, if i == n { 1 } else { i + 1 });
        y += &format!("  - connectivity: {{r_ii: {r}, r_i: [1, 1], b_i: 0, coupling: [{{player: {a}, c: 1}}, {{player: {b}, c: 1}}]}}\n");
    }
    y += "graph:\n  edges: [";
    y += &(1..=n).map(|i| format!("[{i}, {}]", if i == n { 1 } else { i + 1 })).collect::<Vec<_>>().join(", ");
    y += "]\nplant:\n  unmodeled: [";
    y += &(1..=n).flat_map(|i| [format!("\"0.1*x{}_1\"", i % n + 1), format!("\"0.1*x{}_2\"", i % n + 1)]).collect::<Vec<_>>().join(", ");
    y += "]\n  disturbance: [";
    y += &(1..=n)
        .flat_map(|i| {
            let d = format!("\"sin({} * t)\"", 1 + i % 5);
            [d.clone(), d]
        })
        .collect::<Vec<_>>()
        .join(", ");
    y += &format!("]\nstrategy: {{observer: rise, theta: 20, ks: 50, c: 50, beta: 30}}\nintegration: {{method: rk4, dt: 0.001, horizon: {horizon}, output_every: 0.01}}\n");
    y
}
