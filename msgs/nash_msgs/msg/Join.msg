# A player announces itself to the coordinator (topic: <ns>/join), repeatedly until the run
# starts. The coordinator admits it only if scenario_hash equals its own.
string run_id          # the run the player wants to join; empty: any run of this scenario
uint32 player          # 1-based player index
string scenario_hash   # SHA-256 (hex) of the scenario file's bytes
string node_name       # fully qualified node name, for messages
