# A player announces itself to the coordinator (topic: <ns>/join), repeatedly until the run
# starts. The coordinator admits it only if scenario_hash equals its own.
string run_id          # the run the player wants to join; empty: any run of this scenario
uint32 player          # 1-based player index
string scenario_hash   # SHA-256 (hex) of what the scenario file means (parsed, keys sorted: comments do not count)
string node_name       # fully qualified node name, for messages
string observer        # the player's observer: pi, rise or gradient (the scenario's strategy.observer)
float64[] gains        # its gains as it runs them (after parameter overrides): pi: sigma k1 k2; rise: ks c beta; gradient: none
float64[] theta        # its consensus gains theta_ij, one per player j (eq9/eq12)
