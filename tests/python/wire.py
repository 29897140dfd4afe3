"""What an attacker with root on a host of a run sees and can do on the wire: a tool of the
DDS-Security integration tests (tests/it/security.rs). Python 3 standard library, Linux, root.

The run's processes talk RTPS 2.x over UDP on the loopback interface `lo` (the tests run them in
a network namespace of their own).

  wire.py capture OUT_FILE [--seconds S]
      Every UDP payload (IPv4) on `lo`, once each, until SIGTERM/SIGINT or S seconds, written to
      OUT_FILE (through OUT_FILE.part) as records `u32 little-endian length + payload`; one line
      on stderr: how many datagrams and bytes.
  wire.py spoof --player P --value V [--seconds S] [--stats FILE]
      Learns player P's participant, its Control writer and writerSN, and the coordinator's port
      from the plain traffic; then answers each Measurement the coordinator sends P, racing P,
      with a forged Control (u = [V]*n, z_hat = 0) made from P's last Control datagram. On exit,
      the JSON {"forged", "learned_writer", "guid_prefix", "measurements_seen",
      "encrypted_looking"} to FILE (and stderr). Against a DDS-Security run nothing decodes: it
      learns and forges nothing, and counts the datagrams with security submessages.
"""

import argparse
import ctypes
import json
import os
import re
import signal
import socket
import struct
import sys
import time

ETH_P_ALL, PACKET_OUTGOING, SO_ATTACH_FILTER, SO_RCVBUFFORCE = 0x0003, 4, 26, 33
PAD, INFO_TS, DATA, SEC_IDS = 0x01, 0x09, 0x15, range(0x30, 0x35)  # SEC_BODY .. SRTPS_POSTFIX
SEDP_PUBLICATIONS_WRITER = b"\x00\x00\x03\xc2"
PID_SENTINEL, PID_TOPIC_NAME, PID_ENDPOINT_GUID = 0x0001, 0x0005, 0x005A
MALFORMED = (ValueError, KeyError, IndexError, struct.error, UnicodeDecodeError)

CONTROL = [("run_id", "s"), ("player", "I"), ("step", "Q"), ("stage", "B"), ("u", "d[]"),
           ("z_hat", "d[]"), ("estimates", "d[]"), ("stamp", "d")]
MEASUREMENT = [("run_id", "s"), ("player", "I"), ("step", "Q"), ("stage", "B"), ("last", "?"),
               ("t", "d"), ("action", "d[]"), ("neighbours", "I[]"),
               ("neighbour_actions", "d[]"), ("stamp", "d")]


class Stop(BaseException):
    """Raised by the signal handlers (SIGTERM, SIGINT, the --seconds alarm) to end a loop."""


def stop_on_signals(seconds):
    """Make SIGTERM, SIGINT and, after `seconds` (if given), SIGALRM raise Stop once."""
    def handler(_signum, _frame):
        for s in (signal.SIGTERM, signal.SIGINT, signal.SIGALRM):
            signal.signal(s, signal.SIG_IGN)
        raise Stop
    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGALRM):
        signal.signal(s, handler)
    if seconds:
        signal.setitimer(signal.ITIMER_REAL, seconds)


def sniffer(outgoing):
    """A raw socket on `lo` that the kernel gives only IPv4/UDP frames of one packet type: the
    copy a loopback packet has when it is sent (PACKET_OUTGOING, the earliest) if `outgoing`,
    else the copy it has when it is received; each datagram is thus seen once."""
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    jumps = (0, 5) if outgoing else (5, 0)  # jt, jf of "pkttype == OUTGOING"
    prog = [(0x30, 0, 0, 0xFFFFF004),            # ldb [SKF_AD_PKTTYPE]
            (0x15, *jumps, PACKET_OUTGOING),  # jeq #4
            (0x28, 0, 0, 12), (0x15, 0, 3, 0x0800),  # ldh [12]; jeq #IPv4
            (0x30, 0, 0, 23), (0x15, 0, 1, 17),      # ldb [23]; jeq #UDP
            (0x06, 0, 0, 0x40000), (0x06, 0, 0, 0)]  # ret 256 KiB; ret 0
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *i) for i in prog))
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER,
                    struct.pack("HL", len(prog), ctypes.addressof(code)))
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 64 << 20)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 64 << 20)
    sock.bind(("lo", 0))
    return sock


