#!/usr/bin/env python3
"""A Parrot Bebop 2 stand-in for peers/gateway/tests/bebop_vehicle.rs, checked against
pyparrot (pinned in requirements.txt), an independent implementation of the controller
side of ARSDK3.

It plays the drone's side: the TCP discovery handshake (JSON request, JSON answer ending
in NUL with status 0 and our c2d port), then UDP: pings, acknowledgements of the
gateway's acknowledged frames, its own acknowledged and unacknowledged state frames,
flying-state changes after TakeOff and Landing, a motor cut on Emergency, and a simple
kinematic response to PCMD (tilt to acceleration, gaz to climb rate, yaw to yaw rate)
so that the gateway can close its loop on the pose this stand-in prints.

Every frame received is checked byte for byte against what pyparrot's own encoder
(`pyparrot.Bebop` and its `WifiConnection`, their socket replaced by a capture) builds
for the same command, except the sequence numbers and PCMD's timestamp. Every state
frame sent is first decoded by pyparrot's `DroneSensorParser` and checked to read back
as the intended values.

Faults on purpose: the first TakeOff frame is not acknowledged (the gateway must send
it again, same sequence number); a garbage datagram every 0.5 s; with --silence-after,
the drone goes silent (sends nothing, drops what it gets) that many seconds after it
first flies, until the gateway makes a new handshake.

stdout: one line {"port": N} (the discovery port), then {"pose": ...} lines at 50 Hz
(ENU position, FLU attitude quaternion, monotonic time). --log: JSON lines, one per
frame received and per handshake, and a last line {"summary": ...}.
"""
import argparse
import contextlib
import json
import math
import os
import socket
import struct
import sys
import threading
import time
import types

# pyparrot's wifiConnection imports zeroconf for mDNS discovery, which this stand-in
# never uses (it is given its address): a stub keeps zeroconf out of the test's venv.
sys.modules.setdefault("zeroconf", types.SimpleNamespace(ServiceBrowser=None, Zeroconf=None))

OUT = sys.stdout
# pyparrot prints a line per command it sends: keep stdout for the pose lines, and the
# test's output readable.
sys.stdout = open(os.devnull, "w")

from pyparrot.Bebop import Bebop  # noqa: E402
from pyparrot.commandsandsensors.DroneSensorParser import DroneSensorParser  # noqa: E402

G = 9.81
ACK, DATA, LOW_LATENCY, DATA_WITH_ACK = 1, 2, 3, 4
FLYING_STATES = ["landed", "takingoff", "hovering", "flying", "landing", "emergency",
                 "usertakeoff", "motor_ramping", "emergency_landing"]


class PyparrotEncoder:
    """pyparrot's encoder, its socket replaced by a capture of the bytes it sends."""

    def __init__(self):
        self.bebop = Bebop(drone_type="Bebop2")
        self.conn = self.bebop.drone_connection
        self.captured = []
        self.conn.safe_send = self.captured.append
        self.conn.smart_sleep = lambda _t: None
        self.parser = self.bebop.command_parser

    def _take(self, send):
        self.captured.clear()
        send()
        assert len(self.captured) == 1, self.captured
        return self.captured[0]

    def expected(self, name, args):
        c, b = self.conn, self.bebop
        p = self.parser
        if name == "TakeOff":
            return self._take(b.takeoff)
        if name == "Landing":
            return self._take(b.land)
        if name == "AllStates":
            return self._take(b.ask_for_state_update)
        if name == "AllSettings":
            t = p.get_command_tuple("common", "Settings", "AllSettings")
            return self._take(lambda: c.send_noparam_command_packet_ack(t))
        if name == "Emergency":
            t = p.get_command_tuple("ardrone3", "Piloting", "Emergency")
            return self._take(lambda: c.send_noparam_high_priority_command_packet(t))
        if name in ("MaxTilt", "MaxVerticalSpeed", "MaxRotationSpeed"):
            klass = "PilotingSettings" if name == "MaxTilt" else "SpeedSettings"
            t = p.get_command_tuple("ardrone3", klass, name)
            # What Bebop.set_max_tilt / set_max_vertical_speed / set_max_rotation_speed
            # send (they then wait for the drone's answer, which is not needed here).
            return self._take(lambda: c.send_param_command_packet(
                t, param_tuple=[args["value"]], param_type_tuple=["float"]))
        if name == "PCMD":
            t = p.get_command_tuple("ardrone3", "Piloting", "PCMD")
            if args["flag"] == 1:
                # Bebop.fly_direct's encoder (flag 1, timestamp 0).
                return self._take(lambda: c.send_single_pcmd_command(
                    t, args["roll"], args["pitch"], args["yaw"], args["gaz"]))
            return self._take(lambda: c.send_param_command_packet(
                t, param_tuple=[args["flag"], args["roll"], args["pitch"], args["yaw"],
                                args["gaz"], 0],
                param_type_tuple=["u8", "i8", "i8", "i8", "i8", "u32"], ack=False))
        return None

    def ack(self, buffer_id, seq):
        return self._take(lambda: self.conn.ack_packet(buffer_id, seq))

    def pong(self, payload):
        return self._take(lambda: self.conn._send_pong(payload))


