"""A real five-player run, watched from rclpy.

Starts the five `nash_agent` processes and `nash_coordinator` (release binaries) on a domain of
its own, then (half a second later) an rclpy node that watches them, and checks that:
- the Python side sees all six nodes (/nash/coordinator, /nash/player_1..5) at once;
- it decodes every message on the player topics (estimates of all five players; measured_action
  and control of players 1 and 5) with the nash_msgs Python classes, and each one names the
  right player, carries the run id given on the command line, a step and stage within the run
  and vectors of the right length (n = 2 for actions, N*n = 10 for estimates); the steps
  advance to the end of the run;
- /nash/status and /clock (and /nash/join, if a Join is still sent when the observer is up)
  decode as well and make sense: the run id, the phases ending with "done", a clock that does
  not go backwards and ends at the horizon;
- the run ends with exit code 0 everywhere and a summary.json of a distributed run;
- launch_scripts/nash_inspect.py lists the run's nodes and topics, echoes a player topic, and
  reports an unknown topic with a one-line error naming it and the topics that exist.

The scenario is launch_scripts/scenarios/example1_rise.yaml with its horizon shortened (a copy
in a temporary folder; 1 s by default) and paced slower than real time (real-time factor 0.1 by
default), so that the run lasts about ten seconds of wall time while Python watches, and sends
few enough messages per second that this observer keeps up on a 2-core machine (unpaced, the
lockstep rounds produce more than 10,000 messages a second, which keeps an rclpy process at
100 % CPU and slows discovery for everybody). Environment knobs:
NASH_BIN_DIR (default <repo>/target/release), NASH_TEST_DOMAIN_ID (default 100 + pid % 100),
NASH_TEST_HORIZON, NASH_TEST_REAL_TIME_FACTOR, NASH_TEST_TIMEOUT (whole run, default 240 s).
Every process started here is ended in all cases. DDS stays on loopback.
"""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import unittest  # noqa: E402
from pathlib import Path  # noqa: E402

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from nash_msgs.msg import Control, Estimates, Join, Measurement, RunStatus  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "launch_scripts" / "scenarios" / "example1_rise.yaml"
INSPECT = REPO / "launch_scripts" / "nash_inspect.py"
BIN_DIR = Path(os.environ.get("NASH_BIN_DIR", REPO / "target" / "release"))
PLAYERS = 5
DIM = 2
DT = 0.001
RK4_STAGES = 4
HORIZON = float(os.environ.get("NASH_TEST_HORIZON", "1"))
# Paced to last 20 s of wall time (200 rounds/s): the observer and the three user tools started
# after it (each discovers the run, then reads it) must find the run still going however slow
# their discovery is on a loaded machine.
REAL_TIME_FACTOR = float(os.environ.get("NASH_TEST_REAL_TIME_FACTOR", "0.05"))
OBSERVER_DELAY = float(os.environ.get("NASH_TEST_OBSERVER_DELAY", "0.5"))
RUN_TIMEOUT = float(os.environ.get("NASH_TEST_TIMEOUT", "240"))
STEPS = round(HORIZON / DT)
NS = "/nash"
# Players whose measured_action and control topics are watched too (the estimates of all are):
# every topic costs this process CPU time per message, and a busy observer slows the run.
DETAILED_PLAYERS = (1, 5)
EXPECTED_NODES = {f"{NS}/coordinator"} | {f"{NS}/player_{i}" for i in range(1, PLAYERS + 1)}
# Best effort matches every writer of a run: the round topics and /clock are best effort, the
# status and join topics reliable (a reliable reader would not match a best-effort writer).
QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=16,
)


def domain_id():
    if os.environ.get("NASH_TEST_DOMAIN_ID"):
        return int(os.environ["NASH_TEST_DOMAIN_ID"])
    return 100 + os.getpid() % 100


def _terminate(signum, _frame):
    raise KeyboardInterrupt(f"terminated by signal {signum}")


class TopicLog:
    """What arrived on one topic: a count, a few samples, and every check that failed."""

    def __init__(self, check):
        self.check = check
        self.count = 0
        self.samples = []
        self.last = None
        self.max_step = -1
        self.problems = []

    def __call__(self, msg):
        self.count += 1
        if len(self.samples) < 3:
            self.samples.append(msg)
        self.last = msg
        step = getattr(msg, "step", None)
        if step is not None:
            self.max_step = max(self.max_step, step)
        try:
            self.check(msg)
        except AssertionError as e:
            if len(self.problems) < 10:
                self.problems.append(f"{e} in {msg}")


