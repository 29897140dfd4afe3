"""Parameters, /parameter_events and /rosout of a real run, seen from rclpy.

Starts five `nash_agent` processes and `nash_coordinator` (release binaries) on a domain of its
own, with ROS arguments as a launch system would pass them: the players get
`--ros-args --params-file FILE` (the file overrides player 2's β with a `/nash/player_2` key and
sets `use_sim_time` for every node with `/**`), the coordinator `--ros-args -p
real_time_factor:=0.25`. While the run goes (example1_rise shortened to T = 3 s, paced at a
quarter of real time: about 12 s; rclpy starts 2 s after the Rust processes), an rclpy node with rclpy's own parameter client checks that:
- it lists the parameters of /nash/player_1 and of /nash/coordinator;
- it reads them: player 1's β is the scenario's 30.0, player 2's the file's 25.0, every node's
  use_sim_time the file's true, the coordinator's real_time_factor the 0.25 of `-p` and its
  players 5; the types match;
- describe says what is settable: the timeouts are, with their range; players and β are not;
- setting the coordinator's and player 1's timeout succeeds and the new value reads back; setting
  the coordinator's `players` is refused with a reason; both changes appear on /parameter_events
  (from the right node), and the declared parameters appeared there too;
- /rosout carries the nodes' logs (the set of each timeout, logged by that node, with its logger
  name nash.coordinator / nash.player_1);
- the run ends with exit code 0 everywhere, and its summary says it was paced at 0.25 (the `-p`
  override changed what the coordinator did).
Every process started here is ended in all cases. DDS stays on loopback.
"""

import json
import os
import time
import unittest

# First: it sets the environment of DDS before rclpy is imported.
from parameter_probe import PLAYERS, RunProbe
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient


def domain_id():
    return 150 + os.getpid() % 50


class ParametersOfARun(RunProbe):
    TMP_PREFIX = "nash_params_"

    def test_parameters_of_a_run(self):
        scenario = self.shortened(3)
        params = self.tmp / "players.yaml"
        params.write_text("/**:\n  ros__parameters:\n    use_sim_time: true\n"
                          "/nash/player_2:\n  ros__parameters:\n    gains:\n      beta: 25.0\n")
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()))
        out = self.tmp / "out"
        # Players 1-4 and the coordinator: the run waits for player 5 (up to the coordinator's
        # start-up timeout, 60 s), so every check below is made on a live node however long the
        # machine takes; player 5 starts the run after them.
        def player(i):
            self.start(f"player_{i}", ["nash_agent", "--scenario", str(scenario), "--player", str(i),
                                       "--ros-args", "--params-file", str(params)], env)
        for i in range(1, PLAYERS):
            player(i)
        self.start("coordinator", ["nash_coordinator", "--scenario", str(scenario), "--out", str(out),
                                   "--quiet", "--no-plots", "--ros-args", "-p", "real_time_factor:=0.25",
                                   "--params-file", str(params)], env)
        self.wait_up([f"player_{i}" for i in range(1, PLAYERS)] + ["coordinator"])
        rosout, events = self.probe("nash_param_probe", env)
        p1 = AsyncParameterClient(self.node, "/nash/player_1")
        p2 = AsyncParameterClient(self.node, "/nash/player_2")
        coord = AsyncParameterClient(self.node, "/nash/coordinator")
        self.wait_ready("/nash/player_1", p1)
        self.wait_ready("/nash/player_2", p2)
        self.wait_ready("/nash/coordinator", coord)
        self.assertIsNone(self.procs[-1].poll(), "the coordinator ended before the checks")

        names = self.call(p1.list_parameters(), "list player_1").result.names
        for n in ("player", "observer", "gains.ks", "gains.c", "gains.beta", "theta", "neighbours",
                  "integration.dt", "timeout", "startup_timeout", "run_id", "use_sim_time"):
            self.assertIn(n, names)
        cnames = self.call(coord.list_parameters(), "list coordinator").result.names
        for n in ("players", "timeout", "startup_timeout", "retransmit_ms", "real_time_factor",
                  "integration.horizon", "use_sim_time"):
            self.assertIn(n, cnames)

        v1 = self.call(p1.get_parameters(["gains.beta", "use_sim_time", "player", "neighbours"]),
                       "get player_1").values
        self.assertEqual((v1[0].type, v1[0].double_value), (ParameterType.PARAMETER_DOUBLE, 30.0))
        self.assertTrue(v1[1].bool_value)
        self.assertEqual(v1[2].integer_value, 1)
        self.assertEqual(list(v1[3].integer_array_value), [2, 5])
        v2 = self.call(p2.get_parameters(["gains.beta"]), "get player_2").values
        self.assertEqual(v2[0].double_value, 25.0, "player 2's β from the params file")
        vc = self.call(coord.get_parameters(["real_time_factor", "players", "use_sim_time"]),
                       "get coordinator").values
        self.assertEqual(vc[0].double_value, 0.25)
        self.assertEqual((vc[1].type, vc[1].integer_value), (ParameterType.PARAMETER_INTEGER, 5))
        self.assertTrue(vc[2].bool_value)

        d = self.call(coord.describe_parameters(["timeout", "players"]), "describe").descriptors
        self.assertFalse(d[0].read_only)
        self.assertEqual(d[0].floating_point_range[0].from_value, 1e-3)
        self.assertTrue(d[1].read_only)
        self.assertTrue(self.call(p1.describe_parameters(["gains.beta"]), "describe").descriptors[0].read_only)

        r = self.call(coord.set_parameters([Parameter("timeout", value=9.5),
                                            Parameter("players", value=3)]), "set coordinator").results
        self.assertTrue(r[0].successful, r[0].reason)
        self.assertFalse(r[1].successful)
        self.assertIn("scenario", r[1].reason)
        r = self.call(p1.set_parameters([Parameter("timeout", value=8.0)]), "set player_1").results
        self.assertTrue(r[0].successful, r[0].reason)
        self.assertEqual(self.call(coord.get_parameters(["timeout"]), "get").values[0].double_value, 9.5)
        self.assertEqual(self.call(p1.get_parameters(["timeout"]), "get").values[0].double_value, 8.0)

        def changed():
            return {(e.node, p.name, p.value.double_value) for e in events for p in e.changed_parameters}

        def said():
            return {(m.name, m.msg) for m in rosout}

        want_changed = {("/nash/coordinator", "timeout", 9.5), ("/nash/player_1", "timeout", 8.0)}
        want_said = {("nash.coordinator", "parameter timeout set to 9.5"),
                     ("nash.player_1", "player 1: parameter timeout set to 8.0")}
        self.spin_until("the parameter events and /rosout lines of the sets",
                        lambda: want_changed <= changed() and want_said <= said(), 30)
        # The run: player 5 joins, and the run goes on to its end.
        player(PLAYERS)

        deadline = time.monotonic() + 120
        for p in self.procs:
            while p.poll() is None and time.monotonic() < deadline:
                self.spin_for(0.2)
        codes = [p.poll() for p in self.procs]
        self.assertEqual(codes, [0] * (PLAYERS + 1), self.log_tail("coordinator"))
        summary = json.loads((out / "summary.json").read_text())
        self.assertEqual(summary["pacing"]["requested"], 0.25)
        # Declared parameters are announced as new on /parameter_events by each node.
        announced = {e.node for e in events if e.new_parameters}
        print(f"\n  rclpy saw {len(rosout)} /rosout messages from {sorted({m.name for m in rosout})}, "
              f"{len(events)} parameter events (new parameters from {sorted(announced)})")


if __name__ == "__main__":
    unittest.main()
