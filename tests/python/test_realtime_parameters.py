"""The real-time parameters of a real-time run (`--mode realtime`), seen and set from rclpy.

Starts `nash_coordinator --mode realtime` and players 1-4 (`nash_agent --mode realtime`, release
binaries) on a domain of their own; the run waits for player 5. An rclpy node (2 s later, once
the Rust participants are up) with rclpy's own parameter client checks that:
- player 1 lists `realtime.rate` and `realtime.staleness` (the scenario's 500 Hz and 50 ms),
  described as settable with their ranges; the coordinator lists `realtime.measurement_rate`
  (read-only while it runs) and `realtime.hold` (settable);
- a set of `realtime.rate` to 0 is refused with the range as the reason, one of the coordinator's
  `realtime.measurement_rate` as read-only; a set of its `realtime.hold` succeeds and reads back.
Then player 5 starts and the run goes (Example 1 RISE shortened to T = 10 s). rclpy reads player
1's reports (`/nash/player_1/report`, nash_msgs/Report) and, after two of them, sets player 1's
`realtime.rate` to 50 Hz while the run goes. The change takes effect in the machine, not only in
the table:
- the value reads back, and the set is on /parameter_events and logged on /rosout by
  nash.player_1;
- the reports sent after it carry rate 50.0 (the machine's own), and between two of them the
  ticks are at most 50 Hz times the interval between their stamps, plus one (the machine never
  ticks faster than its rate), which the reports before it exceed (at 500 Hz, ten times over);
- the run ends with exit code 0 everywhere, and summary.json gives player 1 rate 50 with fewer
  ticks than every other player, and the coordinator's hold as set.
Nothing here depends on how fast the machine is beyond the players keeping a tenth of their
500 Hz. Every process started here is ended in all cases. DDS stays on loopback. Environment:
NASH_BIN_DIR (default <repo>/target/release), NASH_TEST_DOMAIN_ID (default 98).
"""

import json
import os
import time
import unittest

# First: it sets the environment of DDS before rclpy is imported.
from parameter_probe import PLAYERS, RunProbe
import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from nash_msgs.msg import Report

# A real-time run cannot be held back, only made long: 10 s, so that two reports at 500 Hz, a
# service round trip and three reports at the new rate (about 2 s idle) fit with room for a
# loaded machine's slow discovery and calls.
HORIZON = 10
NEW_RATE = 50.0


def domain_id():
    return int(os.environ.get("NASH_TEST_DOMAIN_ID", "98"))


