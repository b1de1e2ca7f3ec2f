//! One Bebop's session as a sans-IO state machine, like the MAVLink session
//! (`autopilot::vehicle`): the caller does the discovery handshake and tells the session
//! ([`BebopSession::on_connected`]), hands it every datagram with the time, asks it to
//! act on the safety core's [`Command`] at the PCMD rate, and sends what
//! [`BebopSession::poll_transmit`] gives to the drone's c2d port.
//!
//! The flight: connected (date, time, settings and a request for every state) -> wait
//! for the first motion-capture pose and the agent's first setpoint -> TakeOff -> the
//! drone reports hovering -> climb to the take-off height on the velocity loop ->
//! flying: PCMD from [`control::track`] at every step, hover (flag 0) while the safety
//! core holds or the pose is stale. Land: Landing, repeated until the drone reports
//! landing; motor cut: Emergency at every step until the drone reports it.
//!
//! Without any frame from the drone for `link_timeout` the link is lost: the session
//! waits for a new handshake (the Bebop hovers on its own without PCMD, and lands after
//! its own timeout); once connected again it goes on from the flying state the drone
//! reports.

use arsdk::command::{Command as ArCommand, State, StateMessage, date_time};
use arsdk::network::{D2C_ACK, D2C_NON_ACK, Network, NetworkConfig, NetworkCounters};
use arsdk::{FlyingState, Pcmd};
use geom::Vec3;

use super::control::{self, Measured};
use crate::config::BebopConfig;
use crate::safety::Command;

/// Seconds before an unanswered TakeOff is sent again.
pub const TAKEOFF_RETRY_S: f64 = 3.0;
/// Seconds before a Landing the drone did not act on is sent again.
pub const LANDING_RETRY_S: f64 = 1.0;
/// Height error (m) under which the climb after take-off is over.
pub const CLIMB_TOLERANCE: f64 = 0.15;
/// Seconds of climbing after which the drone flies anyway (the agent's setpoints then
/// bring it where it is needed; a drone that cannot climb is not kept waiting).
pub const CLIMB_TIMEOUT_S: f64 = 8.0;

/// Where the session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// No handshake yet (or since the link was lost).
    Discovering,
    /// Connected; waiting for the pose and the agent's first setpoint.
    WaitingForAgent,
    TakingOff,
    /// Airborne, on the way to the take-off height.
    Climbing,
    Flying,
    Landing,
    Landed,
    MotorsCut,
    /// No frame from the drone for `link_timeout`; a new handshake is due.
    LinkLost,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Discovering => "discovering",
            Phase::WaitingForAgent => "waiting-for-agent",
            Phase::TakingOff => "taking-off",
            Phase::Climbing => "climbing",
            Phase::Flying => "flying",
            Phase::Landing => "landing",
            Phase::Landed => "landed",
            Phase::MotorsCut => "motors-cut",
            Phase::LinkLost => "link-lost",
        }
    }
}

/// What the drone last said about itself.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DroneState {
    pub flying: Option<FlyingState>,
    pub battery_percent: Option<u8>,
    /// The drone's own NED velocity (m/s) and attitude (rad).
    pub speed_ned: Option<[f32; 3]>,
    pub attitude: Option<[f32; 3]>,
    /// Height above the take-off point (m).
    pub altitude: Option<f64>,
}

/// The drone's commands this session did not use or could not read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CommandCounters {
    pub unknown: u64,
    pub malformed: u64,
    pub handshakes: u64,
    pub link_losses: u64,
    pub takeoffs_sent: u64,
}

pub struct BebopSession {
    config: BebopConfig,
    network: Network,
    phase: Phase,
    connected_at: Option<f64>,
    state: DroneState,
    takeoff_sent_at: Option<f64>,
    landing_sent_at: Option<f64>,
    takeoff_point: Option<Vec3>,
    climbing_since: Option<f64>,
    pcmd_sequence: u8,
    pub counters: CommandCounters,
}

