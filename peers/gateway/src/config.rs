//! The gateway file (TOML): which agent, which vehicle and how to reach it, the safety
//! limits, motion capture. Unknown keys are errors; [`GatewayFile::validate`] names the
//! key path of a bad value.
//!
//! The agent's own file (`configs/agents/`) stays the one source of the drone's id,
//! swarm, clock epoch and workspace: the gateway file points to it, and the geofence is
//! that workspace unless the gateway file gives its own.

use std::path::{Path, PathBuf};

use geom::Vec3;
use serde::Deserialize;
use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GatewayFile {
    /// The agent file of the drone this gateway flies (relative to the gateway file).
    pub agent_file: PathBuf,
    pub vehicle: VehicleConfig,
    #[serde(default)]
    pub safety: SafetyConfig,
    #[serde(default)]
    pub geofence: GeofenceConfig,
    #[serde(default)]
    pub mocap: MocapConfig,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum VehicleConfig {
    Mavlink(MavlinkConfig),
    /// A Parrot Bebop 2 over its own protocol (ARSDK3 on Wi-Fi).
    Bebop(BebopConfig),
}

/// Which flight stack's conventions to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum StackChoice {
    /// From the autopilot's heartbeat: PX4 for `MAV_AUTOPILOT_PX4`, ArduPilot for
    /// `MAV_AUTOPILOT_ARDUPILOTMEGA`, and the PX4 (common offboard) conventions for
    /// `GENERIC` and any other.
    #[default]
    Auto,
    Px4,
    Ardupilot,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkConfig {
    /// `udpin:ADDR:PORT` (listen; the vehicle's address is learnt from its first
    /// datagram), `udpout:ADDR:PORT`, `tcpout:ADDR:PORT` or `serial:DEVICE:BAUD`.
    pub url: String,
    #[serde(default)]
    pub stack: StackChoice,
    /// Our system and component id (an onboard computer: 191, MAV_COMP_ID_ONBOARD_COMPUTER).
    #[serde(default = "default_system_id")]
    pub system_id: u8,
    #[serde(default = "default_component_id")]
    pub component_id: u8,
    /// Height above the take-off point (m) to climb to before the agent flies.
    #[serde(default = "default_takeoff_height")]
    pub takeoff_height: f64,
    /// Setpoints per second to the vehicle (PX4 leaves offboard below 2 Hz).
    #[serde(default = "default_setpoint_rate")]
    pub setpoint_rate: f64,
    /// The swarm-frame (ENU) position of the vehicle's local origin; zero when the
    /// vehicle fuses the motion capture (its local frame is then the swarm's).
    #[serde(default)]
    pub local_origin: [f64; 3],
    /// The vehicle's heading in flight, ENU degrees (counter-clockwise from east).
    #[serde(default)]
    pub yaw_deg: f64,
    /// A file with the 32-byte MAVLink 2 signing key (raw, or 64 hex digits); every
    /// message out is signed and unsigned ones in are rejected.
    #[serde(default)]
    pub signing_key: Option<PathBuf>,
    /// Seconds without a heartbeat before the link counts as lost.
    #[serde(default = "default_link_timeout")]
    pub link_timeout: f64,
}

/// A Parrot Bebop 2, flown by PCMD (attitude and climb-rate percentages) from a
/// velocity loop on the motion-capture pose.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BebopConfig {
    /// The drone's address (its own access point gives it 192.168.42.1).
    #[serde(default = "default_bebop_address")]
    pub address: String,
    /// The drone's TCP port for the discovery handshake.
    #[serde(default = "default_discovery_port")]
    pub discovery_port: u16,
    /// Our UDP port for the drone's frames (0: any free port, told in the handshake).
    #[serde(default = "default_d2c_port")]
    pub d2c_port: u16,
    /// Height (m, swarm frame) to climb to after the drone's own take-off.
    #[serde(default = "default_takeoff_height")]
    pub takeoff_height: f64,
    /// PCMD per second (Parrot's SDK sends 20).
    #[serde(default = "default_setpoint_rate")]
    pub pcmd_rate: f64,
    /// The tilt of 100 % roll or pitch (degrees), set on the drone at connection.
    #[serde(default = "default_max_tilt_deg")]
    pub max_tilt_deg: f64,
    /// The climb rate of 100 % gaz (m/s), set on the drone at connection.
    #[serde(default = "default_max_vertical_speed")]
    pub max_vertical_speed: f64,
    /// The yaw rate of 100 % yaw (degrees/s), set on the drone at connection.
    #[serde(default = "default_max_yaw_rate_deg")]
    pub max_yaw_rate_deg: f64,
    /// Velocity per metre of position error (1/s) added to the commanded velocity.
    #[serde(default = "default_position_gain")]
    pub position_gain: f64,
    /// Acceleration per m/s of velocity error (1/s), turned into tilt.
    #[serde(default = "default_velocity_gain")]
    pub velocity_gain: f64,
    /// Yaw rate per radian of heading error (1/s).
    #[serde(default = "default_yaw_gain")]
    pub yaw_gain: f64,
    /// The heading in flight, ENU degrees (counter-clockwise from east).
    #[serde(default)]
    pub yaw_deg: f64,
    /// Seconds without any frame from the drone before the link counts as lost.
    #[serde(default = "default_link_timeout")]
    pub link_timeout: f64,
}

