# A player's statistics of a real-time run (`--mode realtime`; topic: <ns>/player_<i>/report),
# a few times per second and when the run ends; counts since the player's process started.
# Ages are the receiver's clock minus the sender's stamp, in a histogram of 8 bins per octave
# from 1 us (bin b holds ages in [2^(b/8), 2^((b+1)/8)) us; bin 0 also everything below 1 us).
string run_id
uint32 player                   # 1-based
uint64 ticks                    # timer ticks
uint64 overruns                 # ticks that fired a whole period or more late
uint64 stale_neighbour_ticks    # (tick, neighbour) pairs whose latest estimates were older than the staleness limit
uint32[] measurement_ages       # histogram of the ages of the measurements used, one count a tick
uint32[] estimates_ages         # histogram of the ages of the neighbours' estimates used, one count a (tick, neighbour)
float64 measurement_age_max     # [s]
float64 estimates_age_max       # [s]
float64 stamp                   # the sender's clock when it sent this (s since the UNIX epoch)
float64 rate                    # the timer rate when this was sent [Hz] (parameter realtime.rate, settable while it runs)
float64 staleness               # the staleness limit when this was sent [s] (parameter realtime.staleness)
