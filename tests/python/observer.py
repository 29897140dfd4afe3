"""An rclpy observer of a run, as a user starts one: `python observer.py DOMAIN few|all`.

Subscribes (best effort, and reliable on the reliable topics, both: the QoS users pick) to the
run's topics under /nash: `few` is what `topic echo` of one player does (status, /clock, player
1's estimates), `all` is every topic of every player. Prints one line of counts a second to
stdout and runs until killed. Used by test_observers.py; DDS stays on loopback.
"""

import os
import sys
import time

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ["ROS_DOMAIN_ID"] = sys.argv[1]

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from nash_msgs.msg import Control, Estimates, Join, Measurement, RunStatus  # noqa: E402


def qos(reliability):
    return QoSProfile(reliability=reliability, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=16)


def main():
    mode = sys.argv[2]
    rclpy.init()
    node = rclpy.create_node("observer")
    counts = {}

    def sub(cls, topic, reliabilities):
        for r in reliabilities:
            key = f"{topic} ({r.name.lower()})"
            counts[key] = 0

            def cb(_msg, key=key):
                counts[key] += 1
            node.create_subscription(cls, topic, cb, qos(r))

    both = (ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE)
    sub(RunStatus, "/nash/status", both)
    sub(Join, "/nash/join", both)
    sub(Clock, "/clock", both)
    players = range(1, 6) if mode == "all" else (1,)
    for i in players:
        sub(Estimates, f"/nash/player_{i}/estimates", both)
        if mode == "all":
            sub(Measurement, f"/nash/player_{i}/measured_action", both)
            sub(Control, f"/nash/player_{i}/control", both)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    print("observer up", flush=True)
    last = time.monotonic()
    while True:
        ex.spin_once(timeout_sec=0.1)
        if time.monotonic() - last > 1.0:
            last = time.monotonic()
            print(sum(counts.values()), flush=True)


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        pass