fn default_bebop_address() -> String {
    "192.168.42.1".into()
}
fn default_discovery_port() -> u16 {
    44444
}
fn default_d2c_port() -> u16 {
    43210
}
fn default_max_tilt_deg() -> f64 {
    10.0
}
fn default_max_vertical_speed() -> f64 {
    1.0
}
fn default_max_yaw_rate_deg() -> f64 {
    90.0
}
fn default_position_gain() -> f64 {
    1.0
}
fn default_velocity_gain() -> f64 {
    2.0
}
fn default_yaw_gain() -> f64 {
    1.0
}

impl Default for BebopConfig {
    fn default() -> Self {
        Self {
            address: default_bebop_address(),
            discovery_port: default_discovery_port(),
            d2c_port: default_d2c_port(),
            takeoff_height: default_takeoff_height(),
            pcmd_rate: default_setpoint_rate(),
            max_tilt_deg: default_max_tilt_deg(),
            max_vertical_speed: default_max_vertical_speed(),
            max_yaw_rate_deg: default_max_yaw_rate_deg(),
            position_gain: default_position_gain(),
            velocity_gain: default_velocity_gain(),
            yaw_gain: default_yaw_gain(),
            yaw_deg: 0.0,
            link_timeout: default_link_timeout(),
        }
    }
}

fn default_system_id() -> u8 {
    1
}
fn default_component_id() -> u8 {
    191
}
fn default_takeoff_height() -> f64 {
    1.0
}
fn default_setpoint_rate() -> f64 {
    20.0
}
fn default_link_timeout() -> f64 {
    2.0
}

/// The watchdog and the clamps.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Seconds without a setpoint from the agent before the vehicle holds its position.
    #[serde(default = "default_hold_after")]
    pub hold_after: f64,
    /// Seconds without a setpoint before the vehicle lands (latched).
    #[serde(default = "default_land_after")]
    pub land_after: f64,
    /// Speed limit (m/s) on what the vehicle is told.
    #[serde(default = "default_max_speed")]
    pub max_speed: f64,
    /// Limit on the change of the commanded velocity (m/s^2).
    #[serde(default = "default_max_acceleration")]
    pub max_acceleration: f64,
    /// How far the position setpoint may lead the vehicle (m).
    #[serde(default = "default_leash")]
    pub leash: f64,
}

fn default_hold_after() -> f64 {
    0.4
}
fn default_land_after() -> f64 {
    2.5
}
fn default_max_speed() -> f64 {
    1.5
}
fn default_max_acceleration() -> f64 {
    3.0
}
fn default_leash() -> f64 {
    0.5
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            hold_after: default_hold_after(),
            land_after: default_land_after(),
            max_speed: default_max_speed(),
            max_acceleration: default_max_acceleration(),
            leash: default_leash(),
        }
    }
}

