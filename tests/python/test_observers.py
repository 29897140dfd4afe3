"""Passive observers never stall a run (issue 7, section 4).

- Ten times: an rclpy observer (subscribed best effort and reliable to the status, join and clock
  topics and to a player's estimates, as `topic echo` does) is started *before* the Rust
  processes of a run of 10,001 rounds; every run must end with exit 0 everywhere.
- Once: an observer of every topic of the run, with both QoS, frozen with SIGSTOP halfway through
  a run of 10,001 rounds, and left frozen: the run must end with exit 0.
The wall time of each run is printed beside a run without observer (a benchmark figure: on two
cores an observer also takes CPU from the run). DDS stays on loopback.
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import unittest
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("NASH_BIN_DIR", REPO / "target" / "release"))
OBSERVER = Path(__file__).resolve().parent / "observer.py"
SCENARIO = REPO / "launch_scripts" / "scenarios" / "example1_rise.yaml"
HORIZON = 2.5  # 10,001 rounds
RUN_TIMEOUT = 120


def env(domain):
    e = dict(os.environ)
    e["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    e["ROS_DOMAIN_ID"] = str(domain)
    return e


class Observers(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = Path(tempfile.mkdtemp(prefix="nash_observers_"))
        text = SCENARIO.read_text().replace("  horizon: 20", f"  horizon: {HORIZON}")
        assert f"horizon: {HORIZON}" in text
        cls.scenario = cls.tmp / "example1_rise.yaml"
        cls.scenario.write_text(text)
        cls.domain = 150 + os.getpid() % 40

    def start_observer(self, mode):
        p = subprocess.Popen([sys.executable, str(OBSERVER), str(self.domain), mode], env=env(self.domain),
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True)
        line = p.stdout.readline()
        self.assertEqual(line.strip(), "observer up", "the observer did not start")
        return p

    def run_once(self, tag, during=None, coordinator_args=()):
        """One distributed run; `during(coordinator, its log's path)` is called once the processes
        are started. Returns wall seconds."""
        out = self.tmp / tag
        e = env(self.domain)
        t0 = time.monotonic()
        coord = subprocess.Popen([str(BIN_DIR / "nash_coordinator"), "--scenario", str(self.scenario), "--out", str(out),
                                  "--domain-id", str(self.domain), "--quiet", "--no-plots", *coordinator_args],
                                 env=e, stdout=subprocess.DEVNULL, stderr=open(self.tmp / f"{tag}.coordinator.log", "wb"))
        agents = [subprocess.Popen([str(BIN_DIR / "nash_agent"), "--scenario", str(self.scenario), "--player", str(i),
                                    "--domain-id", str(self.domain)],
                                   env=e, stdout=subprocess.DEVNULL, stderr=open(self.tmp / f"{tag}.agent{i}.log", "wb"))
                  for i in range(1, 6)]
        try:
            if during:
                during(coord, self.tmp / f"{tag}.coordinator.log")
            rc = coord.wait(timeout=RUN_TIMEOUT)
            rcs = [a.wait(timeout=20) for a in agents]
        finally:
            for p in [coord] + agents:
                if p.poll() is None:
                    p.kill()
                    p.wait()
        wall = time.monotonic() - t0
        log = (self.tmp / f"{tag}.coordinator.log").read_text(errors="replace")
        self.assertEqual(rc, 0, f"{tag}: the coordinator failed:\n{log[-3000:]}")
        self.assertEqual(rcs, [0] * 5, f"{tag}: players' exit codes")
        summary = json.loads((out / "summary.json").read_text())
        self.assertEqual(summary["rounds"], 10001)
        self.assertIsNone(summary["failure"])
        return wall, summary["rounds_per_second"]

    def test_observers_started_before_the_run_never_stall_it(self):
        base = self.run_once("no-observer")
        print(f"\n  without observer: {base[0]:.1f} s wall, {base[1]:.0f} rounds/s")
        for k in range(10):
            obs = self.start_observer("few")
            try:
                wall, rps = self.run_once(f"observed-{k}")
            finally:
                obs.kill()
                obs.wait()
            print(f"  observer started first, run {k + 1}: {wall:.1f} s wall, {rps:.0f} rounds/s")

    def test_a_frozen_observer_of_every_topic_never_stalls_the_run(self):
        obs = self.start_observer("all")

        frozen_while_running = []

        def freeze_halfway(coord, log):
            # Once the run is under way (its log says so), in a run paced to last at least
            # HORIZON / 0.25 s whatever the machine's speed: the freeze falls inside it.
            limit = time.monotonic() + 120
            while "running" not in log.read_text(errors="replace") and time.monotonic() < limit:
                time.sleep(0.05)
            time.sleep(1.0)
            os.kill(obs.pid, signal.SIGSTOP)
            frozen_while_running.append(coord.poll() is None)

        try:
            wall, rps = self.run_once("frozen", during=freeze_halfway, coordinator_args=("--real-time-factor", "0.25"))
        finally:
            os.kill(obs.pid, signal.SIGCONT)
            obs.kill()
            obs.wait()
        self.assertEqual(frozen_while_running, [True], "the observer was not frozen while the run went on")
        print(f"\n  observer of every topic, frozen halfway: {wall:.1f} s wall, {rps:.0f} rounds/s")


if __name__ == "__main__":
    unittest.main()
