# What player `player` publishes to its neighbours for a round (topic: <ns>/player_<i>/estimates):
# its consensus estimates of everybody's actions at that round, and its own action as it last
# measured it. A player publishes the estimates of round r as soon as it has answered round r-1
# (they depend only on its own state), so that they reach its neighbours while the plant advances.
string run_id
uint32 player          # 1-based
uint64 step            # the round (step, stage) these estimates are for
uint8 stage
float64[] action       # x_i as last measured: at the previous round (x_i(0) for the first round), n values
float64[] estimates    # y_i = (y_i1, ..., y_iN) at this round, N*n values, player-major; y_ii is
                       # x_i as last measured under `self_estimate: measured` (the receiver uses
                       # this round's measured x_i there), the estimator's own state under `literal`
float64 stamp          # the sender's clock when it sent this (s since the UNIX epoch; 0 in lockstep runs)
