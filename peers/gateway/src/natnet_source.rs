//! Motion capture straight from OptiTrack Motive over NatNet: one drone's rigid body out
//! of Motive's stream, as [`MocapPose`]s in the swarm's frame.
//!
//! [`NatNetTracker`] is the protocol as a sans-IO state machine (the caller passes the
//! time in and carries the datagrams): it asks for the server's description
//! (`NAT_CONNECT`, again every second until it answers and whenever the stream has gone
//! silent), keeps a unicast subscription alive, decodes frames with the NatNet version
//! the server announced (or the configured one until then), picks the configured rigid
//! body, skips frames where Motive lost it, and converts Motive's y-up frame to ENU
//! ([`frames::optitrack_to_enu`], [`frames::optitrack_attitude_to_enu`]). [`run`] drives
//! it with tokio sockets.
//!
//! **Time stamps.** A pose carries the swarm time of the camera exposure, estimated from
//! the frame's own timestamp (Motive's clock) plus an offset to the swarm clock: the
//! smallest `receipt - server latency - timestamp` seen so far, where the server
//! latency is the frame's transmit stamp minus its mid-exposure stamp. Network jitter
//! thus does not reach the poses' spacing (which the gateway differentiates for the
//! velocity); the offset may creep up by [`CLOCK_DRIFT`] per second to follow the two
//! clocks' drift and is reset when Motive's timestamp goes back or jumps (a restart, a
//! new take). What remains is the network's smallest delay, well under a millisecond on
//! a wired LAN.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::{Arc, Mutex};

use geom::Vec3;
use natnet::{FrameOfData, Header, ServerInfo, Version, message_id};
use serde::{Deserialize, Deserializer, Serialize};
use thiserror::Error;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

use crate::frames::{self, Quaternion};
use crate::messages::MocapPose;

/// Motive's default multicast group.
pub const DEFAULT_MULTICAST_GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 42, 99);
/// Seconds between `NAT_CONNECT`s while the server has not answered.
pub const CONNECT_RETRY_S: f64 = 1.0;
/// Seconds between keep-alives of a unicast subscription.
pub const KEEPALIVE_S: f64 = 1.0;
/// Seconds without a datagram after which the server is asked again.
pub const SILENCE_S: f64 = 2.0;
/// How fast (s/s) the clock offset may grow: far above a quartz's drift (1e-4).
pub const CLOCK_DRIFT: f64 = 1e-3;
/// A change of the clock offset beyond this (s) restarts the estimate.
pub const CLOCK_RESET_S: f64 = 0.5;
/// Server latencies (transmit minus mid-exposure, s) above this are not believed.
const MAX_SERVER_LATENCY_S: f64 = 0.5;

/// How Motive streams frames (Motive's "Transmission Type").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum NatNetTransport {
    /// Frames to a multicast group on the data port, for every client at once.
    #[default]
    Multicast,
    /// Frames to each client that connected, which must send keep-alives.
    Unicast,
}

/// `[mocap.source]` with `kind = "natnet"`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NatNetConfig {
    /// The address of the computer running Motive.
    pub server: Ipv4Addr,
    #[serde(default)]
    pub transport: NatNetTransport,
    #[serde(default = "default_multicast_group")]
    pub multicast_group: Ipv4Addr,
    /// The local interface (its address) to join the multicast group on; unspecified:
    /// the system's choice.
    #[serde(default = "default_interface")]
    pub interface: Ipv4Addr,
    #[serde(default = "default_data_port")]
    pub data_port: u16,
    #[serde(default = "default_command_port")]
    pub command_port: u16,
    /// The Streaming ID of this drone's rigid body in Motive.
    pub rigid_body_id: i32,
    /// The NatNet version (`"4.1"`) to decode with until the server's description
    /// arrives; without it, frames wait for the description (a wrong version is refused
    /// frame by frame, never misread, but the server's word is safer).
    #[serde(default, deserialize_with = "optional_version")]
    pub assume_version: Option<Version>,
}

fn default_multicast_group() -> Ipv4Addr {
    DEFAULT_MULTICAST_GROUP
}
fn default_interface() -> Ipv4Addr {
    Ipv4Addr::UNSPECIFIED
}
fn default_data_port() -> u16 {
    1511
}
fn default_command_port() -> u16 {
    1510
}