/// The box the vehicle's setpoints stay in (ENU, swarm frame), shrunk by `margin`.
/// Without `min`/`max` and `file`, the agent file's workspace.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct GeofenceConfig {
    pub min: Option<[f64; 3]>,
    pub max: Option<[f64; 3]>,
    /// A TOML file with `min` and `max` (relative to the gateway file).
    pub file: Option<PathBuf>,
    #[serde(default)]
    pub margin: f64,
}

/// Where the drone's pose comes from besides the vehicle, and whether the vehicle gets it.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct MocapConfig {
    #[serde(default)]
    pub source: MocapSource,
    /// What the vehicle is sent of each motion-capture pose.
    #[serde(default)]
    pub forward: MocapForward,
}

#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MocapSource {
    /// The vehicle's own estimate (`LOCAL_POSITION_NED`) is the pose.
    #[default]
    None,
    /// `MocapPose` samples on a Zenoh key (default `mocap/<agent>` of the swarm).
    Zenoh { key: Option<String> },
    /// OptiTrack Motive's NatNet stream, read by the gateway itself
    /// ([`crate::natnet_source`]): one rigid body, converted from Motive's y-up frame.
    Natnet(crate::natnet_source::NatNetConfig),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MocapForward {
    #[default]
    None,
    VisionPositionEstimate,
    Odometry,
}

/// A geofence file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct FenceFile {
    min: [f64; 3],
    max: [f64; 3],
}

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("reading {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("parsing {path}")]
    Parse {
        path: PathBuf,
        #[source]
        source: toml::de::Error,
    },
    #[error("{key} = {value}: {reason}")]
    Invalid {
        key: &'static str,
        value: String,
        reason: &'static str,
    },
    #[error("agent file {path}")]
    Agent {
        path: PathBuf,
        #[source]
        source: scenario::ScenarioError,
    },
    #[error("signing key {path}: {reason}")]
    SigningKey { path: PathBuf, reason: String },
}

fn invalid(key: &'static str, value: impl std::fmt::Debug, reason: &'static str) -> ConfigError {
    ConfigError::Invalid {
        key,
        value: format!("{value:?}"),
        reason,
    }
}

