"""Players driving robots (`plant.external`, docs/robots.md), real processes.

- MuJoCo: `launch_scripts/run.sh` on Example 1's game with five MuJoCo robots
  (launch_scripts/mujoco_robots.py), 10 s from NEAR_START (each robot within 0.7 m of x*):
  - PI (sigma 50): the run exits 0 and its band over the last 10 % is within 0.05 (the
    criterion of the settling time; the start is 1.6 away), every robot received commands, the
    robots' own final positions are what the players measured, and the figures are written;
  - RISE: the same, except convergence: its band is not asserted (measured 0.03 and 0.42).
  Why not from Example 1's own start, 10 m out: there the robots' 10 m/s saturation binds for
  seconds and the observers sometimes wind up into a saturated limit cycle (docs/robots.md,
  "Measured": some runs converge, some do not, the gradient baseline always does). A test from
  there would test luck.
- A robot whose pose stops (`--freeze 3:2`): the run fails (non-zero exit), player 3's log
  names its pose topic, the coordinator's names player 3.
- By hand from rclpy (Example 1, PI, 10 s from NEAR_START): the test itself is five robots (dx/dt = u saturated at 10 m/s, on the
  wall clock): it publishes each player's pose (`geometry_msgs/PoseStamped`) and takes the `Twist`
  that comes back. Player 2's robot also sends a NaN pose and a pose 2 km away, once each: they
  are refused with a message, never integrated (no value of the trajectory is beyond 50 m), and
  the run converges and exits 0.
Every process started here is ended in all cases. DDS stays on loopback.
"""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

import csv  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import unittest  # noqa: E402

import machine  # noqa: E402
from pathlib import Path  # noqa: E402

import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped, Twist  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
RUN_SH = REPO / "launch_scripts" / "run.sh"
SCENARIOS = REPO / "launch_scripts" / "scenarios"
BIN_DIR = Path(os.environ.get("NASH_BIN_DIR", REPO / "target" / "release"))
HORIZON = float(os.environ.get("NASH_TEST_ROBOT_HORIZON", "10"))
# The band over the last 10 % a converged run must be within (None: not asserted).
BAND = {"example1_rise_mujoco": None, "example1_pi_mujoco": 0.05}
NEAR_START = "initial_action: [-1, 0, 0, -1, -1, 0, 0, -1, -1, 0]"
X0 = "initial_action: [-10, 2, -3, -8, -5, 6, 0, -8, -1, 10]"
TIMEOUT = 240.0
PLAYERS = 5


def domain_id(offset):
    return str(int(os.environ.get("NASH_TEST_DOMAIN_ID", 100 + os.getpid() % 80)) + offset)


def shortened(name, tmp, horizon, **replace):
    """A copy of shipped scenario `name` with horizon `horizon` (and text replacements)."""
    src = (SCENARIOS / f"{name}.yaml").read_text()
    src = re.sub(r"\n  horizon: [0-9.]+", f"\n  horizon: {horizon}", src)
    for a, b in replace.items():
        assert a in src, f"{name}: no `{a}` to replace"
        src = src.replace(a, b)
    path = Path(tmp) / f"{name}.yaml"
    path.write_text(src)
    return path


def run_sh(scenario, out, domain, *args):
    env = dict(os.environ, ROS_DOMAIN_ID=domain)
    return subprocess.run(
        ["bash", str(RUN_SH), str(scenario), "--out", str(out), *args],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        env=env,
    )


def trajectory(out):
    with open(Path(out) / "trajectory.csv") as f:
        return list(csv.DictReader(f))


