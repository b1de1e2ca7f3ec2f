//! OptiTrack NatNet, the streaming protocol of Motive, sans-IO: the message header, the
//! requests a client sends (`NAT_CONNECT`, `NAT_KEEPALIVE`), the server's description
//! (`NAT_SERVERINFO`) and the frame of data (`NAT_FRAMEOFDATA`) down to its rigid
//! bodies.
//!
//! Every message is a little-endian header (message id `u16`, payload size `u16`) and a
//! payload. The layout of a frame of data depends on the NatNet version the server
//! announces in its `NAT_SERVERINFO`, so [`decode`] takes it. Versions 2.0 to 4.x are
//! read; 4.1 prefixes every section with its size in bytes, which is checked against
//! what the section holds. Only the rigid bodies are kept: every other section is walked
//! through (and so validated) and counted.
//!
//! Bad bytes are a [`NatNetError`], never a panic: every count is bounded by the bytes
//! left before anything is allocated, so a datagram of at most 64 KiB costs at most that
//! much memory.

mod frame;
mod reader;

use thiserror::Error;

pub use frame::{FrameOfData, RigidBody, SectionCounts, decode_frame, decode_frame_into};

/// Message ids (`NAT_*` in OptiTrack's SDK).
pub mod message_id {
    pub const CONNECT: u16 = 0;
    pub const SERVERINFO: u16 = 1;
    pub const REQUEST: u16 = 2;
    pub const RESPONSE: u16 = 3;
    pub const REQUEST_MODELDEF: u16 = 4;
    pub const MODELDEF: u16 = 5;
    pub const REQUEST_FRAMEOFDATA: u16 = 6;
    pub const FRAMEOFDATA: u16 = 7;
    pub const MESSAGESTRING: u16 = 8;
    pub const DISCONNECT: u16 = 9;
    pub const KEEPALIVE: u16 = 10;
    pub const UNRECOGNIZED_REQUEST: u16 = 100;
}

/// The size of the message header.
pub const HEADER_LEN: usize = 4;

/// A NatNet (or application) version: major, minor, revision, build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Version {
    pub major: u8,
    pub minor: u8,
    pub revision: u8,
    pub build: u8,
}

impl Version {
    pub const fn new(major: u8, minor: u8) -> Self {
        Self {
            major,
            minor,
            revision: 0,
            build: 0,
        }
    }

    /// Whether this version is at least `major.minor` (revision and build ignored: the
    /// layout changes only with those two).
    pub const fn at_least(&self, major: u8, minor: u8) -> bool {
        self.major > major || (self.major == major && self.minor >= minor)
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}.{}.{}.{}",
            self.major, self.minor, self.revision, self.build
        )
    }
}

/// A version written `MAJOR.MINOR[.REVISION[.BUILD]]`, as in a configuration file.
impl std::str::FromStr for Version {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s.trim().split('.').collect();
        if !(2..=4).contains(&parts.len()) {
            return Err(format!("{s:?}: expected MAJOR.MINOR[.REVISION[.BUILD]]"));
        }
        let mut n = [0u8; 4];
        for (slot, part) in n.iter_mut().zip(&parts) {
            *slot = part
                .parse()
                .map_err(|_| format!("{s:?}: {part:?} is not a number from 0 to 255"))?;
        }
        Ok(Self {
            major: n[0],
            minor: n[1],
            revision: n[2],
            build: n[3],
        })
    }
}

/// The oldest layout this decoder reads (marker errors arrived in 2.0).
pub const OLDEST_SUPPORTED: Version = Version::new(2, 0);

