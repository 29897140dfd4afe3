#!/usr/bin/env bash
# Runs one scenario distributed: the coordinator and one nash_agent process per player, each its
# own ROS 2 node, on DDS over loopback. Builds what is missing first. Ctrl-C stops every process.
#
#   launch_scripts/run.sh [SCENARIO.yaml | NAME] [--out DIR] [--mode lockstep|realtime] [--rate HZ]
#                         [--keystore KEYSTORE] [--foxglove [ADDR:PORT]]
#                         [--robots mujoco|none] [--robot-args "ARGS"]
#                         [-- extra nash_coordinator options [--ros-args ...]]
#
# `--mode realtime` runs every node on its own clock (docs/realtime.md), `--rate` sets the
# players' timer rate there. A `--ros-args ...` block or a `--mode` among the extra options goes
# to every node (the players too), so that `run.sh -- --ros-args -r __ns:=/g2` runs the whole game
# in /g2.
# With no scenario it runs the paper's Example 1 with the RISE observer. The summary is printed
# at the end; summary.json, trajectory.csv and the figures are written to DIR
# (default out/<scenario name>). ROS_DOMAIN_ID picks the DDS domain (default 0).
# `--keystore KEYSTORE` runs it secured (DDS Security, SROS2: docs/security.md), each node with
# its own enclave (NS/coordinator, NS/player_<i>) and ROS_SECURITY_STRATEGY=Enforce; a KEYSTORE
# that does not exist yet is made first for this scenario (launch_scripts/keystore.sh).
# `--foxglove [ADDR:PORT]` also starts nash_foxglove (default 127.0.0.1:8765) for the run's live
# view in Foxglove (docs/foxglove.md); it ends with the run. Not with --keystore (the bridge has
# no enclave).
# A scenario whose plant is `external` (robots: docs/robots.md) runs in real time, and by default
# with N MuJoCo robots (launch_scripts/mujoco_robots.py, started first, stopped last;
# its timing statistics go to DIR/robots.json); player i is pointed at /robot_<i>/pose (or odom)
# and /robot_<i>/cmd_vel. `--robot-args "--wind 2,0 --mass-scale 3"` passes options to it;
# `--robots none` starts no physics (your own robots publish those topics).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
scenario="$here/scenarios/example1_rise.yaml"
out=""
extra=()
keystore=""
foxglove=""
robots=""
robot_args=""
every=()      # options for every node
player_only=()
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="$2"; shift 2 ;;
    --mode) [ $# -ge 2 ] || { echo "run.sh: --mode needs lockstep or realtime" >&2; exit 2; }; every+=(--mode "$2"); shift 2 ;;
    --rate) [ $# -ge 2 ] || { echo "run.sh: --rate needs a rate in Hz" >&2; exit 2; }; player_only+=(--rate "$2"); shift 2 ;;
    --keystore) [ $# -ge 2 ] || { echo "run.sh: --keystore needs a keystore directory" >&2; exit 2; }; keystore="$2"; shift 2 ;;
    --foxglove)
      foxglove="127.0.0.1:8765"
      case "${2-}" in ''|-*) shift ;; *:*) foxglove="$2"; shift 2 ;; *) shift ;; esac ;;
    --robots) [ $# -ge 2 ] || { echo "run.sh: --robots needs mujoco or none" >&2; exit 2; }; robots="$2"; shift 2 ;;
    --robot-args) [ $# -ge 2 ] || { echo "run.sh: --robot-args needs a quoted list of options" >&2; exit 2; }; robot_args="$2"; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,28p' "$0"; exit 0 ;;
    *) scenario="$1"; shift ;;
  esac
done
# A bare name (example2_pi_loss) means one of the shipped scenarios.
if [ ! -f "$scenario" ] && [ -f "$here/scenarios/$scenario.yaml" ]; then scenario="$here/scenarios/$scenario.yaml"; fi
if [ ! -f "$scenario" ]; then
  shipped=$(cd "$here/scenarios" && ls -1 -- *.yaml | sed 's/\.yaml$//')
  nearest=$(printf '%s\n' "$shipped" | python3 -c 'import difflib, sys; m = difflib.get_close_matches(sys.argv[1], sys.stdin.read().split(), 1); print(m[0] if m else "")' "$(basename "$scenario" .yaml)" 2>/dev/null || true)
  echo "run.sh: no scenario file $scenario (nor $here/scenarios/$scenario.yaml)${nearest:+; did you mean $nearest?}" >&2
  echo "run.sh: the shipped scenarios are: $(printf '%s\n' "$shipped" | paste -sd' ' | sed 's/ /, /g')" >&2
  exit 2
