# What player `player` publishes to its neighbours in a round
# (topic: <ns>/player_<i>/estimates): its action and its consensus estimates of everybody's.
string run_id
uint32 player          # 1-based
uint64 step
uint8 stage
float64[] action       # x_i, n values
float64[] estimates    # y_i = (y_i1, ..., y_iN), N*n values, player-major
