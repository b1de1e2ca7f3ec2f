//! A simulated PX4 autopilot in front of one world drone, for running the swarm through
//! its hardware gateways (`swarm-sim --mavlink-to`): the drone's body is the world's
//! motion model, and what flies it is what a PX4 multicopter would make of the MAVLink
//! the gateway sends. Sans-IO: the world hands it the messages received, the time and
//! the body's state, and asks it for the body's velocity command at every motion step.
//!
//! What it plays of PX4 (v1.14 conventions):
//! - heartbeats as `MAV_AUTOPILOT_PX4`, a quadrotor, with the custom mode (main mode in
//!   bits 16..24, sub mode in 24..32) and the armed flag;
//! - `DO_SET_MODE` to offboard (main mode 6) only while setpoints stream (one within the
//!   last 0.5 s and two within the last second), as PX4 refuses it otherwise; to hold
//!   (auto, loiter) and land (auto, land) at any time;
//! - `COMPONENT_ARM_DISARM`: arms on the ground in a mode that flies, disarms on the
//!   ground, and in the air only when forced (21196): the motors stop and the drone
//!   falls;
//! - `NAV_LAND`: lands where it is (0.7 m/s), disarms on the ground;
//! - `SET_POSITION_TARGET_LOCAL_NED` in `MAV_FRAME_LOCAL_NED`: position and velocity as
//!   the type mask says; in offboard the body is commanded `v + k (p - x)` (PX4's
//!   position controller, `k` = 1/s as `MPC_XY_P`); without a setpoint for 0.5 s it
//!   leaves offboard for hold (PX4's offboard loss, `COM_OF_LOSS_T`);
//! - `LOCAL_POSITION_NED` at 50 Hz, `ATTITUDE` and `EXTENDED_SYS_STATE` at 10 Hz,
//!   `SYS_STATUS` at 1 Hz, every `COMMAND_LONG` acknowledged.
//!
//! Its local frame is the swarm's (ENU to NED), as for a vehicle that fuses motion
//! capture. The ground is the height the drone starts at: it starts landed and
//! disarmed there, so the gateway's take-off climbs from the scenario's start position.

use std::collections::VecDeque;

use geom::Vec3;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, COMMAND_ACK_DATA, COMMAND_LONG_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA,
    LOCAL_POSITION_NED_DATA, MavAutopilot, MavCmd, MavFrame, MavLandedState, MavMessage,
    MavModeFlag, MavResult, MavState, MavSysStatusSensor, MavType, MavVtolState,
    PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA, SYS_STATUS_DATA,
};
use world::DroneState;

/// PX4's main modes (`custom_mode` bits 16..24) and auto sub modes (bits 24..32).
pub const MAIN_POSCTL: u8 = 3;
pub const MAIN_AUTO: u8 = 4;
pub const MAIN_OFFBOARD: u8 = 6;
pub const SUB_AUTO_LOITER: u8 = 3;
pub const SUB_AUTO_LAND: u8 = 6;
/// `COMPONENT_ARM_DISARM`'s param2 that disarms in flight.
const FORCE_MAGIC: f32 = 21196.0;
/// Offboard is left this long after the last setpoint (PX4's `COM_OF_LOSS_T`).
pub const OFFBOARD_LOSS_S: f64 = 0.5;
/// Position gain of the velocity command (1/s, PX4's `MPC_XY_P` and `MPC_Z_P`).
const POSITION_GAIN: f64 = 1.0;
const LAND_SPEED: f64 = 0.7;
const FALL_SPEED: f64 = 3.0;
/// Height above the ground below which the drone counts as on it.
const GROUND_TOLERANCE: f64 = 0.05;
const POSITION_PERIOD: f64 = 0.02;
const STATE_PERIOD: f64 = 0.1;
const HEARTBEAT_PERIOD: f64 = 1.0;

/// The latest setpoint, in the swarm frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Target {
    position: Option<Vec3>,
    velocity: Option<Vec3>,
    at: f64,
}

/// What a simulated autopilot counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AutopilotCounters {
    pub setpoints: u64,
    /// Setpoints in another frame than `MAV_FRAME_LOCAL_NED`, or with non-finite fields.
    pub setpoints_refused: u64,
    pub commands: u64,
    pub commands_refused: u64,
    /// Offboard left because the setpoints stopped.
    pub offboard_losses: u64,
}

/// One simulated PX4.
#[derive(Debug)]
pub struct SimulatedPx4 {
    system_id: u8,
    ground: f64,
    armed: bool,
    main_mode: u8,
    sub_mode: u8,
    /// Motors stopped in the air.
    falling: bool,
    target: Option<Target>,
    /// Arrival times of the setpoints of the last second (the offboard signal).
    recent_setpoints: VecDeque<f64>,
    hold: Option<Vec3>,
    yaw_ned: f32,
    next_position: f64,
    next_state: f64,
    next_heartbeat: f64,
    next_status: f64,
    outbox: VecDeque<MavMessage>,
    pub counters: AutopilotCounters,
}