fn optional_version<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Version>, D::Error> {
    let text = String::deserialize(d)?;
    text.parse().map(Some).map_err(serde::de::Error::custom)
}

impl NatNetConfig {
    /// With the defaults of everything but the server and the body.
    pub fn new(server: Ipv4Addr, rigid_body_id: i32) -> Self {
        Self {
            server,
            transport: NatNetTransport::default(),
            multicast_group: DEFAULT_MULTICAST_GROUP,
            interface: Ipv4Addr::UNSPECIFIED,
            data_port: default_data_port(),
            command_port: default_command_port(),
            rigid_body_id,
            assume_version: None,
        }
    }

    /// Why the configuration cannot work, if it cannot.
    pub fn validate(&self) -> Result<(), &'static str> {
        if self.transport == NatNetTransport::Multicast && !self.multicast_group.is_multicast() {
            return Err("multicast_group is not a multicast address");
        }
        if self.command_port == 0 || self.data_port == 0 {
            return Err("ports must not be 0");
        }
        if self
            .assume_version
            .is_some_and(|v| v < natnet::OLDEST_SUPPORTED)
        {
            return Err("assume_version: NatNet before 2.0 is not supported");
        }
        Ok(())
    }
}

/// What the receiver saw, for the gateway's state report.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct NatNetCounters {
    pub frames_decoded: u64,
    /// Datagrams that did not decode: the last reason is `last_error`.
    pub frames_rejected: u64,
    /// Frames dropped because no NatNet version was known yet.
    pub frames_before_version: u64,
    /// Frames without this drone's body, or with the body not tracked.
    pub body_missing: u64,
    pub body_untracked: u64,
    pub poses_sent: u64,
    /// Poses the gateway's queue had no room for.
    pub poses_dropped: u64,
    /// Datagrams on the command socket from another host than the server.
    pub foreign_datagrams: u64,
    /// Other NatNet messages (responses, model definitions, text).
    pub other_messages: u64,
    pub unrecognized_requests: u64,
    pub last_frame_number: Option<u32>,
    /// `application version, NatNet version` of the server, once it answered.
    pub server: Option<String>,
    pub last_error: Option<String>,
}

/// The offset from Motive's frame timestamps to the swarm clock (see the module's
/// comment).
#[derive(Debug, Clone, Default)]
struct FrameClock {
    offset: Option<f64>,
    last_timestamp: f64,
    last_received: f64,
}

impl FrameClock {
    fn exposure_time(&mut self, received: f64, server_latency: f64, timestamp: f64) -> f64 {
        let candidate = received - server_latency - timestamp;
        let offset = match self.offset {
            Some(o)
                if timestamp >= self.last_timestamp && (candidate - o).abs() < CLOCK_RESET_S =>
            {
                let creep = CLOCK_DRIFT * (received - self.last_received).max(0.0);
                candidate.min(o + creep)
            }
            _ => candidate,
        };
        self.offset = Some(offset);
        self.last_timestamp = timestamp;
        self.last_received = received;
        timestamp + offset
    }
}

/// The NatNet client's state, sans IO.
#[derive(Debug, Clone)]
pub struct NatNetTracker {
    config: NatNetConfig,
    server_info: Option<ServerInfo>,
    counters: NatNetCounters,
    clock: FrameClock,
    /// Monotonic times (s).
    last_connect: Option<f64>,
    last_keepalive: Option<f64>,
    last_heard: Option<f64>,
    /// The frame being decoded, kept so that its storage is reused.
    frame: FrameOfData,
}

impl NatNetTracker {
    pub fn new(config: NatNetConfig) -> Self {
        Self {
            config,
            server_info: None,
            counters: NatNetCounters::default(),
            clock: FrameClock::default(),
            last_connect: None,
            last_keepalive: None,
            last_heard: None,
            frame: FrameOfData::default(),
        }
    }

    pub fn config(&self) -> &NatNetConfig {
        &self.config
    }

    pub fn counters(&self) -> &NatNetCounters {
        &self.counters
    }

    pub fn server_info(&self) -> Option<&ServerInfo> {
        self.server_info.as_ref()
    }