def same_but_sequence(ours, expected, ignore_tail=0):
    """Equal except the sequence number (byte 2) and `ignore_tail` trailing bytes."""
    if expected is None or len(ours) != len(expected):
        return False
    end = len(ours) - ignore_tail
    return ours[:2] == expected[:2] and ours[3:end] == expected[3:end]


COMMANDS = {
    (1, 0, 0): "FlatTrim", (1, 0, 1): "TakeOff", (1, 0, 2): "PCMD", (1, 0, 3): "Landing",
    (1, 0, 4): "Emergency", (1, 2, 1): "MaxTilt", (1, 11, 0): "MaxVerticalSpeed",
    (1, 11, 1): "MaxRotationSpeed", (0, 2, 0): "AllSettings", (0, 4, 0): "AllStates",
    (0, 4, 1): "CurrentDate", (0, 4, 2): "CurrentTime",
}


def decode_command(payload):
    project, klass, cmd = struct.unpack_from("<BBH", payload)
    name = COMMANDS.get((project, klass, cmd), "unknown")
    body = payload[4:]
    args = {}
    if name == "PCMD":
        flag, roll, pitch, yaw, gaz, ts = struct.unpack("<BbbbbI", body)
        args = dict(flag=flag, roll=roll, pitch=pitch, yaw=yaw, gaz=gaz, timestamp=ts)
    elif name in ("MaxTilt", "MaxVerticalSpeed", "MaxRotationSpeed"):
        (args["value"],) = struct.unpack("<f", body)
    elif name in ("CurrentDate", "CurrentTime"):
        args["text"] = body.rstrip(b"\0").decode()
        args["nul_terminated"] = body.endswith(b"\0") and body.count(b"\0") == 1
    return name, args


