# What player `player` sends the coordinator in a round (topic: <ns>/player_<i>/control):
# its control input and its observer's estimate of the extended state.
string run_id
uint32 player          # 1-based
uint64 step
uint8 stage
float64[] u            # u_i, n values (eq8 / eq11)
float64[] z_hat        # ẑ_i, n values (eq9 / eq12)
float64[] estimates    # y_i (N*n values) at stage 0, for the coordinator's consensus error; empty at other stages
float64 stamp          # the sender's clock when it sent this (s since the UNIX epoch; 0 in lockstep runs)
