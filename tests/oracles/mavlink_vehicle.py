#!/usr/bin/env python3
"""A MAVLink 2 vehicle stand-in built on pymavlink (pinned in requirements.txt), for
peers/gateway/tests/mavlink_vehicle.rs: an independent implementation of the autopilot
side of the protocol that the gateway must talk to.

It plays a PX4-like (MAV_AUTOPILOT_PX4), an ArduPilot-like (ARDUPILOTMEGA) or a GENERIC
autopilot: heartbeats with the stack's custom modes, COMMAND_ACKs, PX4's rule that
offboard needs a setpoint stream of more than 2 Hz beforehand (DENIED otherwise) and its
offboard loss after 0.5 s without setpoints, ArduPilot's GUIDED take-off, a point-mass
that follows SET_POSITION_TARGET_LOCAL_NED, and LOCAL_POSITION_NED, ATTITUDE, SYS_STATUS
and EXTENDED_SYS_STATE out. With a key, it signs what it sends and refuses unsigned
messages. It writes every message it receives, with its receive time, as JSON lines to
--log, and a last line {"summary": ...}.
"""
import argparse
import json
import math
import os
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

PX4_POSCTL = 3 << 16
PX4_OFFBOARD = 6 << 16
PX4_LAND = (4 << 16) | (6 << 24)
AP_STABILIZE, AP_GUIDED, AP_LAND = 0, 4, 9


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--stack", choices=["px4", "ardupilot", "generic"], required=True)
    link = ap.add_mutually_exclusive_group(required=True)
    link.add_argument("--connect", help="the gateway's udpin address")
    link.add_argument("--device", help="a serial port (pyserial), e.g. a pseudo-terminal")
    ap.add_argument("--baud", type=int, default=57600)
    ap.add_argument("--log", required=True)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--signing-key", help="64 hex digits")
    ap.add_argument("--start", default="1.0,2.0,0.0", help="NED start position")
    args = ap.parse_args()

    conn = mavutil.mavlink_connection(
        args.device if args.device else "udpout:" + args.connect,
        baud=args.baud,
        source_system=1,
        source_component=1,
        dialect="ardupilotmega",
    )
    if args.signing_key:
        conn.setup_signing(
            bytes.fromhex(args.signing_key),
            sign_outgoing=True,
            allow_unsigned_callback=lambda _mav, _msg_id: False,
        )
    px4_like = args.stack in ("px4", "generic")
    autopilot = {
        "px4": mav.MAV_AUTOPILOT_PX4,
        "ardupilot": mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        "generic": mav.MAV_AUTOPILOT_GENERIC,
    }[args.stack]
    mode = PX4_POSCTL if px4_like else AP_STABILIZE
    armed = False
    pos = [float(x) for x in args.start.split(",")]
    vel = [0.0, 0.0, 0.0]
    target = None  # (pos, vel) NED
    takeoff_alt = None
    setpoint_times = []
    offboard_lost = 0
    landed_since = None
    log = open(args.log, "w")
    start = time.monotonic()
    last = {"hb": -10.0, "pos": -10.0, "ext": -10.0, "att": -10.0, "sys": -10.0}

    def now():
        return time.monotonic() - start

    def ack(cmd, result):
        conn.mav.command_ack_send(cmd, result)

    def landed_state():
        if not armed:
            return mav.MAV_LANDED_STATE_ON_GROUND
        if mode in (PX4_LAND, AP_LAND):
            return mav.MAV_LANDED_STATE_LANDING
        return mav.MAV_LANDED_STATE_IN_AIR if pos[2] < -0.05 else mav.MAV_LANDED_STATE_ON_GROUND

    step = 0.02
    while now() < args.duration:
        t = now()
        while True:
            m = conn.recv_match(blocking=False)
            if m is None:
                break
            kind = m.get_type()
            if kind == "BAD_DATA":
                continue
            entry = {"t": t, "wall": time.time(), "sys": m.get_srcSystem(), "comp": m.get_srcComponent()}
            # NaN ("here", "unknown") is not JSON: null.
            entry.update(
                {
                    k: (None if isinstance(v, float) and math.isnan(v) else v)
                    for k, v in m.to_dict().items()
                    if k != "mavpackettype"
                }
            )
            entry["msg"] = kind  # after the fields: HEARTBEAT has a field "type"
            entry["signed"] = bool(getattr(m, "_signed", False))
            log.write(json.dumps(entry) + "\n")
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                setpoint_times.append(t)
                ignore_pos = m.type_mask & 0b111 == 0b111
                ignore_vel = m.type_mask & 0b111000 == 0b111000
                p = pos[:] if ignore_pos else [m.x, m.y, m.z]
                v = [0.0, 0.0, 0.0] if ignore_vel else [m.vx, m.vy, m.vz]
                if (px4_like and mode == PX4_OFFBOARD) or (not px4_like and mode == AP_GUIDED and takeoff_alt is None):
                    if armed:
                        target = (p, v)
            elif kind == "COMMAND_LONG":
                c = m.command
                if c == mav.MAV_CMD_DO_SET_MODE:
                    wanted = int(m.param2)
                    if px4_like and wanted == 6:
                        recent = [s for s in setpoint_times if t - s <= 1.0]
                        if len(recent) > 2 and t - setpoint_times[0] >= 1.0:
                            mode = PX4_OFFBOARD
                            ack(c, mav.MAV_RESULT_ACCEPTED)
                        else:
                            ack(c, mav.MAV_RESULT_DENIED)
                    elif not px4_like and wanted == AP_GUIDED:
                        mode = AP_GUIDED
                        ack(c, mav.MAV_RESULT_ACCEPTED)
                    else:
                        ack(c, mav.MAV_RESULT_UNSUPPORTED)
                elif c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                    if m.param1 == 1.0:
                        armed = True
                    elif int(m.param2) == 21196 or pos[2] > -0.05:
                        armed = False
                        target = None
                    ack(c, mav.MAV_RESULT_ACCEPTED)
                elif c == mav.MAV_CMD_NAV_TAKEOFF:
                    if not px4_like and armed and mode == AP_GUIDED:
                        takeoff_alt = m.param7
                        ack(c, mav.MAV_RESULT_ACCEPTED)
                    else:
                        ack(c, mav.MAV_RESULT_DENIED)
                elif c == mav.MAV_CMD_NAV_LAND:
                    mode = PX4_LAND if px4_like else AP_LAND
                    target = None
                    ack(c, mav.MAV_RESULT_ACCEPTED)
                else:
                    ack(c, mav.MAV_RESULT_UNSUPPORTED)

        # PX4 leaves offboard when the stream stops for 0.5 s.
        if px4_like and mode == PX4_OFFBOARD and setpoint_times and t - setpoint_times[-1] > 0.5:
            offboard_lost += 1
            mode = PX4_POSCTL
            target = None
        # The point mass.
        if armed:
            if mode in (PX4_LAND, AP_LAND):
                vel = [0.0, 0.0, 1.0]
            elif takeoff_alt is not None:
                vel = [0.0, 0.0, -1.0]
                if -pos[2] >= takeoff_alt:
                    takeoff_alt = None
                    target = (pos[:], [0.0, 0.0, 0.0])
            elif target is not None:
                p, v = target
                vel = [v[i] + 2.0 * (p[i] - pos[i]) for i in range(3)]
                speed = math.sqrt(sum(x * x for x in vel))
                if speed > 3.0:
                    vel = [x * 3.0 / speed for x in vel]
            else:
                vel = [0.0, 0.0, 0.0]
            pos = [pos[i] + vel[i] * step for i in range(3)]
            if pos[2] >= 0.0:
                pos[2] = 0.0
                vel[2] = 0.0
                if mode in (PX4_LAND, AP_LAND):
                    landed_since = landed_since if landed_since is not None else t
                    if t - landed_since > 0.3:
                        armed = False
        boot_ms = int(t * 1000)
        if t - last["hb"] >= 1.0:
            last["hb"] = t
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, autopilot, base, mode, mav.MAV_STATE_ACTIVE)
        if t - last["pos"] >= 0.05:
            last["pos"] = t
            conn.mav.local_position_ned_send(boot_ms, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2])
        if t - last["ext"] >= 0.2:
            last["ext"] = t
            conn.mav.extended_sys_state_send(mav.MAV_VTOL_STATE_MC, landed_state())
        if t - last["att"] >= 0.1:
            last["att"] = t
            conn.mav.attitude_send(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if t - last["sys"] >= 1.0:
            last["sys"] = t
            conn.mav.sys_status_send(0, 0, 0, 100, 12300, 0, 0, 0, 0, 0, 0, 0, 87)
        if landed_since is not None and not armed and t - landed_since > 1.0:
            break
        time.sleep(step)

    signing = conn.mav.signing
    summary = {
        "offboard_lost": offboard_lost,
        "armed": armed,
        "position": pos,
        "mode": mode,
        "goodsig": getattr(signing, "goodsig_count", 0),
        "badsig": getattr(signing, "badsig_count", 0),
        "unsigned": getattr(signing, "unsigned_count", 0),
        "reject": getattr(signing, "reject_count", 0),
    }
    log.write(json.dumps({"summary": summary}) + "\n")
    log.close()


if __name__ == "__main__":
    main()