/// Why some bytes are not a NatNet message we can use.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum NatNetError {
    #[error("datagram of {0} bytes is shorter than the 4-byte header")]
    NoHeader(usize),
    #[error("header says {declared} payload bytes, the datagram has {actual}")]
    PayloadSize { declared: usize, actual: usize },
    #[error("{what}: needs {needed} bytes, {left} left")]
    Truncated {
        what: &'static str,
        needed: usize,
        left: usize,
    },
    #[error("{what}: count {count} cannot fit in the {left} bytes left")]
    CountTooLarge {
        what: &'static str,
        count: u32,
        left: usize,
    },
    #[error("{what}: the section declares {declared} bytes, its contents take {actual}")]
    SectionSize {
        what: &'static str,
        declared: u32,
        actual: usize,
    },
    #[error("{what}: the entries run past the section's declared {declared} bytes")]
    SectionOverrun { what: &'static str, declared: u32 },
    #[error("{what}: string without its terminating NUL")]
    UnterminatedString { what: &'static str },
    #[error("{0} bytes left after the end of the frame")]
    TrailingBytes(usize),
    #[error("NatNet {0} is older than 2.0, not supported")]
    UnsupportedVersion(Version),
    #[error("{0} is not a finite number")]
    NotFinite(&'static str),
}

/// A message header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub id: u16,
    pub payload_size: u16,
}

impl Header {
    /// The header of a datagram, and its payload, checked against the datagram's length.
    pub fn split(datagram: &[u8]) -> Result<(Header, &[u8]), NatNetError> {
        let [a, b, c, d, payload @ ..] = datagram else {
            return Err(NatNetError::NoHeader(datagram.len()));
        };
        let header = Header {
            id: u16::from_le_bytes([*a, *b]),
            payload_size: u16::from_le_bytes([*c, *d]),
        };
        if usize::from(header.payload_size) != payload.len() {
            return Err(NatNetError::PayloadSize {
                declared: header.payload_size.into(),
                actual: payload.len(),
            });
        }
        Ok((header, payload))
    }
}

/// `NAT_SERVERINFO`: who the server is and which NatNet version it streams.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerInfo {
    pub application: String,
    pub application_version: Version,
    pub natnet_version: Version,
    /// Ticks per second of the server's clock, which the frames' camera and transmit
    /// stamps count in (NatNet 3.0 and later).
    pub clock_frequency: Option<u64>,
    pub data_port: Option<u16>,
    pub multicast: Option<bool>,
    pub multicast_group: Option<[u8; 4]>,
}

/// What a client gets from the server.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    ServerInfo(ServerInfo),
    FrameOfData(FrameOfData),
    /// The server did not understand a request of ours.
    UnrecognizedRequest,
    KeepAlive,
    /// Any other message (responses, model definitions, text), by id.
    Other(u16),
}

/// Decodes one datagram. `version` is the NatNet version of the stream (from the
/// server's `NAT_SERVERINFO`); it matters only for frames of data.
pub fn decode(datagram: &[u8], version: Version) -> Result<Message, NatNetError> {
    let (header, payload) = Header::split(datagram)?;
    Ok(match header.id {
        message_id::SERVERINFO => Message::ServerInfo(decode_server_info(payload)?),
        message_id::FRAMEOFDATA => Message::FrameOfData(frame::decode_frame(payload, version)?),
        message_id::UNRECOGNIZED_REQUEST => Message::UnrecognizedRequest,
        message_id::KEEPALIVE => Message::KeepAlive,
        other => Message::Other(other),
    })
}

/// The payload of a `NAT_SERVERINFO`: the 256-byte application name, its version and
/// the NatNet version, then (3.0 and later) the clock frequency, the data port and the
/// multicast settings.
pub fn decode_server_info(payload: &[u8]) -> Result<ServerInfo, NatNetError> {
    let mut r = reader::Reader::new(payload);
    let name = r.bytes(256, "server name")?;
    let end = name
        .iter()
        .position(|&b| b == 0)
        .ok_or(NatNetError::UnterminatedString {
            what: "server name",
        })?;
    let application = String::from_utf8_lossy(&name[..end]).into_owned();
    let version = |b: &[u8]| Version {
        major: b[0],
        minor: b[1],
        revision: b[2],
        build: b[3],
    };
    let application_version = version(r.bytes(4, "server version")?);
    let natnet_version = version(r.bytes(4, "NatNet version")?);
    let mut info = ServerInfo {
        application,
        application_version,
        natnet_version,
        clock_frequency: None,
        data_port: None,
        multicast: None,
        multicast_group: None,
    };
    // The extension is all or nothing: 8 + 2 + 1 + 4 bytes.
    if r.left() >= 15 {
        info.clock_frequency = Some(r.u64("clock frequency")?);
        info.data_port = Some(r.u16("data port")?);
        info.multicast = Some(r.bytes(1, "multicast flag")?[0] != 0);
        let g = r.bytes(4, "multicast group")?;
        info.multicast_group = Some([g[0], g[1], g[2], g[3]]);
    }
    Ok(info)
}

fn request(id: u16, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + body.len());
    out.extend_from_slice(&id.to_le_bytes());
    // Requests are a few bytes: the size always fits.
    out.extend_from_slice(&(body.len() as u16).to_le_bytes());
    out.extend_from_slice(body);
    out
}

/// `NAT_CONNECT`, as OptiTrack's own clients send it ("Ping"): the server answers with
/// its `NAT_SERVERINFO` and, in unicast, starts streaming to the sender.
pub fn encode_connect() -> Vec<u8> {
    request(message_id::CONNECT, b"Ping\0")
}

/// `NAT_KEEPALIVE` (an empty string, as OptiTrack's clients send it): keeps a unicast
/// subscription alive.
pub fn encode_keepalive() -> Vec<u8> {
    request(message_id::KEEPALIVE, b"\0")
}

#[cfg(test)]
mod tests;
