#!/usr/bin/env python3
"""A stand-in for OptiTrack Motive's NatNet server, for peers/gateway/tests/natnet_mocap.rs.

It binds a command socket on loopback, prints {"command_port": PORT} on stdout, answers a
client's NAT_CONNECT with a NAT_SERVERINFO for the requested NatNet version, then streams
NAT_FRAMEOFDATA frames, unicast to the client that connected, or to a multicast group.
The frames carry marker sets, unlabeled markers, three rigid bodies (1 on a known circle,
untracked on every seventh frame; 2 on a line; 3 never tracked), a skeleton, an asset
(4.1+), labeled markers, a force plate and a device, so that a decoder must walk every
section to reach the suffix. Between frames it sends datagrams that are not valid frames
("garbage") and one text message that is valid but no frame.

Each frame is decoded, before it is sent, by the third-party `natnet` package (pinned in
requirements.txt: a port of OptiTrack's own Python client), and the server stops with an
error if that decoder reads anything other than what was meant. The package does not read
the precision timestamp that NatNet 4.0 added before the frame's parameters, so for 4.x
it reads the parameters from that timestamp's first bytes; that one field is checked to
be exactly this misreading, everything else to be equal.

Every datagram sent is logged as a JSON line to --log, frames with the package's decoded
rigid bodies and the datagram's hex; the last line is {"summary": ...}.
"""
import argparse
import json
import math
import random
import select
import socket
import struct
import sys
import time

from natnet import DataFrame, PacketBuffer, ServerInfo, Version

NAT_CONNECT, NAT_SERVERINFO, NAT_FRAMEOFDATA, NAT_MESSAGESTRING, NAT_KEEPALIVE = 0, 1, 7, 8, 10
CLOCK_HZ = 10_000_000
# Frames after which a bad datagram follows.
GARBAGE_AFTER = {5: "short", 11: "cut", 17: "cut-consistent", 23: "count", 29: "sizes", 35: "random"}
IGNORED_AFTER = 40


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def at_least(v, major, minor):
    return (v[0], v[1]) >= (major, minor)


class Writer:
    def __init__(self, v):
        self.v = v
        self.out = bytearray()

    def pack(self, fmt, *values):
        self.out += struct.pack("<" + fmt, *values)

    def section(self, count, fill):
        """A count, its byte size from 4.1, then the entries `fill` writes."""
        self.pack("I", count)
        size_at = len(self.out)
        if at_least(self.v, 4, 1):
            self.pack("I", 0)
        start = len(self.out)
        fill()
        if at_least(self.v, 4, 1):
            struct.pack_into("<I", self.out, size_at, len(self.out) - start)

    def rigid_body(self, body):
        self.pack("I3f4f", body["id"], *body["pos"], *body["rot"])
        if not at_least(self.v, 3, 0):
            markers = body["markers"]
            self.pack("I", len(markers))
            for m in markers:
                self.pack("3f", *m)
            for i in range(len(markers)):
                self.pack("I", i + 1)
            for _ in markers:
                self.pack("f", 0.014)
        self.pack("f", body["error"])
        if at_least(self.v, 2, 6):
            self.pack("H", 1 if body["tracked"] else 0)


def quat_about(axis, angle):
    s = math.sin(angle / 2)
    return [axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2)]


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]


