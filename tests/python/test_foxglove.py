"""A real five-player run, watched live through `nash_foxglove` by Foxglove WebSocket clients.

Starts the five `nash_agent` processes, `nash_coordinator` and `nash_foxglove` (release
binaries) on a domain of its own, the bridge on a free port of 127.0.0.1, and three clients of
the Foxglove WebSocket protocol (subprotocol `foxglove.sdk.v1`, the one the SDK's server
negotiates besides `foxglove.sdk.v1.1`):
- a reading client: it receives serverInfo and the advertised channels (each with its `ros2msg`
  schema, `cdr` encoding and the rate-limit metadata), subscribes to player 1's
  measured_action, /clock and the status, decodes every binary message-data frame (opcode 1:
  u32 subscription id, u64 log time, payload) with rclpy's `deserialize_message`, and the test
  checks that each measured action at a step on trajectory.csv's output grid (stage 0) equals
  that row's x_1, that the status and /clock make sense, and that no channel delivers faster
  than the limit;
- a slow client, subscribed to every channel, which reads nothing for seconds at a time;
- a silent client, subscribed to every channel, which never reads at all;
- if chromium is installed (Debian: apt-get install chromium), a browser: headless Chromium
  opens tests/python/foxglove_count.html, whose script counts player 1's measured_action
  frames for 4 s and POSTs the count to an HTTP server of the test's (--dump-dom would dump
  the page at its load event, before any frame arrives).
The run must still complete (exit code 0 everywhere) at its pace (a real-time factor at least
PACE_FRACTION of the one asked), and the bridge's resident memory (/proc/<pid>/status VmRSS,
sampled every 0.25 s) stays bounded: both are printed.

Two more runs, the same way: ten clients at once, each subscribed to every channel, five reading
everything and five never reading (the memory bound, and every reader gets every channel of a
lockstep run; the pace is printed, not bounded: the readers share the two cores with the run); and a client that reads while two others leave mid-run, one abruptly (its TCP
socket shut down, no WebSocket close frame), one with a close frame: the bridge still sends to
the first after they left, logs no error of its own or of the WebSocket server, drops the DDS
reader of the one channel only the two leaving clients subscribed to (the bridge reads a topic
only while a client subscribes to it), and the run completes.

The scenario is example1_rise with its horizon shortened (NASH_TEST_HORIZON, default 0.75 s) and
paced (NASH_TEST_REAL_TIME_FACTOR, default 0.05: about fifteen seconds of wall time). Other knobs:
NASH_BIN_DIR, NASH_TEST_DOMAIN_ID (default 150 + pid % 50), NASH_TEST_FOXGLOVE_RATE (default
30 Hz, below the run's message rates so the limit bites), NASH_TEST_TIMEOUT. Every process
started here is ended in all cases. DDS stays on loopback.
"""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

import csv  # noqa: E402
import http.server  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import socket  # noqa: E402
import struct  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import unittest  # noqa: E402
from pathlib import Path  # noqa: E402

from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from websockets.exceptions import ConnectionClosed  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

import machine  # noqa: E402
from nash_msgs.msg import Estimates, Measurement, RunStatus  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "launch_scripts" / "scenarios" / "example1_rise.yaml"
BIN_DIR = Path(os.environ.get("NASH_BIN_DIR", REPO / "target" / "release"))
PLAYERS = 5
DT = 0.001
OUTPUT_EVERY = 10  # steps between rows of trajectory.csv (output_every: 0.01 s)
# A run paced to last 15 s of wall time (the clients, the browser and the rate limits need wall
# time) for few rounds (750 steps, 3,000 rounds: 200 rounds/s), so that its pace is bounded by
# the bridge, not by how busy the machine is.
HORIZON = float(os.environ.get("NASH_TEST_HORIZON", "0.75"))
REAL_TIME_FACTOR = float(os.environ.get("NASH_TEST_REAL_TIME_FACTOR", "0.05"))
RATE = float(os.environ.get("NASH_TEST_FOXGLOVE_RATE", "30"))
RUN_TIMEOUT = float(os.environ.get("NASH_TEST_TIMEOUT", "180"))
NS = "/nash"
SUBPROTOCOL = "foxglove.sdk.v1"
MEAS = f"{NS}/player_1/measured_action"
WATCHED = {MEAS: Measurement, "/clock": Clock, f"{NS}/status": RunStatus}
# A headless browser as a client too, if there is one (Debian: apt-get install chromium).
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# launch_scripts/test.sh installs chromium and sets this: there, a missing browser is a failure.
REQUIRE_CHROMIUM = os.environ.get("NASH_REQUIRE_CHROMIUM") == "1"
PAGE = Path(__file__).resolve().parent / "foxglove_count.html"
BROWSER_SECONDS = 4.0
# The bridge's resident memory may not grow by more than this once the clients are connected.
RSS_GROWTH_LIMIT_KB = 64 * 1024
# The run's speed with clients of the bridge: at least this fraction of the real-time factor
# asked for (the pacing is the run's speed limit, the bridge must not become it). Not closer:
# on two shared cores another build alone took a run at 0.2 (800 rounds/s) to 0.62 of its pace;
# at 0.05 the run needs a quarter of that.
PACE_FRACTION = 0.5


