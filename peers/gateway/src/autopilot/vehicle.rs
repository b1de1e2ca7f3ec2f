//! One vehicle's MAVLink session as a sans-IO state machine: the caller hands it the
//! messages received and the time, asks it to act on the safety core's [`Command`] at
//! the setpoint rate, and drains the messages it wants sent.
//!
//! The take-off sequence per stack:
//! - **PX4** (and autopilots that report `MAV_AUTOPILOT_GENERIC`: the common offboard
//!   protocol): stream setpoints at the take-off point for more than 1 s (PX4 refuses
//!   offboard without a stream above 2 Hz), `DO_SET_MODE(1, 6)` (custom mode, main mode
//!   offboard), arm, climb on the setpoint stream; setpoints keep flowing, or PX4 leaves
//!   offboard after 0.5 s.
//! - **ArduPilot**: `DO_SET_MODE(1, 4)` (GUIDED), arm, `NAV_TAKEOFF` to the height,
//!   wait for the climb; then setpoints. ArduPilot's position targets never time out:
//!   the safety core's watchdog lands it.
//!
//! Each command is repeated every second until acknowledged (at most five times); a
//! refusal stops the sequence with the reason in the phase. The sequence starts only once
//! the agent talks, so a vehicle without its agent never leaves the ground. A pilot who
//! takes the vehicle out of offboard or GUIDED mode is left in control: no more setpoints.
//!
//! Setpoints are `SET_POSITION_TARGET_LOCAL_NED` in `MAV_FRAME_LOCAL_NED`: position,
//! velocity and yaw for tracking ([`TYPE_MASK_TRACK`]), position and yaw for holding
//! ([`TYPE_MASK_HOLD`]); both stacks take these bits (PX4's offboard, ArduPilot Copter's
//! GUIDED since 4.0); acceleration and yaw rate are ignored.

use std::collections::VecDeque;

use geom::Vec3;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavFrame, MavLandedState, MavMessage,
    MavModeFlag, MavResult, MavState, MavType, ODOMETRY_DATA, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA, VISION_POSITION_ESTIMATE_DATA,
};

use crate::config::{MavlinkConfig, StackChoice};
use crate::frames::{
    Quaternion, attitude_enu_flu_to_ned_frd, enu_to_ned, ned_to_enu, yaw_enu_to_ned,
};
use crate::messages::MocapPose;
use crate::safety::Command;

/// Position, velocity and yaw; acceleration and yaw rate ignored.
pub const TYPE_MASK_TRACK: u16 = 0b1001_1100_0000;
/// Position and yaw; velocity, acceleration and yaw rate ignored.
pub const TYPE_MASK_HOLD: u16 = 0b1001_1111_1000;
/// PX4's custom main mode "offboard" (`custom_mode` bits 16..24).
pub const PX4_MAIN_MODE_OFFBOARD: u32 = 6;
/// ArduPilot Copter's GUIDED mode number.
pub const ARDUPILOT_GUIDED: u32 = 4;
/// `MAV_CMD_COMPONENT_ARM_DISARM`'s param2 that disarms in flight.
pub const FORCE_DISARM_MAGIC: f32 = 21196.0;
/// Pre-stream duration before PX4's switch to offboard (more than its 1 s).
pub const PX4_PRESTREAM_S: f64 = 1.2;
const COMMAND_RETRY_S: f64 = 1.0;
const COMMAND_TRIES: u32 = 5;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stack {
    Px4,
    ArduPilot,
}

impl Stack {
    pub fn name(self) -> &'static str {
        match self {
            Stack::Px4 => "px4",
            Stack::ArduPilot => "ardupilot",
        }
    }
}

/// Where the session is.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    WaitingForHeartbeat,
    /// Vehicle found; waiting for its position and for the agent's first setpoint.
    WaitingForAgent,
    Prestreaming {
        since: f64,
    },
    SwitchingMode,
    Arming,
    TakingOff,
    Climbing,
    Flying,
    Landing,
    Landed,
    MotorsCut,
    /// The pilot switched the vehicle out of offboard/GUIDED: it is theirs now.
    PilotOverride,
    Failed(String),
}

