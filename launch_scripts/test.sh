#!/usr/bin/env bash
# Runs every test: builds the workspace once (release), runs the Rust unit and integration tests
# (which spawn real player and coordinator processes), then the rclpy tests when present.
# Does its own set-up; DDS stays on loopback.
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
command -v cargo >/dev/null || { echo "test.sh: cargo not found; install Rust with rustup (https://rustup.rs)" >&2; exit 1; }
# The packet-loss test drops packets with iptables inside a network namespace of its own.
if ! command -v iptables >/dev/null; then
  echo "== installing iptables (for tests/loss.rs)"
  (apt-get update -qq && apt-get install -y -qq iptables) >/dev/null 2>&1 || echo "test.sh: could not install iptables; tests/loss.rs will fail" >&2
fi
echo "== build (release, once for all tests)"
cargo build --release --locked --workspace --bins --tests
echo "== Rust tests"
cargo test --release --locked --workspace
if [ -x launch_scripts/python_tests.sh ]; then
  echo "== rclpy tests"
  bash launch_scripts/python_tests.sh
fi
echo "== all tests passed"