impl BebopSession {
    pub fn new(config: BebopConfig) -> Self {
        Self {
            config,
            network: Network::new(NetworkConfig::default()),
            phase: Phase::Discovering,
            connected_at: None,
            state: DroneState::default(),
            takeoff_sent_at: None,
            landing_sent_at: None,
            takeoff_point: None,
            climbing_since: None,
            pcmd_sequence: 0,
            counters: CommandCounters::default(),
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn state(&self) -> &DroneState {
        &self.state
    }

    pub fn network_counters(&self) -> &NetworkCounters {
        &self.network.counters
    }

    /// The drone's motors may be running: what a shutdown must land first.
    pub fn airborne(&self) -> bool {
        let in_flight_phase = matches!(
            self.phase,
            Phase::TakingOff | Phase::Climbing | Phase::Flying | Phase::Landing
        );
        let motors_on = self
            .state
            .flying
            .is_some_and(|f| !matches!(f, FlyingState::Landed | FlyingState::Emergency));
        in_flight_phase || (motors_on && self.phase != Phase::Landed)
    }

    /// The drone flies and takes the agent's setpoints.
    pub fn ready(&self) -> bool {
        self.phase == Phase::Flying
    }

    /// A handshake is due.
    pub fn needs_discovery(&self) -> bool {
        self.connected_at.is_none()
    }

    pub fn link_up(&self, now: f64) -> bool {
        self.connected_at.is_some_and(|since| {
            let last = self.network.last_frame_at().map_or(since, |t| t.max(since));
            now - last <= self.config.link_timeout
        })
    }

    /// The handshake succeeded at `now` (`unix_s`: the wall clock, for the drone's date).
    pub fn on_connected(&mut self, now: f64, unix_s: i64) {
        self.network.reset();
        self.connected_at = Some(now);
        self.counters.handshakes += 1;
        let (date, time) = date_time(unix_s);
        let c = &self.config;
        for command in [
            date,
            time,
            ArCommand::MaxTilt(c.max_tilt_deg as f32),
            ArCommand::MaxVerticalSpeed(c.max_vertical_speed as f32),
            ArCommand::MaxRotationSpeed(c.max_yaw_rate_deg as f32),
            ArCommand::AllSettings,
            ArCommand::AllStates,
        ] {
            self.network.send(now, &command);
        }
        self.phase = match self.phase {
            // Back after a loss: the drone's flying state says where we are.
            Phase::LinkLost if self.state.flying.is_some_and(FlyingState::airborne) => {
                Phase::Flying
            }
            Phase::MotorsCut => Phase::MotorsCut,
            _ => Phase::WaitingForAgent,
        };
    }

    /// One datagram from the drone.
    pub fn handle_datagram(&mut self, now: f64, datagram: &[u8]) {
        // Bad frames are counted by the network layer.
        let _ = self.network.handle_datagram(now, datagram);
        while let Some(r) = self.network.poll_received() {
            if r.buffer != D2C_ACK && r.buffer != D2C_NON_ACK {
                continue;
            }
            match State::decode(&r.payload) {
                Ok(StateMessage::Known(s)) => self.on_state(s),
                Ok(StateMessage::Unknown(_)) => self.counters.unknown += 1,
                Err(_) => self.counters.malformed += 1,
            }
        }
    }

    fn on_state(&mut self, s: State) {
        match s {
            State::FlyingStateChanged(f) => self.state.flying = Some(f),
            State::BatteryStateChanged(p) => self.state.battery_percent = Some(p),
            State::SpeedChanged { north, east, down } => {
                self.state.speed_ned = Some([north, east, down])
            }
            State::AttitudeChanged { roll, pitch, yaw } => {
                self.state.attitude = Some([roll, pitch, yaw])
            }
            State::AltitudeChanged(a) => self.state.altitude = Some(a),
            State::AlertStateChanged(_)
            | State::PositionChanged { .. }
            | State::AllStatesChanged
            | State::AllSettingsChanged => {}
        }
    }

    /// Acts on the safety core's `command` at `now`. `measured`: the fresh
    /// motion-capture state (`None` when stale or missing); `agent_alive`: the agent's
    /// setpoints flow (the take-off waits for them).
    pub fn step(
        &mut self,
        now: f64,
        command: Command,
        measured: Option<&Measured>,
        agent_alive: bool,
    ) {
        if self.connected_at.is_none() {
            return;
        }
        if !self.link_up(now) {
            self.connected_at = None;
            self.counters.link_losses += 1;
            if self.phase != Phase::MotorsCut {
                self.phase = Phase::LinkLost;
            }
            return;
        }
        self.network.tick(now);
        let flying = self.state.flying;
        match command {
            Command::MotorCut => {
                self.phase = Phase::MotorsCut;
                // Repeated (it is not acknowledged) until the drone reports it.
                if !matches!(flying, Some(FlyingState::Emergency | FlyingState::Landed)) {
                    self.network.send(now, &ArCommand::Emergency);
                }
                return;
            }
            Command::Land => {
                self.land(now);
                return;
            }
            Command::Idle | Command::Hold { .. } | Command::Track { .. } => {}
        }
        match self.phase {
            Phase::Discovering | Phase::LinkLost => {}
            Phase::WaitingForAgent => {
                if flying.is_some_and(FlyingState::airborne) {
                    // Connected to a drone already in the air.
                    self.phase = Phase::Flying;
                } else if let Some(m) = measured.filter(|_| agent_alive) {
                    self.takeoff_point = Some(m.position);
                    self.take_off(now);
                }
            }
            Phase::TakingOff => {
                if flying.is_some_and(FlyingState::airborne) {
                    self.phase = Phase::Climbing;
                    self.climbing_since = Some(now);
                } else if self
                    .takeoff_sent_at
                    .is_some_and(|t| now - t >= TAKEOFF_RETRY_S)
                    && matches!(flying, None | Some(FlyingState::Landed))
                {
                    self.take_off(now);
                }
            }
            Phase::Climbing => {
                if self
                    .climbing_since
                    .is_some_and(|t| now - t >= CLIMB_TIMEOUT_S)
                {
                    self.phase = Phase::Flying;
                }
                let pcmd = match (measured, self.takeoff_point) {
                    (Some(m), Some(p)) => {
                        let target = Vec3::new(p.x, p.y, self.config.takeoff_height);
                        if (m.position.z - target.z).abs() < CLIMB_TOLERANCE {
                            self.phase = Phase::Flying;
                        }
                        control::track(&self.config, target, Vec3::zeros(), self.heading(), m)
                    }
                    _ => control::hover(),
                };
                self.send_pcmd(now, pcmd);
            }
            Phase::Flying => {
                if matches!(flying, Some(FlyingState::Landed)) {
                    self.phase = Phase::Landed;
                    return;
                }
                let pcmd = match (command, measured) {
                    (Command::Track { position, velocity }, Some(m)) => {
                        control::track(&self.config, position, velocity, self.heading(), m)
                    }
                    _ => control::hover(),
                };
                self.send_pcmd(now, pcmd);
            }
            Phase::Landing => {
                if matches!(flying, Some(FlyingState::Landed)) {
                    self.phase = Phase::Landed;
                }
            }
            Phase::Landed | Phase::MotorsCut => {}
        }
    }

    fn heading(&self) -> f64 {
        self.config.yaw_deg.to_radians()
    }

    fn take_off(&mut self, now: f64) {
        self.network.send(now, &ArCommand::TakeOff);
        self.takeoff_sent_at = Some(now);
        self.counters.takeoffs_sent += 1;
        self.phase = Phase::TakingOff;
    }

    fn land(&mut self, now: f64) {
        let flying = self.state.flying;
        if matches!(flying, Some(FlyingState::Landed)) && self.phase != Phase::TakingOff {
            self.phase = Phase::Landed;
            return;
        }
        if self.phase == Phase::MotorsCut {
            return;
        }
        let acted = matches!(
            flying,
            Some(FlyingState::Landing | FlyingState::EmergencyLanding)
        );
        let due = self
            .landing_sent_at
            .is_none_or(|t| now - t >= LANDING_RETRY_S);
        if self.phase != Phase::Landing || (due && !acted) {
            self.network.send_first(now, &ArCommand::Landing);
            self.landing_sent_at = Some(now);
        }
        self.phase = Phase::Landing;
    }

    fn send_pcmd(&mut self, now: f64, mut pcmd: Pcmd) {
        // ARSDK's timestampAndSeqNum: milliseconds in the low 24 bits, a sequence
        // number in the high 8.
        self.pcmd_sequence = self.pcmd_sequence.wrapping_add(1);
        let ms = ((now * 1000.0) as u64 & 0x00ff_ffff) as u32;
        pcmd.timestamp = ms | (u32::from(self.pcmd_sequence) << 24);
        self.network.send(now, &ArCommand::Pcmd(pcmd));
    }

    /// The next datagram for the drone.
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.network.poll_transmit()
    }
}

#[cfg(test)]
mod tests {
    use arsdk::frame::{DataType, Frame, decode_one};