def domain_id():
    if os.environ.get("NASH_TEST_DOMAIN_ID"):
        return int(os.environ["NASH_TEST_DOMAIN_ID"])
    return 150 + os.getpid() % 50


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_kb(pid):
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def _terminate(signum, _frame):
    raise KeyboardInterrupt(f"terminated by signal {signum}")


class Process:
    """A child process in its own process group, with its output in a log file."""

    def __init__(self, name, argv, env, log_dir):
        self.name = name
        self.log_path = Path(log_dir) / f"{name}.log"
        self.log = open(self.log_path, "wb")
        self.popen = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=self.log,
                                      stderr=subprocess.STDOUT, start_new_session=True)

    def stop(self, first=signal.SIGTERM):
        """Ends the process (and its group) if it still runs: `first`, then SIGKILL."""
        p = self.popen
        if p.poll() is None:
            for sig, grace in ((first, 5), (signal.SIGKILL, 5)):
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    p.wait(timeout=grace)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if not self.log.closed:
            self.log.close()

    def tail(self, lines=15):
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class Client(threading.Thread):
    """A Foxglove WebSocket client: the handshake, serverInfo, the advertisements, and
    subscriptions to the channels `wanted` (a set of topics, or None: every channel; `unwanted`
    taken out) as they are advertised. `mode` is "read" (decode and keep every message),
    "drain" (read every message, count and time them, decode none), "slow" (read nothing for
    `pause` seconds, then read for a while, again and again) or "silent" (never read after
    subscribing; "read" decodes with `types`). `leave(abrupt)` ends the connection during the run: with a WebSocket close
    frame, or abruptly (the TCP socket shut down, no close frame)."""

    def __init__(self, url, wanted, mode, pause=3.0, unwanted=(), types=WATCHED):
        super().__init__(daemon=True)
        # Every channel: the run's two, then four per player once the status names them.
        self.need = (len(wanted) if wanted is not None else 2 + 4 * PLAYERS) - len(unwanted)
        self.url, self.wanted, self.mode, self.pause = url, wanted, mode, pause
        self.unwanted = set(unwanted)
        self.types = types  # read mode: topic -> message type
        self.stop_flag = threading.Event()
        self.subscribed = threading.Event()
        self.leaving = None  # None, or "abrupt" / "close" once asked to leave
        self.left = threading.Event()
        self.received = []  # drain mode: time.monotonic() of each message-data frame
        self.per_topic = {}  # drain mode: topic -> message-data frames
        self.server_info = None
        self.channels = {}  # id -> advertised channel
        self.subs = {}  # subscription id -> topic
        self.messages = {}  # topic -> [(received, log_time, msg)]
        self.frames = 0
        self.error = None
        self.subprotocol = None

    def _handle(self, ws, frame):
        if isinstance(frame, str):
            m = json.loads(frame)
            if m.get("op") == "serverInfo":
                self.server_info = m
            elif m.get("op") == "advertise":
                new = []
                for c in m["channels"]:
                    self.channels[c["id"]] = c
                    if (self.wanted is None or c["topic"] in self.wanted) and c["topic"] not in self.unwanted:
                        sid = len(self.subs) + 1
                        self.subs[sid] = c["topic"]
                        new.append({"id": sid, "channelId": c["id"]})
                if len(self.subs) >= self.need and not self.subscribed.is_set():
                    self.subscribed_at = time.monotonic()
                if new:
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                if len(self.subs) >= self.need:
                    self.subscribed.set()
            return
        self.frames += 1
        if self.mode == "drain":
            self.received.append(time.monotonic())
            topic = self.subs[struct.unpack_from("<I", frame, 1)[0]]
            self.per_topic[topic] = self.per_topic.get(topic, 0) + 1
        if self.mode != "read":
            return
        assert frame[0] == 1, f"binary opcode {frame[0]}"
        sid, log_time = struct.unpack_from("<IQ", frame, 1)
        topic = self.subs[sid]
        msg = deserialize_message(bytes(frame[13:]), self.types[topic])
        self.messages.setdefault(topic, []).append((time.monotonic(), log_time, msg))

    def run(self):
        try:
            # max_queue: frames the library's reader thread buffers before it stops reading the
            # socket (so that a client that does not call recv() pushes back on the server).
            with connect(self.url, subprotocols=[SUBPROTOCOL], max_queue=4, open_timeout=20,
                         max_size=None) as ws:
                self.subprotocol = ws.subprotocol
                while not self.stop_flag.is_set():
                    if self.leaving is not None:
                        self._leave(ws)
                        return
                    if self.mode == "silent" and self.subscribed.is_set():
                        self.stop_flag.wait(0.5)
                        continue
                    if self.mode == "slow" and self.subscribed.is_set():
                        self.stop_flag.wait(self.pause)
                        end = time.monotonic() + 0.3
                        while time.monotonic() < end and not self.stop_flag.is_set():
                            try:
                                self._handle(ws, ws.recv(timeout=0.1))
                            except TimeoutError:
                                pass
                        continue
                    try:
                        self._handle(ws, ws.recv(timeout=0.2))
                    except TimeoutError:
                        pass
        except ConnectionClosed as e:
            if not self.stop_flag.is_set() and not self.left.is_set():
                self.error = f"connection closed: {e}"
        except Exception as e:  # noqa: BLE001 (reported by the test)
            # Once it has left, what the library makes of the closed socket is not an error.
            if not self.left.is_set():
                self.error = f"{type(e).__name__}: {e}"

    def leave(self, abrupt):
        """Asks the client to end its connection (see `left`)."""
        self.leaving = "abrupt" if abrupt else "close"

    def _leave(self, ws):
        # Gone for the server once the FIN or the close frame is sent (ws.close() then waits for
        # the server's close frame behind the data frames it queued).
        self.left_at = time.monotonic()
        if self.leaving == "abrupt":
            # FIN in both directions and nothing more: the library's close frame, if it tries
            # one on the way out of `connect`, cannot be written.
            ws.socket.shutdown(socket.SHUT_RDWR)
        else:
            ws.close()
        self.left.set()


