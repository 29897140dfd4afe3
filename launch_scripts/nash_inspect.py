#!/usr/bin/env python3
"""Looks at a running Nash equilibrium seeking run from rclpy (for machines without `ros2`).

    nash_inspect.py list [--wait S] [--json]
    nash_inspect.py echo TOPIC [--count N] [--timeout S] [--json]
    nash_inspect.py rate TOPIC [--seconds S]

`list` shows the nodes (with their namespaces) and the topics (with their types and their
publisher and subscriber counts) seen after a discovery wait. `echo` subscribes to a topic with
the Python class of the type the graph reports for it (nash_msgs/msg/*, rosgraph_msgs/msg/Clock,
any other type whose Python package is installed) and prints each message, YAML-like or as JSON
lines. `rate` measures how many messages per second arrive, like `ros2 topic hz`.

Every command reads best effort, volatile, keep last 16 (it matches every writer of a run), keeps DDS on
loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and ends by itself (timeouts everywhere).
Options common to all commands: --domain-id D (default: ROS_DOMAIN_ID, else 0), --wait S (how
long to wait for discovery or for the topic to appear).

Run it with the venv's Python (launch_scripts/nash_inspect.sh does that, after
launch_scripts/setup_python.sh). Exit codes: 0 success, 1 nothing (or too little) received or a
topic that does not exist, 2 bad usage.
"""

import os

# Before rclpy is imported: loopback only, Fast DDS (the only RMW the wheels have).
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

import argparse  # noqa: E402
import array  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

PROG = "nash_inspect"
QOS_DEPTH = 16
DEFAULT_WAIT = {"list": 2.0, "echo": 5.0, "rate": 5.0}


class InspectError(Exception):
    """An error to report in one line, without a traceback."""

    def __init__(self, message, code=1):
        super().__init__(message)
        self.code = code


# --- rclpy, imported lazily so that `--help` and usage errors need no ROS 2 environment


def _import_rclpy():
    try:
        import rclpy  # noqa: F401
        from rclpy.qos import (  # noqa: F401
            DurabilityPolicy,
            HistoryPolicy,
            QoSProfile,
            ReliabilityPolicy,
        )
    except ImportError as e:
        raise InspectError(
            f"cannot import rclpy ({e}); run this with the venv's Python: "
            "launch_scripts/nash_inspect.sh (it runs launch_scripts/setup_python.sh first)"
        )
    return rclpy


