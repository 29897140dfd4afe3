#!/usr/bin/env bash
# The cost of a live view: rounds/s of `nash_bench distributed --horizon H` (the eight paper
# cases, median over them) with no bridge, with `nash_foxglove` on the run's domain and no client,
# and with the bridge and a client reading every channel (Python `websockets` from the venv),
# the three alternating REPEAT times, so that they are compared in the same minutes.
# Runs inside a network namespace with only loopback (as root: unshare -n), so that nothing
# else on the machine hears the runs.
#
# Usage: launch_scripts/foxglove_bench.sh [HORIZON (default 1)] [REPEAT (default 1)]
# Needs: cargo build --release -p nash_bench -p nash_foxglove -p nash_agent -p nash_coordinator,
# and launch_scripts/setup_python.sh (for the client).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
HORIZON=${1:-1}
REPEAT=${2:-1}
BIN=${NASH_BIN_DIR:-target/release}
if [ "${NASH_IN_NETNS:-}" != 1 ]; then
  exec unshare -n env NASH_IN_NETNS=1 bash -c 'ip link set lo up; exec bash "$0" "$@"' "$0" "$HORIZON" "$REPEAT"
fi
DOMAIN=90
PORT=8765
COUNT=$(mktemp)
trap 'rm -f "$COUNT"' EXIT
client() {
  .venv/bin/python - "$PORT" "$COUNT" >/dev/null 2>&1 <<'PY' &
import json, signal, sys, time
from websockets.sync.client import connect
n = 0


def done(*_):
    with open(sys.argv[2], "w") as f:
        f.write(f"{n}\n")
    sys.exit(0)


signal.signal(signal.SIGTERM, done)
for attempt in range(100):
    try:
        ws = connect(f"ws://127.0.0.1:{sys.argv[1]}", subprotocols=["foxglove.sdk.v1"], max_size=None)
        break
    except OSError:
        time.sleep(0.1)
subs = 0
with ws:
    while True:
        m = ws.recv()
        if isinstance(m, str):
            j = json.loads(m)
            if j.get("op") == "advertise":
                new = [{"id": subs + k + 1, "channelId": c["id"]} for k, c in enumerate(j["channels"])]
                subs += len(new)
                ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
        else:
            n += 1
PY
  echo $!
}
case_run() {
  local label=$1 bridge=$2 reader=$3 bpid="" cpid=""
  if [ "$bridge" = 1 ]; then
    "$BIN/nash_foxglove" --domain-id "$DOMAIN" --address "127.0.0.1:$PORT" >/dev/null 2>&1 &
    bpid=$!
    sleep 0.5
  fi
  if [ "$reader" = 1 ]; then cpid=$(client); sleep 0.5; fi
  local line
  line=$("$BIN/nash_bench" distributed --horizon "$HORIZON" --pings 500 --domain-id "$DOMAIN" | grep "^median over the cases")
  local rss=""
  [ -n "$bpid" ] && rss=$(awk '/VmHWM/ {print $2 " kB peak RSS of the bridge"}' "/proc/$bpid/status")
  local got=""
  if [ -n "$cpid" ]; then
    kill "$cpid" 2>/dev/null || true
    wait "$cpid" 2>/dev/null || true
    got="; the client received $(cat "$COUNT") messages"
  fi
  [ -n "$bpid" ] && { kill -INT "$bpid"; wait "$bpid" 2>/dev/null || true; }
  echo "$label: ${line#median over the cases, }${rss:+ ($rss$got)}"
}
for r in $(seq "$REPEAT"); do
  case_run "no bridge              " 0 0
  case_run "bridge, no client      " 1 0
  case_run "bridge, reading client " 1 1
done