class ReportServer:
    """An HTTP server on a free port of 127.0.0.1 that keeps the body of the first POST."""

    def __init__(self):
        report = self
        self.received = threading.Event()
        self.body = None

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_POST(self):
                n = int(self.headers.get("Content-Length", "0"))
                if report.body is None:
                    report.body = self.rfile.read(n).decode()
                    report.received.set()
                self.send_response(204)
                self.end_headers()

            def log_message(self, *_):
                pass

        self.server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/result"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()


class BridgeRun(unittest.TestCase):
    """A run watched through the bridge, for all the checks of a class: set up in setUpClass
    (`_run`, each subclass's clients), each check its own test. The helpers start the processes
    (`_start`), sample the bridge's VmRSS until the coordinator ends (`_monitor`) and end
    everything (`_finish`)."""

    __test__ = False  # the subclasses are the tests

    @classmethod
    def setUpClass(cls):
        for exe in ("nash_agent", "nash_coordinator", "nash_foxglove"):
            if not (BIN_DIR / exe).is_file():
                raise AssertionError(f"{BIN_DIR / exe} does not exist: build the workspace first "
                                     "(cargo build --release --workspace --bins)")
        cls.domain = domain_id()
        cls.run_id = f"pytest-fox-{os.getpid()}-{int(time.time())}"
        cls.tmp = Path(tempfile.mkdtemp(prefix="nash_foxglove_"))
        cls.procs = []
        cls.clients = []
        cls.failed = True
        previous = signal.signal(signal.SIGTERM, _terminate)
        try:
            # The first run's pace is bounded: the machine alone (tests/python/machine.py).
            with machine.alone():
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

    @classmethod
    def _scenario(cls):
        text = SCENARIO.read_text()
        short, n = re.subn(r"(?m)^(\s*horizon:\s*)[0-9.eE+-]+", lambda m: f"{m.group(1)}{HORIZON:g}", text)
        assert n == 1, f"no `horizon:` line in {SCENARIO}"
        path = cls.tmp / SCENARIO.name
        path.write_text(short)
        return path

    @classmethod
    def _start(cls):
        """Starts the bridge, the players and the coordinator; returns once the bridge says that
        it serves (`cls.url`)."""
        scenario = cls._scenario()
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(cls.domain))
        port = free_port()
        cls.url = f"ws://127.0.0.1:{port}"
        cls.bridge = Process("nash_foxglove", [
            str(BIN_DIR / "nash_foxglove"), "--address", f"127.0.0.1:{port}", "--domain-id", str(cls.domain),
            "--rate", f"{RATE:g}"], env, cls.tmp)
        cls.procs.append(cls.bridge)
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
        cls.started = time.monotonic()
        cls.deadline = cls.started + RUN_TIMEOUT
        # The server is up once the bridge prints where (a connection that only probed the port
        # would be a client whose handshake failed, an error in the bridge's log).
        serving = f" on {cls.url}\n"
        while serving not in cls.bridge.log_path.read_text(errors="replace"):
            if time.monotonic() > cls.started + 20 or cls.bridge.popen.poll() is not None:
                raise AssertionError(f"the bridge does not serve on {cls.url}:\n{cls.bridge.tail()}")
            time.sleep(0.05)

    @classmethod
    def _monitor(cls, tick=None):
        """Samples the bridge's VmRSS every 0.25 s (`cls.rss`: seconds since the start, kB) until
        the coordinator ends or the deadline; calls `tick(seconds since the start)` each time."""
        cls.rss = []
        while time.monotonic() < cls.deadline and cls.coordinator.popen.poll() is None:
            kb = rss_kb(cls.bridge.popen.pid)
            if kb is not None:
                cls.rss.append((round(time.monotonic() - cls.started, 2), kb))
            if tick is not None:
                tick(time.monotonic() - cls.started)
            time.sleep(0.25)
        cls.wall = time.monotonic() - cls.started

    @classmethod
    def _wait_for_the_run(cls):
        """Waits for the players and the coordinator to end (the last messages on the way)."""
        time.sleep(0.5)  # the last messages
        for p in cls.procs:
            if p is not cls.bridge:
                try:
                    p.popen.wait(timeout=max(0.1, min(15.0, cls.deadline - time.monotonic())))
                except subprocess.TimeoutExpired:
                    pass

    @classmethod
    def _finish(cls):
        """Ends the clients, then the bridge (Ctrl-C); keeps the exit codes and the VmRSS at
        3 s (`rss_base`, once the clients subscribed) and at most (`rss_max`)."""
        cls.bridge_alive = cls.bridge.popen.poll() is None
        # The clients leave first (a server that goes away under them is not their error).
        for c in cls.clients:
            c.stop_flag.set()
        for c in cls.clients:
            c.join(timeout=5)
        cls.bridge.stop(first=signal.SIGINT)
        cls.returncodes = {p.name: p.popen.poll() for p in cls.procs}
        subscribed_at = next((t for t, _ in cls.rss if t >= 3.0), None)
        base = [kb for t, kb in cls.rss if subscribed_at is not None and t <= subscribed_at]
        cls.rss_base = base[-1] if base else None
        cls.rss_max = max((kb for _, kb in cls.rss), default=None)
        summary = cls.tmp / "out" / "summary.json"
        cls.summary = json.loads(summary.read_text()) if summary.is_file() else None

    @classmethod
    def _cleanup(cls):
        b = getattr(cls, "browser", None)
        if b is not None and b.poll() is None:
            os.killpg(b.pid, signal.SIGKILL)
            b.wait()
        for c in cls.clients:
            c.stop_flag.set()
        for p in cls.procs:
            p.stop()

    def diagnose(self):
        return "\n".join(f"--- {p.name} (rc {p.popen.returncode}):\n{p.tail()}" for p in self.procs)

    def assert_the_run_completes(self):
        """Exit code 0 for the run's processes, 130 (Ctrl-C, from `_finish`) for the bridge,
        which stayed up through the run."""
        self.assertTrue(self.bridge_alive, f"the bridge ended during the run\n{self.diagnose()}")
        want = {p.name: 0 for p in self.procs if p is not self.bridge}
        got = {k: v for k, v in self.returncodes.items() if k != "nash_foxglove"}
        self.assertEqual(got, want, self.diagnose())
        # Interrupted by the test: 130, as our binaries exit on Ctrl-C.
        self.assertEqual(self.returncodes["nash_foxglove"], 130, self.diagnose())
        self.assertIsNotNone(self.summary, "no summary.json")
        self.assertEqual(self.summary["mode"], "distributed")

    def assert_the_run_keeps_its_pace(self):
        """The bound on the run's speed with clients of the bridge: the real-time factor it
        achieved is at least PACE_FRACTION of the one asked for."""
        achieved = self.summary["real_time_factor_achieved"]
        self.assertGreaterEqual(achieved, PACE_FRACTION * REAL_TIME_FACTOR,
                                f"real-time factor {achieved:.3f} for {REAL_TIME_FACTOR:g} asked "
                                f"({self.summary['rounds_per_second']:.0f} rounds/s, {self.wall:.1f} s wall)")

    def assert_the_bridge_stays_bounded(self):
        self.assertIsNotNone(self.rss_base)
        self.assertLess(self.rss_max - self.rss_base, RSS_GROWTH_LIMIT_KB, f"VmRSS over time: {self.rss}")


