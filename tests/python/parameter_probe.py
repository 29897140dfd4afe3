"""What the rclpy tests of a run's parameters share (test_parameters.py,
test_realtime_parameters.py): the environment (DDS on loopback, Fast DDS), where the scenario and
the binaries are, and a test case that starts the run's processes, probes them from an rclpy node
with rclpy's own parameter client, and ends every process, the node and rclpy in all cases.
Environment: NASH_BIN_DIR (default <repo>/target/release), NASH_KEEP (keep the temporary
directory).
"""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

import shutil  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import unittest  # noqa: E402
from pathlib import Path  # noqa: E402

import rclpy  # noqa: E402
from rcl_interfaces.msg import Log, ParameterEvent  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "launch_scripts" / "scenarios" / "example1_rise.yaml"
BIN_DIR = Path(os.environ.get("NASH_BIN_DIR", REPO / "target" / "release"))
PLAYERS = 5
# Seconds after every Rust process has said it is up (`wait_up`) before rclpy starts: a Fast DDS
# participant that is up *before* RustDDS ones start sometimes never matches some of them
# (docs/limits.md).
STARTUP = 0.5


class RunProbe(unittest.TestCase):
    """A test that starts a run's processes (`start`), then an rclpy node (`probe`)."""

    TMP_PREFIX = "nash_probe_"

    def setUp(self):
        self.tmp = Path(tempfile.mkdtemp(prefix=self.TMP_PREFIX))
        self.procs = []
        self.logs = []
        self.node = None

    def tearDown(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait()
        for log in self.logs:
            log.close()
        if self.node is not None:
            self.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        if not os.environ.get("NASH_KEEP"):
            shutil.rmtree(self.tmp, ignore_errors=True)
        else:
            print("kept", self.tmp)

    def shortened(self, horizon):
        """example1_rise with `horizon`, written into the temporary directory."""
        text = SCENARIO.read_text().replace("  horizon: 20", f"  horizon: {horizon}")
        self.assertIn(f"horizon: {horizon}\n", text)
        scenario = self.tmp / "example1_rise.yaml"
        scenario.write_text(text)
        return scenario

    def start(self, name, args, env):
        """Starts BIN_DIR/args[0] with args[1:], its output in <tmp>/<name>.log."""
        log = open(self.tmp / f"{name}.log", "wb")
        self.logs.append(log)
        self.procs.append(subprocess.Popen([str(BIN_DIR / args[0])] + args[1:], env=env,
                                           stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT))

    def wait_up(self, names, limit=120.0):
        """Waits until the log of each process in `names` says it is up (its DDS participant
        exists: `coordinator up`, `player <i> up`), then STARTUP more. `limit` only bounds a hang."""
        end = time.monotonic() + limit
        for name in names:
            path = self.tmp / f"{name}.log"
            while " up" not in path.read_text(errors="replace"):
                self.assertLess(time.monotonic(), end, f"{name} never said it was up:\n{self.log_tail(name)}")
                time.sleep(0.05)
        time.sleep(STARTUP)

    def spin_until(self, what, done, limit):
        """Spins the probe until `done()`; fails after `limit` s (which only bounds a hang)."""
        end = time.monotonic() + limit
        while not done():
            self.assertLess(time.monotonic(), end, f"{what}: not within {limit} s; coordinator log:\n"
                            + self.log_tail("coordinator"))
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def log_tail(self, name):
        return (self.tmp / f"{name}.log").read_text(errors="replace")[-2000:]

    def probe(self, node_name, env):
        """The rclpy node `node_name` on the run's domain, and what it hears on /rosout and
        /parameter_events from now on (two lists, filled while it spins)."""
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        rclpy.init()
        self.node = rclpy.create_node(node_name)
        rosout, events = [], []
        self.node.create_subscription(Log, "/rosout", rosout.append, QoSProfile(
            depth=200, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
        self.node.create_subscription(ParameterEvent, "/parameter_events", events.append, 200)
        return rosout, events

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def call(self, future, what):
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=10.0)
        self.assertTrue(future.done(), f"{what}: no answer within 10 s")
        return future.result()

    def wait_ready(self, name, client):
        t0 = time.monotonic()
        ready = client.wait_for_services(timeout_sec=30.0)
        self.assertTrue(ready, f"{name}: parameter services not found within 30 s; rclpy sees nodes "
                        f"{self.node.get_node_names_and_namespaces()} and services "
                        f"{[s for s, _ in self.node.get_service_names_and_types() if name in s]}")
        print(f"\n  {name}: parameter services found after {time.monotonic() - t0:.2f} s", end="")