    /// The version frames are decoded with: the server's, else the configured one.
    pub fn version(&self) -> Option<Version> {
        self.server_info
            .as_ref()
            .map(|i| i.natnet_version)
            .or(self.config.assume_version)
    }

    /// The next request for the server's command port due at `now` (monotonic s).
    pub fn poll_request(&mut self, now: f64) -> Option<Vec<u8>> {
        let silent = self.last_heard.is_none_or(|t| now - t > SILENCE_S);
        let due = |last: Option<f64>, period: f64| last.is_none_or(|t| now - t >= period);
        if (self.server_info.is_none() || silent) && due(self.last_connect, CONNECT_RETRY_S) {
            self.last_connect = Some(now);
            return Some(natnet::encode_connect());
        }
        if self.config.transport == NatNetTransport::Unicast
            && self.server_info.is_some()
            && due(self.last_keepalive, KEEPALIVE_S)
        {
            self.last_keepalive = Some(now);
            return Some(natnet::encode_keepalive());
        }
        None
    }

    /// A datagram on the command socket from `from`: the server's, or counted foreign.
    pub fn on_command_datagram(
        &mut self,
        now: f64,
        swarm_time: f64,
        from: Ipv4Addr,
        bytes: &[u8],
    ) -> Option<MocapPose> {
        if from != self.config.server {
            self.counters.foreign_datagrams += 1;
            return None;
        }
        self.on_datagram(now, swarm_time, bytes)
    }

    /// One datagram from the server, received at `now` (monotonic s) and `swarm_time`.
    /// A pose when it is a frame with this drone's body tracked in it.
    pub fn on_datagram(&mut self, now: f64, swarm_time: f64, bytes: &[u8]) -> Option<MocapPose> {
        self.last_heard = Some(now);
        let (header, payload) = match Header::split(bytes) {
            Ok(split) => split,
            Err(e) => return self.reject(e),
        };
        match header.id {
            message_id::SERVERINFO => match natnet::decode_server_info(payload) {
                Ok(info) => {
                    self.counters.server = Some(format!(
                        "{} {}, NatNet {}",
                        info.application, info.application_version, info.natnet_version
                    ));
                    self.server_info = Some(info);
                    None
                }
                Err(e) => self.reject(e),
            },
            message_id::FRAMEOFDATA => {
                let Some(version) = self.version() else {
                    self.counters.frames_before_version += 1;
                    return None;
                };
                let mut frame = std::mem::take(&mut self.frame);
                let pose = match natnet::decode_frame_into(payload, version, &mut frame) {
                    Ok(()) => self.on_frame(swarm_time, &frame),
                    Err(e) => self.reject(e),
                };
                self.frame = frame;
                pose
            }
            message_id::UNRECOGNIZED_REQUEST => {
                self.counters.unrecognized_requests += 1;
                None
            }
            _ => {
                self.counters.other_messages += 1;
                None
            }
        }
    }

    fn reject(&mut self, e: natnet::NatNetError) -> Option<MocapPose> {
        self.counters.frames_rejected += 1;
        self.counters.last_error = Some(e.to_string());
        None
    }

    fn on_frame(&mut self, swarm_time: f64, frame: &FrameOfData) -> Option<MocapPose> {
        self.counters.frames_decoded += 1;
        self.counters.last_frame_number = Some(frame.frame_number);
        let Some(body) = frame.rigid_body(self.config.rigid_body_id) else {
            self.counters.body_missing += 1;
            return None;
        };
        let [qx, qy, qz, qw] = body.orientation.map(f64::from);
        let q = Quaternion {
            w: qw,
            x: qx,
            y: qy,
            z: qz,
        };
        let p = body.position.map(f64::from);
        // Motive sends a lost body as not tracked; a degenerate one is no better.
        let usable = body.tracking_valid
            && p.iter().all(|x| x.is_finite())
            && q.is_finite()
            && q.norm() > 0.5;
        if !usable {
            self.counters.body_untracked += 1;
            return None;
        }
        let server_latency = self.server_latency(frame).unwrap_or(0.0);
        let time = self
            .clock
            .exposure_time(swarm_time, server_latency, frame.timestamp);
        let a = frames::optitrack_attitude_to_enu(&q);
        let pose = MocapPose {
            time,
            position: frames::optitrack_to_enu(Vec3::new(p[0], p[1], p[2])),
            attitude: [a.w, a.x, a.y, a.z],
        };
        // A timestamp far out of range can still make the time overflow.
        if !pose.is_finite() {
            return self.reject(natnet::NatNetError::NotFinite("the pose's time"));
        }
        Some(pose)
    }

