#!/usr/bin/env bash
# Looks at a running run from rclpy: `nash_inspect.sh list`, `nash_inspect.sh echo TOPIC`,
# `nash_inspect.sh rate TOPIC` (see nash_inspect.sh --help). Sets up the Python venv first if
# needed (launch_scripts/setup_python.sh; its output goes to stderr), then runs
# launch_scripts/nash_inspect.py with the venv's Python. DDS stays on loopback.
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
VENV=${NASH_VENV:-$HERE/../.venv}
bash "$HERE/setup_python.sh" -q >&2
# shellcheck disable=SC1091
. "$VENV/bin/nash-env"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec "$VENV/bin/python" "$HERE/nash_inspect.py" "$@"
