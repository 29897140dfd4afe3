"""An MCAP recording of a distributed run, read with readers we did not write.

Runs the coordinator with --record and five players (a shortened Example 2, RISE, with the
communication loss), then decodes the file with the PyPI packages `mcap` and
`mcap-ros2-support` (the schemas in the file are all they get) and checks that:
- the file has the ros2 profile, one channel per topic, ros2msg schemas and cdr messages, and
  every topic of the run (measured_action, estimates and control of every player, join,
  status, /clock); its chunks are zstd-compressed, and every message decodes;
- the `rosbag2` metadata record (what `ros2 bag info` reads) parses and its message counts,
  per topic and in all, are those of the file; each channel has the QoS its writer offers;
- /clock starts at t = 0 and then has every output sample;
- every round of the run is there: one Measurement and one Control per player and round;
- the decoded values equal the trajectory CSV the coordinator wrote: at every output sample,
  each player's measured action is the CSV's x columns, its Control's z_hat the zhat columns,
  and the Estimates' action of a round equals the Measurement's of the round before (exactly,
  as f64): a player publishes its estimates for a round as soon as it has answered the one before.
DDS stays on loopback; the domain id is the test's own.
"""

import csv
import math
import os
import shutil
import subprocess
import tempfile
import unittest
from collections import Counter, defaultdict
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

REPO = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("NASH_BIN_DIR", REPO / "target" / "release"))
SCENARIO = REPO / "launch_scripts" / "scenarios" / "example2_rise_loss.yaml"
PLAYERS, DIM, DT, STAGES = 5, 2, 0.001, 4
HORIZON = 0.3
STRIDE = 10  # output_every 0.01 s / dt


def domain_id():
    return 200 + os.getpid() % 30


