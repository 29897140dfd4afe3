#!/usr/bin/env bash
# Runs one scenario distributed: the coordinator and one nash_agent process per player, each its
# own ROS 2 node, on DDS over loopback. Builds what is missing first. Ctrl-C stops every process.
#
#   launch_scripts/run.sh [SCENARIO.yaml | NAME] [--out DIR] [--mode lockstep|realtime] [--rate HZ]
#                         [--keystore KEYSTORE] [--foxglove [ADDR:PORT]]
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
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
scenario="$here/scenarios/example1_rise.yaml"
out=""
extra=()
keystore=""
foxglove=""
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
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
    *) scenario="$1"; shift ;;
  esac
done
# A bare name (example2_pi_loss) means one of the shipped scenarios.
if [ ! -f "$scenario" ] && [ -f "$here/scenarios/$scenario.yaml" ]; then scenario="$here/scenarios/$scenario.yaml"; fi
[ -f "$scenario" ] || { echo "run.sh: no scenario file $scenario (nor $here/scenarios/$scenario.yaml)" >&2; exit 2; }
players=$(awk '/^players:/ {print $2; exit}' "$scenario")
case "$players" in ''|*[!0-9]*) echo "run.sh: $scenario: no 'players: N' line" >&2; exit 2 ;; esac
name=$(awk '/^name:/ {print $2; exit}' "$scenario"); name=${name:-$(basename "$scenario" .yaml)}
out=${out:-"$root/out/$name"}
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
cleanup() {
  for p in ${pids[@]+"${pids[@]}"} $fox_pid; do kill -INT "$p" 2>/dev/null || true; done
  sleep 0.5
  for p in ${pids[@]+"${pids[@]}"} $fox_pid; do kill -KILL "$p" 2>/dev/null || true; done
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
echo "== $name: coordinator + $players players (domain $domain, run $run_id); logs in $logs"
"$bin/nash_coordinator" --scenario "$scenario" --out "$out" --domain-id "$domain" --run-id "$run_id" --progress ${extra[@]+"${extra[@]}"} $(enclave coordinator) 2> "$logs/coordinator.log" &
coord=$!; pids+=("$coord")
for i in $(seq 1 "$players"); do
  "$bin/nash_agent" --scenario "$scenario" --player "$i" --domain-id "$domain" --run-id "$run_id" ${every[@]+"${every[@]}"} ${player_only[@]+"${player_only[@]}"} ${ros_args[@]+"${ros_args[@]}"} $(enclave "player_$i") 2> "$logs/player_$i.log" &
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
if [ $rc -ne 0 ]; then
  echo "run.sh: the coordinator failed (exit $rc); last lines of its log:" >&2
  tail -n 5 "$logs/coordinator.log" >&2
fi
exit $rc