def run_qos():
    """Best effort, volatile, keep last 16: it matches every writer of a run (the round topics
    and /clock are best effort, the status and join topics reliable)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
        history=HistoryPolicy.KEEP_LAST,
        depth=QOS_DEPTH,
    )


class Session:
    """One rclpy context and node on a domain, cleaned up on exit."""

    def __init__(self, domain_id):
        rclpy = _import_rclpy()
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        try:
            from rclpy.signals import SignalHandlerOptions

            # Ctrl-C stays Python's KeyboardInterrupt (handled in entry()).
            rclpy.init(context=self.context, domain_id=domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
        except Exception as e:  # rclpy raises its own RCLError types
            raise InspectError(f"cannot start ROS 2 on domain {domain_id}: {e}")
        self.node_name = f"nash_inspect_{os.getpid()}"
        self.node = rclpy.create_node(
            self.node_name,
            context=self.context,
            enable_rosout=False,
            start_parameter_services=False,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds, until=None):
        """Processes callbacks for `seconds`, or until `until()` is true."""
        deadline = time.monotonic() + max(0.0, seconds)
        while True:
            if until is not None and until():
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return until() if until is not None else True
            self.executor.spin_once(timeout_sec=min(0.05, left))

    def nodes(self):
        """Fully qualified names of the other nodes in the graph, sorted."""
        out = set()
        for name, ns in self.node.get_node_names_and_namespaces():
            full = (ns.rstrip("/") + "/" + name) if ns else "/" + name
            if name != self.node_name:
                out.add(full)
        return sorted(out)

    def topics(self):
        """{topic: [type, ...]} of the graph, without what only this tool itself has."""
        out = {}
        for name, types in self.node.get_topic_names_and_types():
            pubs = self._others(self.node.get_publishers_info_by_topic(name))
            subs = self._others(self.node.get_subscriptions_info_by_topic(name))
            if pubs or subs:
                out[name] = list(types)
        return out

    def counts(self, topic):
        pubs = self._others(self.node.get_publishers_info_by_topic(topic))
        subs = self._others(self.node.get_subscriptions_info_by_topic(topic))
        return len(pubs), len(subs)

    def _others(self, infos):
        return [i for i in infos if i.node_name != self.node_name]

    def close(self):
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)


# --- Messages as plain data


def to_plain(value):
    """A ROS 2 message (or field value) as dicts, lists and Python scalars."""
    if hasattr(value, "get_fields_and_field_types"):
        return {f: to_plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple, array.array)):
        return [to_plain(v) for v in value]
    if type(value).__module__ == "numpy":
        return to_plain(value.tolist())
    if isinstance(value, bytes):
        return list(value)
    return value


def _scalar(v):
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return ".nan"
        if math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        return repr(v)
    if v is None:
        return "null"
    return str(v)


def yaml_lines(data, indent=""):
    """YAML-like lines of a message's plain data, as `ros2 topic echo` prints them."""
    lines = []
    for key, v in data.items():
        if isinstance(v, dict):
            lines.append(f"{indent}{key}:")
            lines.extend(yaml_lines(v, indent + "  "))
        elif isinstance(v, list) and any(isinstance(x, dict) for x in v):
            lines.append(f"{indent}{key}:")
            for x in v:
                sub = yaml_lines(x, indent + "  ") if isinstance(x, dict) else [indent + "  " + _scalar(x)]
                sub[0] = indent + "- " + sub[0][len(indent) + 2:]
                lines.extend(sub)
        elif isinstance(v, list):
            lines.append(f"{indent}{key}: [{', '.join(_scalar(x) for x in v)}]")
        else:
            lines.append(f"{indent}{key}: {_scalar(v)}")
    return lines


