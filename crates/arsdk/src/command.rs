//! ARCommands: a 4-byte id (project u8, class u8, command u16 little-endian) and the
//! arguments in the XML's order, little-endian; enums are 4 bytes, strings end in NUL.
//! Ids and layouts from Parrot's `ardrone3.xml` (project 1) and `common.xml` (project 0).

use thiserror::Error;

use crate::network::OutBuffer;

/// The id of a command or state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CommandId {
    pub project: u8,
    pub class: u8,
    pub command: u16,
}

const fn id(project: u8, class: u8, command: u16) -> CommandId {
    CommandId {
        project,
        class,
        command,
    }
}

pub const ARDRONE3: u8 = 1;
pub const COMMON: u8 = 0;

pub const FLAT_TRIM: CommandId = id(ARDRONE3, 0, 0);
pub const TAKE_OFF: CommandId = id(ARDRONE3, 0, 1);
pub const PCMD: CommandId = id(ARDRONE3, 0, 2);
pub const LANDING: CommandId = id(ARDRONE3, 0, 3);
pub const EMERGENCY: CommandId = id(ARDRONE3, 0, 4);
pub const MAX_ALTITUDE: CommandId = id(ARDRONE3, 2, 0);
pub const MAX_TILT: CommandId = id(ARDRONE3, 2, 1);
pub const MAX_VERTICAL_SPEED: CommandId = id(ARDRONE3, 11, 0);
pub const MAX_ROTATION_SPEED: CommandId = id(ARDRONE3, 11, 1);
pub const ALL_SETTINGS: CommandId = id(COMMON, 2, 0);
pub const ALL_STATES: CommandId = id(COMMON, 4, 0);
pub const CURRENT_DATE: CommandId = id(COMMON, 4, 1);
pub const CURRENT_TIME: CommandId = id(COMMON, 4, 2);

pub const FLYING_STATE_CHANGED: CommandId = id(ARDRONE3, 4, 1);
pub const ALERT_STATE_CHANGED: CommandId = id(ARDRONE3, 4, 2);
pub const POSITION_CHANGED: CommandId = id(ARDRONE3, 4, 4);
pub const SPEED_CHANGED: CommandId = id(ARDRONE3, 4, 5);
pub const ATTITUDE_CHANGED: CommandId = id(ARDRONE3, 4, 6);
pub const ALTITUDE_CHANGED: CommandId = id(ARDRONE3, 4, 8);
pub const ALL_SETTINGS_CHANGED: CommandId = id(COMMON, 3, 0);
pub const ALL_STATES_CHANGED: CommandId = id(COMMON, 5, 0);
pub const BATTERY_STATE_CHANGED: CommandId = id(COMMON, 5, 1);

/// The longest string argument accepted (dates and times are 10 to 12 characters).
pub const MAX_STRING_LEN: usize = 256;

/// A piloting command: attitude and climb rate as percentages of the drone's limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pcmd {
    /// 1: roll and pitch are used; 0: the drone holds its position (hover).
    pub flag: u8,
    /// Percent of the max tilt, positive to the right.
    pub roll: i8,
    /// Percent of the max tilt, positive nose down (forward).
    pub pitch: i8,
    /// Percent of the max rotation speed, positive clockwise (seen from above).
    pub yaw: i8,
    /// Percent of the max vertical speed, positive up.
    pub gaz: i8,
    pub timestamp: u32,
}

/// What a controller sends.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    FlatTrim,
    TakeOff,
    Pcmd(Pcmd),
    Landing,
    /// Motors off at once: the drone falls.
    Emergency,
    /// Max altitude (m).
    MaxAltitude(f32),
    /// Max tilt (degrees): PCMD's 100 % of roll and pitch.
    MaxTilt(f32),
    /// Max vertical speed (m/s): PCMD's 100 % of gaz.
    MaxVerticalSpeed(f32),
    /// Max yaw rate (degrees/s): PCMD's 100 % of yaw.
    MaxRotationSpeed(f32),
    /// Asks for every setting (answered by the settings, then AllSettingsChanged).
    AllSettings,
    /// Asks for every state (answered by the states, then AllStatesChanged).
    AllStates,
    /// ISO 8601 date, `2026-12-18`.
    CurrentDate(String),
    /// ISO 8601 time, `T041131+0000`.
    CurrentTime(String),
}

/// The flight state of `FlyingStateChanged`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlyingState {
    Landed,
    TakingOff,
    Hovering,
    Flying,
    Landing,
    Emergency,
    UserTakeOff,
    MotorRamping,
    EmergencyLanding,
    /// A value this version does not know.
    Other(u32),
}