class Process:
    """A child process in its own process group, with its output in a log file."""

    def __init__(self, name, argv, env, log_dir):
        self.name = name
        self.log_path = Path(log_dir) / f"{name}.log"
        self.log = open(self.log_path, "wb")
        self.popen = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=self.log,
                                      stderr=subprocess.STDOUT, start_new_session=True)

    def stop(self):
        """Ends the process (and its group) if it still runs: SIGTERM, then SIGKILL."""
        p = self.popen
        if p.poll() is None:
            for sig, grace in ((signal.SIGTERM, 5), (signal.SIGKILL, 5)):
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    p.wait(timeout=grace)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self.log.close()

    def tail(self, lines=15):
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class Inspect:
    """launch_scripts/nash_inspect.py run as a user would, its output captured."""

    def __init__(self, args, env):
        self.args = args
        self.popen = subprocess.Popen([sys.executable, str(INSPECT)] + args, env=env,
                                      stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.out = self.err = None

    def collect(self, timeout):
        try:
            self.out, self.err = self.popen.communicate(timeout=max(0.1, timeout))
        except subprocess.TimeoutExpired:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.out, self.err = self.popen.communicate()
            self.err += "\n(killed by the test: it did not end in time)"
        return self

    @property
    def rc(self):
        return self.popen.returncode


class FivePlayerRun(unittest.TestCase):
    """One run for all checks: set up in setUpClass, each check its own test."""

    @classmethod
    def setUpClass(cls):
        for exe in ("nash_agent", "nash_coordinator"):
            if not (BIN_DIR / exe).is_file():
                raise AssertionError(f"{BIN_DIR / exe} does not exist: build the workspace first "
                                     "(cargo build --release --workspace --bins)")
        cls.domain = domain_id()
        cls.run_id = f"pytest-{os.getpid()}-{int(time.time())}"
        cls.tmp = Path(tempfile.mkdtemp(prefix="nash_rclpy_run_"))
        cls.procs = []
        cls.inspects = {}
        cls.context = None
        cls.failed = True
        # SIGTERM (a CI time-out, a killed test runner) must still end the children: make it
        # raise, so that the finally below runs.
        previous = signal.signal(signal.SIGTERM, _terminate)
        try:
            cls._run()
            cls.failed = False
        except BaseException:
            print(f"\n(the run failed; logs kept in {cls.tmp})", file=sys.stderr)
            raise
        finally:
            cls._cleanup()
            signal.signal(signal.SIGTERM, previous)

    @classmethod
    def tearDownClass(cls):
        if getattr(cls, "tmp", None) is None:
            return
        if cls.failed or os.environ.get("NASH_TEST_KEEP"):
            print(f"\n(logs kept in {cls.tmp})", file=sys.stderr)
        else:
            shutil.rmtree(cls.tmp, ignore_errors=True)

    # --- the run

    @classmethod
    def _scenario(cls):
        text = SCENARIO.read_text()
        short, n = re.subn(r"(?m)^(\s*horizon:\s*)[0-9.eE+-]+", lambda m: f"{m.group(1)}{HORIZON:g}", text)
        assert n == 1, f"no `horizon:` line in {SCENARIO}"
        path = cls.tmp / SCENARIO.name
        path.write_text(short)
        return path

    @classmethod
    def _observer(cls):
        cls.context = rclpy.Context()
        rclpy.init(context=cls.context, domain_id=cls.domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        cls.node = rclpy.create_node("nash_test_observer", context=cls.context,
                                     enable_rosout=False, start_parameter_services=False)
        cls.executor = SingleThreadedExecutor(context=cls.context)
        cls.executor.add_node(cls.node)
        cls.logs = {}

        def sub(cls_, topic, check):
            cls.logs[topic] = TopicLog(check)
            cls.node.create_subscription(cls_, topic, cls.logs[topic], QOS)

        run_id = cls.run_id

        def common(i):
            def check(m):
                assert m.player == i, f"player {m.player}, expected {i}"
                assert m.run_id == run_id, f"run_id {m.run_id!r}, expected {run_id!r}"
                assert 0 <= m.step <= STEPS, f"step {m.step} outside 0..{STEPS}"
                assert 0 <= m.stage < RK4_STAGES, f"stage {m.stage} outside 0..{RK4_STAGES - 1}"
            return check

        for i in range(1, PLAYERS + 1):
            base = common(i)

            def measurement(m, base=base):
                base(m)
                assert len(m.action) == DIM, f"{len(m.action)} action values, expected {DIM}"
                assert m.step * DT - 1e-9 <= m.t <= (m.step + 1) * DT + 1e-9, \
                    f"t = {m.t} is not in step {m.step}'s interval"

            def estimates(m, base=base):
                base(m)
                assert len(m.action) == DIM, f"{len(m.action)} action values, expected {DIM}"
                assert len(m.estimates) == PLAYERS * DIM, \
                    f"{len(m.estimates)} estimates, expected {PLAYERS * DIM}"

            def control(m, base=base):
                base(m)
                assert len(m.u) == DIM, f"{len(m.u)} control values, expected {DIM}"
                assert len(m.z_hat) == DIM, f"{len(m.z_hat)} z_hat values, expected {DIM}"

            sub(Estimates, f"{NS}/player_{i}/estimates", estimates)
            if i in DETAILED_PLAYERS:
                sub(Measurement, f"{NS}/player_{i}/measured_action", measurement)
                sub(Control, f"{NS}/player_{i}/control", control)

        cls.joined = set()

        def join(m):
            assert 1 <= m.player <= PLAYERS, f"player {m.player}"
            assert m.node_name == f"{NS}/player_{m.player}", f"node_name {m.node_name!r}"
            assert re.fullmatch(r"[0-9a-f]{64}", m.scenario_hash), f"hash {m.scenario_hash!r}"
            cls.joined.add(m.player)

        cls.phases = []

        def status(m):
            assert m.run_id == run_id, f"run_id {m.run_id!r}"
            assert m.phase in ("waiting", "running", "done", "failed"), f"phase {m.phase!r}"
            assert m.step <= STEPS, f"step {m.step}"
            if not cls.phases or cls.phases[-1] != m.phase:
                cls.phases.append(m.phase)

        cls.clock_backwards = []
        cls.last_clock = [-1.0]

        def clock(m):
            t = m.clock.sec + m.clock.nanosec * 1e-9
            if t < cls.last_clock[0]:
                cls.clock_backwards.append((cls.last_clock[0], t))
            cls.last_clock[0] = t
            assert 0 <= t <= HORIZON + 1e-6, f"clock {t} outside the run"

        sub(Join, f"{NS}/join", join)
        sub(RunStatus, f"{NS}/status", status)
        sub(Clock, "/clock", clock)

    @classmethod
    def _graph_nodes(cls):
        return {(ns.rstrip("/") + "/" + name) for name, ns in cls.node.get_node_names_and_namespaces()}

    @classmethod
    def _run(cls):
        scenario = cls._scenario()
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(cls.domain))
        common = ["--scenario", str(scenario), "--domain-id", str(cls.domain), "--run-id", cls.run_id]
        for i in range(1, PLAYERS + 1):
            cls.procs.append(Process(f"player_{i}", [str(BIN_DIR / "nash_agent"), *common,
                                                     "--player", str(i), "--startup-timeout", "60"],
                                     env, cls.tmp))
        cls.coordinator = Process("coordinator", [
            str(BIN_DIR / "nash_coordinator"), *common, "--out", str(cls.tmp / "out"),
            "--real-time-factor", f"{REAL_TIME_FACTOR:g}", "--no-plots", "--quiet",
            "--startup-timeout", "60"], env, cls.tmp)
        cls.procs.append(cls.coordinator)

        started = time.monotonic()
        # The observer joins after the Rust participants exist, as a user's tool would: once each
        # process's log says it is up (its participant exists), then OBSERVER_DELAY more. (An
        # rclpy participant that is up *before* the ros2-client ones start has been seen to miss
        # one of them, or its node name, for a whole run, in about one run of 16 or 20.)
        for p in cls.procs:
            while " up" not in p.log_path.read_text(errors="replace"):
                if time.monotonic() > started + 120 or p.popen.poll() is not None:
                    raise AssertionError(f"{p.name} never said it was up:\n{p.log_path.read_text(errors='replace')[-2000:]}")
                time.sleep(0.05)
        time.sleep(OBSERVER_DELAY)
        cls._observer()
        deadline = started + RUN_TIMEOUT
        cls.all_nodes_at_once = None
        cls.nodes_seen = set()
        cls.first_seen = {}
        cls.publishers_seen = {}
        next_graph = 0.0
        d = ["--domain-id", str(cls.domain)]
        running_since = None
        inspect_queue = [
            ("list", ["list", "--json", "--wait", "8"]),
            ("echo", ["echo", f"{NS}/player_3/estimates", "--count", "3", "--json", "--wait", "15",
                      "--timeout", "20"]),
            ("unknown", ["echo", f"{NS}/player_9/estimates", "--wait", "3"]),
        ]
        while time.monotonic() < deadline:
            cls.executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            if now >= next_graph and cls.coordinator.popen.poll() is None:
                next_graph = now + 0.2
                nodes = cls._graph_nodes()
                for n in nodes - cls.nodes_seen:
                    cls.first_seen[n] = round(now - started, 2)
                cls.nodes_seen |= nodes
                if cls.all_nodes_at_once is None and EXPECTED_NODES <= nodes:
                    cls.all_nodes_at_once = now - started
                if cls.all_nodes_at_once is None:
                    # For the failure message: who publishes the player topics, as the graph
                    # has it (a node missing from the graph shows as _NODE_NAME_UNKNOWN_).
                    cls.publishers_seen = {
                        i: sorted({f"{p.node_namespace}/{p.node_name}" for p in
                                   cls.node.get_publishers_info_by_topic(f"{NS}/player_{i}/estimates")})
                        for i in range(1, PLAYERS + 1)}
            # Once the run is on, the user tool looks at it too (each ends by itself).
            # One at a time, a second apart: three rclpy processes starting at once on two busy
            # cores can take seconds to discover anybody.
            if running_since is None and ("running" in cls.phases or now - started > 10):
                running_since = now
            if running_since is not None and inspect_queue and now >= running_since + 1.0 * len(cls.inspects):
                name, args = inspect_queue.pop(0)
                cls.inspects[name] = Inspect(d + args, env)
            if cls.coordinator.popen.poll() is not None:
                break
        cls.wall = time.monotonic() - started
        # Messages still in flight, then the players' own ends.
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            cls.executor.spin_once(timeout_sec=0.02)
        for p in cls.procs:
            try:
                p.popen.wait(timeout=max(0.1, min(15.0, deadline - time.monotonic())))
            except subprocess.TimeoutExpired:
                pass
        for ins in cls.inspects.values():
            ins.collect(timeout=max(0.1, min(30.0, deadline + 30 - time.monotonic())))
        cls.returncodes = {p.name: p.popen.poll() for p in cls.procs}
        counts = sum(log.count for log in cls.logs.values())
        print(f"\nrun {cls.run_id} on domain {cls.domain}: {cls.wall:.1f} s wall for {HORIZON:g} s "
              f"simulated (real-time factor {REAL_TIME_FACTOR:g}); all six nodes seen after "
              f"{cls.all_nodes_at_once if cls.all_nodes_at_once is None else round(cls.all_nodes_at_once, 2)} s "
              f"(first seen: {cls.first_seen}); "
              f"{counts} messages decoded; exit codes {cls.returncodes}", file=sys.stderr)

    @classmethod
    def _cleanup(cls):
        for p in cls.procs:
            p.stop()
        for ins in cls.inspects.values():
            if ins.popen.poll() is None:
                os.killpg(ins.popen.pid, signal.SIGKILL)
                ins.popen.communicate()
        if cls.context is not None:
            try:
                if getattr(cls, "executor", None) is not None:
                    cls.executor.shutdown(timeout_sec=1.0)
                if getattr(cls, "node", None) is not None:
                    cls.node.destroy_node()
            finally:
                rclpy.try_shutdown(context=cls.context)

    # --- the checks

    def diagnose(self):
        return "\n".join(f"--- {p.name} (rc {p.popen.returncode}):\n{p.tail()}" for p in self.procs)

    def test_run_succeeds(self):
        self.assertEqual(self.returncodes, {p.name: 0 for p in self.procs},
                         f"exit codes after {self.wall:.1f} s\n{self.diagnose()}")
        summary = json.loads((self.tmp / "out" / "summary.json").read_text())
        self.assertEqual(summary["mode"], "distributed")
        self.assertEqual(summary["players"], PLAYERS)
        self.assertEqual(summary["dim"], DIM)
        self.assertEqual(summary["steps"], STEPS)
        self.assertIsNone(summary["failure"])

    def test_sees_all_six_nodes(self):
        self.assertIsNotNone(self.all_nodes_at_once,
                             f"never saw all of {sorted(EXPECTED_NODES)} at once; saw {sorted(self.nodes_seen)}; "
                             f"publishers of the estimates topics: {self.publishers_seen}; first seen [s]: {self.first_seen}")

    def test_decodes_player_topics(self):
        for i in range(1, PLAYERS + 1):
            kinds = ("estimates", "measured_action", "control") if i in DETAILED_PLAYERS else ("estimates",)
            for kind in kinds:
                topic = f"{NS}/player_{i}/{kind}"
                log = self.logs[topic]
                with self.subTest(topic=topic):
                    self.assertGreater(log.count, 0, f"no message on {topic}")
                    self.assertEqual(log.problems, [], f"bad messages on {topic}")
                    # The run went on to its end, and Python saw (nearly) all of it.
                    self.assertGreaterEqual(log.max_step, STEPS - 1, f"last step seen on {topic}")

    def test_estimates_content(self):
        for i in range(1, PLAYERS + 1):
            last = self.logs[f"{NS}/player_{i}/estimates"].last
            self.assertIsNotNone(last)
            # Decoded numbers, not garbage: finite and of the size of example 1's actions.
            for v in list(last.estimates) + list(last.action):
                self.assertTrue(math.isfinite(v) and abs(v) < 100, f"player {i}: {last}")

    def test_join_status_clock(self):
        # A player announces itself only until admitted, usually before the observer is up:
        # the Joins that were seen must be right, but there may be none.
        self.assertEqual(self.logs[f"{NS}/join"].problems, [])
        self.assertLessEqual(self.joined, set(range(1, PLAYERS + 1)))
        self.assertEqual(self.logs[f"{NS}/status"].problems, [])
        self.assertIn("running", self.phases)
        self.assertEqual(self.phases[-1], "done", f"phases seen: {self.phases}")
        self.assertGreater(self.logs["/clock"].count, 0)
        self.assertEqual(self.logs["/clock"].problems, [])
        self.assertEqual(self.clock_backwards, [], "/clock went backwards")
        self.assertAlmostEqual(self.last_clock[0], HORIZON, delta=0.05)

    def test_inspect_list(self):
        ins = self.inspects.get("list")
        self.assertIsNotNone(ins, "the run never got going: nash_inspect was not started")
        self.assertEqual(ins.rc, 0, ins.err)
        data = json.loads(ins.out)
        self.assertEqual(data["domain_id"], self.domain)
        self.assertLessEqual(EXPECTED_NODES, set(data["nodes"]))
        topics = {t["name"]: t for t in data["topics"]}
        expected = {f"{NS}/status": "nash_msgs/msg/RunStatus", "/clock": "rosgraph_msgs/msg/Clock"}
        for i in range(1, PLAYERS + 1):
            expected[f"{NS}/player_{i}/estimates"] = "nash_msgs/msg/Estimates"
            expected[f"{NS}/player_{i}/measured_action"] = "nash_msgs/msg/Measurement"
            expected[f"{NS}/player_{i}/control"] = "nash_msgs/msg/Control"
        for name, type_name in expected.items():
            with self.subTest(topic=name):
                self.assertIn(name, topics)
                self.assertIn(type_name, topics[name]["types"])
                # The Rust node's publisher, not only this test's own subscription.
                self.assertGreaterEqual(topics[name]["publishers"], 1)

    def test_inspect_echo(self):
        ins = self.inspects.get("echo")
        self.assertIsNotNone(ins, "the run never got going: nash_inspect was not started")
        self.assertEqual(ins.rc, 0, ins.err)
        lines = ins.out.splitlines()
        self.assertEqual(len(lines), 3, ins.out)
        for line in lines:
            m = json.loads(line)
            self.assertEqual(m["player"], 3)
            self.assertEqual(m["run_id"], self.run_id)
            self.assertEqual(len(m["action"]), DIM)
            self.assertEqual(len(m["estimates"]), PLAYERS * DIM)

    def test_inspect_unknown_topic(self):
        ins = self.inspects.get("unknown")
        self.assertIsNotNone(ins, "the run never got going: nash_inspect was not started")
        self.assertEqual(ins.rc, 1, ins.err)
        self.assertEqual(ins.out, "")
        self.assertIn(f"unknown topic {NS}/player_9/estimates", ins.err)
        # The topics that exist follow, one a line with its type (which ones depends on what
        # discovery found in the wait; this test's own subscriptions are among them at least).
        self.assertIn("topics that exist:", ins.err)
        self.assertRegex(ins.err, r"\n  /nash/\S+ +\[nash_msgs/msg/\w+\]")
        self.assertNotIn("Traceback", ins.err)


if __name__ == "__main__":
    unittest.main()