impl SimulatedPx4 {
    /// An autopilot of system `system_id` whose drone stands on the ground at `ground`
    /// (the height it starts at).
    pub fn new(system_id: u8, ground: f64) -> Self {
        Self {
            system_id,
            ground,
            armed: false,
            main_mode: MAIN_POSCTL,
            sub_mode: 0,
            falling: false,
            target: None,
            recent_setpoints: VecDeque::with_capacity(128),
            hold: None,
            yaw_ned: 0.0,
            next_position: 0.0,
            next_state: 0.0,
            next_heartbeat: 0.0,
            next_status: 0.0,
            outbox: VecDeque::with_capacity(16),
            counters: AutopilotCounters::default(),
        }
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    /// PX4's `custom_mode` word.
    pub fn custom_mode(&self) -> u32 {
        (u32::from(self.main_mode) << 16) | (u32::from(self.sub_mode) << 24)
    }

    pub fn in_offboard(&self) -> bool {
        self.main_mode == MAIN_OFFBOARD
    }

    /// The header of what it sends.
    pub fn header(&self, sequence: u8) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.system_id),
            component_id: 1,
            sequence,
        }
    }

    pub fn poll_transmit(&mut self) -> Option<MavMessage> {
        self.outbox.pop_front()
    }

    /// A message from the link, at `now`, with the body in `state`.
    pub fn handle(&mut self, now: f64, message: &MavMessage, state: &DroneState) {
        match message {
            MavMessage::COMMAND_LONG(c) => self.on_command(now, c, state),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => self.on_setpoint(now, s),
            _ => {}
        }
    }

    fn on_setpoint(&mut self, now: f64, s: &SET_POSITION_TARGET_LOCAL_NED_DATA) {
        let ignore = |bits: PositionTargetTypemask| s.type_mask.intersects(bits);
        let position = (!ignore(
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
        ))
        .then(|| ned_to_enu(s.x, s.y, s.z));
        let velocity = (!ignore(
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
        ))
        .then(|| ned_to_enu(s.vx, s.vy, s.vz));
        let finite = |v: Option<Vec3>| v.is_none_or(|v| v.iter().all(|x| x.is_finite()));
        if s.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED
            || (position.is_none() && velocity.is_none())
            || !finite(position)
            || !finite(velocity)
        {
            self.counters.setpoints_refused += 1;
            return;
        }
        self.counters.setpoints += 1;
        if s.yaw.is_finite()
            && !s
                .type_mask
                .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        {
            self.yaw_ned = s.yaw;
        }
        self.target = Some(Target {
            position,
            velocity,
            at: now,
        });
        self.recent_setpoints.push_back(now);
        while self
            .recent_setpoints
            .front()
            .is_some_and(|&t| now - t > 1.0)
        {
            self.recent_setpoints.pop_front();
        }
    }

    /// Whether setpoints stream as PX4 wants before it enters offboard.
    fn offboard_signal(&self, now: f64) -> bool {
        let fresh = self.target.is_some_and(|t| now - t.at <= OFFBOARD_LOSS_S);
        let streamed = self
            .recent_setpoints
            .iter()
            .filter(|&&t| now - t <= 1.0)
            .count()
            >= 2;
        fresh && streamed
    }

    fn on_ground(&self, state: &DroneState) -> bool {
        state.position.z - self.ground <= GROUND_TOLERANCE
    }

    fn on_command(&mut self, now: f64, c: &COMMAND_LONG_DATA, state: &DroneState) {
        self.counters.commands += 1;
        let result = match c.command {
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let main = c.param2 as u8;
                let sub = c.param3 as u8;
                let custom = MavModeFlag::from_bits_truncate(c.param1 as u8)
                    .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED);
                match (custom, main) {
                    (true, MAIN_OFFBOARD) if self.offboard_signal(now) => {
                        self.set_mode(MAIN_OFFBOARD, 0, state);
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (true, MAIN_OFFBOARD) => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                    (true, MAIN_AUTO) if sub == SUB_AUTO_LAND || sub == SUB_AUTO_LOITER => {
                        self.set_mode(MAIN_AUTO, sub, state);
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (true, MAIN_POSCTL) => {
                        self.set_mode(MAIN_POSCTL, 0, state);
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    _ => MavResult::MAV_RESULT_UNSUPPORTED,
                }
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let arm = c.param1 >= 0.5;
                let forced = (c.param2 - FORCE_MAGIC).abs() < 0.5;
                match (arm, self.on_ground(state)) {
                    (true, _) if self.armed => MavResult::MAV_RESULT_ACCEPTED,
                    (true, true) => {
                        self.armed = true;
                        self.falling = false;
                        self.hold = Some(state.position);
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (true, false) => MavResult::MAV_RESULT_DENIED,
                    (false, true) => {
                        self.armed = false;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (false, false) if forced => {
                        self.armed = false;
                        self.falling = true;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (false, false) => MavResult::MAV_RESULT_DENIED,
                }
            }
            MavCmd::MAV_CMD_NAV_LAND => {
                self.set_mode(MAIN_AUTO, SUB_AUTO_LAND, state);
                MavResult::MAV_RESULT_ACCEPTED
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        if result != MavResult::MAV_RESULT_ACCEPTED {
            self.counters.commands_refused += 1;
        }
        self.outbox
            .push_back(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: c.command,
                result,
            }));
    }

    fn set_mode(&mut self, main: u8, sub: u8, state: &DroneState) {
        if (main, sub) != (self.main_mode, self.sub_mode) {
            self.hold = Some(state.position);
        }
        self.main_mode = main;
        self.sub_mode = sub;
    }

    /// The body's velocity command (swarm frame) for the next motion step; also leaves
    /// offboard on a lost stream, disarms after a landing and queues the telemetry due.
    pub fn command(&mut self, now: f64, state: &DroneState) -> Vec3 {
        self.telemetry(now, state);
        let on_ground = self.on_ground(state);
        if self.falling {
            if on_ground {
                self.falling = false;
                return Vec3::zeros();
            }
            return Vec3::new(0.0, 0.0, -FALL_SPEED);
        }
        if !self.armed {
            return Vec3::zeros();
        }
        if self.in_offboard() && self.target.is_none_or(|t| now - t.at > OFFBOARD_LOSS_S) {
            self.counters.offboard_losses += 1;
            self.set_mode(MAIN_AUTO, SUB_AUTO_LOITER, state);
        }
        let hold = self.hold.unwrap_or(state.position);
        let toward = |p: Vec3| (p - state.position) * POSITION_GAIN;
        let mut v = match (self.main_mode, self.sub_mode) {
            (MAIN_OFFBOARD, _) => match self.target {
                Some(t) => {
                    t.velocity.unwrap_or_else(Vec3::zeros)
                        + t.position.map(toward).unwrap_or_else(Vec3::zeros)
                }
                None => toward(hold),
            },
            (MAIN_AUTO, SUB_AUTO_LAND) => {
                if on_ground {
                    self.armed = false;
                    return Vec3::zeros();
                }
                let mut v = toward(hold);
                v.z = -LAND_SPEED;
                v
            }
            _ => toward(hold),
        };
        if on_ground && v.z < 0.0 {
            v.z = 0.0;
        }
        v
    }

    fn landed_state(&self, state: &DroneState) -> MavLandedState {
        let in_air = !self.on_ground(state);
        match (in_air, self.main_mode, self.sub_mode) {
            (false, ..) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            (true, MAIN_AUTO, SUB_AUTO_LAND) => MavLandedState::MAV_LANDED_STATE_LANDING,
            (true, ..) => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        }
    }

    fn telemetry(&mut self, now: f64, state: &DroneState) {
        let boot_ms = (now.max(0.0) * 1e3) as u32;
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + HEARTBEAT_PERIOD;
            let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            self.outbox.push_back(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.custom_mode(),
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: base,
                system_status: if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                },
                mavlink_version: 3,
            }));
        }
        if now >= self.next_position {
            self.next_position = now + POSITION_PERIOD;
            let p = enu_to_ned(state.position);
            let v = enu_to_ned(state.velocity);
            self.outbox
                .push_back(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: boot_ms,
                    x: p[0],
                    y: p[1],
                    z: p[2],
                    vx: v[0],
                    vy: v[1],
                    vz: v[2],
                }));
        }
        if now >= self.next_state {
            self.next_state = now + STATE_PERIOD;
            self.outbox.push_back(MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: boot_ms,
                roll: 0.0,
                pitch: 0.0,
                yaw: self.yaw_ned,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.0,
            }));
            self.outbox
                .push_back(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: self.landed_state(state),
                }));
        }
        if now >= self.next_status {
            self.next_status = now + HEARTBEAT_PERIOD;
            let sensors = MavSysStatusSensor::empty();
            self.outbox
                .push_back(MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: sensors,
                    load: 0,
                    voltage_battery: 16_000,
                    current_battery: -1,
                    battery_remaining: 100,
                    drop_rate_comm: 0,
                    errors_comm: 0,
                    errors_count1: 0,
                    errors_count2: 0,
                    errors_count3: 0,
                    errors_count4: 0,
                }));
        }
    }
}