class McapRecording(unittest.TestCase):
    def setUp(self):
        self.tmp = Path(tempfile.mkdtemp(prefix="nash_mcap_"))
        text = SCENARIO.read_text().replace("  horizon: 20", f"  horizon: {HORIZON}")
        self.scenario = self.tmp / "scenario.yaml"
        self.scenario.write_text(text)
        self.procs = []

    def tearDown(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait()
        shutil.rmtree(self.tmp, ignore_errors=True)

    def run_distributed(self, out, bag):
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        d = str(domain_id())
        coord = subprocess.Popen(
            [str(BIN_DIR / "nash_coordinator"), "--scenario", str(self.scenario), "--out", str(out),
             "--domain-id", d, "--record", str(bag), "--quiet", "--no-plots"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.procs.append(coord)
        for i in range(1, PLAYERS + 1):
            self.procs.append(subprocess.Popen(
                [str(BIN_DIR / "nash_agent"), "--scenario", str(self.scenario), "--player", str(i), "--domain-id", d],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        stdout, stderr = coord.communicate(timeout=180)
        self.assertEqual(coord.returncode, 0, stderr[-3000:])
        for p in self.procs[1:]:
            self.assertEqual(p.wait(timeout=20), 0)

    def test_recording_decodes_and_equals_the_trajectory(self):
        out, bag = self.tmp / "out", self.tmp / "run.mcap"
        self.run_distributed(out, bag)

        with open(bag, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            header = reader.get_header()
            self.assertEqual(header.profile, "ros2")
            summary = reader.get_summary()
            schemas = {s.name: s for s in summary.schemas.values()}
            channels = {c.topic: c for c in summary.channels.values()}
            decoded = list(reader.iter_decoded_messages())
            rosbag2 = [m for m in reader.iter_metadata() if m.name == "rosbag2"]

        self.assertTrue(summary.chunk_indexes)
        for c in summary.chunk_indexes:
            self.assertEqual(c.compression, "zstd")
        packed = sum(c.compressed_size for c in summary.chunk_indexes)
        unpacked = sum(c.uncompressed_size for c in summary.chunk_indexes)
        self.assertLess(packed, unpacked / 3, "zstd shrinks the run's messages")
        self.assertEqual(len(decoded), summary.statistics.message_count, "every message decodes")

        for s in schemas.values():
            self.assertEqual(s.encoding, "ros2msg")
        for c in channels.values():
            self.assertEqual(c.message_encoding, "cdr")
        expected = {"/nash/join", "/nash/status", "/clock"}
        for i in range(1, PLAYERS + 1):
            expected |= {f"/nash/player_{i}/{t}" for t in ("measured_action", "estimates", "control")}
        self.assertEqual(set(channels), expected)
        self.assertEqual(schemas["nash_msgs/msg/Estimates"].name, "nash_msgs/msg/Estimates")
        self.assertIn("rosgraph_msgs/msg/Clock", schemas)

        steps = round(HORIZON / DT)
        rounds = steps * STAGES + 1
        measured = {}  # (player, step, stage) -> action
        zhat = {}
        est_action = {}
        count = Counter()
        clock = []
        for schema, channel, message, ros in decoded:
            count[channel.topic] += 1
            if schema.name == "nash_msgs/msg/Measurement":
                measured[(ros.player, ros.step, ros.stage)] = list(ros.action)
                self.assertTrue(channel.topic.endswith(f"player_{ros.player}/measured_action"))
            elif schema.name == "nash_msgs/msg/Control":
                zhat[(ros.player, ros.step, ros.stage)] = list(ros.z_hat)
                self.assertEqual(len(ros.u), DIM)
            elif schema.name == "nash_msgs/msg/Estimates":
                est_action[(ros.player, ros.step, ros.stage)] = list(ros.action)
                self.assertEqual(len(ros.estimates), PLAYERS * DIM)
            elif schema.name == "rosgraph_msgs/msg/Clock":
                clock.append(ros.clock.sec + ros.clock.nanosec * 1e-9)
        self.assertEqual(len(rosbag2), 1, "one rosbag2 metadata record")
        meta = yaml.safe_load(rosbag2[0].metadata["serialized_metadata"])
        self.assertEqual(meta["version"], 9)
        self.assertEqual(meta["storage_identifier"], "mcap")
        self.assertEqual(meta["ros_distro"], "kilted")
        self.assertEqual(meta["message_count"], len(decoded))
        self.assertEqual(meta["relative_file_paths"], [bag.name])
        by_topic = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
        self.assertEqual(set(by_topic), expected)
        for topic, t in by_topic.items():
            self.assertEqual(t["message_count"], count[topic], topic)
            self.assertEqual(t["topic_metadata"]["type"], schemas[t["topic_metadata"]["type"]].name)
            self.assertEqual(t["topic_metadata"]["serialization_format"], "cdr")
            qos = t["topic_metadata"]["offered_qos_profiles"]
            self.assertEqual(qos, yaml.safe_load(channels[topic].metadata["offered_qos_profiles"]), topic)
            want = "reliable" if topic in ("/nash/join", "/nash/status") else "best_effort"
            self.assertEqual(qos[0]["reliability"], want, topic)
        self.assertGreaterEqual(meta["duration"]["nanoseconds"], 0)

        want_clock = [k * STRIDE * DT for k in range(steps // STRIDE + 1)]
        self.assertEqual(len(clock), len(want_clock), clock)
        for c, w in zip(clock, want_clock):
            self.assertTrue(math.isclose(c, w, abs_tol=1e-9), f"/clock {clock[:5]}..., want {want_clock[:5]}...")
        for i in range(1, PLAYERS + 1):
            self.assertEqual(len({k for k in measured if k[0] == i}), rounds, f"player {i}: rounds recorded")
            self.assertEqual(len({k for k in zhat if k[0] == i}), rounds)
        # The estimates of a round are published as soon as the player has answered the round
        # before, so they carry the action it measured then (x_i(0) for the first round).
        def previous(step, stage):
            return (step, stage - 1) if stage > 0 else (step - 1, STAGES - 1)
        for (p, step, stage), a in est_action.items():
            before = (p, 0, 0) if (step, stage) == (0, 0) else (p,) + previous(step, stage)
            self.assertEqual(a, measured[before], f"estimates of {(p, step, stage)} carry the action measured at {before}")

        with open(out / "trajectory.csv") as f:
            rows = list(csv.DictReader(f))
        self.assertEqual(len(rows), steps // STRIDE + 1)
        for n, row in enumerate(rows):
            step = n * STRIDE
            # t on the step grid, written as the step writes it (0.35, not 0.35000000000000003).
            self.assertEqual(row["t"], f"{step * DT:.2f}".rstrip("0").rstrip(".") if step else "0")
            for i in range(1, PLAYERS + 1):
                x = [float(row[f"x{i}_{k}"]) for k in range(1, DIM + 1)]
                z = [float(row[f"zhat_{i}_{k}"]) for k in range(1, DIM + 1)]
                self.assertEqual(measured[(i, step, 0)], x, f"x of player {i} at step {step}")
                self.assertEqual(zhat[(i, step, 0)], z, f"zhat of player {i} at step {step}")


if __name__ == "__main__":
    unittest.main()