fi
players=$(awk '/^players:/ {print $2; exit}' "$scenario")
case "$players" in ''|*[!0-9]*) echo "run.sh: $scenario: no 'players: N' line" >&2; exit 2 ;; esac
name=$(awk '/^name:/ {print $2; exit}' "$scenario"); name=${name:-$(basename "$scenario" .yaml)}
out=${out:-"$root/out/$name"}
# Robots as the plant (plant.external): real time, with MuJoCo unless told otherwise.
external=0
grep -qE '^[[:space:]]+external:' "$scenario" && external=1
case "$robots" in
  "") robots=$([ "$external" = 1 ] && echo mujoco || echo none) ;;
  mujoco|none) [ "$external" = 1 ] || [ "$robots" = none ] || { echo "run.sh: --robots mujoco: $scenario has no plant.external section" >&2; exit 2; } ;;
  *) echo "run.sh: --robots: mujoco or none, got $robots" >&2; exit 2 ;;
esac
if [ "$external" = 1 ] && [[ " ${every[*]-} " != *" --mode "* ]]; then every+=(--mode realtime); fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
domain=${ROS_DOMAIN_ID:-0}

if ! command -v cargo >/dev/null; then
  [ -f "$HOME/.cargo/env" ] && . "$HOME/.cargo/env"
fi
command -v cargo >/dev/null || { echo "run.sh: cargo not found; install Rust with rustup (https://rustup.rs)" >&2; exit 1; }
echo "== building (release; quick when up to date)"
(cd "$root" && cargo build --release --locked --bins -q)
bin="$root/target/release"
run_id="run-$(date +%s)-$$"
logs="$out/logs"; mkdir -p "$logs"

pids=()
fox_pid=""
robot_pid=""
cleanup() {
  for p in ${pids[@]+"${pids[@]}"} $fox_pid $robot_pid; do kill -INT "$p" 2>/dev/null || true; done
  # The robots write their statistics when stopped: a moment for that.
  for _ in $(seq 1 30); do [ -n "$robot_pid" ] && kill -0 "$robot_pid" 2>/dev/null || break; sleep 0.1; done
  sleep 0.5
  for p in ${pids[@]+"${pids[@]}"} $fox_pid $robot_pid; do kill -KILL "$p" 2>/dev/null || true; done
}
trap 'echo; echo "run.sh: interrupted; stopping every process"; cleanup; exit 130' INT TERM

# The --ros-args block (up to a lone --) is for every node; the rest is the coordinator's.
# A --mode (and its value) is for every node too.
coord_extra=(); ros_args=(); in_ros=0; next_is_mode=0
for a in ${extra[@]+"${extra[@]}"}; do
  if [ "$in_ros" = 1 ]; then
    if [ "$a" = "--" ]; then in_ros=0; else ros_args+=("$a"); fi
  elif [ "$next_is_mode" = 1 ]; then
    every+=("$a"); next_is_mode=0
  elif [ "$a" = "--mode" ]; then
    every+=("$a"); next_is_mode=1
  elif [ "$a" = "--ros-args" ]; then
    in_ros=1; ros_args+=("$a")
  else
    coord_extra+=("$a")
  fi