    use super::*;

    fn state_frame(sequence: u8, s: State) -> Vec<u8> {
        Frame {
            data_type: DataType::DataWithAck,
            buffer: D2C_ACK,
            sequence,
            payload: &s.encode(),
        }
        .to_bytes()
    }

    fn sent(s: &mut BebopSession) -> Vec<(u8, Option<ArCommand>)> {
        std::iter::from_fn(|| s.poll_transmit())
            .map(|b| {
                let (f, _) = decode_one(&b).unwrap();
                (f.buffer, ArCommand::decode(f.payload).ok().flatten())
            })
            .collect()
    }

    fn measured(z: f64) -> Measured {
        Measured {
            position: Vec3::new(1.0, 1.0, z),
            velocity: Vec3::zeros(),
            yaw: 0.0,
        }
    }

    #[test]
    fn takes_off_once_pose_and_agent_are_there_then_climbs_and_flies() {
        let mut s = BebopSession::new(BebopConfig::default());
        s.on_connected(0.0, 0);
        let init = sent(&mut s);
        assert_eq!(init.len(), 1, "one acknowledged frame in flight");
        s.step(0.1, Command::Idle, None, true);
        s.step(0.2, Command::Idle, Some(&measured(0.0)), false);
        assert_eq!(s.phase(), Phase::WaitingForAgent);
        s.step(0.3, Command::Idle, Some(&measured(0.0)), true);
        assert_eq!(s.phase(), Phase::TakingOff);
        s.handle_datagram(
            0.5,
            &state_frame(1, State::FlyingStateChanged(FlyingState::Hovering)),
        );
        s.step(0.55, Command::Idle, Some(&measured(0.5)), true);
        assert_eq!(s.phase(), Phase::Climbing);
        let _ = sent(&mut s);
        s.step(0.6, Command::Idle, Some(&measured(0.5)), true);
        let climb = sent(&mut s);
        let pcmd = climb.iter().find_map(|(b, c)| match c {
            Some(ArCommand::Pcmd(p)) if *b == 10 => Some(*p),
            _ => None,
        });
        assert!(pcmd.is_some_and(|p| p.gaz > 0 && p.flag == 1), "{climb:?}");
        s.step(0.65, Command::Idle, Some(&measured(0.95)), true);
        assert!(s.ready());
    }