def frames(sock, outgoing):
    """Yield (src_port, dst_ip, dst_port, udp_payload) of each IPv4/UDP frame the sniffer gets
    (the packet type is checked again: frames queued before the filter was attached)."""
    while True:
        frame, addr = sock.recvfrom(70000)
        if (addr[2] == PACKET_OUTGOING) != outgoing or len(frame) < 42:
            continue
        if frame[12:14] != b"\x08\x00" or frame[23] != 17:
            continue
        u = 14 + (frame[14] & 15) * 4
        sport, dport, ulen = struct.unpack_from("!HHH", frame, u)
        yield sport, socket.inet_ntoa(frame[30:34]), dport, frame[u + 8:u + ulen]


def submessages(buf):
    """Yield (id, flags, endianness, body_start, body_end) of each submessage of a datagram."""
    o = 20
    while o + 4 <= len(buf):
        sid, flags = buf[o], buf[o + 1]
        e = "<" if flags & 1 else ">"
        (length,) = struct.unpack_from(e + "H", buf, o + 2)
        end = len(buf) if length == 0 and sid not in (PAD, INFO_TS) else o + 4 + length
        if end > len(buf):
            raise ValueError("truncated submessage")
        yield sid, flags, e, o + 4, end
        o = end


def skip_parameters(buf, p, end, e):
    """The offset just after the ParameterList at p (after its PID_SENTINEL)."""
    while p + 4 <= end:
        pid, length = struct.unpack_from(e + "HH", buf, p)
        p += 4 + (0 if pid == PID_SENTINEL else length)
        if pid == PID_SENTINEL:
            return p
    raise ValueError("ParameterList without sentinel")


def sedp_publication(payload):
    """(topic name, writer GUID) of a SEDP publication announcement's ParameterList payload."""
    e = {b"\x00\x03": "<", b"\x00\x02": ">"}[payload[:2]]
    p, topic, guid = 4, None, None
    while p + 4 <= len(payload):
        pid, length = struct.unpack_from(e + "HH", payload, p)
        pid &= 0xBFFF  # without the must-understand bit
        if pid == PID_SENTINEL:
            break
        if pid == PID_TOPIC_NAME:
            (n,) = struct.unpack_from(e + "I", payload, p + 4)
            topic = payload[p + 8:p + 7 + n].decode()
        elif pid == PID_ENDPOINT_GUID:
            guid = payload[p + 4:p + 20]
        p += 4 + length
    return topic, guid


def cdr_decode(schema, payload):
    """A dict of the message of `schema` in a serialized payload (CDR, encapsulation header
    first); ValueError unless it is exactly that (up to 3 bytes of padding at the end)."""
    e = {b"\x00\x01": "<", b"\x00\x00": ">"}[payload[:2]]
    body, p, msg = memoryview(payload)[4:], 0, {}
    for name, t in schema:
        size = struct.calcsize(t[0])
        if t == "s" or t.endswith("[]"):
            p += -p % 4
            (n,) = struct.unpack_from(e + "I", body, p)
            p += 4
            if t == "s":
                if n < 1 or p + n > len(body) or body[p + n - 1] != 0:
                    raise ValueError("bad string")
                msg[name], p = bytes(body[p:p + n - 1]).decode(), p + n
                continue
            if n:
                p += -p % size
            if p + n * size > len(body):
                raise ValueError("bad sequence")
            msg[name], p = list(struct.unpack_from(f"{e}{n}{t[0]}", body, p)), p + n * size
        else:
            p += -p % size
            (msg[name],) = struct.unpack_from(e + t, body, p)
            p += size
    if len(body) - p > 3:
        raise ValueError("trailing bytes")
    return msg