done
[ "$next_is_mode" = 0 ] || { echo "run.sh: --mode needs lockstep or realtime" >&2; exit 2; }
if [ ${#player_only[@]} -gt 0 ] && [[ " ${every[*]-} " != *" --mode realtime "* ]]; then
  echo "run.sh: --rate is for --mode realtime" >&2; exit 2
fi
extra=(${every[@]+"${every[@]}"} ${coord_extra[@]+"${coord_extra[@]}"} ${ros_args[@]+"${ros_args[@]}"})

# DDS Security: each node's enclave is NS/<node> (NS from a __ns:= remap, else /nash).
ns=/nash
for a in ${ros_args[@]+"${ros_args[@]}"}; do case "$a" in __ns:=*) ns="${a#__ns:=}" ;; esac; done
enclave() { :; }
if [ -n "$keystore" ]; then
  if [ ! -e "$keystore" ]; then
    echo "== making the keystore $keystore for $name (namespace $ns)"
    bash "$here/keystore.sh" "$keystore" "$scenario" --namespace "$ns"
  fi
  [ -d "$keystore/enclaves" ] || { echo "run.sh: --keystore $keystore: not a keystore (no enclaves/ directory)" >&2; exit 2; }
  export ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce ROS_SECURITY_KEYSTORE="$(cd "$keystore" && pwd)"
  unset ROS_SECURITY_ENCLAVE_OVERRIDE
  echo "== secured: DDS Security with the keystore $ROS_SECURITY_KEYSTORE (Enforce)"
  enclave() { echo "--ros-args -e ${ns%/}/$1"; }
fi

if [ -n "$foxglove" ]; then
  [ -z "$keystore" ] || { echo "run.sh: --foxglove and --keystore: the bridge cannot join a secured run (no enclave)" >&2; exit 2; }
  "$bin/nash_foxglove" --address "$foxglove" --domain-id "$domain" ${ros_args[@]+"${ros_args[@]}"} > "$logs/foxglove.out" 2> "$logs/foxglove.log" &
  fox_pid=$!
  echo "== live view: Foxglove → Open connection → ws://$foxglove (layout docs/foxglove/nash_layout.json)"
fi
robot_remap() { :; }
if [ "$robots" = mujoco ]; then
  bash "$here/setup_python.sh" -q
  init=$(sed -n 's/^initial_action:[[:space:]]*\[\(.*\)\].*/\1/p' "$scenario" | tr -d ' ')
  [ -n "$init" ] || { echo "run.sh: $scenario: the robots' start needs initial_action as one line [x11, x12, ...]" >&2; exit 2; }
  pose_topic=pose; odom=()
  if grep -qE '^[[:space:]]+pose:[[:space:]]*odometry' "$scenario"; then pose_topic=odom; odom=(--odometry); fi
  rm -f "$logs/robots.ready" "$out/robots.json"
  # shellcheck disable=SC2086 # --robot-args is a list of options
  (. "$root/.venv/bin/nash-env" && exec python "$here/mujoco_robots.py" --robots "$players" --initial="$init" \
    ${odom[@]+"${odom[@]}"} --stats "$out/robots.json" --ready "$logs/robots.ready" $robot_args) 2> "$logs/robots.log" &
  robot_pid=$!
  for _ in $(seq 1 600); do
    [ -e "$logs/robots.ready" ] && break
    kill -0 "$robot_pid" 2>/dev/null || { echo "run.sh: the MuJoCo robots failed to start; their log:" >&2; tail -n 5 "$logs/robots.log" >&2; exit 1; }
    sleep 0.1
  done
  [ -e "$logs/robots.ready" ] || { echo "run.sh: the MuJoCo robots were not up within 60 s" >&2; cleanup; exit 1; }
  echo "== robots: $players MuJoCo robots (launch_scripts/robots/planar_robots.xml${robot_args:+, $robot_args}); log $logs/robots.log"
  robot_remap() { echo "--ros-args -r ~/$pose_topic:=/robot_$1/$pose_topic -r ~/cmd_vel:=/robot_$1/cmd_vel"; }
fi
echo "== $name: coordinator + $players players (domain $domain, run $run_id); logs in $logs"
"$bin/nash_coordinator" --scenario "$scenario" --out "$out" --domain-id "$domain" --run-id "$run_id" --progress ${extra[@]+"${extra[@]}"} $(enclave coordinator) 2> "$logs/coordinator.log" &
coord=$!; pids+=("$coord")
for i in $(seq 1 "$players"); do
  "$bin/nash_agent" --scenario "$scenario" --player "$i" --domain-id "$domain" --run-id "$run_id" ${every[@]+"${every[@]}"} ${player_only[@]+"${player_only[@]}"} ${ros_args[@]+"${ros_args[@]}"} $(enclave "player_$i") $(robot_remap "$i") 2> "$logs/player_$i.log" &
  pids+=("$!")
done
set +e
wait "$coord"; rc=$?
set -e
# Players end by themselves when the coordinator says the run is over; give them a moment.
for p in "${pids[@]:1}"; do
  for _ in $(seq 1 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
done
cleanup
trap - INT TERM
if [ -n "$robot_pid" ] && [ -f "$out/robots.json" ]; then
  echo "robots: $(python3 -c 'import json,sys; s=json.load(open(sys.argv[1])); print("%d steps over %.1f s, at most %.1f ms behind real time; commands per robot %s, largest gap %.0f ms" % (s["steps"], s["wall_seconds"], 1e3*s["behind_max_s"], s["commands_received"], 1e3*max(s["command_gap_max_s"])))' "$out/robots.json")"
fi
if [ $rc -ne 0 ]; then
  echo "run.sh: the coordinator failed (exit $rc); last lines of its log:" >&2
  tail -n 5 "$logs/coordinator.log" >&2
fi
exit $rc
