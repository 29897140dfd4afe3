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
  echo "== installing iptables (for tests/it/loss.rs)"
  (apt-get update -qq && apt-get install -y -qq iptables) >/dev/null 2>&1 || echo "test.sh: could not install iptables; tests/it/loss.rs will fail" >&2
fi
# The live view's browser test (tests/python/test_foxglove.py) drives Debian's headless Chromium;
# with NASH_REQUIRE_CHROMIUM=1 that test fails, not skips, when there is no browser.
if ! command -v chromium >/dev/null && ! command -v chromium-browser >/dev/null; then
  echo "== installing chromium (for the live view's browser test, tests/python/test_foxglove.py)"
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1 \
    || echo "test.sh: could not install chromium (apt-get install chromium); the browser test will fail" >&2
fi
export NASH_REQUIRE_CHROMIUM=1
# Habits first, before the long build: formatting (rustfmt.toml) and lints, warnings as errors.
if ! cargo fmt --version >/dev/null 2>&1 || ! cargo clippy --version >/dev/null 2>&1; then
  echo "== installing rustfmt and clippy (rustup component add)"
  rustup component add rustfmt clippy || { echo "test.sh: rustfmt and clippy are needed (rustup component add rustfmt clippy)" >&2; exit 1; }
fi
echo "== cargo fmt --check"
cargo fmt --all --check || { echo "test.sh: the code is not formatted as rustfmt.toml says; run \`cargo fmt --all\` and commit the result" >&2; exit 1; }
echo "== cargo clippy (warnings are errors)"
cargo clippy --locked --workspace --all-targets -- -D warnings || { echo "test.sh: clippy found the problems above; fix them (or, for a deliberate exception, an #[allow] with a comment saying why)" >&2; exit 1; }
echo "== module cycles (docs/ARCHITECTURE.md: no module cycle in any crate)"
python3 launch_scripts/module_cycles.py >/dev/null || { python3 launch_scripts/module_cycles.py >&2; echo "test.sh: the modules above use each other in a cycle; move what both need below both" >&2; exit 1; }
echo "== build (release, once for all tests)"
cargo build --release --locked --workspace --bins --tests
echo "== Rust tests"
cargo test --release --locked --workspace
# The patched RustDDS's own unit tests of our patches (patches/PATCHES.md, 9-13): a crate outside
# the workspace, with its own lock file and dev-dependencies; a debug build is enough.
echo "== RustDDS patch tests (patches/rustdds)"
CARGO_TARGET_DIR=target/rustdds-tests cargo test --locked --manifest-path patches/rustdds/Cargo.toml \
  --features mio_1,security --lib -- polling::tests mio_source::tests writer_send_buffer direct_send \
  udp_sender::tests::the_unicast rtps::reader::tests::the_waker_is_woken \
  udp_listener::tests::a_multicast_group_joined_on_loopback
if [ -x launch_scripts/python_tests.sh ]; then
  echo "== rclpy tests"
  bash launch_scripts/python_tests.sh
fi
echo "== all tests passed"
