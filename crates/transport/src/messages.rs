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

pub use onboard::{MAX_POSE_EXTRAPOLATION, Pose, Setpoint, Telemetry};

/// The obstacles a drone senses at `time` (within `r_B`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensed {
    pub time: Time,
    pub obstacles: Vec<SensedObstacle>,
}

/// A new reference for a team (or all). It travels as a
/// [`WireReference`](protocol::wire::WireReference): postcard
/// serialises the internally tagged [`Reference`] but cannot decode it (it would need a
/// self-describing format), so that a bare `Reference` here never decoded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceUpdate {
    #[serde(with = "as_wire_reference")]
    pub reference: Reference,
}

/// A [`Reference`] (de)serialised as the radio's [`WireReference`].
mod as_wire_reference {
    use protocol::Reference;
    use protocol::wire::WireReference;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(r: &Reference, s: S) -> Result<S::Ok, S::Error> {
        WireReference::from(r).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Reference, D::Error> {
        WireReference::deserialize(d).map(|w| Reference::from(&w))
    }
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

/// Lockstep (crate `lockstep`): the world grants the emulator one motion step, once the
/// step's `poses` (pose samples published so far, in all) and `sensed` (sensed samples
/// published to each drone so far) are out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepGrant {
    pub time: Time,
    pub until: Time,
    pub poses: u64,
    pub sensed: u64,
}

/// Lockstep: the emulator has run every window of the step up to `until`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepDone {
    pub until: Time,
}

/// Lockstep: the emulator grants every agent the window `[from, until)` of shared time,
/// once it has published the window's deliveries. An agent runs it when it holds the
/// step's world samples (`poses`, `sensed`, as in [`StepGrant`]) and its `deliveries`
/// (how many `radio/<id>/in` samples it has been sent so far, per agent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowGrant {
    pub from: Time,
    pub until: Time,
    pub poses: u64,
    pub sensed: u64,
    pub deliveries: Vec<(AgentId, u64)>,
}

/// Lockstep: an agent has run its window up to `until`, having published `broadcasts`
/// on `radio/<id>/out` so far; its next requested wake-up, if any.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindowDone {
    pub until: Time,
    pub broadcasts: u64,
    pub next_wake: Option<Time>,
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
    #[error(transparent)]
    NonFinite(#[from] onboard::NonFinite),
}

impl MessageError {
    /// The reason as the drop counters name it (`<channel>/<reason>`).
    pub fn reason(&self) -> &'static str {
        match self {
            Self::Oversized(_) => "oversized",
            Self::Empty => "empty",
            Self::WrongVersion(_) => "wrong_version",
            Self::Malformed(_) => "malformed",
            Self::NonFinite(_) => "non_finite",
        }
    }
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
            Err(onboard::NonFinite("sensed obstacles").into())
        }
    }
}

impl Clock {
    pub fn check(&self) -> Result<(), MessageError> {
        if self.time.is_finite() && self.scale.is_finite() && self.scale > 0.0 {
            Ok(())
        } else {
            Err(onboard::NonFinite("clock").into())
        }
    }
}

/// The shared-clock time of a radio frame in lockstep, as its sample's attachment: when
/// the agent sent it (`radio/<id>/out`) or when the emulated radio delivers it
/// (`radio/<id>/in`).
pub fn time_attachment(t: Time) -> [u8; 8] {
    t.to_le_bytes()
}

/// The time of [`time_attachment`]; none if the bytes are not one finite time.
pub fn time_of_attachment(bytes: &[u8]) -> Option<Time> {
    let t = Time::from_le_bytes(bytes.try_into().ok()?);
    t.is_finite().then_some(t)
}

fn window(from: Time, until: Time) -> Result<(), MessageError> {
    if from.is_finite() && until.is_finite() && from <= until {
        Ok(())
    } else {
        Err(onboard::NonFinite("lockstep window").into())
    }
}

impl StepGrant {
    pub fn check(&self) -> Result<(), MessageError> {
        window(self.time, self.until)
    }
}

impl StepDone {
    pub fn check(&self) -> Result<(), MessageError> {
        window(self.until, self.until)
    }
}

impl WindowGrant {
    pub fn check(&self) -> Result<(), MessageError> {
        window(self.from, self.until)
    }

    /// How many deliveries `agent` has been sent so far (0 if it is not listed).
    pub fn deliveries_to(&self, agent: AgentId) -> u64 {
        self.deliveries
            .iter()
            .find(|(a, _)| *a == agent)
            .map_or(0, |(_, n)| *n)
    }
}

impl WindowDone {
    pub fn check(&self) -> Result<(), MessageError> {
        window(self.until, self.until)?;
        match self.next_wake {
            Some(t) if !t.is_finite() => Err(onboard::NonFinite("next wake-up").into()),
            _ => Ok(()),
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

    #[test]
    fn a_reference_update_round_trips_for_every_kind_of_reference() {
        for reference in [
            Reference::Fixed {
                position: Vec3::new(14.0, 8.0, 6.0),
            },
            Reference::Setpoints {
                points: vec![
                    (0.0, Vec3::new(1.0, 1.0, 2.0)),
                    (10.0, Vec3::new(6.0, 1.0, 2.0)),
                ],
            },
            Reference::Circle {
                centre: Vec3::new(5.0, 5.0, 3.0),
                radius: 2.0,
                speed: 0.5,
                phase: 0.25,
            },
        ] {
            let update = ReferenceUpdate { reference };
            assert_eq!(decode::<ReferenceUpdate>(&encode(&update)), Ok(update));
        }
    }

    #[test]
    fn lockstep_messages_round_trip_and_reject_bad_windows() {
        let grant = WindowGrant {
            from: 1.0,
            until: 1.002,
            poses: 40,
            sensed: 2,
            deliveries: vec![(0, 3), (5, 7)],
        };
        assert_eq!(decode::<WindowGrant>(&encode(&grant)), Ok(grant.clone()));
        assert_eq!(grant.deliveries_to(5), 7);
        assert_eq!(grant.deliveries_to(1), 0);
        assert!(grant.check().is_ok());
        let backwards = WindowGrant {
            until: 0.5,
            ..grant.clone()
        };
        assert!(backwards.check().is_err());
        let done = WindowDone {
            until: 1.0,
            broadcasts: 4,
            next_wake: Some(f64::INFINITY),
        };
        assert!(
            decode::<WindowDone>(&encode(&done))
                .unwrap()
                .check()
                .is_err()
        );
        assert_eq!(time_of_attachment(&time_attachment(2.25)), Some(2.25));
        assert_eq!(time_of_attachment(&time_attachment(f64::NAN)), None);
        assert_eq!(time_of_attachment(&[1, 2, 3]), None);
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
            let _ = decode::<ReferenceUpdate>(&bytes);
            let _ = decode::<StepGrant>(&bytes);
            let _ = decode::<WindowGrant>(&bytes);
            let _ = decode::<WindowDone>(&bytes);
            let _ = time_of_attachment(&bytes);
        }
    }
}
