#!/usr/bin/env python3
"""An autopilot built on MAVSDK's server plugins (the `mavsdk` 4.1.0 package pinned in
requirements.txt, MAVSDK's C++ core through its C API), for
peers/gateway/tests/mavsdk_autopilot.rs: a second autopilot emulation, independent of
the pymavlink one in mavlink_vehicle.py, for the arm and offboard handshake.

One MAVSDK instance configured as an autopilot component (system 1, component 1) sends
to the gateway's `udpin:` address (`udpout://` here). What MAVSDK does, and through
which API:
- heartbeats: MAVSDK's own, once a second, with the base and custom mode that the
  ActionServer keeps (PX4 custom modes); the vehicle type is set to a quadrotor with
  the C API's `mavsdk_configuration_set_mav_type`, which the Python wrapper does not
  bind. MAVSDK 4.1.0's C API has no setter for the heartbeat's autopilot field, so it
  says MAV_AUTOPILOT_GENERIC: a gateway on `stack = "auto"` takes it for PX4's common
  offboard protocol.
- ActionServer: arming and disarming (armable, also forced), DO_SET_MODE and SET_MODE
  (read as PX4 custom modes: without the custom-mode flag MAVSDK answers UNSUPPORTED,
  a custom mode it does not know or allow TEMPORARILY_REJECTED), NAV_TAKEOFF
  (allowed). PX4's rule that offboard needs a setpoint stream above 2 Hz for a second
  is played through the allowable flight modes: offboard is allowed only while the
  stream is there, so MAVSDK itself refuses an early switch (TEMPORARILY_REJECTED).
  The script plays PX4's offboard loss (0.5 s without a setpoint) and its land
  detector's disarm; its own mode changes go through `set_flight_mode_internal`, its
  own disarm through `set_armed_state`.
- TelemetryServer: LOCAL_POSITION_NED (`publish_position_velocity_ned`),
  EXTENDED_SYS_STATE (`publish_extended_sys_state`), ATTITUDE (`publish_attitude`).

Fallbacks, where MAVSDK 4.1.0 has no server API:
- SET_POSITION_TARGET_LOCAL_NED: no server plugin takes setpoints, so they are read with
  MavlinkDirectServer's `subscribe_message` (MAVSDK's libmav decoding, fields as JSON)
  and flown by a point mass here, as PX4's offboard position and velocity controller
  would.
- MAV_CMD_NAV_LAND: the ActionServer registers no handler for it (its `subscribe_land`
  never fires), so MavlinkDirectServer's `subscribe_command` takes it and the script
  answers COMMAND_ACK with `send_message`.
- The time each command arrives is taken from MavlinkDirectServer's
  `subscribe_message("COMMAND_LONG")`, a passive copy on MAVSDK's receive thread, the
  same thread the setpoints are read on; the ActionServer's callbacks run later, on
  MAVSDK's user-callback thread, and give MAVSDK's verdict.

Every event goes to stdout as one JSON line with its wall time (`time.time()`), MAVSDK's
own log to stderr, and a last event "summary" on exit (at --duration, once landed
and disarmed for a second, or on SIGTERM).
"""
import argparse
import ctypes
import json
import math
import signal
import sys
import threading
import time

import mavsdk
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.cmavsdk_loader import _cmavsdk_lib
from mavsdk.plugins.action_server import ActionServer, AllowableFlightModes, FlightMode
from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer, MavlinkMessage
from mavsdk.plugins.telemetry_server import (
    AngularVelocityBody,
    EulerAngle,
    LandedState,
    PositionNed,
    PositionVelocityNed,
    TelemetryServer,
    VelocityNed,
    VtolState,
)

MAV_TYPE_QUADROTOR = 2
MAV_CMD_NAV_LAND = 21
MAV_RESULT_ACCEPTED = 0
# PX4 leaves offboard after this long without a setpoint (COM_OF_LOSS_T).
OFFBOARD_LOSS_S = 0.5
# PX4 takes offboard only with a stream above 2 Hz for a second.
PRESTREAM_S = 1.0
PRESTREAM_HZ = 2.0
STEP_S = 0.02
# Messages the log keeps, from MAVSDK's JSON of them.
SETPOINT_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "yaw")