def message_class(type_name):
    """The Python class of a type name like `nash_msgs/msg/Estimates`."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise InspectError(f"cannot handle the type name `{type_name}` (expected pkg/msg/Name)")
    pkg, kind, name = parts
    try:
        module = importlib.import_module(f"{pkg}.{kind}")
        return getattr(module, name)
    except (ImportError, AttributeError) as e:
        hint = ""
        if pkg == "nash_msgs":
            hint = "; build it with launch_scripts/setup_python.sh"
        raise InspectError(f"no Python class for `{type_name}` in this environment ({e}){hint}")


# --- Commands


def normalize_topic(topic):
    topic = topic.strip()
    if not topic:
        raise InspectError("empty topic name", code=2)
    return topic if topic.startswith("/") else "/" + topic


def find_topic(session, topic, wait):
    """Waits up to `wait` s for `topic` to have a publisher; returns its type name."""
    seen = {}

    def present():
        seen.clear()
        seen.update(session.topics())
        return topic in seen and session.counts(topic)[0] > 0

    if not session.spin_for(wait, until=present):
        if topic in seen:
            raise InspectError(f"topic {topic} has no publisher (waited {wait:g} s)")
        names = sorted(seen)
        width = max([len(n) for n in names] + [0])
        listing = "\n".join(f"  {n:<{width}}  [{', '.join(seen[n])}]" for n in names) or "  (none)"
        raise InspectError(
            f"unknown topic {topic} on domain {session.domain_id} (waited {wait:g} s); "
            f"topics that exist:\n{listing}"
        )
    types = seen[topic]
    if len(types) > 1:
        # A topic can show several types when some subscriber asks for another one (ros2-client
        # nodes subscribe to /clock as builtin_interfaces/msg/Time); what counts is what the
        # publishers send.
        pub_types = []
        for info in session.node.get_publishers_info_by_topic(topic):
            if info.node_name != session.node_name and info.topic_type not in pub_types:
                pub_types.append(info.topic_type)
        types = pub_types or types
    if len(types) > 1:
        print(f"{PROG}: warning: {topic} has several types {types}; using {types[0]}", file=sys.stderr)
    return types[0]


def cmd_list(session, args):
    session.spin_for(args.wait)
    nodes = session.nodes()
    topics = session.topics()
    rows = []
    for name in sorted(topics):
        pubs, subs = session.counts(name)
        rows.append({"name": name, "types": topics[name], "publishers": pubs, "subscribers": subs})
    if args.json:
        print(json.dumps({"domain_id": session.domain_id, "nodes": nodes, "topics": rows}))
        return 0
    print(f"nodes ({len(nodes)}) on domain {session.domain_id}:")
    for n in nodes:
        print(f"  {n}")
    print(f"topics ({len(rows)}):")
    width = max([len(r["name"]) for r in rows] + [0])
    for r in rows:
        print(f"  {r['name']:<{width}}  [{', '.join(r['types'])}]  "
              f"pub {r['publishers']}, sub {r['subscribers']}")
    return 0


def cmd_echo(session, args):
    topic = normalize_topic(args.topic)
    if args.count is not None and args.count < 1:
        raise InspectError("--count must be at least 1", code=2)
    type_name = find_topic(session, topic, args.wait)
    cls = message_class(type_name)
    received = [0]

    def on_message(msg):
        if args.count is not None and received[0] >= args.count:
            return
        received[0] += 1
        data = to_plain(msg)
        if args.json:
            print(json.dumps(data), flush=True)
        else:
            print("\n".join(yaml_lines(data)) + "\n---", flush=True)

    session.node.create_subscription(cls, topic, on_message, run_qos())
    if not args.json:
        print(f"# {topic} [{type_name}]", file=sys.stderr)
    try:
        session.spin_for(args.timeout, until=lambda: args.count is not None and received[0] >= args.count)
    except KeyboardInterrupt:  # Ctrl-C ends the listening, like the timeout
        print("# interrupted", file=sys.stderr)
    n = received[0]
    if args.count is not None and n < args.count:
        raise InspectError(f"received {n} of {args.count} messages on {topic} within {args.timeout:g} s")
    if n == 0:
        raise InspectError(f"no message on {topic} within {args.timeout:g} s")
    return 0


def rate_stats(stamps):
    """Mean rate and period statistics of receive times (seconds, increasing)."""
    periods = [b - a for a, b in zip(stamps, stamps[1:])]
    if not periods:
        return None
    span = stamps[-1] - stamps[0]
    mean = span / len(periods)
    var = sum((p - mean) ** 2 for p in periods) / len(periods)
    return {
        "count": len(stamps),
        "rate": (len(periods) / span) if span > 0 else float("inf"),
        "min_period": min(periods),
        "max_period": max(periods),
        "std_period": math.sqrt(var),
        "window": span,
    }


def format_rate(s):
    return (f"average rate: {s['rate']:.3f} Hz  ({s['count']} messages in {s['window']:.3f} s)\n"
            f"  period min: {s['min_period'] * 1e3:.3f} ms  max: {s['max_period'] * 1e3:.3f} ms  "
            f"std dev: {s['std_period'] * 1e3:.3f} ms")


def cmd_rate(session, args):
    topic = normalize_topic(args.topic)
    if args.seconds <= 0:
        raise InspectError("--seconds must be positive", code=2)
    type_name = find_topic(session, topic, args.wait)
    cls = message_class(type_name)
    stamps = []
    session.node.create_subscription(cls, topic, lambda _m: stamps.append(time.monotonic()), run_qos())
    print(f"# {topic} [{type_name}]: measuring for {args.seconds:g} s", file=sys.stderr)
    end = time.monotonic() + args.seconds
    next_report = time.monotonic() + 1.0
    try:
        while time.monotonic() < end:
            session.spin_for(min(next_report, end) - time.monotonic())
            if time.monotonic() >= next_report:
                if not args.quiet and time.monotonic() < end:
                    s = rate_stats(stamps)
                    print(format_rate(s) if s else f"  {len(stamps)} messages so far", flush=True)
                next_report += 1.0
    except KeyboardInterrupt:
        print("# interrupted", file=sys.stderr)
    s = rate_stats(stamps)
    if s is None:
        raise InspectError(f"{len(stamps)} message(s) on {topic} in {args.seconds:g} s: too few for a rate")
    if args.json:
        print(json.dumps(dict(s, topic=topic, type=type_name)))
    else:
        print(format_rate(s))
    return 0


# --- Command line


def default_domain_id():
    v = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not v:
        return 0
    try:
        return int(v)
    except ValueError:
        raise InspectError(f"ROS_DOMAIN_ID=`{v}` is not a domain id (0..232)", code=2)


def parser():
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--domain-id", type=int, default=argparse.SUPPRESS,
                        help="DDS domain id (default: ROS_DOMAIN_ID, else 0)")
    common.add_argument("--wait", type=float, default=argparse.SUPPRESS, metavar="S",
                        help="discovery wait [s] (list: 2; echo, rate: up to 5 for the topic to appear)")
    p = argparse.ArgumentParser(prog=PROG, parents=[common], description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    pl = sub.add_parser("list", parents=[common], help="nodes and topics of the graph")
    pl.add_argument("--json", action="store_true", help="one JSON object")
    pe = sub.add_parser("echo", parents=[common], help="print the messages of a topic")
    pe.add_argument("topic", metavar="TOPIC")
    pe.add_argument("--count", type=int, default=None, metavar="N", help="stop after N messages")
    pe.add_argument("--timeout", type=float, default=10.0, metavar="S",
                    help="stop after S seconds of listening (default 10)")
    pe.add_argument("--json", action="store_true", help="one JSON object per message")
    pr = sub.add_parser("rate", parents=[common], help="messages per second on a topic")
    pr.add_argument("topic", metavar="TOPIC")
    pr.add_argument("--seconds", type=float, default=5.0, metavar="S",
                    help="measure for S seconds (default 5)")
    pr.add_argument("--json", action="store_true", help="the final statistics as one JSON object")
    pr.add_argument("-q", "--quiet", action="store_true", help="no report every second")
    return p


def main(argv=None):
    args = parser().parse_args(argv)
    if not hasattr(args, "domain_id"):
        args.domain_id = default_domain_id()
    if not 0 <= args.domain_id <= 232:
        raise InspectError(f"domain id {args.domain_id} is out of range (0..232)", code=2)
    if not hasattr(args, "wait"):
        args.wait = DEFAULT_WAIT[args.command]
    if args.wait < 0 or getattr(args, "timeout", 0) < 0:
        raise InspectError("--wait and --timeout must not be negative", code=2)
    session = Session(args.domain_id)
    session.domain_id = args.domain_id
    try:
        return {"list": cmd_list, "echo": cmd_echo, "rate": cmd_rate}[args.command](session, args)
    finally:
        session.close()


def _interrupt(_signum, _frame):
    raise KeyboardInterrupt


def entry():
    # SIGTERM ends the tool like Ctrl-C does: cleanly, without a traceback.
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        code = main()
    except InspectError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        code = e.code
    except KeyboardInterrupt:
        code = 130
    except Exception as e:  # anything unexpected: one line, or the traceback on request
        if os.environ.get("NASH_INSPECT_DEBUG"):
            raise
        print(f"{PROG}: error: {type(e).__name__}: {e} (NASH_INSPECT_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        code = 1
    sys.stdout.flush()
    sys.exit(code)


if __name__ == "__main__":
    entry()
