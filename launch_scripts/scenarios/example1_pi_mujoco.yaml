# Example 1's game (eq16, x* = -1/2 everywhere), PI observer (eq8-9), on five MuJoCo robots: docs/robots.md.
# The same game, graph and x(0) as example1_pi.yaml, sigma 50 (not 200); the plant is physics the paper did not model (mass, damping, friction, saturated velocity actuators).
name: example1_pi_mujoco
players: 5
dim: 2
initial_action: [-10, 2, -3, -8, -5, 6, 0, -8, -1, 10]
costs:
  - connectivity: {r_ii: 1, r_i: [1, 1], b_i: 1, coupling: [{player: 2, c: 1}]}
  - connectivity: {r_ii: 2, r_i: [2, 2], b_i: 2, coupling: [{player: 3, c: 1}]}
  - connectivity: {r_ii: 3, r_i: [3, 3], b_i: 3, coupling: [{player: 2, c: 1}]}
  - connectivity: {r_ii: 4, r_i: [4, 4], b_i: 4, coupling: [{player: 2, c: 1}, {player: 5, c: 1}]}
  - connectivity: {r_ii: 5, r_i: [5, 5], b_i: 5, coupling: [{player: 1, c: 1}]}
graph:
  edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]
plant:
  # The robots are the plant: five MuJoCo robots (launch_scripts/mujoco_robots.py, model
  # launch_scripts/robots/planar_robots.xml), each player's action its robot's position in the plane.
  external:
    pose: odometry       # nav_msgs/Odometry on ~/odom; u goes out as a Twist on ~/cmd_vel
    action: [x, y]       # action coordinate j is the position along this axis
    pose_timeout: 0.5    # no valid pose for 0.5 s ends the player's run
    max_jump: 0.5        # a pose farther than max_jump + max_speed · Δt from the last one accepted
    max_speed: 20        # is refused (m, m/s)
strategy:
  observer: pi
  theta: 20
  sigma: 50               # not example1_pi's 200: poles at sigma*k1/2 = 50 rad/s, for poses 5-10 ms old (docs/robots.md)
  k1: 2
  k2: 1
integration:
  method: rk4
  dt: 0.001
  horizon: 20
  output_every: 0.01
realtime:
  rate: 250              # the players' timer [Hz]: each tick also sends the robot a command
  hold: 0.5