impl Phase {
    pub fn name(&self) -> String {
        match self {
            Phase::WaitingForHeartbeat => "waiting-for-heartbeat".into(),
            Phase::WaitingForAgent => "waiting-for-agent".into(),
            Phase::Prestreaming { .. } => "prestreaming".into(),
            Phase::SwitchingMode => "switching-mode".into(),
            Phase::Arming => "arming".into(),
            Phase::TakingOff => "taking-off".into(),
            Phase::Climbing => "climbing".into(),
            Phase::Flying => "flying".into(),
            Phase::Landing => "landing".into(),
            Phase::Landed => "landed".into(),
            Phase::MotorsCut => "motors-cut".into(),
            Phase::PilotOverride => "pilot-override".into(),
            Phase::Failed(why) => format!("failed: {why}"),
        }
    }
}

/// What the vehicle last said about itself.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VehicleState {
    pub armed: bool,
    pub custom_mode: u32,
    pub landed_state: u8,
    /// Swarm frame (ENU), from LOCAL_POSITION_NED or ODOMETRY.
    pub position: Option<Vec3>,
    pub velocity: Vec3,
    /// NED roll, pitch, yaw (rad).
    pub attitude: Option<(f64, f64, f64)>,
    pub battery_voltage: Option<f64>,
    pub battery_remaining: Option<i8>,
}

/// What a received message changed that the gateway passes on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VehicleEvent {
    /// A new position and velocity (swarm frame).
    Position { position: Vec3, velocity: Vec3 },
}

#[derive(Debug, Clone)]
struct Pending {
    command: MavCmd,
    params: [f32; 7],
    sent_at: f64,
    tries: u32,
}

pub struct VehicleSession {
    config: MavlinkConfig,
    origin: Vec3,
    yaw_ned: f32,
    stack: Option<Stack>,
    target: Option<(u8, u8)>,
    phase: Phase,
    state: VehicleState,
    last_heartbeat: Option<f64>,
    last_own_heartbeat: Option<f64>,
    last_stream: Option<f64>,
    pending: Option<Pending>,
    /// The take-off setpoint (swarm frame).
    takeoff_point: Option<Vec3>,
    /// Heartbeats in a row that show a mode other than ours while flying.
    foreign_mode_beats: u32,
    outbox: VecDeque<MavMessage>,
}

impl VehicleSession {
    pub fn new(config: MavlinkConfig) -> Self {
        let origin = Vec3::from(config.local_origin);
        let yaw_ned = yaw_enu_to_ned(config.yaw_deg.to_radians()) as f32;
        Self {
            config,
            origin,
            yaw_ned,
            stack: None,
            target: None,
            phase: Phase::WaitingForHeartbeat,
            state: VehicleState::default(),
            last_heartbeat: None,
            last_own_heartbeat: None,
            last_stream: None,
            pending: None,
            takeoff_point: None,
            foreign_mode_beats: 0,
            outbox: VecDeque::new(),
        }
    }

    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    pub fn stack(&self) -> Option<Stack> {
        self.stack
    }

    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// Flying and taking setpoints: the safety core may start its watchdog.
    pub fn ready(&self) -> bool {
        self.phase == Phase::Flying
    }

    pub fn link_up(&self, now: f64) -> bool {
        self.last_heartbeat
            .is_some_and(|t| now - t <= self.config.link_timeout)
    }

    pub fn poll_transmit(&mut self) -> Option<MavMessage> {
        self.outbox.pop_front()
    }