def finite_or_none(v):
    """NaN ("here", "unknown") is not JSON: null."""
    if isinstance(v, (list, tuple)):
        return [finite_or_none(x) for x in v]
    return None if isinstance(v, float) and not math.isfinite(v) else v


def as_float(v):
    """A float field from MAVSDK's JSON, where NaN is null."""
    return math.nan if v is None else float(v)


class Autopilot:
    def __init__(self, start_ned):
        self.lock = threading.Lock()
        self.out_lock = threading.Lock()
        self.t0 = time.monotonic()
        self.pos = list(start_ned)
        self.vel = [0.0, 0.0, 0.0]
        self.armed = False
        self.mode = FlightMode.POSCTL
        self.target = None  # (position, velocity), NED
        self.setpoint_times = []
        self.landed_since = None
        self.offboard_allowed = False
        # Disarms of our own (after touch-down), told apart from the gateway's.
        self.own_disarms = 0
        self.counts = {
            "setpoints": 0,
            "bad_setpoints": 0,
            "commands": 0,
            "mode_changes": 0,
            "arm_requests": 0,
            "offboard_lost": 0,
            "land": 0,
        }

    def now(self):
        return time.monotonic() - self.t0

    def emit(self, event, **fields):
        entry = {"event": event, "wall": time.time(), "t": self.now()}
        entry.update({k: finite_or_none(v) for k, v in fields.items()})
        with self.out_lock:
            sys.stdout.write(json.dumps(entry, allow_nan=False) + "\n")
            sys.stdout.flush()

    # --- MAVSDK callbacks (receive thread and user-callback thread) ---

    def on_setpoint(self, message, _ud):
        try:
            f = json.loads(message.fields_json)
            values = {k: as_float(f[k]) for k in SETPOINT_FIELDS}
            values["type_mask"] = int(f["type_mask"])
            values["coordinate_frame"] = int(f["coordinate_frame"])
        except (ValueError, KeyError, TypeError):
            with self.lock:
                self.counts["bad_setpoints"] += 1
            return
        self.emit(
            "setpoint",
            sys=message.system_id,
            comp=message.component_id,
            target_system=message.target_system_id,
            target_component=message.target_component_id,
            **values,
        )
        mask = values["type_mask"]
        with self.lock:
            t = self.now()
            self.counts["setpoints"] += 1
            self.setpoint_times.append(t)
            # Only the last second matters for PX4's rule; the first one for its lead.
            if len(self.setpoint_times) > 200:
                del self.setpoint_times[1:100]
            ignore_pos = mask & 0b111 == 0b111
            ignore_vel = mask & 0b111000 == 0b111000
            p = self.pos[:] if ignore_pos else [values["x"], values["y"], values["z"]]
            v = [0.0, 0.0, 0.0] if ignore_vel else [values["vx"], values["vy"], values["vz"]]
            finite = all(math.isfinite(x) for x in p + v)
            if self.mode == FlightMode.OFFBOARD and self.armed and finite:
                self.target = (p, v)

    def on_command_seen(self, message, _ud):
        try:
            f = json.loads(message.fields_json)
            params = [as_float(f[f"param{i}"]) for i in range(1, 8)]
            command = int(f["command"])
            confirmation = int(f.get("confirmation", 0))
        except (ValueError, KeyError, TypeError):
            print("undecodable COMMAND_LONG:", message.fields_json, file=sys.stderr)
            return
        with self.lock:
            self.counts["commands"] += 1
        self.emit(
            "command",
            command=command,
            params=params,
            confirmation=confirmation,
            sys=message.system_id,
            comp=message.component_id,
            target_system=message.target_system_id,
            target_component=message.target_component_id,
        )

    def on_heartbeat(self, message, _ud):
        try:
            f = json.loads(message.fields_json)
            self.emit(
                "heartbeat",
                sys=message.system_id,
                comp=message.component_id,
                type=int(f["type"]),
                autopilot=int(f["autopilot"]),
            )
        except (ValueError, KeyError, TypeError):
            pass

    def on_arm_disarm(self, result, arm_disarm, _ud):
        with self.lock:
            own = not arm_disarm.arm and arm_disarm.force and self.own_disarms > 0
            if own:
                self.own_disarms -= 1
            else:
                self.counts["arm_requests"] += 1
                if result.name == "SUCCESS":
                    self.armed = arm_disarm.arm
                    if not arm_disarm.arm:
                        self.target = None
        self.emit(
            "arm_disarm",
            result=result.name,
            arm=arm_disarm.arm,
            force=arm_disarm.force,
            origin="autopilot" if own else "request",
        )

    def on_flight_mode_change(self, result, mode, _ud):
        with self.lock:
            self.counts["mode_changes"] += 1
            if result.name == "SUCCESS":
                self.mode = mode
                if mode != FlightMode.OFFBOARD:
                    self.target = None
        self.emit("flight_mode_change", result=result.name, mode=mode.name)

    def on_takeoff(self, result, accepted, _ud):
        self.emit("takeoff", result=result.name, accepted=bool(accepted))

    @staticmethod
    def on_log(level, text, _file, _line):
        """MAVSDK's log to stderr: stdout is the event log."""
        if level >= mavsdk.LogLevel.INFO:
            print(f"[mavsdk {level.name}] {text}", file=sys.stderr, flush=True)
        return True

    def main(self, args):
        mavsdk.log_subscribe(self.on_log)
        config = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        _cmavsdk_lib.mavsdk_configuration_set_mav_type.argtypes = [ctypes.c_void_p, ctypes.c_uint8]
        _cmavsdk_lib.mavsdk_configuration_set_mav_type.restype = None
        _cmavsdk_lib.mavsdk_configuration_set_mav_type(config._handle, MAV_TYPE_QUADROTOR)
        system_id, component_id = config.system_id, config.component_id
        drone = Mavsdk(config)
        stopping = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stopping.set())
        try:
            self.run(args, drone, system_id, component_id, stopping)
        finally:
            drone.destroy()
            config.destroy()

    def run(self, args, drone, system_id, component_id, stopping):
        server = drone.server_component()
        action = ActionServer(server)
        telemetry = TelemetryServer(server)
        direct = MavlinkDirectServer(server)
        action.set_armable(True, True)
        action.set_disarmable(True, True)
        action.set_allow_takeoff(True)
        self.set_offboard_allowed(action, False)
        action.set_flight_mode_internal(FlightMode.POSCTL)
        action.subscribe_arm_disarm(self.on_arm_disarm)
        action.subscribe_flight_mode_change(self.on_flight_mode_change)
        action.subscribe_takeoff(self.on_takeoff)
        direct.subscribe_message("SET_POSITION_TARGET_LOCAL_NED", self.on_setpoint)
        direct.subscribe_message("COMMAND_LONG", self.on_command_seen)
        direct.subscribe_message("HEARTBEAT", self.on_heartbeat)

        def on_land(message, _ud):
            with self.lock:
                self.counts["land"] += 1
                self.mode = FlightMode.LAND
                self.target = None
            action.set_flight_mode_internal(FlightMode.LAND)
            ack = {
                "command": MAV_CMD_NAV_LAND,
                "result": MAV_RESULT_ACCEPTED,
                "progress": 255,
                "result_param2": 0,
                "target_system": message.system_id,
                "target_component": message.component_id,
            }
            direct.send_message(
                MavlinkMessage(
                    message_name="COMMAND_ACK",
                    system_id=system_id,
                    component_id=component_id,
                    target_system_id=message.system_id,
                    target_component_id=message.component_id,
                    fields_json=json.dumps(ack),
                )
            )
            self.emit("land", sys=message.system_id, comp=message.component_id)

        direct.subscribe_command(MAV_CMD_NAV_LAND, on_land)

        url = f"udpout://{args.connect}"
        result = drone.add_any_connection(url)
        self.emit(
            "ready",
            mavsdk_version=drone.version(),
            system_id=system_id,
            component_id=component_id,
            connection=url,
            connection_result=result.name,
        )
        last = {"pos": -10.0, "ext": -10.0, "att": -10.0, "state": -10.0}
        done_at = None
        while self.now() < args.duration and not stopping.is_set():
            t = self.now()
            disarm = False
            with self.lock:
                recent = [s for s in self.setpoint_times if t - s <= PRESTREAM_S]
                streaming = (
                    len(recent) > PRESTREAM_HZ * PRESTREAM_S
                    and t - self.setpoint_times[0] >= PRESTREAM_S
                )
                lost = (
                    self.mode == FlightMode.OFFBOARD
                    and bool(self.setpoint_times)
                    and t - self.setpoint_times[-1] > OFFBOARD_LOSS_S
                )
                if lost:
                    self.counts["offboard_lost"] += 1
                    self.mode = FlightMode.POSCTL
                    self.target = None
                disarm = self.step(t)
                pos, vel, armed, mode = self.pos[:], self.vel[:], self.armed, self.mode
                landed = self.landed_state()
            if streaming != self.offboard_allowed:
                self.set_offboard_allowed(action, streaming)
            if lost:
                action.set_flight_mode_internal(FlightMode.POSCTL)
                self.emit("offboard_lost")
            if disarm:
                with self.lock:
                    self.own_disarms += 1
                action.set_armed_state(False)
                action.set_flight_mode_internal(FlightMode.POSCTL)
                with self.lock:
                    self.mode = FlightMode.POSCTL
                self.emit("landed", position=pos)
            if t - last["pos"] >= 0.05:
                last["pos"] = t
                telemetry.publish_position_velocity_ned(
                    PositionVelocityNed(PositionNed(*pos), VelocityNed(*vel))
                )
            if t - last["ext"] >= 0.2:
                last["ext"] = t
                telemetry.publish_extended_sys_state(VtolState.MC, landed)
            if t - last["att"] >= 0.1:
                last["att"] = t
                telemetry.publish_attitude(
                    EulerAngle(0.0, 0.0, 0.0, int(t * 1e6)), AngularVelocityBody(0.0, 0.0, 0.0)
                )
            if t - last["state"] >= 0.1:
                last["state"] = t
                self.emit(
                    "state",
                    position=pos,
                    velocity=vel,
                    armed=armed,
                    mode=mode.name,
                    landed_state=landed.name,
                )
            if self.landed_since is not None and not armed:
                done_at = done_at if done_at is not None else t
                if t - done_at > 1.0:
                    break
            time.sleep(STEP_S)
        with self.lock:
            summary = dict(self.counts, armed=self.armed, mode=self.mode.name, position=self.pos)
        self.emit("summary", **summary)

    def set_offboard_allowed(self, action, allowed):
        self.offboard_allowed = allowed
        action.set_allowable_flight_modes(
            AllowableFlightModes(
                can_auto_mode=False,
                can_guided_mode=allowed,  # MAVSDK's gate for OFFBOARD
                can_stabilize_mode=True,
                can_auto_rtl_mode=True,
                can_auto_takeoff_mode=True,
                can_auto_land_mode=True,
                can_auto_loiter_mode=True,
            )
        )

    def landed_state(self):
        if not self.armed:
            return LandedState.ON_GROUND
        if self.mode == FlightMode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR if self.pos[2] < -0.05 else LandedState.ON_GROUND

    def step(self, t):
        """One step of the point mass (under the lock); True when it has touched down
        in LAND long enough to disarm, as PX4's land detector does."""
        if not self.armed:
            self.vel = [0.0, 0.0, 0.0]
            return False
        if self.mode == FlightMode.LAND:
            self.vel = [0.0, 0.0, 1.0]
        elif self.target is not None:
            p, v = self.target
            vel = [v[i] + 2.0 * (p[i] - self.pos[i]) for i in range(3)]
            speed = math.sqrt(sum(x * x for x in vel))
            if speed > 3.0:
                vel = [x * 3.0 / speed for x in vel]
            self.vel = vel
        else:
            self.vel = [0.0, 0.0, 0.0]
        self.pos = [self.pos[i] + self.vel[i] * STEP_S for i in range(3)]
        if self.pos[2] >= 0.0:
            self.pos[2] = 0.0
            self.vel[2] = 0.0
            if self.mode == FlightMode.LAND:
                self.landed_since = self.landed_since if self.landed_since is not None else t
                if t - self.landed_since > 0.3:
                    self.armed = False
                    return True
        return False


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--connect", required=True, help="the gateway's udpin address, HOST:PORT")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--start", default="1.0,2.0,0.0", help="NED start position")
    args = ap.parse_args()
    start = [float(x) for x in args.start.split(",")]
    if len(start) != 3 or not all(math.isfinite(x) for x in start):
        ap.error("--start takes three finite numbers")
    Autopilot(start).main(args)


if __name__ == "__main__":
    main()