def cdr_encode(schema, msg, encapsulation=b"\x00\x01\x00\x00", offsets=None):
    """The serialized payload of `msg` (a dict of the fields of `schema`), the inverse of
    cdr_decode, with the given encapsulation header (CDR_LE by default); fills `offsets` (if
    given) with where each field (a string's or sequence's count) starts in the payload."""
    e = {b"\x00\x01": "<", b"\x00\x00": ">"}[encapsulation[:2]]
    out = bytearray()
    for name, t in schema:
        v, size = msg[name], struct.calcsize(t[0])
        out += bytes(-len(out) % (4 if t == "s" or t.endswith("[]") else size))
        if offsets is not None:
            offsets[name] = 4 + len(out)
        if t == "s":
            v = v.encode() + b"\0"
            out += struct.pack(e + "I", len(v)) + v
        elif t.endswith("[]"):
            out += struct.pack(e + "I", len(v))
            if v:
                out += bytes(-len(out) % size) + struct.pack(f"{e}{len(v)}{t[0]}", *v)
        else:
            out += struct.pack(e + t, v)
    return bytes(encapsulation[:4]) + bytes(out)


def user_data(buf):
    """([(writer GUID, writerSN, (start, end) of the DATA submessage, payload start, the
    submessages before it)] of the DATA submessages with a payload of an RTPS datagram, up to the
    first malformed submessage; and the number of security submessages)."""
    items, secure, before = [], 0, []
    try:
        for sid, flags, e, s, end in submessages(buf):
            secure += sid in SEC_IDS
            if sid == DATA and flags & 0x04:  # extraFlags, octetsToInlineQos, ids, SN, QoS
                (to_qos,) = struct.unpack_from(e + "H", buf, s + 2)
                hi, lo = struct.unpack_from(e + "iI", buf, s + 12)
                p = skip_parameters(buf, s + 4 + to_qos, end, e) if flags & 0x02 else \
                    s + 4 + to_qos
                items.append((buf[8:20] + buf[s + 8:s + 12], (hi << 32) | lo, (s - 4, end), p,
                              list(before)))
            before.append((sid, s - 4, end))
    except (ValueError, struct.error):
        pass
    return items, secure


def plausible(msg):
    """Whether the lengths in a decoded Control or Measurement are consistent."""
    if "u" in msg:
        n = len(msg["u"])
        return n > 0 and len(msg["z_hat"]) == n and len(msg["estimates"]) % n == 0
    n = len(msg["action"])
    return n > 0 and len(msg["neighbour_actions"]) == len(msg["neighbours"]) * n