    /// A message from the link.
    pub fn handle(
        &mut self,
        now: f64,
        header: MavHeader,
        message: &MavMessage,
    ) -> Option<VehicleEvent> {
        if let MavMessage::HEARTBEAT(hb) = message {
            return self.on_heartbeat(now, header, hb);
        }
        let (sys, _) = self.target?;
        if header.system_id != u32::from(sys) {
            return None;
        }
        match message {
            MavMessage::COMMAND_ACK(ack) => self.on_ack(now, ack.command, ack.result),
            MavMessage::LOCAL_POSITION_NED(p) => {
                let position = ned_to_enu(vec(p.x, p.y, p.z)) + self.origin;
                let velocity = ned_to_enu(vec(p.vx, p.vy, p.vz));
                return self.position(position, velocity);
            }
            MavMessage::ODOMETRY(o) if o.frame_id == MavFrame::MAV_FRAME_LOCAL_NED => {
                let position = ned_to_enu(vec(o.x, o.y, o.z)) + self.origin;
                let v = vec(o.vx, o.vy, o.vz);
                let q = Quaternion {
                    w: f64::from(o.q[0]),
                    x: f64::from(o.q[1]),
                    y: f64::from(o.q[2]),
                    z: f64::from(o.q[3]),
                };
                let v_ned = match o.child_frame_id {
                    MavFrame::MAV_FRAME_BODY_FRD if q.is_finite() && q.norm() > 0.5 => q.rotate(v),
                    MavFrame::MAV_FRAME_LOCAL_NED => v,
                    _ => Vec3::repeat(f64::NAN),
                };
                let velocity = ned_to_enu(v_ned);
                return self.position(position, velocity);
            }
            MavMessage::ATTITUDE(a) => {
                self.state.attitude =
                    Some((f64::from(a.roll), f64::from(a.pitch), f64::from(a.yaw)));
            }
            MavMessage::SYS_STATUS(s) => {
                self.state.battery_voltage =
                    (s.voltage_battery != u16::MAX).then(|| f64::from(s.voltage_battery) / 1000.0);
                self.state.battery_remaining =
                    (s.battery_remaining >= 0).then_some(s.battery_remaining);
            }
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.state.landed_state = e.landed_state as u8;
                if self.phase == Phase::Landing
                    && e.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND
                {
                    self.phase = Phase::Landed;
                }
            }
            _ => {}
        }
        None
    }

    fn position(&mut self, position: Vec3, velocity: Vec3) -> Option<VehicleEvent> {
        if !position.iter().all(|x| x.is_finite()) {
            return None;
        }
        let velocity = if velocity.iter().all(|x| x.is_finite()) {
            velocity
        } else {
            Vec3::zeros()
        };
        self.state.position = Some(position);
        self.state.velocity = velocity;
        Some(VehicleEvent::Position { position, velocity })
    }

    fn on_heartbeat(
        &mut self,
        now: f64,
        header: MavHeader,
        hb: &HEARTBEAT_DATA,
    ) -> Option<VehicleEvent> {
        // Ground stations, companions and gimbals are not the autopilot.
        if hb.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID
            || matches!(
                hb.mavtype,
                MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER
            )
        {
            return None;
        }
        let Ok(sys) = u8::try_from(header.system_id) else {
            return None;
        };
        match self.target {
            None => {
                self.target = Some((sys, header.component_id));
                self.stack = Some(match (self.config.stack, hb.autopilot) {
                    (StackChoice::Px4, _) => Stack::Px4,
                    (StackChoice::Ardupilot, _) => Stack::ArduPilot,
                    (StackChoice::Auto, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA) => {
                        Stack::ArduPilot
                    }
                    // PX4, GENERIC and the rest: the common offboard protocol.
                    (StackChoice::Auto, _) => Stack::Px4,
                });
                tracing::info!(system = sys, component = header.component_id, autopilot = ?hb.autopilot,
                    stack = ?self.stack, "vehicle found");
                if self.phase == Phase::WaitingForHeartbeat {
                    self.phase = Phase::WaitingForAgent;
                }
            }
            Some((s, c)) if s != sys || c != header.component_id => return None,
            Some(_) => {}
        }
        self.last_heartbeat = Some(now);
        self.state.armed = hb
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        self.state.custom_mode = hb.custom_mode;
        if self.phase == Phase::Flying {
            if self.in_our_mode() {
                self.foreign_mode_beats = 0;
            } else {
                self.foreign_mode_beats += 1;
                if self.foreign_mode_beats >= 2 {
                    tracing::warn!(
                        custom_mode = hb.custom_mode,
                        "the vehicle left our mode: the pilot has it"
                    );
                    self.phase = Phase::PilotOverride;
                }
            }
        }
        if matches!(self.phase, Phase::Landing | Phase::MotorsCut) && !self.state.armed {
            self.phase = Phase::Landed;
        }
        None
    }

    fn in_our_mode(&self) -> bool {
        match self.stack {
            Some(Stack::Px4) => (self.state.custom_mode >> 16) & 0xff == PX4_MAIN_MODE_OFFBOARD,
            Some(Stack::ArduPilot) => self.state.custom_mode == ARDUPILOT_GUIDED,
            None => false,
        }
    }

    fn on_ack(&mut self, now: f64, command: MavCmd, result: MavResult) {
        let Some(p) = &self.pending else { return };
        if p.command != command {
            return;
        }
        match result {
            MavResult::MAV_RESULT_ACCEPTED => {
                self.pending = None;
                self.advance_after(command, now);
            }
            MavResult::MAV_RESULT_IN_PROGRESS => {
                if let Some(p) = &mut self.pending {
                    p.sent_at = now;
                }
            }
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED => {} // the retry repeats it
            other => {
                self.pending = None;
                tracing::warn!(?command, result = ?other, "command refused");
                self.phase = Phase::Failed(format!("{command:?} refused: {other:?}"));
            }
        }
    }

    fn advance_after(&mut self, command: MavCmd, now: f64) {
        let stack = self.stack.unwrap_or(Stack::Px4);
        self.phase = match (&self.phase, command) {
            (Phase::SwitchingMode, MavCmd::MAV_CMD_DO_SET_MODE) => {
                self.send_command(
                    now,
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
                Phase::Arming
            }
            (Phase::Arming, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) => match stack {
                Stack::Px4 => Phase::Climbing,
                Stack::ArduPilot => {
                    let h = self.config.takeoff_height as f32;
                    self.send_command(
                        now,
                        MavCmd::MAV_CMD_NAV_TAKEOFF,
                        [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, h],
                    );
                    Phase::TakingOff
                }
            },
            (Phase::TakingOff, MavCmd::MAV_CMD_NAV_TAKEOFF) => Phase::Climbing,
            (phase, _) => phase.clone(),
        };
    }

    fn send_command(&mut self, now: f64, command: MavCmd, params: [f32; 7]) {
        self.pending = Some(Pending {
            command,
            params,
            sent_at: now,
            tries: 1,
        });
        self.push_command(command, params, 0);
    }

    fn push_command(&mut self, command: MavCmd, params: [f32; 7], confirmation: u8) {
        let (target_system, target_component) = self.target.unwrap_or((1, 1));
        let [param1, param2, param3, param4, param5, param6, param7] = params;
        self.outbox
            .push_back(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1,
                param2,
                param3,
                param4,
                param5,
                param6,
                param7,
                command,
                target_system,
                target_component,
                confirmation,
            }));
    }

    /// Acts at `now` on the safety core's command; called at the setpoint rate.
    /// `agent_alive`: the agent's setpoints flow (the take-off waits for them).
    pub fn step(&mut self, now: f64, command: Command, agent_alive: bool) {
        self.own_heartbeat(now);
        self.retry_pending(now);
        if self.target.is_none() {
            return;
        }
        let stack = self.stack.unwrap_or(Stack::Px4);
        // Emergencies and the watchdog's landing reach every phase.
        match command {
            Command::MotorCut
                if self.phase != Phase::MotorsCut
                    && (self.state.armed || self.phase != Phase::Landed) =>
            {
                self.send_command(
                    now,
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [0.0, FORCE_DISARM_MAGIC, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
                self.phase = Phase::MotorsCut;
                return;
            }
            Command::Land
                if !matches!(
                    self.phase,
                    Phase::Landing | Phase::Landed | Phase::MotorsCut
                ) =>
            {
                if self.state.armed
                    || matches!(
                        self.phase,
                        Phase::Climbing | Phase::TakingOff | Phase::Flying | Phase::PilotOverride
                    )
                {
                    // NaN latitude and longitude: here (PX4); ArduPilot takes 0 for here.
                    let here = match stack {
                        Stack::Px4 => f32::NAN,
                        Stack::ArduPilot => 0.0,
                    };
                    self.send_command(
                        now,
                        MavCmd::MAV_CMD_NAV_LAND,
                        [0.0, 0.0, 0.0, f32::NAN, here, here, 0.0],
                    );
                    self.phase = Phase::Landing;
                } else {
                    // Still on the ground: the take-off is called off.
                    self.pending = None;
                    self.phase = Phase::Landed;
                }
                return;
            }
            _ => {}
        }
        let period = 1.0 / self.config.setpoint_rate;
        // The caller steps at the setpoint rate, and its ticks jitter: a tick a little
        // early is still the next one (a tolerance of a hair skipped every other tick).
        let stream_due = self.last_stream.is_none_or(|t| now - t >= period * 0.5);
        match self.phase.clone() {
            Phase::WaitingForAgent => {
                if let (Some(p), true) = (self.state.position, agent_alive) {
                    self.takeoff_point = Some(p + Vec3::new(0.0, 0.0, self.config.takeoff_height));
                    self.phase = match stack {
                        Stack::Px4 => Phase::Prestreaming { since: now },
                        Stack::ArduPilot => {
                            self.send_command(
                                now,
                                MavCmd::MAV_CMD_DO_SET_MODE,
                                [1.0, ARDUPILOT_GUIDED as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                            );
                            Phase::SwitchingMode
                        }
                    };
                }
            }
            Phase::Prestreaming { since } => {
                if stream_due {
                    self.stream_takeoff(now);
                }
                if now - since >= PX4_PRESTREAM_S {
                    self.send_command(
                        now,
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        [1.0, PX4_MAIN_MODE_OFFBOARD as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                    );
                    self.phase = Phase::SwitchingMode;
                }
            }
            Phase::SwitchingMode | Phase::Arming | Phase::Climbing if stack == Stack::Px4 => {
                if stream_due {
                    self.stream_takeoff(now);
                }
                if self.phase == Phase::Climbing && self.climbed() {
                    self.phase = Phase::Flying;
                }
            }
            Phase::Climbing if self.climbed() => self.phase = Phase::Flying,
            Phase::Flying if stream_due => match command {
                Command::Track { position, velocity } => {
                    self.stream(now, position, velocity, TYPE_MASK_TRACK)
                }
                Command::Hold { position } => {
                    self.stream(now, position, Vec3::zeros(), TYPE_MASK_HOLD)
                }
                Command::Idle => {
                    if let Some(p) = self.takeoff_point {
                        self.stream(now, p, Vec3::zeros(), TYPE_MASK_HOLD);
                    }
                }
                Command::Land | Command::MotorCut => {}
            },
            _ => {}
        }
    }

    fn climbed(&self) -> bool {
        match (self.state.position, self.takeoff_point) {
            (Some(p), Some(t)) => p.z >= t.z - 0.1 * self.config.takeoff_height.max(1.0),
            _ => false,
        }
    }

    fn stream_takeoff(&mut self, now: f64) {
        if let Some(p) = self.takeoff_point {
            self.stream(now, p, Vec3::zeros(), TYPE_MASK_HOLD);
        }
    }

    /// One SET_POSITION_TARGET_LOCAL_NED from a swarm-frame position and velocity.
    fn stream(&mut self, now: f64, position: Vec3, velocity: Vec3, mask: u16) {
        let (target_system, target_component) = self.target.unwrap_or((1, 1));
        let p = enu_to_ned(position - self.origin);
        let v = enu_to_ned(velocity);
        self.outbox
            .push_back(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
                SET_POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms: boot_ms(now),
                    x: p.x as f32,
                    y: p.y as f32,
                    z: p.z as f32,
                    vx: v.x as f32,
                    vy: v.y as f32,
                    vz: v.z as f32,
                    afx: 0.0,
                    afy: 0.0,
                    afz: 0.0,
                    yaw: self.yaw_ned,
                    yaw_rate: 0.0,
                    type_mask: PositionTargetTypemask::from_bits_truncate(mask),
                    target_system,
                    target_component,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                },
            ));
        self.last_stream = Some(now);
    }

    /// A motion-capture pose for an autopilot that fuses it, as VISION_POSITION_ESTIMATE
    /// or ODOMETRY (local NED, FRD body) in the vehicle's local frame.
    pub fn forward_mocap(&mut self, now: f64, pose: &MocapPose, odometry: bool) {
        if !pose.is_finite() {
            return;
        }
        let p = enu_to_ned(pose.position - self.origin);
        let [w, x, y, z] = pose.attitude;
        let q = attitude_enu_flu_to_ned_frd(&Quaternion { w, x, y, z });
        let usec = (now * 1e6) as u64;
        let message = if odometry {
            let mut covariance = [0.0f32; 21];
            covariance[0] = f32::NAN; // unknown
            MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: usec,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                q: [q.w as f32, q.x as f32, q.y as f32, q.z as f32],
                vx: f32::NAN,
                vy: f32::NAN,
                vz: f32::NAN,
                rollspeed: f32::NAN,
                pitchspeed: f32::NAN,
                yawspeed: f32::NAN,
                pose_covariance: covariance,
                velocity_covariance: covariance,
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            })
        } else {
            let (roll, pitch, yaw) = q.euler();
            MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
                usec,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: yaw as f32,
            })
        };
        self.outbox.push_back(message);
    }

    fn own_heartbeat(&mut self, now: f64) {
        if self.last_own_heartbeat.is_some_and(|t| now - t < 1.0) {
            return;
        }
        self.last_own_heartbeat = Some(now);
        self.outbox.push_back(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }));
    }

    fn retry_pending(&mut self, now: f64) {
        let Some(p) = &mut self.pending else { return };
        if now - p.sent_at < COMMAND_RETRY_S {
            return;
        }
        if p.tries >= COMMAND_TRIES {
            let command = p.command;
            self.pending = None;
            tracing::warn!(?command, "command not acknowledged");
            if command == MavCmd::MAV_CMD_NAV_LAND
                || command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM && self.phase == Phase::MotorsCut
            {
                // Never give up on landing or cutting: keep asking.
                self.send_command(now, command, self.last_params(command));
            } else {
                self.phase = Phase::Failed(format!("{command:?} not acknowledged"));
            }
            return;
        }
        p.tries += 1;
        p.sent_at = now;
        let (command, params, confirmation) = (p.command, p.params, (p.tries - 1).min(255) as u8);
        self.push_command(command, params, confirmation);
    }

    fn last_params(&self, command: MavCmd) -> [f32; 7] {
        match command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                [0.0, FORCE_DISARM_MAGIC, 0.0, 0.0, 0.0, 0.0, 0.0]
            }
            _ => {
                let here = if self.stack == Some(Stack::ArduPilot) {
                    0.0
                } else {
                    f32::NAN
                };
                [0.0, 0.0, 0.0, f32::NAN, here, here, 0.0]
            }
        }
    }
}

fn vec(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(f64::from(x), f64::from(y), f64::from(z))
}

fn boot_ms(now: f64) -> u32 {
    ((now.max(0.0) * 1000.0) as u64 % (u64::from(u32::MAX) + 1)) as u32
}
