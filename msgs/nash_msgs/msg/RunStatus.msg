# The coordinator's view of the run (topic: <ns>/status), at every phase change and a few times
# per second.
string run_id
string scenario_hash
string phase           # "waiting", "running", "done" or "failed"
uint64 step            # integration steps completed
float64 t              # simulated time [s]
float64 ne_error       # ||x - x*||
uint32[] missing       # 1-based players not present (waiting) or not answering (failed)
string message         # human-readable detail (why it failed, ...)
string[] participants   # once running: the DDS participant (GUID prefix, 24 hex digits) each player 1..N joined from; players accept estimates only from these