impl FlyingState {
    pub fn from_u32(v: u32) -> Self {
        match v {
            0 => Self::Landed,
            1 => Self::TakingOff,
            2 => Self::Hovering,
            3 => Self::Flying,
            4 => Self::Landing,
            5 => Self::Emergency,
            6 => Self::UserTakeOff,
            7 => Self::MotorRamping,
            8 => Self::EmergencyLanding,
            other => Self::Other(other),
        }
    }

    pub fn to_u32(self) -> u32 {
        match self {
            Self::Landed => 0,
            Self::TakingOff => 1,
            Self::Hovering => 2,
            Self::Flying => 3,
            Self::Landing => 4,
            Self::Emergency => 5,
            Self::UserTakeOff => 6,
            Self::MotorRamping => 7,
            Self::EmergencyLanding => 8,
            Self::Other(v) => v,
        }
    }

    /// In the air and taking piloting commands.
    pub fn airborne(self) -> bool {
        matches!(self, Self::Hovering | Self::Flying)
    }
}

/// What the drone reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum State {
    FlyingStateChanged(FlyingState),
    /// `none`, `user`, `cut_out`, `critical_battery`, `low_battery`, `too_much_angle`.
    AlertStateChanged(u32),
    /// GPS position (degrees, m); 500 when the drone has no fix.
    PositionChanged {
        latitude: f64,
        longitude: f64,
        altitude: f64,
    },
    /// NED velocity (m/s).
    SpeedChanged {
        north: f32,
        east: f32,
        down: f32,
    },
    /// Roll, pitch, yaw (rad), NED.
    AttitudeChanged {
        roll: f32,
        pitch: f32,
        yaw: f32,
    },
    /// Height above the take-off point (m).
    AltitudeChanged(f64),
    /// Percent.
    BatteryStateChanged(u8),
    AllStatesChanged,
    AllSettingsChanged,
}

/// A received command: one this crate reads, or one it skips.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StateMessage {
    Known(State),
    Unknown(CommandId),
}

#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum CommandError {
    #[error("{have} bytes, a command id needs 4")]
    NoId { have: usize },
    #[error("{id:?}: the arguments need {need} bytes, {have} are there")]
    Truncated {
        id: CommandId,
        need: usize,
        have: usize,
    },
    #[error("{id:?}: a string argument without its NUL within {MAX_STRING_LEN} bytes")]
    BadString { id: CommandId },
}

impl Command {
    pub fn id(&self) -> CommandId {
        match self {
            Self::FlatTrim => FLAT_TRIM,
            Self::TakeOff => TAKE_OFF,
            Self::Pcmd(_) => PCMD,
            Self::Landing => LANDING,
            Self::Emergency => EMERGENCY,
            Self::MaxAltitude(_) => MAX_ALTITUDE,
            Self::MaxTilt(_) => MAX_TILT,
            Self::MaxVerticalSpeed(_) => MAX_VERTICAL_SPEED,
            Self::MaxRotationSpeed(_) => MAX_ROTATION_SPEED,
            Self::AllSettings => ALL_SETTINGS,
            Self::AllStates => ALL_STATES,
            Self::CurrentDate(_) => CURRENT_DATE,
            Self::CurrentTime(_) => CURRENT_TIME,
        }
    }