fn ned_to_enu(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(f64::from(y), f64::from(x), -f64::from(z))
}

fn enu_to_ned(v: Vec3) -> [f32; 3] {
    [v.y as f32, v.x as f32, -v.z as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover(z: f64) -> DroneState {
        DroneState {
            position: Vec3::new(1.0, 2.0, z),
            velocity: Vec3::zeros(),
        }
    }

    fn command(command: MavCmd, params: [f32; 3]) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command,
            confirmation: 0,
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
        })
    }

    fn setpoint(position_ned: [f32; 3], velocity_ned: [f32; 3], mask: u16) -> MavMessage {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 0,
            x: position_ned[0],
            y: position_ned[1],
            z: position_ned[2],
            vx: velocity_ned[0],
            vy: velocity_ned[1],
            vz: velocity_ned[2],
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: 0.0,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        })
    }

    fn acks(ap: &mut SimulatedPx4) -> Vec<(MavCmd, MavResult)> {
        let mut out = Vec::new();
        while let Some(m) = ap.poll_transmit() {
            if let MavMessage::COMMAND_ACK(a) = m {
                out.push((a.command, a.result));
            }
        }
        out
    }

    const OFFBOARD: [f32; 3] = [1.0, MAIN_OFFBOARD as f32, 0.0];
    /// Position and velocity, as the gateway tracks.
    const TRACK: u16 = 0b1001_1100_0000;

    #[test]
    fn offboard_needs_a_stream_first_then_the_body_tracks_position_and_velocity() {
        let ground = hover(5.0);
        let mut ap = SimulatedPx4::new(1, 5.0);
        ap.handle(
            0.0,
            &command(MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD),
            &ground,
        );
        assert_eq!(
            acks(&mut ap),
            [(
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            )]
        );
        // ENU (1, 2, 6) is NED (2, 1, -6); velocity ENU (0.5, 0, 0) is NED (0, 0.5, 0).
        for k in 0..12 {
            ap.handle(
                0.1 * f64::from(k),
                &setpoint([2.0, 1.0, -6.0], [0.0, 0.5, 0.0], TRACK),
                &ground,
            );
        }
        ap.handle(
            1.1,
            &command(MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD),
            &ground,
        );
        ap.handle(
            1.1,
            &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]),
            &ground,
        );
        assert_eq!(
            acks(&mut ap),
            [
                (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
                (
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    MavResult::MAV_RESULT_ACCEPTED
                )
            ]
        );
        assert!(ap.armed() && ap.in_offboard());
        let v = ap.command(1.15, &ground);
        // v_ff + k (p - x) = (0.5, 0, 0) + (0, 0, 1).
        assert!((v - Vec3::new(0.5, 0.0, 1.0)).norm() < 1e-6, "{v:?}");
        // The stream stops: offboard is left for hold after 0.5 s.
        let v = ap.command(1.7, &hover(5.5));
        assert!(!ap.in_offboard());
        assert_eq!(ap.counters.offboard_losses, 1);
        assert!(v.norm() < 1e-9);
    }

    #[test]
    fn a_landing_descends_and_disarms_on_the_ground_and_a_forced_disarm_falls() {
        let mut ap = SimulatedPx4::new(1, 5.0);
        ap.handle(
            0.0,
            &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]),
            &hover(5.0),
        );
        assert!(ap.armed());
        // In the air (after a climb): landing descends at 0.7 m/s.
        ap.handle(
            1.0,
            &command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 3]),
            &hover(6.0),
        );
        let v = ap.command(1.0, &hover(6.0));
        assert!((v.z + LAND_SPEED).abs() < 1e-9);
        ap.command(3.0, &hover(5.01));
        assert!(!ap.armed());
        // A plain disarm in the air is refused; a forced one stops the motors.
        ap.handle(
            4.0,
            &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]),
            &hover(5.0),
        );
        ap.handle(
            5.0,
            &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 0.0, 0.0]),
            &hover(6.0),
        );
        assert!(ap.armed());
        ap.handle(
            5.0,
            &command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [0.0, FORCE_MAGIC, 0.0],
            ),
            &hover(6.0),
        );
        assert!(!ap.armed());
        assert!(ap.command(5.0, &hover(6.0)).z < -1.0);
        assert_eq!(ap.counters.commands_refused, 1);
    }

    #[test]
    fn setpoints_in_another_frame_or_not_finite_are_refused() {
        let mut ap = SimulatedPx4::new(1, 0.0);
        let mut s = setpoint([0.0; 3], [0.0; 3], TRACK);
        if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &mut s {
            d.coordinate_frame = MavFrame::MAV_FRAME_BODY_FRD;
        }
        ap.handle(0.0, &s, &hover(0.0));
        ap.handle(
            0.0,
            &setpoint([f32::NAN, 0.0, 0.0], [0.0; 3], TRACK),
            &hover(0.0),
        );
        assert_eq!(ap.counters.setpoints_refused, 2);
        assert_eq!(ap.counters.setpoints, 0);
    }
}