    /// Seconds from the cameras' mid-exposure to the frame leaving the server.
    fn server_latency(&self, frame: &FrameOfData) -> Option<f64> {
        let hz = self
            .server_info
            .as_ref()?
            .clock_frequency
            .filter(|&f| f > 0)?;
        let ticks = frame.transmit?.checked_sub(frame.camera_mid_exposure?)?;
        let s = ticks as f64 / hz as f64;
        (s < MAX_SERVER_LATENCY_S).then_some(s)
    }
}

/// The receiver's counters, shared with whoever reports them.
#[derive(Debug, Clone, Default)]
pub struct NatNetStatus(Arc<Mutex<NatNetCounters>>);

impl NatNetStatus {
    pub fn snapshot(&self) -> NatNetCounters {
        // A poisoned lock only means a reader panicked: the counters are still whole.
        self.0.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    fn store(&self, counters: &NatNetCounters) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = counters.clone();
    }
}

#[derive(Debug, Error)]
pub enum NatNetSourceError {
    #[error("natnet: {0}")]
    Config(&'static str),
    #[error("natnet {what}")]
    Socket {
        what: &'static str,
        #[source]
        source: std::io::Error,
    },
}

fn socket_error(what: &'static str) -> impl FnOnce(std::io::Error) -> NatNetSourceError {
    move |source| NatNetSourceError::Socket { what, source }
}

/// The data socket of a multicast stream: the data port, shared with other clients of
/// this host (address reuse), in the group.
fn multicast_socket(config: &NatNetConfig) -> Result<UdpSocket, NatNetSourceError> {
    use socket2::{Domain, Protocol, Socket, Type};
    let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
        .map_err(socket_error("data socket"))?;
    socket
        .set_reuse_address(true)
        .map_err(socket_error("data socket address reuse"))?;
    let local = SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, config.data_port);
    socket
        .bind(&SocketAddr::V4(local).into())
        .map_err(socket_error("data port"))?;
    socket
        .join_multicast_v4(&config.multicast_group, &config.interface)
        .map_err(socket_error("multicast group"))?;
    socket
        .set_nonblocking(true)
        .map_err(socket_error("data socket"))?;
    UdpSocket::from_std(socket.into()).map_err(socket_error("data socket"))
}