class FoxgloveBridge(BridgeRun):
    """A reading client, a slow one, a silent one and, if there is chromium, a browser."""

    __test__ = True

    @classmethod
    def _run(cls):
        cls._start()
        cls.reader = Client(cls.url, set(WATCHED), "read")
        cls.slow = Client(cls.url, None, "slow")
        cls.silent = Client(cls.url, None, "silent")
        cls.clients = [cls.reader, cls.slow, cls.silent]
        for c in cls.clients:
            c.start()
        cls.browser = None
        if CHROMIUM:
            # A browser client too: once the player channels exist (the reader subscribed).
            cls.reader.subscribed.wait(timeout=30)
            cls.report = ReportServer()
            page = (PAGE.as_uri() + f"?url={cls.url}&topic={MEAS}&seconds={BROWSER_SECONDS:g}"
                    f"&report={cls.report.url}")
            cls.browser_log = open(cls.tmp / "chromium.log", "wb")
            cls.browser = subprocess.Popen(
                [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-quic",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={cls.tmp / 'chromium-profile'}", page],
                stdin=subprocess.DEVNULL, stdout=cls.browser_log, stderr=cls.browser_log,
                start_new_session=True)
        cls._monitor()
        cls._wait_for_the_run()
        cls.browser_result = None
        if cls.browser is not None:
            if cls.report.received.wait(timeout=max(0.1, cls.deadline - time.monotonic())):
                cls.browser_result = json.loads(cls.report.body)
            os.killpg(cls.browser.pid, signal.SIGKILL)
            cls.browser.wait()
            cls.browser_log.close()
            cls.report.server.shutdown()
        cls._finish()
        counts = {t: len(v) for t, v in cls.reader.messages.items()}
        print(f"\nrun {cls.run_id} on domain {cls.domain}: {cls.wall:.1f} s wall for {HORIZON:g} s simulated "
              f"(real-time factor {REAL_TIME_FACTOR:g}, achieved {cls.summary and cls.summary['real_time_factor_achieved']}); "
              f"bridge at {cls.url}, {RATE:g} Hz per channel; "
              f"reader got {counts}; slow client {cls.slow.frames} frames, silent {cls.silent.frames}; "
              f"bridge VmRSS {cls.rss_base} kB at 3 s, at most {cls.rss_max} kB "
              f"({len(cls.rss)} samples; each second: {[kb for _, kb in cls.rss[::4]]}); "
              f"headless Chromium: {cls.browser_result if CHROMIUM else 'not installed'}; "
              f"exit codes {cls.returncodes}", file=sys.stderr)

    def test_run_completes_with_the_bridge_and_its_clients(self):
        self.assert_the_run_completes()
        self.assert_the_run_keeps_its_pace()

    def test_handshake_server_info_and_channels(self):
        r = self.reader
        self.assertIsNone(r.error)
        self.assertEqual(r.subprotocol, SUBPROTOCOL)
        self.assertIsNotNone(r.server_info)
        self.assertEqual(r.server_info["name"], "nash_foxglove")
        topics = {c["topic"]: c for c in r.channels.values()}
        want = {f"{NS}/status", "/clock"} | {f"{NS}/player_{i}/{k}" for i in range(1, PLAYERS + 1)
                                            for k in ("measured_action", "estimates", "control", "report")}
        self.assertEqual(set(topics), want)
        m = topics[MEAS]
        self.assertEqual(m["encoding"], "cdr")
        self.assertEqual(m["schemaName"], "nash_msgs/msg/Measurement")
        self.assertEqual(m["schemaEncoding"], "ros2msg")
        self.assertEqual(m["schema"], (REPO / "msgs/nash_msgs/msg/Measurement.msg").read_text())
        self.assertIn("MSG: builtin_interfaces/Time", topics["/clock"]["schema"])
        self.assertEqual(m["metadata"], {"nash.rate_limit_hz": f"{RATE:g}", "nash.policy": "latest sample"})

    def test_measured_actions_match_the_trajectory(self):
        rows = {}
        with open(self.tmp / "out" / "trajectory.csv") as f:
            for row in csv.DictReader(f):
                rows[round(float(row["t"]) / DT)] = (float(row["x1_1"]), float(row["x1_2"]))
        msgs = [m for _, _, m in self.reader.messages.get(MEAS, [])]
        self.assertGreater(len(msgs), 20, "too few measured actions arrived")
        compared = 0
        for m in msgs:
            self.assertEqual(m.run_id, self.run_id)
            self.assertEqual(m.player, 1)
            if m.stage == 0 and m.step in rows:
                self.assertEqual(tuple(m.action), rows[m.step], f"step {m.step}")
                compared += 1
        print(f"\n{len(msgs)} measured actions of player 1, {compared} at trajectory.csv's rows, all equal",
              file=sys.stderr)
        self.assertGreater(compared, 0, "no measured action at an output step")
        steps = [m.step for m in msgs]
        self.assertGreater(max(steps), 0.8 * HORIZON / DT, "the view did not follow the run to its end")

    def test_status_and_clock(self):
        statuses = [m for _, _, m in self.reader.messages.get(f"{NS}/status", [])]
        self.assertTrue(statuses)
        self.assertEqual(statuses[-1].phase, "done")
        self.assertTrue(all(s.run_id == self.run_id for s in statuses))
        clocks = [m.clock.sec + m.clock.nanosec * 1e-9 for _, _, m in self.reader.messages.get("/clock", [])]
        self.assertTrue(clocks)
        self.assertEqual(clocks, sorted(clocks))
        self.assertLessEqual(clocks[-1], HORIZON + 1e-6)

    def test_no_channel_exceeds_the_rate_limit(self):
        period = 1.0 / RATE
        for topic, got in self.reader.messages.items():
            times = [log_time * 1e-9 for _, log_time, _ in got]
            gaps = [b - a for a, b in zip(times, times[1:])]
            # The log time is when the bridge's limiter let the message go: never closer than
            # one period (1 µs: the nanosecond rounding).
            self.assertTrue(all(g >= period - 1e-6 for g in gaps), f"{topic}: gap {min(gaps, default=None)}")
            if len(got) > 10:
                # Over the bridge's own log times (a reader that stalls receives a burst: its
                # receipt times would measure this process, not the limiter).
                span = times[-1] - times[0]
                self.assertLessEqual((len(got) - 1) / span, RATE * 1.001, topic)
        n = len(self.reader.messages.get(MEAS, []))
        print(f"\nplayer 1's measured_action: {n} messages at most {RATE:g} Hz", file=sys.stderr)

    def test_slow_and_silent_clients_keep_the_bridge_bounded(self):
        self.assertTrue(self.slow.subscribed.is_set() and self.silent.subscribed.is_set())
        self.assert_the_bridge_stays_bounded()

    @unittest.skipUnless(CHROMIUM or REQUIRE_CHROMIUM, "no chromium (apt-get install chromium)")
    def test_a_browser_counts_a_channel(self):
        self.assertTrue(CHROMIUM, "NASH_REQUIRE_CHROMIUM is set (test.sh) but there is no chromium: apt-get install chromium")
        r = self.browser_result
        self.assertIsInstance(r, dict, f"no result from the page: {r!r}")
        self.assertEqual(r["subprotocol"], SUBPROTOCOL)
        self.assertEqual(r["error"], "")
        self.assertEqual(r["channels"], 2 + 4 * PLAYERS)
        self.assertGreater(r["count"], BROWSER_SECONDS * RATE * 0.5, r)
        # Log times of the messages it counted: at most the rate.
        self.assertLessEqual((r["count"] - 1) / r["span"], RATE * 1.02, r)


