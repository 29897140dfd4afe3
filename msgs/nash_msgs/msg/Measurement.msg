# The plant gives player `player` what it senses at the start of a round
# (topic: <ns>/player_<i>/measured_action): its own action and its neighbours' actions
# (a_ij (y_ij - x_j) in eq9/eq12 uses the neighbours' actions directly). One round per
# integrator stage.
string run_id
uint32 player          # 1-based
uint64 step            # integration step index k (t_k = k dt)
uint8 stage            # integrator stage (0 for Euler; 0..3 for RK4)
bool last              # the evaluation round at t = T: answer, do not integrate
float64 t              # the stage's time [s]
float64[] action       # x_i, n values
uint32[] neighbours     # 1-based neighbours of the player, in the order of neighbour_actions
float64[] neighbour_actions  # x_k of each neighbour k, n values each, neighbour-major
float64 stamp          # the sender's clock when it sent this (s since the UNIX epoch; 0 in lockstep runs)