impl GatewayFile {
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let file: Self = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        file.validate()?;
        Ok(file)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if let MocapSource::Natnet(n) = &self.mocap.source {
            n.validate()
                .map_err(|reason| invalid("mocap.source", n, reason))?;
        }
        let s = &self.safety;
        let positive = |key, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(key, v, "must be a positive number"))
            }
        };
        positive("safety.hold_after", s.hold_after)?;
        positive("safety.land_after", s.land_after)?;
        positive("safety.max_speed", s.max_speed)?;
        positive("safety.max_acceleration", s.max_acceleration)?;
        positive("safety.leash", s.leash)?;
        if s.hold_after > 0.5 {
            return Err(invalid(
                "safety.hold_after",
                s.hold_after,
                "the vehicle must hold within 0.5 s of the agent going silent",
            ));
        }
        if s.land_after > 3.0 || s.land_after <= s.hold_after {
            return Err(invalid(
                "safety.land_after",
                s.land_after,
                "must be after hold_after and at most 3 s",
            ));
        }
        let m = match &self.vehicle {
            VehicleConfig::Mavlink(m) => m,
            VehicleConfig::Bebop(b) => {
                self.validate_bebop(b)?;
                return self.validate_geofence();
            }
        };
        parse_url(&m.url).map_err(|reason| invalid("vehicle.url", &m.url, reason))?;
        positive("vehicle.takeoff_height", m.takeoff_height)?;
        positive("vehicle.link_timeout", m.link_timeout)?;
        if !(10.0..=100.0).contains(&m.setpoint_rate) {
            return Err(invalid(
                "vehicle.setpoint_rate",
                m.setpoint_rate,
                "must be between 10 and 100 Hz",
            ));
        }
        // One stream period must fit well inside the hold deadline.
        if 1.0 / m.setpoint_rate > 0.5 - s.hold_after + 1e-9 {
            return Err(invalid(
                "vehicle.setpoint_rate",
                m.setpoint_rate,
                "hold_after plus one setpoint period must not exceed 0.5 s",
            ));
        }
        if !m.local_origin.iter().all(|x| x.is_finite()) {
            return Err(invalid(
                "vehicle.local_origin",
                m.local_origin,
                "not finite",
            ));
        }
        if !m.yaw_deg.is_finite() {
            return Err(invalid("vehicle.yaw_deg", m.yaw_deg, "not finite"));
        }
        if m.system_id == 0 {
            return Err(invalid(
                "vehicle.system_id",
                m.system_id,
                "0 is the broadcast id",
            ));
        }
        self.validate_geofence()
    }

    fn validate_geofence(&self) -> Result<(), ConfigError> {
        let g = &self.geofence;
        if g.file.is_some() && (g.min.is_some() || g.max.is_some()) {
            return Err(invalid(
                "geofence.file",
                &g.file,
                "give either file or min and max",
            ));
        }
        if g.min.is_some() != g.max.is_some() {
            return Err(invalid("geofence.min", g.min, "min and max go together"));
        }
        if !(g.margin.is_finite() && g.margin >= 0.0) {
            return Err(invalid("geofence.margin", g.margin, "must be >= 0"));
        }
        if let (Some(min), Some(max)) = (g.min, g.max) {
            check_box("geofence", min, max, g.margin)?;
        }
        Ok(())
    }

    fn validate_bebop(&self, b: &BebopConfig) -> Result<(), ConfigError> {
        let positive = |key, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(key, v, "must be a positive number"))
            }
        };
        let within = |key, v: f64, lo: f64, hi: f64, reason| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(invalid(key, v, reason))
            }
        };
        if b.address.is_empty() || b.address.contains(char::is_whitespace) {
            return Err(invalid(
                "vehicle.address",
                &b.address,
                "a host name or IP address",
            ));
        }
        if b.discovery_port == 0 {
            return Err(invalid(
                "vehicle.discovery_port",
                b.discovery_port,
                "not a port",
            ));
        }
        positive("vehicle.takeoff_height", b.takeoff_height)?;
        positive("vehicle.link_timeout", b.link_timeout)?;
        positive("vehicle.position_gain", b.position_gain)?;
        positive("vehicle.velocity_gain", b.velocity_gain)?;
        positive("vehicle.yaw_gain", b.yaw_gain)?;
        // The Bebop 2's own ranges for these settings.
        within(
            "vehicle.max_tilt_deg",
            b.max_tilt_deg,
            5.0,
            30.0,
            "the Bebop takes 5 to 30 degrees",
        )?;
        within(
            "vehicle.max_vertical_speed",
            b.max_vertical_speed,
            0.5,
            6.0,
            "the Bebop takes 0.5 to 6 m/s",
        )?;
        within(
            "vehicle.max_yaw_rate_deg",
            b.max_yaw_rate_deg,
            10.0,
            200.0,
            "the Bebop takes 10 to 200 degrees/s",
        )?;
        within(
            "vehicle.pcmd_rate",
            b.pcmd_rate,
            10.0,
            50.0,
            "must be between 10 and 50 Hz",
        )?;
        // One PCMD period must fit well inside the hold deadline.
        if 1.0 / b.pcmd_rate > 0.5 - self.safety.hold_after + 1e-9 {
            return Err(invalid(
                "vehicle.pcmd_rate",
                b.pcmd_rate,
                "hold_after plus one PCMD period must not exceed 0.5 s",
            ));
        }
        if !b.yaw_deg.is_finite() {
            return Err(invalid("vehicle.yaw_deg", b.yaw_deg, "not finite"));
        }
        // The Bebop's own odometry (optical flow, sonar) drifts by decimetres: a
        // formation needs an external pose.
        if self.mocap.source == MocapSource::None {
            return Err(invalid(
                "mocap.source",
                "none",
                "a Bebop flies on motion capture: give a [mocap] source (zenoh or natnet)",
            ));
        }
        if self.mocap.forward != MocapForward::None {
            return Err(invalid(
                "mocap.forward",
                self.mocap.forward,
                "a Bebop takes no external pose: leave forward out",
            ));
        }
        Ok(())
    }
}