/// Receives the stream until `poses` closes: a [`MocapPose`] per frame with this drone's
/// body tracked, its time from `swarm_clock` (the swarm's seconds now). The counters
/// go to `status` after every datagram. Fails only when the sockets cannot be set up.
pub async fn run(
    config: NatNetConfig,
    swarm_clock: impl Fn() -> f64 + Send,
    poses: mpsc::Sender<MocapPose>,
    status: NatNetStatus,
) -> Result<(), NatNetSourceError> {
    config.validate().map_err(NatNetSourceError::Config)?;
    let server = SocketAddr::V4(SocketAddrV4::new(config.server, config.command_port));
    let command = UdpSocket::bind(SocketAddrV4::new(config.interface, 0))
        .await
        .map_err(socket_error("command socket"))?;
    let data = match config.transport {
        NatNetTransport::Multicast => Some(multicast_socket(&config)?),
        NatNetTransport::Unicast => None,
    };
    let start = std::time::Instant::now();
    let mut tracker = NatNetTracker::new(config);
    let mut ticker = tokio::time::interval(std::time::Duration::from_millis(100));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut command_buf = vec![0u8; 65536];
    let mut data_buf = vec![0u8; 65536];
    loop {
        let pose = tokio::select! {
            r = command.recv_from(&mut command_buf) => match r {
                Ok((n, from)) => {
                    let now = start.elapsed().as_secs_f64();
                    let from = match from.ip() {
                        std::net::IpAddr::V4(ip) => ip,
                        std::net::IpAddr::V6(_) => Ipv4Addr::UNSPECIFIED,
                    };
                    tracker.on_command_datagram(now, swarm_clock(), from, &command_buf[..n])
                }
                // ICMP port unreachable from a server not yet listening, and the like.
                Err(e) => {
                    tracing::debug!(error = %e, "natnet command socket");
                    None
                }
            },
            r = async { data.as_ref()?.recv_from(&mut data_buf).await.ok() }, if data.is_some() => match r {
                Some((n, _)) => {
                    let now = start.elapsed().as_secs_f64();
                    tracker.on_datagram(now, swarm_clock(), &data_buf[..n])
                }
                None => None,
            },
            _ = ticker.tick() => {
                let now = start.elapsed().as_secs_f64();
                while let Some(request) = tracker.poll_request(now) {
                    if let Err(e) = command.send_to(&request, server).await {
                        tracing::debug!(error = %e, "natnet request");
                    }
                }
                None
            }
            () = poses.closed() => return Ok(()),
        };
        if let Some(pose) = pose {
            match poses.try_send(pose) {
                Ok(()) => tracker.counters.poses_sent += 1,
                Err(mpsc::error::TrySendError::Full(_)) => tracker.counters.poses_dropped += 1,
                Err(mpsc::error::TrySendError::Closed(_)) => return Ok(()),
            }
        }
        status.store(tracker.counters());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A NatNet 3.0 frame with the given bodies `(id, position, [qx, qy, qz, qw],
    /// tracked)` and nothing else, stamped `timestamp` (and, in server ticks, exposed at
    /// `mid` and sent at `transmit`).
    fn frame(
        number: u32,
        timestamp: f64,
        (mid, transmit): (u64, u64),
        bodies: &[(i32, [f32; 3], [f32; 4], bool)],
    ) -> Vec<u8> {
        let mut p = Vec::new();
        p.extend_from_slice(&number.to_le_bytes());
        p.extend_from_slice(&0u32.to_le_bytes()); // marker sets
        p.extend_from_slice(&0u32.to_le_bytes()); // unlabeled markers
        p.extend_from_slice(&(bodies.len() as u32).to_le_bytes());
        for (id, pos, rot, tracked) in bodies {
            p.extend_from_slice(&id.to_le_bytes());
            for x in pos.iter().chain(rot) {
                p.extend_from_slice(&x.to_le_bytes());
            }
            p.extend_from_slice(&0.001f32.to_le_bytes());
            p.extend_from_slice(&u16::from(*tracked).to_le_bytes());
        }
        for _ in 0..4 {
            // Skeletons, labeled markers, force plates, devices.
            p.extend_from_slice(&0u32.to_le_bytes());
        }
        p.extend_from_slice(&[0u8; 8]); // timecode
        p.extend_from_slice(&timestamp.to_le_bytes());
        for stamp in [mid, mid, transmit] {
            p.extend_from_slice(&stamp.to_le_bytes());
        }
        p.extend_from_slice(&0u16.to_le_bytes());
        let mut d = message_id::FRAMEOFDATA.to_le_bytes().to_vec();
        d.extend_from_slice(&(p.len() as u16).to_le_bytes());
        d.extend_from_slice(&p);
        d
    }

    fn server_info(version: [u8; 2], clock_hz: u64) -> Vec<u8> {
        let mut p = vec![0u8; 256];
        p[..6].copy_from_slice(b"Motive");
        p.extend_from_slice(&[3, 0, 1, 0, version[0], version[1], 0, 0]);
        p.extend_from_slice(&clock_hz.to_le_bytes());
        p.extend_from_slice(&1511u16.to_le_bytes());
        p.push(0);
        p.extend_from_slice(&[239, 255, 42, 99]);
        let mut d = message_id::SERVERINFO.to_le_bytes().to_vec();
        d.extend_from_slice(&(p.len() as u16).to_le_bytes());
        d.extend_from_slice(&p);
        d
    }

    fn unicast() -> NatNetConfig {
        NatNetConfig {
            transport: NatNetTransport::Unicast,
            ..NatNetConfig::new(Ipv4Addr::LOCALHOST, 4)
        }
    }

    const LEVEL: [f32; 4] = [0.0, 0.0, 0.0, 1.0];

    #[test]
    fn the_file_names_the_server_and_the_body_and_defaults_the_rest() {
        let c: NatNetConfig = toml::from_str(
            "server = \"192.168.1.10\"\nrigid_body_id = 4\nassume_version = \"3.1\"\n",
        )
        .unwrap();
        assert_eq!(c.transport, NatNetTransport::Multicast);
        assert_eq!(c.multicast_group, DEFAULT_MULTICAST_GROUP);
        assert_eq!((c.command_port, c.data_port), (1510, 1511));
        assert_eq!(c.assume_version, Some(Version::new(3, 1)));
        assert_eq!(c.validate(), Ok(()));
        assert!(
            toml::from_str::<NatNetConfig>("server = \"10.0.0.1\"\nrigid_body_id = 1\nport = 3\n")
                .is_err()
        );
        assert!(
            toml::from_str::<NatNetConfig>(
                "server = \"10.0.0.1\"\nrigid_body_id = 1\nassume_version = \"four\"\n"
            )
            .is_err()
        );
        let not_a_group = NatNetConfig {
            multicast_group: Ipv4Addr::new(10, 0, 0, 1),
            ..c
        };
        assert!(not_a_group.validate().is_err());
    }

    #[test]
    fn the_config_nests_in_a_tagged_mocap_source() {
        // As `config::MocapSource` tags its variants.
        #[derive(Debug, Deserialize)]
        #[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
        enum Source {
            Natnet(NatNetConfig),
        }
        let text = "kind = \"natnet\"\nserver = \"192.168.1.10\"\nrigid_body_id = 4\n\
                    transport = \"unicast\"\ninterface = \"192.168.1.20\"\nassume_version = \"4.1\"\n";
        let Source::Natnet(c) = toml::from_str(text).unwrap();
        assert_eq!(c.transport, NatNetTransport::Unicast);
        assert_eq!(c.interface, Ipv4Addr::new(192, 168, 1, 20));
        assert_eq!(c.assume_version, Some(Version::new(4, 1)));
        assert!(toml::from_str::<Source>(&format!("{text}rate = 120\n")).is_err());
    }

    #[test]
    fn connects_until_the_server_answers_then_keeps_a_unicast_stream_alive() {
        let mut t = NatNetTracker::new(unicast());
        assert_eq!(t.poll_request(0.0), Some(natnet::encode_connect()));
        assert_eq!(t.poll_request(0.5), None);
        assert_eq!(t.poll_request(1.0), Some(natnet::encode_connect()));
        assert_eq!(
            t.on_datagram(1.1, 0.0, &server_info([4, 1], 1_000_000)),
            None
        );
        assert_eq!(t.version(), Some(Version::new(4, 1)));
        assert_eq!(t.poll_request(1.2), Some(natnet::encode_keepalive()));
        assert_eq!(t.poll_request(1.5), None);
        assert_eq!(t.poll_request(2.2), Some(natnet::encode_keepalive()));
        // Silence: the server may have restarted and forgotten us.
        assert_eq!(t.poll_request(3.2), Some(natnet::encode_connect()));
        // Multicast needs no keep-alive.
        let mut m = NatNetTracker::new(NatNetConfig::new(Ipv4Addr::LOCALHOST, 4));
        assert_eq!(m.poll_request(0.0), Some(natnet::encode_connect()));
        m.on_datagram(0.1, 0.0, &server_info([3, 0], 1_000_000));
        assert_eq!(m.poll_request(1.5), None);
    }

    #[test]
    fn only_this_drones_tracked_body_becomes_an_enu_pose() {
        let mut t = NatNetTracker::new(unicast());
        let f = frame(1, 1.0, (0, 0), &[(4, [1.0, 2.0, 3.0], LEVEL, true)]);
        // No version yet: the frame waits.
        assert_eq!(t.on_datagram(0.0, 10.0, &f), None);
        assert_eq!(t.counters().frames_before_version, 1);
        t.on_datagram(0.0, 10.0, &server_info([3, 0], 1_000_000));
        let pose = t.on_datagram(0.0, 10.0, &f).unwrap();
        // Motive's (x, y up, z) = (1, 2, 3) is ENU (-1, 3, 2).
        assert_eq!(pose.position, Vec3::new(-1.0, 3.0, 2.0));
        assert_eq!(pose.attitude, [1.0, 0.0, 0.0, 0.0]);
        let others = frame(2, 1.01, (0, 0), &[(5, [0.0; 3], LEVEL, true)]);
        assert_eq!(t.on_datagram(0.0, 10.01, &others), None);
        let lost = frame(3, 1.02, (0, 0), &[(4, [0.0; 3], LEVEL, false)]);
        assert_eq!(t.on_datagram(0.0, 10.02, &lost), None);
        let zero = frame(4, 1.03, (0, 0), &[(4, [0.0; 3], [0.0; 4], true)]);
        assert_eq!(t.on_datagram(0.0, 10.03, &zero), None);
        let c = t.counters();
        assert_eq!(
            (c.frames_decoded, c.body_missing, c.body_untracked),
            (4, 1, 2)
        );
        // Bad bytes are counted with their reason; other messages are not errors.
        assert_eq!(t.on_datagram(0.0, 10.04, &f[..f.len() - 3]), None);
        assert_eq!(
            t.on_datagram(0.0, 10.04, &[8, 0, 3, 0, b'h', b'i', 0]),
            None
        );
        assert_eq!(
            t.on_command_datagram(0.0, 10.04, Ipv4Addr::new(10, 0, 0, 9), &f),
            None
        );
        let c = t.counters();
        assert_eq!(
            (c.frames_rejected, c.other_messages, c.foreign_datagrams),
            (1, 1, 1)
        );
        assert!(
            c.last_error.as_deref().unwrap().contains("header says"),
            "{:?}",
            c.last_error
        );
        assert_eq!(c.server.as_deref(), Some("Motive 3.0.1.0, NatNet 3.0.0.0"));
    }

    #[test]
    fn pose_times_follow_the_exposures_not_the_network_jitter() {
        let mut t = NatNetTracker::new(unicast());
        // Ticks of 1 MHz: 4 ms from mid-exposure to transmit.
        t.on_datagram(0.0, 0.0, &server_info([3, 0], 1_000_000));
        let body = [(4, [0.0, 1.0, 0.0], LEVEL, true)];
        // Frames every 10 ms of Motive's clock (from 50 s), received 20 s later in
        // swarm time with 6, 2, 9 and 2 ms of network delay.
        let mut times = Vec::new();
        for (i, delay) in [0.006, 0.002, 0.009, 0.002].into_iter().enumerate() {
            let ts = 50.0 + 0.01 * i as f64;
            let mid = 1_000_000 + 10_000 * i as u64;
            let received = ts + 20.0 + 0.004 + delay;
            let f = frame(i as u32, ts, (mid, mid + 4_000), &body);
            times.push(t.on_datagram(0.0, received, &f).unwrap().time);
        }
        // The first frame can only be dated by its own delay; from the second on, the
        // smallest delay so far (2 ms) dates them, evenly spaced up to the creep of the
        // offset (CLOCK_DRIFT of the 50 ms elapsed).
        assert!((times[0] - (70.006)).abs() < 1e-9, "{times:?}");
        for (i, time) in times.iter().enumerate().skip(1) {
            let expected = 70.0 + 0.01 * i as f64 + 0.002;
            assert!((time - expected).abs() < 5e-5, "{i}: {time} vs {expected}");
        }
        // Motive restarted: its clock went back, the offset starts again.
        let f = frame(9, 1.0, (0, 4_000), &body);
        let time = t.on_datagram(0.0, 80.0, &f).unwrap().time;
        assert!((time - (80.0 - 0.004)).abs() < 1e-9, "{time}");
    }

    #[test]
    fn the_offset_creeps_up_to_follow_a_slower_server_clock() {
        let mut c = FrameClock::default();
        c.exposure_time(100.0, 0.0, 0.0);
        // The server's clock runs 1e-4 slow: receipts gain 0.1 ms per second.
        let t = c.exposure_time(110.001, 0.0, 10.0);
        assert!((t - 110.001).abs() < 1e-9, "{t}");
        // A jump of more than CLOCK_RESET_S is a restart, not drift.
        let t = c.exposure_time(120.0, 0.0, 11.0);
        assert!((t - 120.0).abs() < 1e-9, "{t}");
    }
}