class RealtimeParametersOfARun(RunProbe):
    TMP_PREFIX = "nash_rt_params_"

    def test_realtime_parameters_of_a_run(self):
        scenario = self.shortened(HORIZON)
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()))
        out = self.tmp / "out"
        common = ["--scenario", str(scenario), "--mode", "realtime"]
        self.start("coordinator", ["nash_coordinator", *common, "--out", str(out), "--quiet", "--no-plots"], env)
        for i in range(1, PLAYERS):
            self.start(f"player_{i}", ["nash_agent", *common, "--player", str(i)], env)
        self.wait_up(["coordinator"] + [f"player_{i}" for i in range(1, PLAYERS)])
        rosout, events = self.probe("nash_rt_param_probe", env)
        reports = []
        self.node.create_subscription(Report, "/nash/player_1/report", reports.append, QoSProfile(
            depth=50, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
            history=HistoryPolicy.KEEP_LAST))
        p1 = AsyncParameterClient(self.node, "/nash/player_1")
        coord = AsyncParameterClient(self.node, "/nash/coordinator")
        self.wait_ready("/nash/player_1", p1)
        self.wait_ready("/nash/coordinator", coord)

        # Before the run: what there is, what may be set.
        names = self.call(p1.list_parameters(), "list player_1").result.names
        for n in ("realtime.rate", "realtime.staleness", "timeout", "gains.beta"):
            self.assertIn(n, names)
        v = self.call(p1.get_parameters(["realtime.rate", "realtime.staleness"]), "get player_1").values
        self.assertEqual((v[0].type, v[0].double_value), (ParameterType.PARAMETER_DOUBLE, 500.0))
        self.assertEqual(v[1].double_value, 0.05)
        d = self.call(p1.describe_parameters(["realtime.rate", "realtime.staleness"]), "describe").descriptors
        self.assertFalse(d[0].read_only)
        self.assertEqual((d[0].floating_point_range[0].from_value, d[0].floating_point_range[0].to_value),
                         (1.0, 100000.0))
        self.assertFalse(d[1].read_only)
        self.assertIn("--mode realtime", d[0].description)
        cnames = self.call(coord.list_parameters(), "list coordinator").result.names
        for n in ("realtime.measurement_rate", "realtime.hold", "timeout"):
            self.assertIn(n, cnames)
        d = self.call(coord.describe_parameters(["realtime.measurement_rate", "realtime.hold"]),
                      "describe coordinator").descriptors
        self.assertTrue(d[0].read_only)
        self.assertFalse(d[1].read_only)

        r = self.call(p1.set_parameters([Parameter("realtime.rate", value=0.0)]), "set rate 0").results
        self.assertFalse(r[0].successful)
        self.assertIn("must be between 1 and 100000, got 0", r[0].reason)
        r = self.call(coord.set_parameters([Parameter("realtime.measurement_rate", value=500.0),
                                            Parameter("realtime.hold", value=1.5)]), "set coordinator").results
        self.assertFalse(r[0].successful)
        self.assertIn("read-only while the node runs", r[0].reason)
        self.assertTrue(r[1].successful, r[1].reason)
        self.assertEqual(self.call(coord.get_parameters(["realtime.hold"]), "get hold").values[0].double_value, 1.5)

        # The run: player 5 completes the roster.
        self.start(f"player_{PLAYERS}", ["nash_agent", *common, "--player", str(PLAYERS)], env)
        self.spin_until("two reports of player 1 at 500 Hz", lambda: len(reports) >= 2, 30)
        r = self.call(p1.set_parameters([Parameter("realtime.rate", value=NEW_RATE)]), "set rate").results
        self.assertTrue(r[0].successful, r[0].reason)
        self.assertEqual(self.call(p1.get_parameters(["realtime.rate"]), "get rate").values[0].double_value,
                         NEW_RATE)
        self.spin_until("three reports of player 1 at the new rate",
                        lambda: sum(x.rate == NEW_RATE for x in reports) >= 3, 10)

        def over_bound(a, b):
            """Ticks between two reports above what NEW_RATE allows in the time between them."""
            return (b.ticks - a.ticks) - (NEW_RATE * (b.stamp - a.stamp) + 1)

        before = [x for x in reports if x.rate == 500.0]
        after = [x for x in reports if x.rate == NEW_RATE]
        self.assertTrue(all(x.rate in (500.0, NEW_RATE) for x in reports), [x.rate for x in reports])
        self.assertLessEqual(max(x.stamp for x in before), min(x.stamp for x in after), "rates in order")
        self.assertGreater(max(over_bound(a, b) for a, b in zip(before, before[1:])), 0,
                           "at 500 Hz the bound is exceeded (the check can fail)")
        for a, b in zip(after, after[1:]):
            self.assertLessEqual(over_bound(a, b), 0, f"ticks {a.ticks} -> {b.ticks} in {b.stamp - a.stamp:.3f} s")

        # The end of the run.
        deadline = time.monotonic() + 60
        for p in self.procs:
            while p.poll() is None and time.monotonic() < deadline:
                rclpy.spin_once(self.node, timeout_sec=0.1)
        codes = [p.poll() for p in self.procs]
        self.assertEqual(codes, [0] * (PLAYERS + 1), self.log_tail("coordinator"))
        changed = {(e.node, p.name, p.value.double_value) for e in events for p in e.changed_parameters}
        self.assertIn(("/nash/player_1", "realtime.rate", NEW_RATE), changed)
        self.assertIn(("/nash/coordinator", "realtime.hold", 1.5), changed)
        said = {(m.name, m.msg) for m in rosout}
        self.assertIn(("nash.player_1", "player 1: parameter realtime.rate set to 50.0"), said, sorted(said)[:20])
        rt = json.loads((out / "summary.json").read_text())["realtime"]
        self.assertEqual(rt["hold"], 1.5)
        ticks = [p["ticks"] for p in rt["players"]]
        self.assertEqual(rt["players"][0]["rate"], NEW_RATE)
        self.assertTrue(all(ticks[0] < t for t in ticks[1:]), ticks)
        print(f"\n  player 1's reports: {len(before)} at 500 Hz, {len(after)} at {NEW_RATE} Hz; "
              f"ticks per player {ticks}")


if __name__ == "__main__":
    unittest.main()