# The round channels and the run's own, on which a lockstep run publishes (not `report`).
LOCKSTEP_TOPICS = {f"{NS}/status", "/clock"} | {f"{NS}/player_{i}/{k}" for i in range(1, PLAYERS + 1)
                                               for k in ("measured_action", "estimates", "control")}


class TenClients(BridgeRun):
    """Ten clients at once, each subscribed to every channel: five read everything, five never
    read. The run completes, every reader gets every channel, the bridge stays bounded. Its pace
    is printed, not bounded: on two cores the five Python readers, decoding about 11,000 frames
    each in this process, take the CPU the run's six processes need (0.08 for 0.2 asked in one CI
    run, 0.200 in a quieter one), so a bound would measure this test's clients rather than the
    bridge. The pace bound holds for the first run (one slow and one silent client)."""

    __test__ = True

    @classmethod
    def _run(cls):
        cls._start()
        cls.readers = [Client(cls.url, None, "drain") for _ in range(5)]
        cls.silents = [Client(cls.url, None, "silent") for _ in range(5)]
        cls.clients = cls.readers + cls.silents
        for c in cls.clients:
            c.start()
        cls._monitor()
        cls._wait_for_the_run()
        cls._finish()
        print(f"\nten clients, run {cls.run_id}: {cls.wall:.1f} s wall, real-time factor "
              f"{cls.summary and cls.summary['real_time_factor_achieved']} for {REAL_TIME_FACTOR:g} asked, "
              f"{cls.summary and cls.summary['rounds_per_second']} rounds/s; readers got "
              f"{[c.frames for c in cls.readers]} frames, the silent ones {[c.frames for c in cls.silents]}; "
              f"bridge VmRSS {cls.rss_base} kB at 3 s, at most {cls.rss_max} kB; exit codes {cls.returncodes}",
              file=sys.stderr)

    def test_the_run_completes(self):
        self.assert_the_run_completes()

    def test_every_client_subscribes_and_every_reader_gets_every_channel(self):
        for c in self.clients:
            self.assertIsNone(c.error)
            self.assertTrue(c.subscribed.is_set(), f"{c.mode} client: {len(c.subs)} subscriptions")
        for c in self.readers:
            self.assertEqual(set(c.per_topic), LOCKSTEP_TOPICS, c.per_topic)

    def test_the_bridge_stays_bounded(self):
        self.assert_the_bridge_stays_bounded()