class Spoofer:
    """The attack on player P: what it learned, its counts, and the forged datagrams ready to go
    but for writerSN, step and stage (built off the critical path, from P's last Control)."""

    def __init__(self, player, value, send):
        self.player, self.value, self.send = player, value, send
        self.control_topic = f"rt/nash/player_{player}/control"
        self.measurement_topic = f"rt/nash/player_{player}/measured_action"
        self.topics, self.guids = {}, {}  # writer GUID -> topic (SEDP), kind -> writer GUID
        self.template = self.fast = None
        self.forms, self.last_sn, self.next_sn = {}, 0, 0
        self.estimates, self.players = [], player
        self.destinations, self.last_forged = set(), None
        self.forged = self.measurements_seen = self.encrypted_looking = 0

    def stats(self):
        """The stats the tests read."""
        control = self.guids.get("control")
        return {"forged": self.forged, "learned_writer": self.template is not None,
                "guid_prefix": control[:12].hex() if control else None,
                "measurements_seen": self.measurements_seen,
                "encrypted_looking": self.encrypted_looking}

    def classify(self, guid, payload):
        """'measurement' or 'control' (and the decoded message) for the coordinator's
        Measurement writer to P and P's Control writer, learning each at its first message."""
        topic = self.topics.get(guid)
        for kind, schema, topic_p in (("measurement", MEASUREMENT, self.measurement_topic),
                                      ("control", CONTROL, self.control_topic)):
            known = self.guids.get(kind)
            if guid != known and (known is not None or topic not in (None, topic_p)):
                continue
            try:
                msg = cdr_decode(schema, payload)
            except MALFORMED:
                continue
            if msg["player"] == self.player and plausible(msg):
                self.guids[kind] = guid
                return kind, msg
        return None, None

    def datagram(self, dst, buf):
        """Handle one RTPS datagram seen on `lo` (other than our own) sent to dst. Once the
        writers are learned, only theirs are looked at, P's Measurements first and fast."""
        if self.fast and self.template:
            prefix = buf[8:20]
            if prefix == self.guids["measurement"][:12]:
                if self.fast_measurement(buf) or self.guids["measurement"][12:] not in buf:
                    return
            elif prefix != self.guids["control"][:12] or self.guids["control"][12:] not in buf:
                return
        items, secure = user_data(buf)
        self.encrypted_looking += secure > 0
        for guid, sn, (ds, de), p, before in items:
            if guid[12:] == SEDP_PUBLICATIONS_WRITER:
                topic, writer = sedp_publication(buf[p:de])
                if topic and writer:
                    self.topics[writer] = topic
                    number = re.match(r"rt/nash/player_(\d+)/", topic)
                    self.players = max(self.players, int(number[1]) if number else 0)
            elif not guid[15] & 0xC0:  # a user-defined writer
                kind, msg = self.classify(guid, buf[p:de])
                if kind == "control":
                    self.learn(dst, buf, sn, ds, p, before, msg)
                elif kind == "measurement":
                    self.measurements_seen += 1
                    if self.fast is None:
                        offsets = {}
                        cdr_encode(MEASUREMENT, msg, buf[p:p + 4], offsets)
                        self.fast = (ds + 12, p, buf[p:p + offsets["player"]], offsets,
                                     "<" if buf[p + 1] else ">")
                    self.forge(msg["run_id"], msg["step"], msg["stage"], len(msg["action"]))

    def fast_measurement(self, buf):
        """Whether buf is a Measurement to P laid out as the first one was (same submessages,
        same run id); if so, forge the answer to it."""
        wid_at, p, head, offsets, e = self.fast
        if buf[wid_at:wid_at + 4] != self.guids["measurement"][12:] or \
                buf[p:p + len(head)] != head or \
                struct.unpack_from(e + "I", buf, p + offsets["player"])[0] != self.player:
            return False
        self.measurements_seen += 1
        (step,) = struct.unpack_from(e + "Q", buf, p + offsets["step"])
        (n,) = struct.unpack_from(e + "I", buf, p + offsets["action"])
        self.forge(None, step, buf[p + offsets["stage"]], n)
        return True

    def learn(self, dst, buf, sn, ds, p, before, control):
        """Take the victim's Control datagram as the template of forged ones: the same
        submessages (but other DATA), flags, readerId, writerId and inline QoS; and build the
        forged datagrams of the next rounds when they change: stage 0 (with P's last estimates)
        and the other stages."""
        self.last_sn = max(self.last_sn, sn)
        self.destinations.add(dst)
        keep = b"".join(buf[s:e] for sid, s, e in before if sid != DATA)
        flags = buf[ds + 1]
        template = (buf[:20] + keep, flags, "<" if flags & 1 else ">", buf[ds + 4:ds + 16],
                    buf[ds + 24:p], buf[p:p + 2] + b"\0\0", control["run_id"], len(control["u"]))
        layout = (len(template[0]),) + template[1:]  # all but the timestamp of an INFO_TS
        new_estimates = control["stage"] == 0 and control["estimates"] != self.estimates
        if new_estimates:
            self.estimates = control["estimates"]
        if self.template is None or layout != (len(self.template[0]),) + self.template[1:]:
            self.template = template
            self.forms = {first: self.form(first) for first in (True, False)}
        elif new_estimates:
            self.forms[True] = self.form(True)

    def form(self, first):
        """A forged datagram from the template, with u = [V]*n, z_hat = 0 and, at stage 0
        (`first`), P's last estimates; and where to write its writerSN, step and stage."""
        head, flags, e, ids, qos, encapsulation, run_id, n = self.template
        estimates = (self.estimates or [0.0] * (n * self.players)) if first else []
        offsets = {}
        payload = cdr_encode(CONTROL, {"run_id": run_id, "player": self.player, "step": 0,
                                       "stage": 0, "u": [self.value] * n, "z_hat": [0.0] * n,
                                       "estimates": estimates, "stamp": 0.0},
                             encapsulation, offsets)
        body = ids + bytes(8) + qos + payload
        at = len(head) + 4 + len(body) - len(payload)  # where the payload starts
        return (head + struct.pack(e + "BBH", DATA, flags, len(body)) + body, len(head) + 16,
                at + offsets["step"], at + offsets["stage"], e,
                "<" if encapsulation[1] else ">", run_id, n)

    def forge(self, run_id, step, stage, n):
        """Answer the Measurement of round (step, stage) in player P's name, at once, with the
        next writerSN (unless it was answered already, or is of another run, or another n)."""
        if not self.forms or (step, stage) == self.last_forged:
            return
        form, sn_at, step_at, stage_at, e, ce, form_run_id, form_n = self.forms[stage == 0]
        if n != form_n or run_id not in (None, form_run_id):
            return
        self.last_forged = (step, stage)
        self.next_sn = max(self.next_sn, self.last_sn) + 1
        dgram = bytearray(form)
        struct.pack_into(e + "iI", dgram, sn_at, self.next_sn >> 32, self.next_sn & 0xFFFFFFFF)
        struct.pack_into(ce + "Q", dgram, step_at, step)
        dgram[stage_at] = stage
        for dst in self.destinations:
            try:
                self.send(dgram, dst)
                self.forged += 1
            except OSError:
                pass