    /// The buffer the Bebop expects it on, as pyparrot and Parrot's SDK send it:
    /// PCMD unacknowledged (it is repeated anyway), Emergency on the high-priority
    /// buffer, everything else acknowledged.
    pub fn buffer(&self) -> OutBuffer {
        match self {
            Self::Pcmd(_) => OutBuffer::NonAck,
            Self::Emergency => OutBuffer::Emergency,
            _ => OutBuffer::Ack,
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(16);
        put_id(&mut out, self.id());
        match self {
            Self::Pcmd(p) => {
                out.push(p.flag);
                out.extend_from_slice(&[p.roll as u8, p.pitch as u8, p.yaw as u8, p.gaz as u8]);
                out.extend_from_slice(&p.timestamp.to_le_bytes());
            }
            Self::MaxAltitude(v)
            | Self::MaxTilt(v)
            | Self::MaxVerticalSpeed(v)
            | Self::MaxRotationSpeed(v) => out.extend_from_slice(&v.to_le_bytes()),
            Self::CurrentDate(s) | Self::CurrentTime(s) => {
                out.extend(s.bytes().filter(|&b| b != 0).take(MAX_STRING_LEN - 1));
                out.push(0);
            }
            _ => {}
        }
        out
    }

    /// Reads a command (the drone's side; for tests and tools). Unknown ids are `None`.
    pub fn decode(bytes: &[u8]) -> Result<Option<Self>, CommandError> {
        let (id, mut args) = Args::new(bytes)?;
        Ok(Some(match id {
            FLAT_TRIM => Self::FlatTrim,
            TAKE_OFF => Self::TakeOff,
            LANDING => Self::Landing,
            EMERGENCY => Self::Emergency,
            PCMD => Self::Pcmd(Pcmd {
                flag: args.u8()?,
                roll: args.u8()? as i8,
                pitch: args.u8()? as i8,
                yaw: args.u8()? as i8,
                gaz: args.u8()? as i8,
                timestamp: args.u32()?,
            }),
            MAX_ALTITUDE => Self::MaxAltitude(args.f32()?),
            MAX_TILT => Self::MaxTilt(args.f32()?),
            MAX_VERTICAL_SPEED => Self::MaxVerticalSpeed(args.f32()?),
            MAX_ROTATION_SPEED => Self::MaxRotationSpeed(args.f32()?),
            ALL_SETTINGS => Self::AllSettings,
            ALL_STATES => Self::AllStates,
            CURRENT_DATE => Self::CurrentDate(args.string()?),
            CURRENT_TIME => Self::CurrentTime(args.string()?),
            _ => return Ok(None),
        }))
    }
}

impl State {
    pub fn id(&self) -> CommandId {
        match self {
            Self::FlyingStateChanged(_) => FLYING_STATE_CHANGED,
            Self::AlertStateChanged(_) => ALERT_STATE_CHANGED,
            Self::PositionChanged { .. } => POSITION_CHANGED,
            Self::SpeedChanged { .. } => SPEED_CHANGED,
            Self::AttitudeChanged { .. } => ATTITUDE_CHANGED,
            Self::AltitudeChanged(_) => ALTITUDE_CHANGED,
            Self::BatteryStateChanged(_) => BATTERY_STATE_CHANGED,
            Self::AllStatesChanged => ALL_STATES_CHANGED,
            Self::AllSettingsChanged => ALL_SETTINGS_CHANGED,
        }
    }