# Only the clients that leave subscribe to it: its reader goes when they have both left.
LEAVERS_ONLY = f"{NS}/player_{PLAYERS}/estimates"
# What the bridge logs when it drops that reader.
DROPPED = f"no longer reading {LEAVERS_ONLY}: no client subscribes to it"
# When the two clients leave, once they receive messages [s since the start].
LEAVE_AFTER = 4.0
# How long after that reader went a latecomer subscribes to its channel again [s].
COME_BACK_AFTER = 2.0


class ClientsLeave(BridgeRun):
    """Mid-run, one client leaves abruptly (its TCP socket shut down, no WebSocket close frame)
    and one with a close frame, while a third keeps reading: the bridge keeps serving it, logs
    nothing at ERROR level, notices that they left (it drops the reader of the channel only they
    subscribed to), and the run completes. Then a latecomer subscribes to that channel (and
    /clock): the bridge reads it again, and the latecomer gets its messages, none from before
    it came (RustDDS keeps a topic's last samples across readers)."""

    __test__ = True

    @classmethod
    def _run(cls):
        cls._start()
        cls.keeper = Client(cls.url, None, "drain", unwanted={LEAVERS_ONLY})
        cls.abrupt = Client(cls.url, None, "drain")
        cls.closing = Client(cls.url, None, "drain")
        cls.clients = [cls.keeper, cls.abrupt, cls.closing]
        for c in cls.clients:
            c.start()
        cls.asked_to_leave = None
        cls.dropped_at = None
        cls.latecomer = None

        def leave(t):
            if cls.asked_to_leave is None:
                if t >= LEAVE_AFTER and all(c.subscribed.is_set() and c.received for c in cls.clients):
                    cls.asked_to_leave = t
                    cls.abrupt.leave(abrupt=True)
                    cls.closing.leave(abrupt=False)
            elif cls.latecomer is None:
                if cls.dropped_at is None and DROPPED in cls.bridge.log_path.read_text(errors="replace"):
                    cls.dropped_at = t
                if cls.dropped_at is not None and t >= cls.dropped_at + COME_BACK_AFTER:
                    cls.latecomer = Client(cls.url, {LEAVERS_ONLY, "/clock"}, "read",
                                           types={LEAVERS_ONLY: Estimates, "/clock": Clock})
                    cls.clients.append(cls.latecomer)
                    cls.latecomer.start()

        cls._monitor(tick=leave)
        cls._wait_for_the_run()
        # While the keeper is still connected (it leaves in _finish, and its channels' readers go).
        cls.log_at_the_end_of_the_run = cls.bridge.log_path.read_text(errors="replace")
        cls._finish()
        cls.bridge_log = cls.bridge.log_path.read_text(errors="replace")
        left = [getattr(c, "left_at", None) for c in (cls.abrupt, cls.closing)]
        cls.last_left = max(left) if None not in left else None
        after = [t for t in cls.keeper.received if cls.last_left is not None and t > cls.last_left]
        cls.after = len(after)
        late = cls.latecomer
        got = late.messages.get(LEAVERS_ONLY, []) if late is not None else []
        cls.late_delay = got[0][0] - late.subscribed_at if got else None
        print(f"\nclients leave, run {cls.run_id}: asked at {cls.asked_to_leave} s; the keeper got "
              f"{cls.keeper.frames} frames, {cls.after} after both had left; the reader dropped at "
              f"{cls.dropped_at} s; the latecomer got {len(got)} estimates (steps {[m.step for _, _, m in got[:3]]}...), "
              f"the first {cls.late_delay} s after it subscribed; exit codes {cls.returncodes}", file=sys.stderr)

    def test_the_run_completes(self):
        self.assert_the_run_completes()

    def test_the_clients_left_during_the_run_and_the_other_is_still_served(self):
        self.assertIsNotNone(self.asked_to_leave, "the clients never all subscribed and received")
        self.assertTrue(self.abrupt.left.is_set() and self.closing.left.is_set())
        self.assertIsNone(self.keeper.error)
        # Still served: at least a second's worth of one channel after both had left; the
        # status among what it got, the channel it left out not.
        self.assertGreater(self.after, RATE, f"{self.after} messages after the others left")
        self.assertGreater(self.keeper.per_topic.get(f"{NS}/status", 0), 0)
        self.assertNotIn(LEAVERS_ONLY, self.keeper.per_topic)

    def test_the_bridge_logs_no_error(self):
        # Ours and the WebSocket server's (RustDDS logs an error of its own when a participant
        # leaves its multicast groups at exit, in every process of the run).
        errors = [line for line in self.bridge_log.splitlines()
                  if re.search(r"\bERROR (nash|foxglove)", line)]
        self.assertEqual(errors, [], "the bridge logged errors")

    def test_the_reader_nobody_needs_any_more_goes(self):
        log = self.log_at_the_end_of_the_run
        self.assertIn(DROPPED, log)
        # The others stay while the keeper subscribes to them; the status, the bridge reads.
        gone = re.findall(r"no longer reading (\S+):", log)
        self.assertEqual(gone, [LEAVERS_ONLY])
        self.assertNotIn(f"no longer reading {NS}/status:", self.bridge_log)

    def test_a_channel_is_read_again_for_a_new_subscriber(self):
        late = self.latecomer
        self.assertIsNotNone(late, "the reader was never dropped, so no latecomer came")
        self.assertIsNone(late.error)
        self.assertEqual(self.log_at_the_end_of_the_run.count(f"reading {LEAVERS_ONLY}\n"), 2)
        got = late.messages.get(LEAVERS_ONLY, [])
        clock = late.messages.get("/clock", [])
        # Half a second's worth at least, in the seconds of the run that remain.
        self.assertGreater(len(got), RATE / 2)
        self.assertTrue(clock)
        # None from before it came: the first is about as recent as the first /clock (whose
        # reader the keeper kept open), not the one left when the reader went COME_BACK_AFTER
        # seconds earlier (COME_BACK_AFTER * REAL_TIME_FACTOR of simulated time).
        first = got[0][2].step * DT
        now = clock[0][2].clock.sec + clock[0][2].clock.nanosec * 1e-9
        self.assertGreater(first, now - 0.25 * COME_BACK_AFTER * REAL_TIME_FACTOR,
                           f"the first estimate is of t = {first}, /clock said {now}")
