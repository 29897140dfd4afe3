# Example 2: the non-quadratic game (player 1 has 10 exp(x11)), RISE observer (eq11-12), unmodeled terms and disturbances, communication lost for 0.01 < t < 2.
# Defaults of the README: ring graph 1-2-3-4-5-1, a_ij = 1, theta_bar = 1, theta = 20, RK4 at 1 ms, T = 20 s.
name: example2_rise_loss
players: 5
dim: 2
initial_action: [-10, 2, -3, -8, -5, 6, 0, -8, -1, 10]
costs:
  - formula: "x11^2 + x12^2 + x11 + x12 + 1 + 10*exp(x11) + (x11 - x21)^2 + (x12 - x22)^2"
  - connectivity: {r_ii: 2, r_i: [2, 2], b_i: 2, coupling: [{player: 3, c: 1}]}
  - connectivity: {r_ii: 3, r_i: [3, 3], b_i: 3, coupling: [{player: 2, c: 1}]}
  - connectivity: {r_ii: 4, r_i: [4, 4], b_i: 4, coupling: [{player: 2, c: 1}, {player: 5, c: 1}]}
  - connectivity: {r_ii: 5, r_i: [5, 5], b_i: 5, coupling: [{player: 1, c: 1}]}
graph:
  edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]
plant:
  unmodeled: ["x21", "x22", "x11^2 + x31", "x22", "x31", "x32", "x41", "x42", "x51", "x52"]
  disturbance: ["sin(t)", "sin(t)", "2*sin(2*t)", "2*sin(2*t)", "3*sin(3*t)", "3*sin(3*t)", "4*sin(4*t)", "4*sin(4*t)", "5*sin(5*t)", "5*sin(5*t)"]
strategy:
  observer: rise
  theta: 20
  ks: 50
  c: 50
  beta: 30
communication:
  outages:
    - {from: 0.01, to: 2.0}
integration:
  method: rk4
  dt: 0.001
  horizon: 20
  output_every: 0.01
  period: 6.283185307179586
