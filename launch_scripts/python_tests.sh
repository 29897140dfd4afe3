#!/usr/bin/env bash
# Runs the rclpy tests (tests/python) with the venv's Python, after launch_scripts/setup_python.sh.
# They start real player and coordinator processes from target/release (build them first:
# cargo build --release --workspace --bins). Each test picks its own ROS_DOMAIN_ID; DDS stays on
# loopback. Extra arguments go to pytest: options (-k inspect, -x) apply to all of tests/python;
# with a path among them (tests/python/test_rclpy_run.py) only what they name runs.
# Exits non-zero on failure.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash launch_scripts/setup_python.sh
# shellcheck disable=SC1091
. .venv/bin/nash-env
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
for exe in nash_agent nash_coordinator nash_foxglove; do
  [ -x "${NASH_BIN_DIR:-target/release}/$exe" ] || {
    echo "python_tests: ${NASH_BIN_DIR:-target/release}/$exe not found; build first: cargo build --release --workspace --bins" >&2
    exit 1
  }
done
targets=(tests/python)
for a in "$@"; do
  case "$a" in -*) ;; *) [ -e "${a%%::*}" ] && targets=() ;; esac
done
# -s: the tests' one-line run summaries show. lark (a rosidl dependency) warns on import.
exec .venv/bin/python -m pytest -p no:cacheprovider -v -s \
  -W "ignore:module 'sre_parse' is deprecated:DeprecationWarning" \
  -W "ignore:module 'sre_constants' is deprecated:DeprecationWarning" \
  "${targets[@]}" "$@"
