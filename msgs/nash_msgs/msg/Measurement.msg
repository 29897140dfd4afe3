# The plant gives player `player` its measured action at the start of a round
# (topic: <ns>/player_<i>/measured_action). One round per integrator stage.
string run_id
uint32 player          # 1-based
uint64 step            # integration step index k (t_k = k dt)
uint8 stage            # integrator stage (0 for Euler; 0..3 for RK4)
bool last              # the evaluation round at t = T: answer, do not integrate
float64 t              # the stage's time [s]
float64[] action       # x_i, n values