class Drone:
    def __init__(self, args):
        self.args = args
        self.lock = threading.Lock()
        self.encoder = PyparrotEncoder()
        self.sensors = DroneSensorParser("Bebop2")
        self.log_file = open(args.log, "w")
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.udp.settimeout(0.05)
        self.tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.tcp.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.tcp.bind(("127.0.0.1", 0))
        self.tcp.listen(4)
        self.tcp.settimeout(0.2)
        self.d2c = None
        self.seq = {}
        self.handshakes = 0
        self.silent = False
        self.silence_done = False
        # Flight.
        x, y = (float(v) for v in args.start.split(","))
        self.pos = [x, y, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.yaw = math.radians(args.yaw_deg)
        self.state = "landed"
        self.first_flying_at = None
        self.pcmd = None
        self.pcmd_at = 0.0
        self.max_tilt, self.max_vz, self.max_yaw_rate = 20.0, 1.0, 100.0
        # Our acknowledged frames waiting for the gateway's ACK: seq -> (bytes, sent_at).
        self.unacked = {}
        self.takeoff_dropped = False
        self.last_in_seq = {}
        self.last_rx_seq = {}
        # Sequence numbers of our acknowledged frames (this connection).
        self.sent_acked = set()
        self.ping_payloads = {}
        self.summary = dict(pings=0, pongs_ok=0, pongs_bad=0, acks_ok=0, acks_bad=0,
                            state_frames=0, sensor_parser_mismatches=[], garbage_sent=0,
                            retransmissions_seen=0, pyparrot_mismatches=0,
                            d2c_source_mismatches=0, frames_in=0)

    def log(self, entry):
        entry["wall"] = time.time()
        self.log_file.write(json.dumps(entry) + "\n")
        self.log_file.flush()

    def next_seq(self, buffer_id):
        self.seq[buffer_id] = (self.seq.get(buffer_id, 0) + 1) % 256
        return self.seq[buffer_id]

    def send(self, data_type, buffer_id, payload, seq=None):
        if self.d2c is None or self.silent:
            return None
        seq = self.next_seq(buffer_id) if seq is None else seq
        if data_type == DATA_WITH_ACK:
            self.sent_acked.add(seq)
        frame = struct.pack("<BBBI", data_type, buffer_id, seq, 7 + len(payload)) + payload
        self.udp.sendto(frame, self.d2c)
        return seq

    # --- states, checked against pyparrot's sensor parser ---------------------------

    def state_payload(self, fmt, ids, values, sensor_names, enum_names=None):
        payload = struct.pack("<BBH" + fmt, *ids, *values)
        decoded = self.sensors.extract_sensor_values(payload) or []
        read = {d[0]: d[1] for d in decoded}
        for name, value in zip(sensor_names, values):
            want = value
            if fmt == "fff":
                want = struct.unpack("<f", struct.pack("<f", value))[0]
            got = read.get(name)
            if enum_names is not None:
                cache = self.sensors.sensor_tuple_cache.get((name, "enum"), [])
                got = cache[got] if isinstance(got, int) and got < len(cache) else got
                want = enum_names
            if got != want:
                self.summary["sensor_parser_mismatches"].append([name, want, got])
        self.summary["state_frames"] += 1
        return payload

    def send_flying_state(self):
        index = FLYING_STATES.index(self.state)
        # ARSDK enums are 4 bytes; pyparrot reads the first (little-endian) byte.
        payload = self.state_payload("I", (1, 4, 1), (index,), ["FlyingStateChanged_state"],
                                     enum_names=self.state)
        seq = self.send(DATA_WITH_ACK, 127, payload)
        if seq is not None:
            frame = struct.pack("<BBBI", DATA_WITH_ACK, 127, seq, 7 + len(payload)) + payload
            self.unacked[seq] = (frame, time.monotonic())

    def send_telemetry(self):
        roll = pitch = 0.0
        if self.pcmd and self.pcmd["flag"]:
            roll = math.radians(self.pcmd["roll"] * self.max_tilt / 100)
            pitch = -math.radians(self.pcmd["pitch"] * self.max_tilt / 100)
        yaw_ned = math.pi / 2 - self.yaw
        self.send(DATA, 126, self.state_payload(
            "fff", (1, 4, 6), (roll, pitch, yaw_ned),
            ["AttitudeChanged_roll", "AttitudeChanged_pitch", "AttitudeChanged_yaw"]))
        vn, ve, vd = self.vel[1], self.vel[0], -self.vel[2]
        self.send(DATA, 126, self.state_payload(
            "fff", (1, 4, 5), (vn, ve, vd),
            ["SpeedChanged_speedX", "SpeedChanged_speedY", "SpeedChanged_speedZ"]))
        self.send(DATA, 126, self.state_payload(
            "d", (1, 4, 8), (self.pos[2],), ["AltitudeChanged_altitude"]))
        self.send(DATA, 126, self.state_payload(
            "B", (0, 5, 1), (87,), ["BatteryStateChanged_battery_percent"]))
        # A command the gateway does not read (ardrone3 GPSSettingsState
        # HomeChanged): to be skipped and counted, not an error.
        self.send(DATA, 126, struct.pack("<BBHddd", 1, 24, 0, 48.8, 2.3, 0.0))

    def set_state(self, state):
        if state != self.state:
            self.state = state
            self.log({"flying_state": state})
            self.send_flying_state()

    # --- what the gateway sends ------------------------------------------------------

    def handle_frame(self, frame, source):
        data_type, buffer_id, seq, size = struct.unpack_from("<BBBI", frame)
        payload = frame[7:size]
        self.summary["frames_in"] += 1
        if source[1] != self.d2c[1]:
            self.summary["d2c_source_mismatches"] += 1
        if data_type == ACK:
            # The gateway's ACK of one of our frames on 128 + 127.
            ok = buffer_id == 255 and len(payload) == 1 and payload[0] in self.sent_acked
            if ok:
                # Byte for byte what pyparrot acknowledges with, but the sequence.
                ok = same_but_sequence(frame, self.encoder.ack(127, payload[0]))
                self.unacked.pop(payload[0], None)
            self.summary["acks_ok" if ok else "acks_bad"] += 1
            return
        if buffer_id == 1:
            # A pong carries the payload of one of our pings.
            ping = next((k for k, v in self.ping_payloads.items() if v == payload), None)
            ok = ping is not None and same_but_sequence(frame, self.encoder.pong(payload))
            self.ping_payloads.pop(ping, None)
            self.summary["pongs_ok" if ok else "pongs_bad"] += 1
            return
        if buffer_id not in (10, 11, 12):
            self.log({"unexpected_buffer": buffer_id})
            return
        name, args = decode_command(payload)
        expected = self.encoder.expected(name, args)
        ignore = 4 if name == "PCMD" else 0
        match = same_but_sequence(frame, expected, ignore) if expected is not None else None
        if match is False:
            self.summary["pyparrot_mismatches"] += 1
        entry = {"cmd": name, "buffer": buffer_id, "type": data_type, "seq": seq,
                 "pyparrot": match, **args}
        if data_type == DATA_WITH_ACK:
            # Sent again (its ACK was late or lost); already acted on.
            entry["retransmission"] = self.last_rx_seq.get(buffer_id) == seq
            self.last_rx_seq[buffer_id] = seq
            duplicate = self.last_in_seq.get(buffer_id) == seq
            entry["duplicate"] = duplicate
            if entry["retransmission"]:
                self.summary["retransmissions_seen"] += 1
            if name == "TakeOff" and not self.takeoff_dropped:
                # Lost on purpose: no ACK, no take-off.
                self.takeoff_dropped = True
                entry["dropped"] = True
                self.log(entry)
                return
            self.send(ACK, 128 + buffer_id, bytes([seq]))
            self.last_in_seq[buffer_id] = seq
            if duplicate:
                self.log(entry)
                return
        self.log(entry)
        self.act(name, args)

    def act(self, name, args):
        now = time.monotonic()
        if name == "TakeOff" and self.state == "landed":
            self.set_state("takingoff")
        elif name == "Landing" and self.state in ("hovering", "flying", "takingoff"):
            self.set_state("landing")
        elif name == "Emergency" and self.state not in ("landed", "emergency"):
            self.set_state("emergency")
        elif name == "PCMD":
            self.pcmd, self.pcmd_at = args, now
        elif name == "MaxTilt":
            self.max_tilt = args["value"]
        elif name == "MaxVerticalSpeed":
            self.max_vz = args["value"]
        elif name == "MaxRotationSpeed":
            self.max_yaw_rate = args["value"]
        elif name == "AllStates":
            self.send_flying_state()
            self.send(DATA, 126, self.state_payload(
                "B", (0, 5, 1), (87,), ["BatteryStateChanged_battery_percent"]))
            self.send(DATA_WITH_ACK, 127, struct.pack("<BBH", 0, 5, 0))

    # --- threads ---------------------------------------------------------------------

    def serve_discovery(self, stop):
        while not stop.is_set():
            try:
                conn, _ = self.tcp.accept()
            except socket.timeout:
                continue
            with conn:
                conn.settimeout(2.0)
                data = b""
                request = None
                while request is None and len(data) < 4096:
                    chunk = conn.recv(4096)
                    if not chunk:
                        break
                    data += chunk
                    try:
                        request = json.loads(data.decode())
                    except ValueError:
                        continue
                if request is None:
                    self.log({"handshake": None, "raw": data.decode(errors="replace")})
                    continue
                with self.lock:
                    self.handshakes += 1
                    self.d2c = ("127.0.0.1", int(request["d2c_port"]))
                    self.seq.clear()
                    self.last_in_seq.clear()
                    self.last_rx_seq.clear()
                    self.sent_acked.clear()
                    self.unacked.clear()
                    if self.silent:
                        self.silent = False
                        self.silence_done = True
                    self.log({"handshake": request, "count": self.handshakes})
                answer = {"status": 0, "c2d_port": self.udp.getsockname()[1],
                          "arstream_fragment_size": 65000,
                          "arstream_fragment_maximum_number": 4,
                          "arstream_max_ack_interval": 0, "c2d_update_port": 51,
                          "c2d_user_port": 21}
                conn.sendall(json.dumps(answer).encode() + b"\0")

    def receive(self, stop):
        while not stop.is_set():
            try:
                datagram, source = self.udp.recvfrom(65536)
            except socket.timeout:
                continue
            with self.lock:
                if self.silent or self.d2c is None:
                    continue
                rest = datagram
                while len(rest) >= 7:
                    size = struct.unpack_from("<I", rest, 3)[0]
                    if size < 7 or size > len(rest):
                        self.log({"bad_frame": rest.hex()})
                        break
                    self.handle_frame(rest[:size], source)
                    rest = rest[size:]

    def step(self, dt, now):
        p, v = self.pos, self.vel
        pcmd = self.pcmd if now - self.pcmd_at < 0.5 else None
        if self.state in ("hovering", "flying"):
            if pcmd and pcmd["flag"]:
                tilt_f = math.radians(pcmd["pitch"] * self.max_tilt / 100)
                tilt_r = math.radians(pcmd["roll"] * self.max_tilt / 100)
                fwd, left = G * math.tan(tilt_f), -G * math.tan(tilt_r)
                ax = math.cos(self.yaw) * fwd - math.sin(self.yaw) * left
                ay = math.sin(self.yaw) * fwd + math.cos(self.yaw) * left
                v[0] += (ax - 0.3 * v[0]) * dt
                v[1] += (ay - 0.3 * v[1]) * dt
            else:
                # Flag 0: the Bebop brakes and holds on its own sensors.
                v[0] -= 3.0 * v[0] * dt
                v[1] -= 3.0 * v[1] * dt
            gaz = pcmd["gaz"] if pcmd else 0
            yaw = pcmd["yaw"] if pcmd else 0
            v[2] += (gaz * self.max_vz / 100 - v[2]) * dt / 0.2
            self.yaw -= math.radians(yaw * self.max_yaw_rate / 100) * dt
            moving = pcmd is not None and pcmd["flag"] == 1
            self.set_state("flying" if moving else "hovering")
            if self.first_flying_at is None:
                self.first_flying_at = now
        elif self.state == "takingoff":
            v[:] = [0.0, 0.0, 0.8]
            if p[2] >= 0.7:
                v[2] = 0.0
                self.set_state("hovering")
        elif self.state == "landing":
            v[:] = [0.0, 0.0, -0.6]
            if p[2] <= 0.0:
                self.set_state("landed")
        elif self.state == "emergency":
            v[0] = v[1] = 0.0
            v[2] -= G * dt
            if p[2] <= 0.0:
                self.set_state("landed")
        else:
            v[:] = [0.0, 0.0, 0.0]
        for i in range(3):
            p[i] += v[i] * dt
        p[2] = max(p[2], 0.0)

    def run(self):
        stop = threading.Event()
        threads = [threading.Thread(target=self.serve_discovery, args=(stop,), daemon=True),
                   threading.Thread(target=self.receive, args=(stop,), daemon=True)]
        for t in threads:
            t.start()
        # The test closes our stdin to end the flight.
        threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
        OUT.write(json.dumps({"port": self.tcp.getsockname()[1]}) + "\n")
        OUT.flush()
        start = time.monotonic()
        last = start
        next_ping = next_telemetry = next_garbage = next_pose = start
        while time.monotonic() - start < self.args.duration and not stop.is_set():
            time.sleep(0.005)
            now = time.monotonic()
            with self.lock:
                self.step(now - last, now)
                last = now
                after = self.args.silence_after
                if (after is not None and not self.silence_done and not self.silent
                        and self.first_flying_at is not None
                        and now - self.first_flying_at > after):
                    self.silent = True
                    self.log({"silence": True})
                if now >= next_pose:
                    next_pose = now + 0.02
                    half = self.yaw / 2
                    OUT.write(json.dumps({"pose": {
                        "t": now, "p": self.pos, "q": [math.cos(half), 0.0, 0.0, math.sin(half)],
                        "state": self.state}}) + "\n")
                    OUT.flush()
                if self.d2c is None or self.silent:
                    continue
                if now >= next_ping:
                    next_ping = now + 0.5
                    payload = struct.pack("<qq", int(now), int((now % 1) * 1e9))
                    seq = self.send(DATA, 0, payload)
                    self.ping_payloads[seq] = payload
                    # Pings the gateway never answered are forgotten after a while.
                    for old in [k for k in self.ping_payloads if k != seq][:-8]:
                        del self.ping_payloads[old]
                    self.summary["pings"] += 1
                if now >= next_telemetry:
                    next_telemetry = now + 0.2
                    self.send_telemetry()
                    for seq, (frame, sent_at) in list(self.unacked.items()):
                        if now - sent_at > 0.3:
                            self.udp.sendto(frame, self.d2c)
                            self.unacked[seq] = (frame, now)
                if now >= next_garbage:
                    next_garbage = now + 0.5
                    # An unknown data type, then a frame claiming more bytes than sent.
                    self.udp.sendto(b"\xff" * 20, self.d2c)
                    self.udp.sendto(struct.pack("<BBBI", DATA, 126, 1, 100) + b"xx", self.d2c)
                    self.summary["garbage_sent"] += 2
        stop.set()
        with self.lock:
            self.summary.update(handshakes=self.handshakes, final_state=self.state,
                                position=self.pos, yaw=self.yaw)
            self.log({"summary": self.summary})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--log", required=True)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--start", default="2.0,1.0", help="ENU x,y on the ground")
    ap.add_argument("--yaw-deg", type=float, default=90.0, help="ENU heading at start")
    ap.add_argument("--silence-after", type=float, default=None,
                    help="seconds after first flying before going silent")
    args = ap.parse_args()
    with contextlib.suppress(KeyboardInterrupt, BrokenPipeError):
        Drone(args).run()


if __name__ == "__main__":
    main()