    #[test]
    fn the_link_is_lost_without_frames_and_comes_back_flying() {
        let mut s = BebopSession::new(BebopConfig::default());
        s.on_connected(0.0, 0);
        s.handle_datagram(
            0.5,
            &state_frame(1, State::FlyingStateChanged(FlyingState::Flying)),
        );
        s.step(1.0, Command::Idle, None, false);
        assert_eq!(s.phase(), Phase::Flying);
        s.step(2.4, Command::Idle, None, false);
        assert!(s.link_up(2.4));
        s.step(2.6, Command::Idle, None, false);
        assert_eq!(s.phase(), Phase::LinkLost);
        assert!(s.needs_discovery());
        s.on_connected(3.0, 0);
        assert_eq!(s.phase(), Phase::Flying);
        assert_eq!(s.counters.link_losses, 1);
    }

    #[test]
    fn land_and_motor_cut() {
        let mut s = BebopSession::new(BebopConfig::default());
        s.on_connected(0.0, 0);
        s.handle_datagram(
            0.1,
            &state_frame(1, State::FlyingStateChanged(FlyingState::Hovering)),
        );
        s.step(0.2, Command::Idle, None, false);
        assert_eq!(s.phase(), Phase::Flying);
        s.step(0.3, Command::Land, None, false);
        assert_eq!(s.phase(), Phase::Landing);
        s.step(0.4, Command::MotorCut, None, false);
        s.step(0.45, Command::MotorCut, None, false);
        let emergencies = sent(&mut s)
            .into_iter()
            .filter(|(b, c)| *b == 12 && *c == Some(ArCommand::Emergency))
            .count();
        assert_eq!(emergencies, 2);
        assert_eq!(s.phase(), Phase::MotorsCut);
    }
}
