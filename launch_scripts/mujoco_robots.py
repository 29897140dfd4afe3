#!/usr/bin/env python3
"""N planar robots on MuJoCo, as a ROS 2 node (rclpy): the plant of a run whose scenario says
`plant: {external: ...}` (docs/robots.md).

It steps a MuJoCo model (launch_scripts/robots/planar_robots.xml by default: bodies
`robot_<i>`, slide joints `robot_<i>_x`/`_y`, velocity actuators `robot_<i>_vx`/`_vy`) in real
time, publishes each robot's pose (`geometry_msgs/PoseStamped` on `/robot_<i>/pose`, or
`nav_msgs/Odometry` on `/robot_<i>/odom` with --odometry) stamped on the system clock, and applies
each robot's latest `geometry_msgs/Twist` from `/robot_<i>/cmd_vel` (linear x, y) as the
actuators' velocity commands. A robot whose commands stop for --cmd-timeout is commanded to
stand still (the usual cmd_vel watchdog). An optional wind (--wind, --gust) pushes every robot.
It knows nothing of the game: it is the robots, not a second copy of eq15.

At exit it writes --stats (JSON): the steps it fell behind real time, the commands each robot
received, their largest gap, and the poses it published.

Usage: mujoco_robots.py --robots 5 --initial x1,y1,x2,y2,... [--model FILE] [--pose-rate HZ]
       [--odometry] [--wind FX,FY] [--gust AMP,HZ] [--mass-scale K] [--gain-scale K]
       [--freeze I:T] [--duration S] [--stats FILE] [--ready FILE]
Exits 0 on SIGINT/SIGTERM or at --duration, 1 on bad input (naming it), never waits forever.
"""

import argparse
import json
import math
import os
import signal
import sys
import time

DEFAULT_MODEL = os.path.join(os.path.dirname(os.path.abspath(__file__)), "robots", "planar_robots.xml")


def fail(msg):
    print(f"mujoco_robots: error: {msg}", file=sys.stderr)
    sys.exit(1)


def floats(text, what, count=None):
    try:
        v = [float(x) for x in text.split(",") if x.strip() != ""]
    except ValueError:
        fail(f"{what}: `{text}` is not a comma-separated list of numbers")
    if count is not None and len(v) != count:
        fail(f"{what}: {len(v)} values, expected {count}")
    if not all(math.isfinite(x) for x in v):
        fail(f"{what}: `{text}` has a value that is not finite")
    return v


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", type=int, required=True, help="how many robots (robot_1 .. robot_N in the model)")
    p.add_argument("--initial", required=True, help="x1,y1,x2,y2,...: each robot's start position [m]")
    p.add_argument("--model", default=DEFAULT_MODEL, help="the MuJoCo XML model")
    p.add_argument("--pose-rate", type=float, default=200.0, help="poses published per robot per second (default 200)")
    p.add_argument("--odometry", action="store_true", help="publish nav_msgs/Odometry on /robot_<i>/odom instead")
    p.add_argument("--wind", default="0,0", help="FX,FY: a constant force on every robot [N]")
    p.add_argument("--gust", default="0,0", help="AMP,HZ: a sinusoidal force added along x and y [N], each robot its own phase")
    p.add_argument("--mass-scale", type=float, default=1.0, help="multiplies every robot's mass")
    p.add_argument("--gain-scale", type=float, default=1.0, help="multiplies every actuator's gain kv and force limit")
    p.add_argument("--cmd-timeout", type=float, default=0.5, help="a robot without a command this long stands still [s]")
    p.add_argument("--freeze", action="append", default=[], help="I:T: robot I's pose stops being published at T s (a fault)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: at SIGINT/SIGTERM)")
    p.add_argument("--stats", help="write the timing statistics (JSON) here at exit")
    p.add_argument("--ready", help="create this file once the node publishes")
    a = p.parse_args(argv)
    if a.robots < 1:
        fail(f"--robots: must be at least 1, got {a.robots}")
    a.initial = floats(a.initial, "--initial", 2 * a.robots)
    a.wind = floats(a.wind, "--wind", 2)
    a.gust = floats(a.gust, "--gust", 2)
    for name in ("pose_rate", "mass_scale", "gain_scale", "cmd_timeout"):
        v = getattr(a, name)
        if not (v > 0 and math.isfinite(v)):
            fail(f"--{name.replace('_', '-')}: must be a positive number, got {v}")
    freeze = {}
    for f in a.freeze:
        try:
            i, t = f.split(":")
            freeze[int(i)] = float(t)
        except ValueError:
            fail(f"--freeze: `{f}` is not I:T (robot number, seconds)")
        if not 1 <= int(i) <= a.robots:
            fail(f"--freeze: robot {i} is not one of 1..{a.robots}")
    a.freeze = freeze
    return a