def scene(i, rate):
    """What frame `i` means: every value already rounded to float32."""
    t = i / rate
    a = 0.8 * t
    # Body 1 circles 1.5 m above Motive's floor (y up), yawing about y, slightly tilted.
    rot1 = quat_mul(quat_about((0, 1, 0), a), quat_about((1, 0, 0), 0.1))
    bodies = [
        {"id": 1, "pos": [1.2 * math.cos(a), 1.5, 1.2 * math.sin(a)], "rot": rot1,
         "error": 0.0004 + 0.00001 * (i % 5), "tracked": i % 7 != 3},
        {"id": 2, "pos": [-2.0 + 0.01 * i, 0.8, 0.5], "rot": quat_about((0, 1, 0), -0.3),
         "error": 0.0007, "tracked": True},
        {"id": 3, "pos": [0.0, 0.0, 0.0], "rot": [0.0, 0.0, 0.0, 1.0], "error": 0.0,
         "tracked": False},
    ]
    for b in bodies:
        b["pos"] = [f32(x) for x in b["pos"]]
        b["rot"] = [f32(x) for x in b["rot"]]
        b["error"] = f32(b["error"])
        b["markers"] = [[f32(p + 0.03 * k) for p in b["pos"]] for k in range(3)]
    bones = [
        {"id": (5 << 16) | k, "pos": [f32(0.1 * k), f32(1.0), f32(0.2)], "rot": [0.0, 0.0, 0.0, 1.0],
         "error": f32(0.001), "tracked": True, "markers": []}
        for k in range(1, 4)
    ]
    return {
        "frame_number": 1000 + i,
        "marker_sets": [
            ("drone1", [[f32(0.01 * k + x) for x in bodies[0]["pos"]] for k in range(4)]),
            ("all", [[f32(0.5 * k), f32(0.1), f32(-0.2 * k)] for k in range(6)]),
        ],
        "unlabeled": [[f32(3.0), f32(0.2), f32(0.1 * i)], [f32(-3.0), f32(0.0), f32(1.0)]],
        "bodies": bodies,
        "skeleton": {"id": 5, "bones": bones},
        "asset": {
            "id": 9,
            "bodies": [(91, [f32(0.0), f32(1.0), f32(2.0)], [0.0, 0.0, 0.0, 1.0], f32(0.002), 1)],
            "markers": [(911, [f32(0.1), f32(1.1), f32(2.1)], f32(0.015), 4, f32(0.0003)),
                        (912, [f32(0.2), f32(1.2), f32(2.2)], f32(0.015), 4, f32(0.0004))],
        },
        "labeled": [((1 << 16) | k, [f32(0.2 * k), f32(1.5), f32(0.3)], f32(0.014), 0x04, f32(0.0002 * k))
                    for k in range(1, 4)],
        "plates": [(1, [[f32(1.0), f32(2.0)], [f32(9.81)]])],
        "devices": [(2, [[f32(0.5)]])],
        "timecode": 0x10203040 + i,
        "timecode_sub": i % 3,
        "timestamp": 100.0 + t,
        "stamps": (5_000_000_000 + i * CLOCK_HZ // int(rate),
                   5_000_000_000 + i * CLOCK_HZ // int(rate) + 30_000,
                   5_000_000_000 + i * CLOCK_HZ // int(rate) + 42_000),
        "precision": (1_797_465_600 + i // int(rate), (i % int(rate)) * 1000),
        "params": 0x02 if i == 0 else 0x00,
    }


def frame_payload(v, s):
    w = Writer(v)
    w.pack("I", s["frame_number"])

    def marker_sets():
        for name, markers in s["marker_sets"]:
            w.out += name.encode() + b"\0"
            w.pack("I", len(markers))
            for m in markers:
                w.pack("3f", *m)

    w.section(len(s["marker_sets"]), marker_sets)
    w.section(len(s["unlabeled"]), lambda: [w.pack("3f", *m) for m in s["unlabeled"]])
    w.section(len(s["bodies"]), lambda: [w.rigid_body(b) for b in s["bodies"]])
    if at_least(v, 2, 1):
        def skeletons():
            w.pack("II", s["skeleton"]["id"], len(s["skeleton"]["bones"]))
            for b in s["skeleton"]["bones"]:
                w.rigid_body(b)
        w.section(1, skeletons)
    if at_least(v, 4, 1):
        def assets():
            a = s["asset"]
            w.pack("II", a["id"], len(a["bodies"]))
            for (i, p, q, e, param) in a["bodies"]:
                w.pack("I3f4ffH", i, *p, *q, e, param)
            w.pack("I", len(a["markers"]))
            for (i, p, size, param, residual) in a["markers"]:
                w.pack("I3ffHf", i, *p, size, param, residual)
        w.section(1, assets)
    if at_least(v, 2, 3):
        def labeled():
            for (i, p, size, param, residual) in s["labeled"]:
                w.pack("I3ff", i, *p, size)
                if at_least(v, 2, 6):
                    w.pack("H", param)
                if at_least(v, 3, 0):
                    w.pack("f", residual)
        w.section(len(s["labeled"]), labeled)

    def channels(items):
        for (i, chans) in items:
            w.pack("II", i, len(chans))
            for c in chans:
                w.pack("I", len(c))
                for x in c:
                    w.pack("f", x)

    if at_least(v, 2, 9):
        w.section(len(s["plates"]), lambda: channels(s["plates"]))
    if at_least(v, 2, 11):
        w.section(len(s["devices"]), lambda: channels(s["devices"]))
    w.pack("II", s["timecode"], s["timecode_sub"])
    w.pack("d" if at_least(v, 2, 7) else "f", s["timestamp"])
    if at_least(v, 3, 0):
        w.pack("QQQ", *s["stamps"])
    if at_least(v, 4, 0):
        w.pack("II", *s["precision"])
    w.pack("H", s["params"])
    w.pack("I", 0)  # end-of-data tag
    return bytes(w.out)


def datagram(message_id, payload):
    return struct.pack("<HH", message_id, len(payload)) + payload


def fail(what, got, meant):
    sys.stderr.write(f"natnet package disagrees on {what}: decoded {got!r}, meant {meant!r}\n")
    sys.exit(3)


def check(what, got, meant):
    if got != meant:
        fail(what, got, meant)


def check_body(what, got, meant, v):
    check(what + " id", got.id_num, meant["id"])
    check(what + " pos", list(got.pos), meant["pos"])
    check(what + " rot", list(got.rot), meant["rot"])
    check(what + " error", got.marker_error, meant["error"])
    check(what + " tracking", got.tracking_valid, meant["tracked"] if at_least(v, 2, 6) else None)
    if not at_least(v, 3, 0):
        check(what + " markers", [list(m.pos) for m in got.markers], meant["markers"])


def verify(data, v, s):
    """Decodes `data` as the package's client does, and checks it against `s`."""
    buf = PacketBuffer(data)
    check("message id", buf.read_uint16(), NAT_FRAMEOFDATA)
    check("payload size", buf.read_uint16(), len(data) - 4)
    f = DataFrame.read_from_buffer(buf, Version(*v))
    check("frame number", f.prefix.frame_number, s["frame_number"])
    check("marker sets", [(m.model_name, [list(p) for p in m.marker_pos_list]) for m in f.marker_sets],
          [(n, ms) for n, ms in s["marker_sets"]])
    check("unlabeled markers", [list(p) for p in f.unlabeled_marker_pos], s["unlabeled"])
    check("rigid body count", len(f.rigid_bodies), len(s["bodies"]))
    for got, meant in zip(f.rigid_bodies, s["bodies"]):
        check_body("rigid body", got, meant, v)
    if at_least(v, 2, 1):
        check("skeleton count", len(f.skeletons), 1)
        check("skeleton id", f.skeletons[0].id_num, s["skeleton"]["id"])
        check("bone count", len(f.skeletons[0].rigid_bodies), len(s["skeleton"]["bones"]))
        for got, meant in zip(f.skeletons[0].rigid_bodies, s["skeleton"]["bones"]):
            check_body("bone", got, meant, v)
    if at_least(v, 4, 1):
        a = f.assets[0]
        check("asset", (a.asset_id, [(b.id_num, list(b.pos), list(b.rot), b.mean_error, b.param) for b in a.rigid_bodies],
                        [(m.marker_id, list(m.pos), m.marker_size, m.marker_params, m.residual) for m in a.markers]),
              (s["asset"]["id"], [(i, p, q, e, pa) for (i, p, q, e, pa) in s["asset"]["bodies"]],
               [(i, p, size, pa, r) for (i, p, size, pa, r) in s["asset"]["markers"]]))
    if at_least(v, 2, 3):
        check("labeled markers", [(m.id_num, list(m.pos), m.size, m.param, m.residual) for m in f.labeled_markers],
              [(i, p, size, pa if at_least(v, 2, 6) else None, r if at_least(v, 3, 0) else None)
               for (i, p, size, pa, r) in s["labeled"]])
    if at_least(v, 2, 9):
        check("force plates", [(p.id_num, [list(c) for c in p.channel_arrays]) for p in f.force_plates], s["plates"])
    if at_least(v, 2, 11):
        check("devices", [(d.id_num, [list(c) for c in d.channel_arrays]) for d in f.devices], s["devices"])
    x = f.suffix
    check("timecode", (x.timecode, x.timecode_sub), (s["timecode"], s["timecode_sub"]))
    ts = s["timestamp"] if at_least(v, 2, 7) else f32(s["timestamp"])
    check("timestamp", x.timestamp, ts)
    if at_least(v, 3, 0):
        check("stamps", (x.stamp_camera_mid_exposure, x.stamp_data_received, x.stamp_transmit), s["stamps"])
    if at_least(v, 4, 0):
        # The package's known gap: no precision timestamp, so its parameters are that
        # timestamp's low two bytes, and the rest of it, the parameters and the tag are
        # left unread (6 + 2 + 4 bytes).
        check("params (read from the precision timestamp)", x.param, s["precision"][0] & 0xFFFF)
        check("bytes left unread", len(data) - buf.pointer, 12)
    else:
        check("params", x.param, s["params"])
        check("bytes left unread (end-of-data tag)", len(data) - buf.pointer, 4)
    return f


def server_info_payload(v, multicast, group, data_port):
    name = b"Motive".ljust(256, b"\0")
    return (name + bytes([3, 1, 0, 0]) + bytes([v[0], v[1], 0, 0])
            + struct.pack("<QH?", CLOCK_HZ, data_port, multicast) + socket.inet_aton(group))


def garbage(kind, v, good):
    """A datagram that is not a valid frame of `v`, made from the valid one `good`."""
    payload = bytearray(good[4:])
    if kind == "short":
        return b"\x07\x00\x01"
    if kind == "cut":  # the header still counts the whole payload
        return good[: len(good) // 2]
    if kind == "cut-consistent":
        return datagram(NAT_FRAMEOFDATA, bytes(payload[: len(payload) // 2]))
    if kind == "count":
        struct.pack_into("<I", payload, 4, 0xFFFFFFFF)
        return datagram(NAT_FRAMEOFDATA, bytes(payload))
    if kind == "sizes":
        if at_least(v, 4, 1):  # the marker sets' byte size, one too many
            size = struct.unpack_from("<I", payload, 8)[0]
            struct.pack_into("<I", payload, 8, size + 1)
            return datagram(NAT_FRAMEOFDATA, bytes(payload))
        return datagram(NAT_FRAMEOFDATA, bytes(payload) + b"\x00\x00\x00")
    if kind == "random":
        rng = random.Random(7)
        return datagram(NAT_FRAMEOFDATA, bytes(rng.randrange(256) for _ in range(300)))
    raise ValueError(kind)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--natnet", required=True, help="the NatNet version to stream, e.g. 4.1")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--log", required=True)
    ap.add_argument("--multicast", help="GROUP:PORT to stream to instead of the client")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for NAT_CONNECT")
    args = ap.parse_args()
    v = tuple(int(x) for x in args.natnet.split("."))[:2]
    log = open(args.log, "w")

    def record(entry):
        log.write(json.dumps(entry) + "\n")
        log.flush()

    command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    command.bind(("127.0.0.1", 0))
    print(json.dumps({"command_port": command.getsockname()[1]}), flush=True)

    group, data_port = "239.255.42.99", 1511
    if args.multicast:
        group, port = args.multicast.rsplit(":", 1)
        data_port = int(port)
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
    info_payload = server_info_payload(v, bool(args.multicast), group, data_port)
    info = ServerInfo.read_from_buffer(PacketBuffer(info_payload), None)
    check("server info", (info.application_name, info.nat_net_protocol_version.components),
          ("Motive", (v[0], v[1], 0, 0)))

    keepalives = connects = 0
    client = None

    def serve(wait):
        """Answers requests for up to `wait` seconds."""
        nonlocal client, keepalives, connects
        deadline = time.monotonic() + wait
        while True:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([command], [], [], max(left, 0))
            if not ready:
                return
            data, addr = command.recvfrom(65536)
            message_id = struct.unpack_from("<H", data)[0] if len(data) >= 2 else None
            if message_id == NAT_CONNECT:
                connects += 1
                client = addr
                command.sendto(datagram(NAT_SERVERINFO, info_payload), addr)
                record({"event": "connect", "payload": data[4:].hex()})
            elif message_id == NAT_KEEPALIVE:
                keepalives += 1

    start = time.monotonic()
    while client is None:
        if time.monotonic() - start > args.timeout:
            sys.stderr.write("no NAT_CONNECT\n")
            sys.exit(2)
        serve(0.05)
    target = (group, data_port) if args.multicast else client
    sender = out if args.multicast else command

    sent_frames = sent_garbage = 0
    for i in range(args.frames):
        s = scene(i, args.rate)
        data = datagram(NAT_FRAMEOFDATA, frame_payload(v, s))
        f = verify(data, v, s)
        sender.sendto(data, target)
        sent_frames += 1
        record({
            "event": "frame",
            "frame_number": f.prefix.frame_number,
            "timestamp": f.suffix.timestamp,
            "rigid_bodies": [
                {"id": b.id_num, "pos": list(b.pos), "rot": list(b.rot), "error": b.marker_error,
                 "tracking_valid": b.tracking_valid}
                for b in f.rigid_bodies
            ],
            "hex": data.hex(),
        })
        if i in GARBAGE_AFTER:
            bad = garbage(GARBAGE_AFTER[i], v, data)
            sender.sendto(bad, target)
            sent_garbage += 1
            record({"event": "garbage", "kind": GARBAGE_AFTER[i], "hex": bad.hex()})
        if i == IGNORED_AFTER:
            sender.sendto(datagram(NAT_MESSAGESTRING, b"Hello\0"), target)
            record({"event": "ignored", "kind": "message-string"})
        serve(1.0 / args.rate)
    # Time for the client's last keep-alives.
    serve(0.3)
    record({"summary": {"frames": sent_frames, "garbage": sent_garbage, "connects": connects,
                        "keepalives": keepalives}})


if __name__ == "__main__":
    main()