/// The transport of a vehicle link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkUrl {
    UdpIn(String),
    UdpOut(String),
    TcpOut(String),
    /// A serial port (a USB or UART link to the autopilot's TELEM port) and its baud rate.
    Serial {
        path: String,
        baud: u32,
    },
}

pub fn parse_url(url: &str) -> Result<LinkUrl, &'static str> {
    const EXPECTED: &str =
        "expected udpin:ADDR:PORT, udpout:ADDR:PORT, tcpout:ADDR:PORT or serial:DEVICE:BAUD";
    let (scheme, addr) = url.split_once(':').ok_or(EXPECTED)?;
    if scheme == "serial" {
        let (path, baud) = addr
            .rsplit_once(':')
            .ok_or("a serial link is serial:DEVICE:BAUD, e.g. serial:/dev/ttyACM0:921600")?;
        let baud = baud
            .parse::<u32>()
            .ok()
            .filter(|&b| b > 0)
            .ok_or("the baud rate must be a positive whole number, e.g. 921600")?;
        if path.is_empty() {
            return Err("the serial device is empty");
        }
        return Ok(LinkUrl::Serial {
            path: path.to_string(),
            baud,
        });
    }
    let addr_ok = addr
        .rsplit_once(':')
        .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok());
    if !addr_ok {
        return Err("the address must be HOST:PORT");
    }
    match scheme {
        "udpin" => Ok(LinkUrl::UdpIn(addr.to_string())),
        "udpout" => Ok(LinkUrl::UdpOut(addr.to_string())),
        "tcpout" => Ok(LinkUrl::TcpOut(addr.to_string())),
        _ => Err(EXPECTED),
    }
}

fn check_box(
    key: &'static str,
    min: [f64; 3],
    max: [f64; 3],
    margin: f64,
) -> Result<(), ConfigError> {
    let ok =
        (0..3).all(|i| min[i].is_finite() && max[i].is_finite() && max[i] - min[i] > 2.0 * margin);
    if ok {
        Ok(())
    } else {
        Err(invalid(
            key,
            (min, max),
            "min < max in every axis, wider than twice the margin",
        ))
    }
}

/// Everything the gateway needs, resolved from the gateway file and the agent file.
#[derive(Debug, Clone)]
pub struct GatewaySetup {
    pub agent: protocol::AgentId,
    pub swarm_id: u32,
    /// The swarm's epoch (Unix seconds): poses carry the swarm's time.
    pub epoch_unix_s: Option<u64>,
    pub fence: crate::safety::Fence,
    pub safety: SafetyConfig,
    pub mavlink: MavlinkConfig,
    pub signing_key: Option<[u8; 32]>,
    pub mocap: MocapConfig,
}

/// What a Bebop gateway needs, resolved like [`GatewaySetup`].
#[derive(Debug, Clone)]
pub struct BebopSetup {
    pub agent: protocol::AgentId,
    pub swarm_id: u32,
    pub epoch_unix_s: Option<u64>,
    pub fence: crate::safety::Fence,
    pub safety: SafetyConfig,
    pub bebop: BebopConfig,
    pub mocap: MocapConfig,
}

/// A gateway file resolved for its kind of vehicle.
#[derive(Debug, Clone)]
pub enum VehicleSetup {
    Mavlink(GatewaySetup),
    Bebop(BebopSetup),
}

impl VehicleSetup {
    pub fn agent(&self) -> protocol::AgentId {
        match self {
            Self::Mavlink(s) => s.agent,
            Self::Bebop(s) => s.agent,
        }
    }

    pub fn swarm_id(&self) -> u32 {
        match self {
            Self::Mavlink(s) => s.swarm_id,
            Self::Bebop(s) => s.swarm_id,
        }
    }