class Robots:
    """The MuJoCo model and the ids of each robot's body, joints and actuators."""

    def __init__(self, mujoco, a):
        self.mj = mujoco
        try:
            self.model = mujoco.MjModel.from_xml_path(a.model)
        except Exception as e:  # mujoco raises ValueError with the parser's message
            fail(f"{a.model}: not a usable MuJoCo model: {e}")
        m = self.model
        self.body, self.qadr, self.dofadr, self.act = [], [], [], []
        for i in range(1, a.robots + 1):
            def need(kind, name):
                k = mujoco.mj_name2id(m, kind, name)
                if k < 0:
                    fail(f"{a.model}: no {kind.name.lower().replace('mjobj_', '')} named `{name}` (robot {i} of {a.robots})")
                return k
            self.body.append(need(mujoco.mjtObj.mjOBJ_BODY, f"robot_{i}"))
            jx, jy = need(mujoco.mjtObj.mjOBJ_JOINT, f"robot_{i}_x"), need(mujoco.mjtObj.mjOBJ_JOINT, f"robot_{i}_y")
            self.qadr.append((m.jnt_qposadr[jx], m.jnt_qposadr[jy]))
            self.dofadr.append((m.jnt_dofadr[jx], m.jnt_dofadr[jy]))
            self.act.append((need(mujoco.mjtObj.mjOBJ_ACTUATOR, f"robot_{i}_vx"), need(mujoco.mjtObj.mjOBJ_ACTUATOR, f"robot_{i}_vy")))
        # Heavier robots, weaker actuators (the fault map's knobs).
        for b in self.body:
            m.body_mass[b] *= a.mass_scale
            m.body_inertia[b] *= a.mass_scale
        for ax, ay in self.act:
            for k in (ax, ay):
                # A velocity actuator: gain kv, bias -kv * velocity.
                m.actuator_gainprm[k, 0] *= a.gain_scale
                m.actuator_biasprm[k, 2] *= a.gain_scale
                m.actuator_forcerange[k] *= a.gain_scale
        self.data = mujoco.MjData(m)
        d = self.data
        for i, (qx, qy) in enumerate(self.qadr):
            # The joints slide from the body's position in the model.
            d.qpos[qx] = a.initial[2 * i] - m.body_pos[self.body[i]][0]
            d.qpos[qy] = a.initial[2 * i + 1] - m.body_pos[self.body[i]][1]
        mujoco.mj_forward(m, d)
        self.dt = m.opt.timestep

    def position(self, i):
        return self.data.xpos[self.body[i]]

    def velocity(self, i):
        dx, dy = self.dofadr[i]
        return self.data.qvel[dx], self.data.qvel[dy]

    def command(self, i, vx, vy):
        ax, ay = self.act[i]
        self.data.ctrl[ax] = vx
        self.data.ctrl[ay] = vy

    def push(self, i, fx, fy):
        self.data.xfrc_applied[self.body[i], 0] = fx
        self.data.xfrc_applied[self.body[i], 1] = fy

    def step(self, k):
        self.mj.mj_step(self.model, self.data, nstep=k)