    /// The drone's encoding (for stand-ins and round trips).
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(32);
        put_id(&mut out, self.id());
        match *self {
            Self::FlyingStateChanged(s) => out.extend_from_slice(&s.to_u32().to_le_bytes()),
            Self::AlertStateChanged(s) => out.extend_from_slice(&s.to_le_bytes()),
            Self::PositionChanged {
                latitude,
                longitude,
                altitude,
            } => {
                for v in [latitude, longitude, altitude] {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            Self::SpeedChanged { north, east, down } => {
                for v in [north, east, down] {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            Self::AttitudeChanged { roll, pitch, yaw } => {
                for v in [roll, pitch, yaw] {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            Self::AltitudeChanged(v) => out.extend_from_slice(&v.to_le_bytes()),
            Self::BatteryStateChanged(p) => out.push(p),
            Self::AllStatesChanged | Self::AllSettingsChanged => {}
        }
        out
    }

    /// Reads a state. Commands this crate does not read are `Unknown`, not errors;
    /// arguments after the known ones (a newer firmware's) are ignored.
    pub fn decode(bytes: &[u8]) -> Result<StateMessage, CommandError> {
        let (id, mut a) = Args::new(bytes)?;
        let state = match id {
            FLYING_STATE_CHANGED => Self::FlyingStateChanged(FlyingState::from_u32(a.u32()?)),
            ALERT_STATE_CHANGED => Self::AlertStateChanged(a.u32()?),
            POSITION_CHANGED => Self::PositionChanged {
                latitude: a.f64()?,
                longitude: a.f64()?,
                altitude: a.f64()?,
            },
            SPEED_CHANGED => Self::SpeedChanged {
                north: a.f32()?,
                east: a.f32()?,
                down: a.f32()?,
            },
            ATTITUDE_CHANGED => Self::AttitudeChanged {
                roll: a.f32()?,
                pitch: a.f32()?,
                yaw: a.f32()?,
            },
            ALTITUDE_CHANGED => Self::AltitudeChanged(a.f64()?),
            BATTERY_STATE_CHANGED => Self::BatteryStateChanged(a.u8()?),
            ALL_STATES_CHANGED => Self::AllStatesChanged,
            ALL_SETTINGS_CHANGED => Self::AllSettingsChanged,
            other => return Ok(StateMessage::Unknown(other)),
        };
        Ok(StateMessage::Known(state))
    }
}

fn put_id(out: &mut Vec<u8>, id: CommandId) {
    out.push(id.project);
    out.push(id.class);
    out.extend_from_slice(&id.command.to_le_bytes());
}

/// A bounds-checked reader over a command's arguments.
struct Args<'a> {
    id: CommandId,
    rest: &'a [u8],
    /// Bytes read so far (for the error's `need`).
    read: usize,
}

impl<'a> Args<'a> {
    fn new(bytes: &'a [u8]) -> Result<(CommandId, Self), CommandError> {
        let Some((head, rest)) = bytes.split_first_chunk::<4>() else {
            return Err(CommandError::NoId { have: bytes.len() });
        };
        let id = id(head[0], head[1], u16::from_le_bytes([head[2], head[3]]));
        Ok((id, Self { id, rest, read: 0 }))
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], CommandError> {
        let Some((head, rest)) = self.rest.split_first_chunk::<N>() else {
            return Err(CommandError::Truncated {
                id: self.id,
                need: self.read + N,
                have: self.read + self.rest.len(),
            });
        };
        self.rest = rest;
        self.read += N;
        Ok(*head)
    }

    fn u8(&mut self) -> Result<u8, CommandError> {
        Ok(self.take::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, CommandError> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32, CommandError> {
        Ok(f32::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64, CommandError> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn string(&mut self) -> Result<String, CommandError> {
        let window = &self.rest[..self.rest.len().min(MAX_STRING_LEN)];
        let end = window
            .iter()
            .position(|&b| b == 0)
            .ok_or(CommandError::BadString { id: self.id })?;
        let s = std::str::from_utf8(&window[..end])
            .map_err(|_| CommandError::BadString { id: self.id })?
            .to_string();
        self.rest = &self.rest[end + 1..];
        self.read += end + 1;
        Ok(s)
    }
}

/// `CurrentDate` and `CurrentTime` for a Unix time (UTC), as FreeFlight sends them at
/// connection: `2026-12-18` and `T041131+0000`.
pub fn date_time(unix_s: i64) -> (Command, Command) {
    let days = unix_s.div_euclid(86_400);
    let secs = unix_s.rem_euclid(86_400);
    let (y, m, d) = civil_from_days(days);
    (
        Command::CurrentDate(format!("{y:04}-{m:02}-{d:02}")),
        Command::CurrentTime(format!(
            "T{:02}{:02}{:02}+0000",
            secs / 3600,
            secs / 60 % 60,
            secs % 60
        )),
    )
}

/// The proleptic Gregorian date of a day count since 1970-01-01 (Howard Hinnant's
/// algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn piloting_commands_have_the_xml_ids_and_layout() {
        assert_eq!(Command::TakeOff.encode(), [1, 0, 1, 0]);
        assert_eq!(Command::Landing.encode(), [1, 0, 3, 0]);
        assert_eq!(Command::Emergency.encode(), [1, 0, 4, 0]);
        let pcmd = Command::Pcmd(Pcmd {
            flag: 1,
            roll: -5,
            pitch: 20,
            yaw: 0,
            gaz: -100,
            timestamp: 0x0102_0304,
        });
        assert_eq!(
            pcmd.encode(),
            [1, 0, 2, 0, 1, 0xfb, 20, 0, 0x9c, 4, 3, 2, 1]
        );
        assert_eq!(Command::decode(&pcmd.encode()), Ok(Some(pcmd)));
        assert_eq!(Command::AllStates.encode(), [0, 4, 0, 0]);
        assert_eq!(Command::AllStates.buffer(), OutBuffer::Ack);
        assert_eq!(Command::Emergency.buffer(), OutBuffer::Emergency);
    }

    #[test]
    fn states_decode_and_unknown_ones_are_skipped() {
        let flying = [1, 4, 1, 0, 3, 0, 0, 0];
        assert_eq!(
            State::decode(&flying),
            Ok(StateMessage::Known(State::FlyingStateChanged(
                FlyingState::Flying
            )))
        );
        assert_eq!(
            State::decode(&[0, 5, 1, 0, 87]),
            Ok(StateMessage::Known(State::BatteryStateChanged(87)))
        );
        assert_eq!(
            State::decode(&[1, 25, 3, 0, 9, 9]),
            Ok(StateMessage::Unknown(id(1, 25, 3)))
        );
        assert_eq!(
            State::decode(&[1, 4, 5, 0, 0, 0]),
            Err(CommandError::Truncated {
                id: SPEED_CHANGED,
                need: 4,
                have: 2
            })
        );
        assert_eq!(State::decode(&[1, 4]), Err(CommandError::NoId { have: 2 }));
    }

    #[test]
    fn date_and_time_are_iso_8601() {
        // 2026-12-18T04:11:31Z.
        let (date, time) = date_time(1_797_567_091);
        assert_eq!(date, Command::CurrentDate("2026-12-18".into()));
        assert_eq!(time, Command::CurrentTime("T041131+0000".into()));
        assert_eq!(date_time(0).0, Command::CurrentDate("1970-01-01".into()));
        assert_eq!(
            date_time(951_782_400).0,
            Command::CurrentDate("2000-02-29".into())
        );
        let encoded = time.encode();
        assert_eq!(encoded.last(), Some(&0));
        assert_eq!(Command::decode(&encoded), Ok(Some(time)));
    }
}