    /// Reads the gateway file at `path` (any vehicle kind), its agent file and its
    /// geofence.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let (file, common) = load_common(path)?;
        match file.vehicle {
            VehicleConfig::Mavlink(mavlink) => {
                let dir = path.parent().unwrap_or(Path::new("."));
                let signing_key = match &mavlink.signing_key {
                    Some(p) => Some(read_signing_key(&dir.join(p))?),
                    None => None,
                };
                Ok(Self::Mavlink(GatewaySetup {
                    agent: common.agent,
                    swarm_id: common.swarm_id,
                    epoch_unix_s: common.epoch_unix_s,
                    fence: common.fence,
                    safety: file.safety,
                    mavlink,
                    signing_key,
                    mocap: file.mocap,
                }))
            }
            VehicleConfig::Bebop(bebop) => Ok(Self::Bebop(BebopSetup {
                agent: common.agent,
                swarm_id: common.swarm_id,
                epoch_unix_s: common.epoch_unix_s,
                fence: common.fence,
                safety: file.safety,
                bebop,
                mocap: file.mocap,
            })),
        }
    }
}

/// The agent's identity and the geofence, common to every vehicle kind.
struct Common {
    agent: protocol::AgentId,
    swarm_id: u32,
    epoch_unix_s: Option<u64>,
    fence: crate::safety::Fence,
}

impl GatewaySetup {
    /// Reads the gateway file at `path` (a MAVLink vehicle), its agent file and its
    /// geofence. A file of another vehicle kind is refused: see [`VehicleSetup::load`].
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        match VehicleSetup::load(path)? {
            VehicleSetup::Mavlink(setup) => Ok(setup),
            VehicleSetup::Bebop(_) => Err(invalid(
                "vehicle.kind",
                "bebop",
                "not a MAVLink vehicle (load it with VehicleSetup::load)",
            )),
        }
    }
}

fn load_common(path: &Path) -> Result<(GatewayFile, Common), ConfigError> {
    let file = GatewayFile::from_toml_str(&read(path)?, path)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let agent_path = dir.join(&file.agent_file);
    let agent = scenario::AgentFile::from_toml_str(&read(&agent_path)?).map_err(|source| {
        ConfigError::Agent {
            path: agent_path.clone(),
            source,
        }
    })?;
    let g = &file.geofence;
    let (min, max) = match (&g.file, g.min, g.max) {
        (Some(fence), _, _) => {
            let fence_path = dir.join(fence);
            let f: FenceFile =
                toml::from_str(&read(&fence_path)?).map_err(|source| ConfigError::Parse {
                    path: fence_path.clone(),
                    source,
                })?;
            (f.min, f.max)
        }
        (None, Some(min), Some(max)) => (min, max),
        _ => {
            let w = agent.workspace.as_ref().ok_or_else(|| {
                invalid(
                    "geofence",
                    "none",
                    "the agent file has no [workspace]: give geofence.min and max or file",
                )
            })?;
            ([w.min.x, w.min.y, w.min.z], [w.max.x, w.max.y, w.max.z])
        }
    };
    check_box("geofence", min, max, g.margin)?;
    let m = Vec3::from(min) + Vec3::repeat(g.margin);
    let n = Vec3::from(max) - Vec3::repeat(g.margin);
    let common = Common {
        agent: agent.id,
        swarm_id: agent.swarm_id,
        epoch_unix_s: agent.clock.map(|c| c.epoch),
        fence: crate::safety::Fence { min: m, max: n },
    };
    Ok((file, common))
}

fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// A 32-byte key: the file holds exactly 32 bytes, or 64 hex digits (and whitespace).
pub fn read_signing_key(path: &Path) -> Result<[u8; 32], ConfigError> {
    let bytes = std::fs::read(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_signing_key(&bytes).map_err(|reason| ConfigError::SigningKey {
        path: path.to_path_buf(),
        reason,
    })
}

pub fn parse_signing_key(bytes: &[u8]) -> Result<[u8; 32], String> {
    let text = std::str::from_utf8(bytes).ok().map(str::trim);
    if let Some(hex) = text.filter(|t| t.len() == 64 && t.bytes().all(|b| b.is_ascii_hexdigit())) {
        let mut key = [0u8; 32];
        for (i, k) in key.iter_mut().enumerate() {
            // Two ASCII hex digits, checked above.
            *k = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
        }
        return Ok(key);
    }
    <[u8; 32]>::try_from(bytes).map_err(|_| {
        format!(
            "{} bytes: expected 32 raw bytes or 64 hex digits",
            bytes.len()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deploy(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs/deploy")
            .join(name)
    }

    #[test]
    fn every_deploy_example_loads_with_its_agent_file_and_fence() {
        let px4 = GatewaySetup::load(&deploy("px4.toml")).unwrap();
        assert_eq!((px4.agent, px4.swarm_id), (0, 1));
        assert_eq!(px4.epoch_unix_s, Some(1797465600));
        // The agent file's workspace [0, 16]^2 x [0, 10], 0.3 m inside.
        assert_eq!(px4.fence.min, Vec3::new(0.3, 0.3, 0.3));
        assert_eq!(px4.fence.max, Vec3::new(15.7, 15.7, 9.7));
        assert_eq!(
            parse_url(&px4.mavlink.url),
            Ok(LinkUrl::UdpIn("0.0.0.0:14540".into()))
        );
        let ardupilot = GatewaySetup::load(&deploy("ardupilot.toml")).unwrap();
        assert_eq!(ardupilot.mavlink.stack, StackChoice::Ardupilot);
        assert_eq!(ardupilot.fence.min, Vec3::new(0.2, 0.2, 0.5));
        assert_eq!(ardupilot.fence.max, Vec3::new(15.8, 15.8, 3.8));
        let mocap = GatewaySetup::load(&deploy("px4-mocap.toml")).unwrap();
        assert_eq!(mocap.mocap.source, MocapSource::Zenoh { key: None });
        assert_eq!(mocap.mocap.forward, MocapForward::Odometry);
        let natnet = GatewaySetup::load(&deploy("px4-natnet.toml")).unwrap();
        assert_eq!(
            parse_url(&natnet.mavlink.url),
            Ok(LinkUrl::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 921600
            })
        );
        let MocapSource::Natnet(n) = &natnet.mocap.source else {
            panic!("{:?}", natnet.mocap.source);
        };
        assert_eq!((n.rigid_body_id, n.data_port), (4, 1511));
        assert_eq!(n.server, std::net::Ipv4Addr::new(192, 168, 1, 10));
    }

    #[test]
    fn serial_links_name_a_device_and_a_baud_rate() {
        assert_eq!(
            parse_url("serial:/dev/serial/by-id/usb-PX4:921600"),
            Ok(LinkUrl::Serial {
                path: "/dev/serial/by-id/usb-PX4".into(),
                baud: 921600
            })
        );
        for bad in [
            "serial:/dev/ttyACM0",
            "serial::57600",
            "serial:/dev/ttyACM0:0",
            "serial:/dev/ttyACM0:fast",
        ] {
            assert!(parse_url(bad).is_err(), "{bad}");
        }
        let text = MINIMAL.replace("udpin:0.0.0.0:14540", "serial:/dev/ttyACM0:57600x");
        let e = parse(&text).unwrap_err();
        assert!(e.to_string().contains("vehicle.url"), "{e}");
    }

    fn parse(text: &str) -> Result<GatewayFile, ConfigError> {
        GatewayFile::from_toml_str(text, Path::new("test.toml"))
    }

    const MINIMAL: &str =
        "agent_file = \"a.toml\"\n[vehicle]\nkind = \"mavlink\"\nurl = \"udpin:0.0.0.0:14540\"\n";

    #[test]
    fn bad_files_name_the_key() {
        assert!(parse(MINIMAL).is_ok());
        let unknown = parse(&format!("{MINIMAL}speed = 3\n")).unwrap_err();
        assert!(matches!(unknown, ConfigError::Parse { .. }), "{unknown}");
        let cases = [
            ("[safety]\nhold_after = 0.8\n", "safety.hold_after"),
            ("[safety]\nland_after = 5.0\n", "safety.land_after"),
            ("[safety]\nmax_speed = nan\n", "safety.max_speed"),
            ("[geofence]\nmin = [0.0, 0.0, 0.0]\n", "geofence.min"),
            (
                "[geofence]\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 1.0, 0.0]\n",
                "geofence",
            ),
        ];
        for (extra, key) in cases {
            let e = parse(&format!("{MINIMAL}{extra}")).unwrap_err().to_string();
            assert!(e.starts_with(&format!("{key} = ")), "{extra}: {e}");
        }
        let bad_url = MINIMAL.replace("udpin:0.0.0.0:14540", "serial:/dev/ttyS0");
        let e = parse(&bad_url).unwrap_err().to_string();
        assert!(e.starts_with("vehicle.url = "), "{e}");
        let slow = format!("{MINIMAL}setpoint_rate = 5.0\n");
        assert!(
            parse(&slow)
                .unwrap_err()
                .to_string()
                .starts_with("vehicle.setpoint_rate")
        );
    }

    #[test]
    fn the_bebop_example_loads_and_the_mavlink_loader_refuses_it() {
        let path = deploy("bebop-mocap.toml");
        let VehicleSetup::Bebop(bebop) = VehicleSetup::load(&path).unwrap() else {
            panic!("not a bebop");
        };
        assert_eq!(bebop.bebop, BebopConfig::default());
        assert_eq!(bebop.mocap.source, MocapSource::Zenoh { key: None });
        assert_eq!(bebop.fence.min, Vec3::new(0.3, 0.3, 0.3));
        let e = GatewaySetup::load(&path).unwrap_err().to_string();
        assert!(e.starts_with("vehicle.kind = "), "{e}");
        assert!(matches!(
            VehicleSetup::load(&deploy("px4.toml")).unwrap(),
            VehicleSetup::Mavlink(_)
        ));
    }

    const BEBOP: &str = "agent_file = \"a.toml\"\n[mocap]\nsource = { kind = \"zenoh\" }\n[vehicle]\nkind = \"bebop\"\n";

    #[test]
    fn bad_bebop_files_name_the_key() {
        assert_eq!(
            parse(BEBOP).unwrap().vehicle,
            VehicleConfig::Bebop(BebopConfig::default())
        );
        let unknown = parse(&format!("{BEBOP}url = \"udpin:0.0.0.0:1\"\n")).unwrap_err();
        assert!(matches!(unknown, ConfigError::Parse { .. }), "{unknown}");
        let no_mocap = BEBOP.replace("[mocap]\nsource = { kind = \"zenoh\" }\n", "");
        let e = parse(&no_mocap).unwrap_err().to_string();
        assert!(
            e.starts_with("mocap.source = ") && e.contains("motion capture"),
            "{e}"
        );
        let cases = [
            ("max_tilt_deg = 45.0\n", "vehicle.max_tilt_deg"),
            ("max_vertical_speed = 0.0\n", "vehicle.max_vertical_speed"),
            ("max_yaw_rate_deg = 500.0\n", "vehicle.max_yaw_rate_deg"),
            ("pcmd_rate = 5.0\n", "vehicle.pcmd_rate"),
            ("velocity_gain = -1.0\n", "vehicle.velocity_gain"),
            ("link_timeout = nan\n", "vehicle.link_timeout"),
            ("address = \"\"\n", "vehicle.address"),
            ("discovery_port = 0\n", "vehicle.discovery_port"),
            ("yaw_deg = inf\n", "vehicle.yaw_deg"),
        ];
        for (extra, key) in cases {
            let e = parse(&format!("{BEBOP}{extra}")).unwrap_err().to_string();
            assert!(e.starts_with(&format!("{key} = ")), "{extra}: {e}");
        }
        let forward = BEBOP.replace(
            "source = { kind = \"zenoh\" }\n",
            "source = { kind = \"zenoh\" }\nforward = \"odometry\"\n",
        );
        let e = parse(&forward).unwrap_err().to_string();
        assert!(e.starts_with("mocap.forward = "), "{e}");
    }

    #[test]
    fn signing_keys_are_32_raw_bytes_or_64_hex_digits() {
        let hex = "00ff".repeat(16) + "\n";
        let key = parse_signing_key(hex.as_bytes()).unwrap();
        assert_eq!((key[0], key[1], key[31]), (0x00, 0xff, 0xff));
        assert_eq!(parse_signing_key(&[7u8; 32]).unwrap(), [7u8; 32]);
        assert!(parse_signing_key(b"too short").is_err());
        assert!(parse_signing_key(&[0u8; 33]).is_err());
    }
}