def main(argv):
    ros = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    a = parse_args(argv[: len(argv) - len(ros)])
    try:
        import mujoco
    except ImportError as e:
        fail(f"the mujoco package is not installed ({e}); run launch_scripts/setup_python.sh")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import PoseStamped, Twist
    from nav_msgs.msg import Odometry

    robots = Robots(mujoco, a)
    rclpy.init(args=["mujoco_robots"] + ros)
    node = rclpy.create_node("mujoco_robots")
    sensor = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
    n = a.robots
    pubs, commands, last_cmd, received, max_gap = [], [[0.0, 0.0] for _ in range(n)], [None] * n, [0] * n, [0.0] * n
    non_finite = [0] * n
    for i in range(n):
        if a.odometry:
            pubs.append(node.create_publisher(Odometry, f"/robot_{i + 1}/odom", sensor))
        else:
            pubs.append(node.create_publisher(PoseStamped, f"/robot_{i + 1}/pose", sensor))

        def on_twist(msg, i=i):
            now = time.monotonic()
            vx, vy = msg.linear.x, msg.linear.y
            if not (math.isfinite(vx) and math.isfinite(vy)):
                non_finite[i] += 1
                return
            if last_cmd[i] is not None:
                max_gap[i] = max(max_gap[i], now - last_cmd[i])
            last_cmd[i] = now
            received[i] += 1
            commands[i] = [vx, vy]

        # Best effort: matches reliable and best-effort publishers alike.
        node.create_subscription(Twist, f"/robot_{i + 1}/cmd_vel", on_twist, sensor)

    stop = {"why": None}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(why="SIGTERM"))
    signal.signal(signal.SIGINT, lambda *_: stop.update(why="SIGINT"))

    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    period = 1.0 / a.pose_rate
    start = time.monotonic()
    next_pose = start
    published = [0] * n
    behind_max, catch_ups, steps = 0.0, 0, 0
    phases = [2.0 * math.pi * i / n for i in range(n)]
    if a.ready:
        open(a.ready, "w").close()
    node.get_logger().info(f"{n} robots from {a.model}, poses at {a.pose_rate} Hz on /robot_<i>/{'odom' if a.odometry else 'pose'}")
    while stop["why"] is None:
        now = time.monotonic()
        if a.duration and now - start >= a.duration:
            stop["why"] = "duration"
            break
        # Physics up to the present, with the latest commands (held) and the wind.
        target = now - start
        behind = target - robots.data.time
        behind_max = max(behind_max, behind)
        if behind > 0.05:
            catch_ups += 1
        for i in range(n):
            stale = last_cmd[i] is None or now - last_cmd[i] > a.cmd_timeout
            vx, vy = (0.0, 0.0) if stale else commands[i]
            robots.command(i, vx, vy)
        # In whole steps; the wind is set once per call (every 1-2 ms: gusts are a few Hz at most).
        k = int((target - robots.data.time) / robots.dt)
        if k > 0:
            t = robots.data.time
            for i in range(n):
                g = a.gust[0] * math.sin(2.0 * math.pi * a.gust[1] * t + phases[i])
                robots.push(i, a.wind[0] + g, a.wind[1] + g)
            robots.step(k)
            steps += k
        if now >= next_pose:
            stamp = node.get_clock().now().to_msg()
            t = robots.data.time
            for i in range(n):
                if i + 1 in a.freeze and t >= a.freeze[i + 1]:
                    continue
                p = robots.position(i)
                if a.odometry:
                    msg = Odometry()
                    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, "world", f"robot_{i + 1}"
                    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = map(float, p)
                    vx, vy = robots.velocity(i)
                    msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(vx), float(vy)
                else:
                    msg = PoseStamped()
                    msg.header.stamp, msg.header.frame_id = stamp, "world"
                    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, p)
                pubs[i].publish(msg)
                published[i] += 1
            next_pose += period
            if next_pose < now:
                next_pose = now + period
        # Every command that is here (one callback per spin_once), then wait for the next one,
        # at most until the next pose or 1 ms: the physics keeps up with the clock.
        for _ in range(4 * n):
            executor.spin_once(timeout_sec=0.0)
        executor.spin_once(timeout_sec=max(0.0, min(next_pose - time.monotonic(), 0.001)))
    wall = time.monotonic() - start
    stats = {
        "robots": n,
        "model": os.path.abspath(a.model),
        "wall_seconds": wall,
        "sim_seconds": robots.data.time,
        "steps": steps,
        "behind_max_s": behind_max,
        "catch_ups_over_50ms": catch_ups,
        "pose_rate": a.pose_rate,
        "poses_published": published,
        "commands_received": received,
        "commands_not_finite": non_finite,
        "command_rate": [r / wall if wall > 0 else 0.0 for r in received],
        "command_gap_max_s": max_gap,
        "final_positions": [[float(v) for v in robots.position(i)[:2]] for i in range(n)],
        "wind": a.wind,
        "gust": a.gust,
        "mass_scale": a.mass_scale,
        "gain_scale": a.gain_scale,
        "stopped_by": stop["why"],
    }
    if a.stats:
        tmp = a.stats + ".tmp"
        with open(tmp, "w") as f:
            json.dump(stats, f, indent=2)
        os.replace(tmp, a.stats)
    node.get_logger().info(
        f"stopped ({stop['why']}) after {wall:.1f} s: {steps} steps, at most {behind_max * 1e3:.1f} ms behind real time; commands per robot {received}"
    )
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