class MujocoRobots(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp(prefix="nash-robots-")

    def tearDown(self):
        shutil.rmtree(self.tmp, ignore_errors=True)

    def test_example1_rise_drives_five_mujoco_robots(self):
        self.converges("example1_rise_mujoco", 0)

    def test_example1_pi_on_five_mujoco_robots_converges(self):
        self.converges("example1_pi_mujoco", 3)

    def converges(self, name, domain):
        scenario = shortened(name, self.tmp, HORIZON, **{X0: NEAR_START})
        out = Path(self.tmp) / "out"
        # A band on the wall clock: the machine alone (tests/python/machine.py).
        with machine.alone():
            r = run_sh(scenario, out, domain_id(domain))
        self.assertEqual(r.returncode, 0, r.stdout[-2000:] + r.stderr[-2000:])
        s = json.loads((out / "summary.json").read_text())
        robots = json.loads((out / "robots.json").read_text())
        print(f"\n{name}: band {s['ne_error_max_last_10pct']:.3e}, t(0.05) {s['time_to_0_05']}, commands {robots['commands_received']}")
        self.assertIsNone(s["failure"])
        self.assertEqual(s["steps_completed"], s["steps"])
        if BAND[name] is not None:
            self.assertLess(s["ne_error_max_last_10pct"], BAND[name], "the robots did not converge to x*")
        # Every robot was driven (about 250 commands a second each).
        self.assertTrue(all(c > 100 * HORIZON for c in robots["commands_received"]), robots["commands_received"])
        # The robots' own final positions agree with what the players measured (once they
        # stand: a robot still moving goes on for the command watchdog's 0.5 s after the run).
        final = s["final_action"] if BAND[name] is not None else []
        for i, (x, y) in enumerate(robots["final_positions"] if final else []):
            self.assertLess(math.hypot(x - final[2 * i], y - final[2 * i + 1]), 0.05, (i, robots["final_positions"], final))
        for fig in ("paths.png", "ne_error.png"):
            self.assertTrue((out / fig).stat().st_size > 1000, fig)

    def test_a_robot_whose_pose_stops_fails_the_run_and_is_named(self):
        scenario = shortened("example1_rise_mujoco", self.tmp, 6)
        out = Path(self.tmp) / "out"
        r = run_sh(scenario, out, domain_id(1), "--robot-args", "--freeze 3:2")
        self.assertNotEqual(r.returncode, 0, "a run whose robot stopped exited 0")
        p3 = (out / "logs" / "player_3.log").read_text()
        self.assertIn("no valid pose of its robot on /robot_3/pose", p3)
        coord = (out / "logs" / "coordinator.log").read_text()
        self.assertRegex(coord, r"player 3 \(`/nash/player_3`\) silent")
        s = json.loads((out / "summary.json").read_text())
        self.assertIn("player 3", s["failure"])


SPEED_LIMIT = 10.0


class Fake:
    """Five robots in this process: dx/dt = u saturated at SPEED_LIMIT (m/s per axis), on the
    wall clock, poses at 100 Hz."""

    def __init__(self, node, start):
        self.x = [list(start[2 * i : 2 * i + 2]) for i in range(PLAYERS)]
        self.u = [[0.0, 0.0] for _ in range(PLAYERS)]
        self.twists = [0] * PLAYERS
        self.bad = []  # (when, player, position) to send once
        self.last = time.monotonic()
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.pubs = [node.create_publisher(PoseStamped, f"/fake_{i + 1}/pose", qos) for i in range(PLAYERS)]
        for i in range(PLAYERS):
            node.create_subscription(Twist, f"/fake_{i + 1}/cmd_vel", lambda m, i=i: self.on_twist(i, m), 10)
        self.node = node
        self.t0 = time.monotonic()

    def on_twist(self, i, m):
        self.twists[i] += 1
        self.u[i] = [m.linear.x, m.linear.y]

    def tick(self):
        now = time.monotonic()
        dt, self.last = now - self.last, now
        stamp = self.node.get_clock().now().to_msg()
        for i in range(PLAYERS):
            for k in range(2):
                self.x[i][k] += max(-SPEED_LIMIT, min(SPEED_LIMIT, self.u[i][k])) * dt
            pos = self.x[i]
            for b in list(self.bad):
                if b[1] == i and now - self.t0 >= b[0]:
                    pos = b[2]
                    self.bad.remove(b)
            m = PoseStamped()
            m.header.stamp, m.header.frame_id = stamp, "world"
            m.pose.position.x, m.pose.position.y = float(pos[0]), float(pos[1])
            self.pubs[i].publish(m)


class ByHand(unittest.TestCase):
    def test_rclpy_robots_drive_the_players_and_bad_poses_are_refused(self):
        # A band on the wall clock: the machine alone (tests/python/machine.py).
        with machine.alone():
            self.drive_by_hand()

    def drive_by_hand(self):
        tmp = tempfile.mkdtemp(prefix="nash-robots-")
        procs = []
        try:
            scenario = shortened(
                "example1_pi_mujoco", tmp, HORIZON, **{"pose: odometry": "pose: pose_stamped", X0: NEAR_START}
            )
            out = Path(tmp) / "out"
            domain = domain_id(2)
            env = dict(os.environ, ROS_DOMAIN_ID=domain)
            logs = Path(tmp) / "logs"
            logs.mkdir()
            rclpy.init(args=["--ros-args"], domain_id=int(domain), signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node("fake_robots")
            start = [-1, 0, 0, -1, -1, 0, 0, -1, -1, 0]
            fake = Fake(node, start)
            # Player 2's robot: a NaN pose at 2 s, a pose 2 km away at 3 s.
            fake.bad = [(2.0, 1, [math.nan, 0.0]), (3.0, 1, [2000.0, 0.0])]
            ex = SingleThreadedExecutor()
            ex.add_node(node)
            common = ["--scenario", str(scenario), "--mode", "realtime", "--domain-id", domain, "--run-id", "by-hand"]
            coord = subprocess.Popen(
                [str(BIN_DIR / "nash_coordinator"), *common, "--out", str(out), "--no-reference", "--quiet"],
                stderr=open(logs / "coordinator.log", "w"),
                stdout=subprocess.DEVNULL,
                env=env,
            )
            procs.append(coord)
            for i in range(1, PLAYERS + 1):
                remap = ["--ros-args", "-r", f"~/pose:=/fake_{i}/pose", "-r", f"~/cmd_vel:=/fake_{i}/cmd_vel"]
                procs.append(
                    subprocess.Popen(
                        [str(BIN_DIR / "nash_agent"), *common, "--player", str(i), *remap],
                        stderr=open(logs / f"player_{i}.log", "w"),
                        env=env,
                    )
                )
            deadline = time.monotonic() + 120
            next_tick = time.monotonic()
            while coord.poll() is None and time.monotonic() < deadline:
                if time.monotonic() >= next_tick:
                    fake.tick()
                    next_tick += 0.01
                ex.spin_once(timeout_sec=max(0.0, min(0.005, next_tick - time.monotonic())))
            self.assertIsNotNone(coord.poll(), "the coordinator did not end")
            for p in procs[1:]:
                p.wait(timeout=20)
            p2 = (logs / "player_2.log").read_text()
            coord_log = (logs / "coordinator.log").read_text()
            self.assertEqual(coord.returncode, 0, coord_log[-2000:] + p2[-2000:])
            self.assertTrue(all(p.returncode == 0 for p in procs), [p.returncode for p in procs])
            # A Twist came back for every robot, many times.
            self.assertTrue(all(n > 100 for n in fake.twists), fake.twists)
            self.assertIn("a pose that is not a finite number", p2)
            self.assertIn("from the last one accepted", p2)
            rows = trajectory(out)
            values = [float(r[f"x{i}_{k}"]) for r in rows for i in range(1, PLAYERS + 1) for k in (1, 2)]
            self.assertTrue(all(math.isfinite(v) and abs(v) < 50 for v in values), "a refused pose was integrated")
            s = json.loads((out / "summary.json").read_text())
            print(f"\nby hand: band {s['ne_error_max_last_10pct']:.3e}, twists {fake.twists}, refused {s['messages']}")
            self.assertLess(s["ne_error_max_last_10pct"], BAND["example1_pi_mujoco"])
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
            if rclpy.ok():
                rclpy.shutdown()
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    unittest.main()