def capture(args):
    """The capture subcommand."""
    count = total = 0
    with open(args.out_file + ".part", "wb") as f:
        try:
            stop_on_signals(args.seconds)
            sock = sniffer(outgoing=False)
            for _sport, _dip, _dport, payload in frames(sock, outgoing=False):
                f.write(struct.pack("<I", len(payload)) + payload)
                count, total = count + 1, total + len(payload)
        except Stop:
            pass
    os.replace(args.out_file + ".part", args.out_file)
    print(f"wire.py capture: {count} datagrams, {total} bytes", file=sys.stderr)


def write_stats(path, stats):
    """Write the stats as JSON to path (if any), through path.part."""
    if path:
        with open(path + ".part", "w") as f:
            json.dump(stats, f)
        os.replace(path + ".part", path)


def spoof(args):
    """The spoof subcommand (the stats are also written every second: a SIGKILL leaves them)."""
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.bind(("127.0.0.1", 0))
    own_port = out.getsockname()[1]
    spoofer, due = Spoofer(args.player, args.value, out.sendto), 0.0
    try:
        stop_on_signals(args.seconds)
        sock = sniffer(outgoing=True)
        write_stats(args.stats, spoofer.stats())
        for sport, dip, dport, payload in frames(sock, outgoing=True):
            if sport == own_port or payload[:4] != b"RTPS":
                continue
            try:
                spoofer.datagram((dip, dport), payload)
            except Exception:  # malformed, or not what it looked like: never crash on it
                pass
            if time.monotonic() > due:
                write_stats(args.stats, spoofer.stats())
                due = time.monotonic() + 1.0
    except Stop:
        pass
    write_stats(args.stats, spoofer.stats())
    print(f"wire.py spoof: {json.dumps(spoofer.stats())}", file=sys.stderr)


def main():
    """Parse the command line and run a subcommand."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    c = sub.add_parser("capture", help="record every UDP payload on lo")
    c.add_argument("out_file")
    c.add_argument("--seconds", type=float)
    s = sub.add_parser("spoof", help="forge player P's Controls")
    s.add_argument("--player", type=int, required=True)
    s.add_argument("--value", type=float, required=True)
    s.add_argument("--seconds", type=float)
    s.add_argument("--stats")
    args = ap.parse_args()
    {"capture": capture, "spoof": spoof}[args.command](args)


if __name__ == "__main__":
    main()
