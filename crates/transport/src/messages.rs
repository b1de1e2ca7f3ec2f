//! The messages of the world and command channels, postcard-encoded. Each carries a
//! format version first; decoding is bounded and total (arbitrary bytes give an error).

use geom::Vec3;
use protocol::{AgentId, Reference, SensedObstacle, Time};
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use thiserror::Error;

/// Version of every message in this module.
pub const FORMAT_VERSION: u8 = 2;
/// No message of this module is larger.
pub const MAX_MESSAGE_BYTES: usize = 256 * 1024;

/// The shared clock of a simulation: simulated seconds, and how fast they run against
/// wall time (1: real time).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub time: Time,
    pub scale: f64,
}

/// A drone's true pose at `time`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub time: Time,
    pub position: Vec3,
    pub velocity: Vec3,
}

/// The obstacles a drone senses at `time` (within `r_B`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensed {
    pub time: Time,
    pub obstacles: Vec<SensedObstacle>,
}

/// A velocity setpoint from the local planner, with the target it steers to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Setpoint {
    pub time: Time,
    pub velocity: Vec3,
    pub target: Option<Vec3>,
}

/// A new reference for a team (or all).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceUpdate {
    pub reference: Reference,
}

/// What an agent reports about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    pub time: Time,
    pub agent: AgentId,
    pub team: u64,
    pub members: Vec<AgentId>,
    pub target: Option<Vec3>,
    pub in_region: bool,
    /// Events since the last telemetry, as the protocol reports them.
    pub events: Vec<protocol::Event>,
    /// Compute time of the agent's last iteration (µs).
    pub compute_us: f64,
    /// Shared-clock seconds from the start of the last decided epoch to its decision
    /// (the latency of one iteration: three floods and the computations).
    pub decision_delay: Option<f64>,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    /// Iterations the agent has run.
    pub iterations: u64,
    /// Radio messages handed to the agent.
    pub messages_received: u64,
    /// Dropped inputs by `<channel>/<reason>`: the driver's (`pose/malformed`, ...) and
    /// the agent's own radio drops (`radio/Malformed`, ...).
    pub dropped: std::collections::BTreeMap<String, u64>,
}

/// A live fault for the emulator (`swarm fault ...`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum FaultCommand {
    Partition { groups: Vec<Vec<AgentId>> },
    Heal,
    Loss { p: f64 },
    Crash { agent: AgentId },
    Restart { agent: AgentId },
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum MessageError {
    #[error("message of {0} bytes exceeds the limit")]
    Oversized(usize),
    #[error("empty message")]
    Empty,
    #[error("format version {0}, expected {FORMAT_VERSION}")]
    WrongVersion(u8),
    #[error("malformed message: {0}")]
    Malformed(String),
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
}

/// Encodes `value` behind the format version.
pub fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    let mut out = vec![FORMAT_VERSION];
    // Serialising these plain structs into a Vec cannot fail.
    out.extend(postcard::to_allocvec(value).unwrap_or_default());
    out
}

/// Decodes a message encoded by [`encode`], checking size and version.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, MessageError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(MessageError::Oversized(bytes.len()));
    }
    let (&version, body) = bytes.split_first().ok_or(MessageError::Empty)?;
    if version != FORMAT_VERSION {
        return Err(MessageError::WrongVersion(version));
    }
    postcard::from_bytes(body).map_err(|e| MessageError::Malformed(e.to_string()))
}

fn finite(v: &Vec3) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A pose is carried forward by its velocity at most this long (s), so that a stale one
/// is not flown off to infinity.
pub const MAX_POSE_EXTRAPOLATION: f64 = 0.5;

impl Pose {
    /// The drone's position at `t`: carried forward by the pose's velocity from its time
    /// (at most [`MAX_POSE_EXTRAPOLATION`]); a pose from after `t` is taken as it is.
    pub fn position_at(&self, t: f64) -> Vec3 {
        let ahead = (t - self.time).clamp(0.0, MAX_POSE_EXTRAPOLATION);
        self.position + self.velocity * ahead
    }

    pub fn check(&self) -> Result<(), MessageError> {
        if self.time.is_finite() && finite(&self.position) && finite(&self.velocity) {
            Ok(())
        } else {
            Err(MessageError::NonFinite("pose"))
        }
    }
}

impl Sensed {
    pub fn check(&self) -> Result<(), MessageError> {
        let ok = self.time.is_finite()
            && self
                .obstacles
                .iter()
                .all(|o| finite(&o.velocity) && o.vertices.iter().all(finite));
        if ok {
            Ok(())
        } else {
            Err(MessageError::NonFinite("sensed obstacles"))
        }
    }
}

impl Setpoint {
    pub fn check(&self) -> Result<(), MessageError> {
        if self.time.is_finite()
            && finite(&self.velocity)
            && self.target.as_ref().is_none_or(finite)
        {
            Ok(())
        } else {
            Err(MessageError::NonFinite("setpoint"))
        }
    }
}

impl Clock {
    pub fn check(&self) -> Result<(), MessageError> {
        if self.time.is_finite() && self.scale.is_finite() && self.scale > 0.0 {
            Ok(())
        } else {
            Err(MessageError::NonFinite("clock"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_between_poses_follow_the_velocity_for_a_bounded_time() {
        let pose = Pose {
            time: 2.0,
            position: Vec3::new(1.0, 2.0, 3.0),
            velocity: Vec3::new(2.0, 0.0, -1.0),
        };
        assert_eq!(pose.position_at(2.0), pose.position);
        let p = pose.position_at(2.1);
        assert!((p - Vec3::new(1.2, 2.0, 2.9)).norm() < 1e-12, "{p:?}");
        // A pose from the future (clock skew) is taken as it is; a stale one is not
        // extrapolated beyond the bound.
        assert_eq!(pose.position_at(1.5), pose.position);
        let far = pose.position_at(100.0);
        assert!((far - Vec3::new(2.0, 2.0, 2.5)).norm() < 1e-12, "{far:?}");
    }

    use proptest::prelude::*;

    #[test]
    fn messages_round_trip_and_reject_other_versions() {
        let p = Pose {
            time: 1.5,
            position: Vec3::new(1.0, 2.0, 3.0),
            velocity: Vec3::zeros(),
        };
        let bytes = encode(&p);
        assert_eq!(decode::<Pose>(&bytes).unwrap(), p);
        let mut other = bytes.clone();
        other[0] = 9;
        assert_eq!(decode::<Pose>(&other), Err(MessageError::WrongVersion(9)));
        assert_eq!(decode::<Pose>(&[]), Err(MessageError::Empty));
        assert!(matches!(
            decode::<Pose>(&vec![1u8; MAX_MESSAGE_BYTES + 1]),
            Err(MessageError::Oversized(_))
        ));
        let bad = Pose {
            time: f64::NAN,
            ..p
        };
        assert!(decode::<Pose>(&encode(&bad)).unwrap().check().is_err());
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = decode::<Pose>(&bytes);
            let _ = decode::<Sensed>(&bytes);
            let _ = decode::<Setpoint>(&bytes);
            let _ = decode::<Telemetry>(&bytes);
            let _ = decode::<FaultCommand>(&bytes);
            let _ = decode::<Clock>(&bytes);
        }
    }
}
