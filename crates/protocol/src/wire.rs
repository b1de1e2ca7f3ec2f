//! The wire format: postcard inside a versioned envelope (design: "Wire format").
//!
//! Every agent broadcasts one [`Envelope`] per flooding round. Its header is the format
//! version, the swarm id, the sender, the sender's team, the iteration epoch and the
//! round; the [`Body`] bundles what the round has to say:
//!
//! * [`Announce`]: the sender's own membership announcement — its current view of its
//!   team, the team it has committed to for the next epoch (if decided) and which other
//!   teams' summaries it holds (for the merge check, Alg. 7);
//! * a [`DigestEntry`] list: the sorted `(key, version)` pairs of every flooded item the
//!   sender holds, the anti-entropy digest (see `flood`);
//! * [`Item`]s: the deltas of the flooding algorithms (Alg. 1, 4, 5, 8) plus whatever a
//!   neighbour's digest showed missing, and the membership claims;
//! * optionally the sender's [`TeamSummary`] for neighbours of other teams (Alg. 7 l. 3);
//! * [`MergeOffer`]s of the merge handshake (Alg. 6).
//!
//! Decoding is bounded and total: the size is checked before decoding
//! ([`MAX_MESSAGE_BYTES`]), the header is read and checked first (version, swarm), every
//! count is limited ([`limits`]), every float must be finite and every normal of a
//! region of unit length; any byte string gives an envelope or a [`WireError`], never a
//! panic. The layout of the header (`version`, then `swarm`, both varints) is fixed for
//! all format versions so that a receiver can always tell a newer format from garbage.

use geom::{HPolytope, Vec3, Vec4};
use regions::goal::AvoidanceAction;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::api::{AgentId, DropReason, Reference, TeamId};
use crate::merge::Stage;

/// The format version this build speaks.
pub const FORMAT_VERSION: u16 = 1;

/// Messages longer than this are dropped before decoding ([`DropReason::Oversized`]).
pub const MAX_MESSAGE_BYTES: usize = 256 * 1024;

/// Limits on counts inside a message; a message beyond any of them is malformed.
pub mod limits {
    /// Items in one message.
    pub const ITEMS: usize = 2048;
    /// Digest entries in one message.
    pub const DIGEST: usize = 8192;
    /// Faces of one region.
    pub const FACES: usize = 1024;
    /// Vertices of one obstacle.
    pub const VERTICES: usize = 512;
    /// Agent ids in one list (members, neighbours, row entries).
    pub const IDS: usize = 1024;
    /// Merge offers in one message.
    pub const OFFERS: usize = 8;
    /// Setpoints of a reference.
    pub const SETPOINTS: usize = 1024;
    /// Team summaries a sender says it holds.
    pub const KNOWN_SUMMARIES: usize = 64;
}

/// Why bytes did not decode into a usable envelope (or an envelope did not encode).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum WireError {
    #[error("message of {len} bytes exceeds the limit of {max}")]
    Oversized { len: usize, max: usize },
    #[error("format version {got}, this build speaks {FORMAT_VERSION}")]
    WrongVersion { got: u16 },
    #[error("swarm {got}, expected {expected}")]
    WrongSwarm { got: u32, expected: u32 },
    #[error("undecodable")]
    Malformed(#[source] postcard::Error),
    /// The envelope ended before the message did.
    #[error("undecodable: {0} trailing bytes")]
    TrailingBytes(usize),
    /// [`encode`] failed (not a drop reason: nothing was received).
    #[error("unencodable")]
    Unencodable(#[source] postcard::Error),
    #[error("{what}: {count} exceeds the limit of {max}")]
    TooMany {
        what: &'static str,
        count: usize,
        max: usize,
    },
    #[error("non-finite number in {0}")]
    NonFinite(&'static str),
    #[error("invalid {0}")]
    Invalid(&'static str),
}

impl WireError {
    /// The reason a message is counted as dropped.
    pub fn drop_reason(&self) -> DropReason {
        match self {
            WireError::Oversized { .. } => DropReason::Oversized,
            WireError::WrongVersion { .. } => DropReason::WrongVersion,
            WireError::WrongSwarm { .. } => DropReason::WrongSwarm,
            WireError::Malformed(_)
            | WireError::TrailingBytes(_)
            | WireError::Unencodable(_)
            | WireError::TooMany { .. }
            | WireError::NonFinite(_)
            | WireError::Invalid(_) => DropReason::Malformed,
        }
    }
}

/// The header every format version starts with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Header {
    version: u16,
    swarm: u32,
}

/// One round's broadcast of one agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    pub version: u16,
    pub swarm: u32,
    pub sender: AgentId,
    /// The sender's team in `epoch`.
    pub team: TeamId,
    /// The iteration `k` (the epoch `T_k = k / f_f` of the shared clock).
    pub epoch: u64,
    /// The flooding round within the epoch.
    pub round: u16,
    pub body: Body,
}

/// What a round says (module doc).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Body {
    pub announce: Announce,
    pub digest: Vec<DigestEntry>,
    pub items: Vec<Item>,
    pub summary: Option<TeamSummary>,
    pub offers: Vec<MergeOffer>,
}

/// The sender's own membership announcement, every round.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Announce {
    /// The sender's view of its team (sorted): the members that confirmed it.
    pub members: Vec<AgentId>,
    /// The team the sender committed to for `epoch + 1`, once decided.
    pub next_team: Option<TeamId>,
    /// Summaries of other teams the sender holds: `(team, epoch)`.
    pub known_summaries: Vec<(TeamId, u64)>,
}

/// An item's version: larger wins. `(0, 0)` for items that never change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Version(pub u64, pub u32);

/// The identity of a flooded item. Ordered, so that digests and sends are canonical.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Key {
    /// `agent`'s membership claim for `epoch`.
    Claim { epoch: u64, agent: AgentId },
    /// `agent`'s neighbour list (not bound to an epoch; the version is its round).
    Neighbours { agent: AgentId },
    /// `agent`'s position and velocity at the start of `epoch`.
    State { epoch: u64, agent: AgentId },
    /// Obstacle `id` of the consensus set of `epoch` (Alg. 1).
    Obstacle { epoch: u64, id: u32 },
    /// `agent`'s regions of `epoch` (Alg. 4).
    Region { epoch: u64, agent: AgentId },
    /// `agent`'s upper-triangle row of the intersection graph of `epoch` (Alg. 5).
    Row { epoch: u64, agent: AgentId },
    /// `agent`'s merge candidate of `epoch` (Alg. 7, flooded for Alg. 8).
    Choice { epoch: u64, agent: AgentId },
    /// The progress of the handshake of team `from` with `to`, effective at `effective`.
    Stage {
        from: TeamId,
        to: TeamId,
        effective: u64,
    },
}

impl Key {
    /// The epoch the item belongs to, `None` for items not bound to one.
    pub fn epoch(&self) -> Option<u64> {
        match *self {
            Key::Claim { epoch, .. }
            | Key::State { epoch, .. }
            | Key::Obstacle { epoch, .. }
            | Key::Region { epoch, .. }
            | Key::Row { epoch, .. }
            | Key::Choice { epoch, .. } => Some(epoch),
            Key::Neighbours { .. } => None,
            Key::Stage { effective, .. } => Some(effective),
        }
    }
}

/// One entry of the anti-entropy digest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct DigestEntry {
    pub key: Key,
    pub version: Version,
}

/// A row `a . (x, y, z, t) <= b` of a region, `[a_x, a_y, a_z, a_t, b]`, unit `a`.
pub type Row = [f64; 5];

/// A goal-directed region `P_i` (4-2) with its additional half-space (4-15) and action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireGoalRegion {
    pub rows: Vec<Row>,
    pub additional: Option<Row>,
    pub action: AvoidanceAction,
}

/// A reference as sent (postcard cannot carry the internally tagged [`Reference`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum WireReference {
    Fixed([f64; 3]),
    Setpoints(Vec<(f64, [f64; 3])>),
    Circle {
        centre: [f64; 3],
        radius: f64,
        speed: f64,
        phase: f64,
    },
}

impl From<&Reference> for WireReference {
    fn from(r: &Reference) -> Self {
        match r {
            Reference::Fixed { position } => WireReference::Fixed(to3(position)),
            Reference::Setpoints { points } => {
                WireReference::Setpoints(points.iter().map(|(t, p)| (*t, to3(p))).collect())
            }
            Reference::Circle {
                centre,
                radius,
                speed,
                phase,
            } => WireReference::Circle {
                centre: to3(centre),
                radius: *radius,
                speed: *speed,
                phase: *phase,
            },
        }
    }
}

impl From<&WireReference> for Reference {
    fn from(r: &WireReference) -> Self {
        match r {
            WireReference::Fixed(p) => Reference::Fixed {
                position: Vec3::from(*p),
            },
            WireReference::Setpoints(points) => Reference::Setpoints {
                points: points.iter().map(|(t, p)| (*t, Vec3::from(*p))).collect(),
            },
            WireReference::Circle {
                centre,
                radius,
                speed,
                phase,
            } => Reference::Circle {
                centre: Vec3::from(*centre),
                radius: *radius,
                speed: *speed,
                phase: *phase,
            },
        }
    }
}

/// A merge candidate (Alg. 7): the team, the size `V^kl` of the common region and the
/// candidate's members (which name the merged team).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub team: TeamId,
    pub volume: f64,
    pub members: Vec<AgentId>,
}

/// A flooded item.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Item {
    /// "In `epoch` I am in `team`": made once, irrevocably, before the epoch starts.
    Claim {
        agent: AgentId,
        epoch: u64,
        team: TeamId,
    },
    /// The agents `agent` heard from recently; `version` is the round it last changed.
    Neighbours {
        agent: AgentId,
        version: u64,
        list: Vec<AgentId>,
    },
    State {
        agent: AgentId,
        epoch: u64,
        position: [f64; 3],
        velocity: [f64; 3],
    },
    /// One obstacle report (Alg. 1): the newest observation wins, ties to the lower
    /// origin id. `vertices` are the hull's vertices at `observed_at`.
    Obstacle {
        epoch: u64,
        id: u32,
        origin: AgentId,
        observed_at: f64,
        vertices: Vec<[f64; 3]>,
        velocity: [f64; 3],
    },
    /// `P_i` (and the original region for the fallback of 4-4), Alg. 4.
    Region {
        agent: AgentId,
        epoch: u64,
        goal: Option<WireGoalRegion>,
        original: Option<Vec<Row>>,
    },
    /// `A_{i,a}(i, j)` for `j > i` and `split_i`, Alg. 5.
    Row {
        agent: AgentId,
        epoch: u64,
        entries: Vec<(AgentId, f64)>,
        split: u32,
    },
    /// `T_{i,best}` with `V_{i,best}`, Alg. 7 / 8.
    Choice {
        agent: AgentId,
        epoch: u64,
        candidate: Option<Candidate>,
    },
    /// Stage of the merge handshake of `from` with `to` (proposed, the peer's offer
    /// seen, the peer has seen ours), flooded in team `from`.
    Stage {
        from: TeamId,
        to: TeamId,
        effective: u64,
        stage: Stage,
    },
}

impl Item {
    pub fn key(&self) -> Key {
        match *self {
            Item::Claim { agent, epoch, .. } => Key::Claim { epoch, agent },
            Item::Neighbours { agent, .. } => Key::Neighbours { agent },
            Item::State { agent, epoch, .. } => Key::State { epoch, agent },
            Item::Obstacle { epoch, id, .. } => Key::Obstacle { epoch, id },
            Item::Region { agent, epoch, .. } => Key::Region { epoch, agent },
            Item::Row { agent, epoch, .. } => Key::Row { epoch, agent },
            Item::Choice { agent, epoch, .. } => Key::Choice { epoch, agent },
            Item::Stage {
                from,
                to,
                effective,
                ..
            } => Key::Stage {
                from,
                to,
                effective,
            },
        }
    }

    pub fn version(&self) -> Version {
        match *self {
            Item::Neighbours { version, .. } => Version(version, 0),
            Item::Obstacle {
                observed_at,
                origin,
                ..
            } => Version(obstacle_time_key(observed_at), u32::MAX - origin),
            Item::Stage { stage, .. } => Version(u64::from(stage.number()), 0),
            _ => Version(0, 0),
        }
    }
}

/// The order of observation times as an integer: non-negative finite floats order like
/// their bits; negative times (before the clock's origin) all count as 0.
pub fn obstacle_time_key(t: f64) -> u64 {
    if t > 0.0 { t.to_bits() } else { 0 }
}

/// What a team tells neighbours of other teams (Alg. 7, line 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamSummary {
    pub team: TeamId,
    /// The epoch whose regions `rows` intersects (its time axis starts at `T_epoch`).
    pub epoch: u64,
    /// The members the team id was derived from.
    pub members: Vec<AgentId>,
    /// `n_l`: the members that confirmed the team this epoch.
    pub size: u32,
    pub centroid: [f64; 3],
    pub reference: WireReference,
    /// `P^l`, the intersection of the members' goal-directed regions.
    pub rows: Vec<Row>,
}

/// A merge request of Alg. 6: team `from` wants to merge with `to` at the start of
/// epoch `effective`; `peer_seen` says that `from` has received `to`'s offer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MergeOffer {
    pub from: TeamId,
    pub to: TeamId,
    pub effective: u64,
    pub peer_seen: bool,
}

pub fn to3(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Rows of a polytope, exactly as stored (unit normals).
pub fn rows_of(p: &HPolytope<4>) -> Vec<Row> {
    p.faces()
        .map(|(a, b)| [a[0], a[1], a[2], a[3], b])
        .collect()
}

/// The polytope of rows that passed [`validate`]: the normals are used bit for bit (not
/// normalised again), so that every agent, the origin included, works on identical
/// numbers.
pub fn polytope_of(rows: &[Row], out: &mut HPolytope<4>) {
    out.clear();
    for r in rows {
        out.push_unit(Vec4::new(r[0], r[1], r[2], r[3]), r[4]);
    }
}

/// Rows as they will arrive: normalised once here so that the sender and the receivers
/// hold identical bits; rows with a zero or non-finite normal are left out.
pub fn canonical_rows(p: &HPolytope<4>) -> Vec<Row> {
    p.faces()
        .filter_map(|(a, b)| {
            let n = a.norm();
            (n.is_finite() && n > 1e-12 && b.is_finite()).then(|| {
                let u = a / n;
                [u[0], u[1], u[2], u[3], b / n]
            })
        })
        .collect()
}

/// Serialises an envelope.
pub fn encode(env: &Envelope) -> Result<Vec<u8>, WireError> {
    postcard::to_stdvec(env).map_err(WireError::Unencodable)
}

/// Decodes and validates one message for swarm `swarm` (module doc). Total: never
/// panics, whatever the bytes.
pub fn decode(bytes: &[u8], swarm: u32) -> Result<Envelope, WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversized {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    let (header, _) = postcard::take_from_bytes::<Header>(bytes).map_err(WireError::Malformed)?;
    if header.version != FORMAT_VERSION {
        return Err(WireError::WrongVersion {
            got: header.version,
        });
    }
    if header.swarm != swarm {
        return Err(WireError::WrongSwarm {
            got: header.swarm,
            expected: swarm,
        });
    }
    let (env, rest) = postcard::take_from_bytes::<Envelope>(bytes).map_err(WireError::Malformed)?;
    if !rest.is_empty() {
        return Err(WireError::TrailingBytes(rest.len()));
    }
    validate(&env)?;
    Ok(env)
}

/// The first fields of every envelope, for [`peek_sender`].
#[derive(Deserialize)]
struct Addressed {
    version: u16,
    swarm: u32,
    sender: AgentId,
}

/// The sender an envelope names, read without decoding the rest: a relay or a
/// signature check compares it with who really sent the bytes.
pub fn peek_sender(bytes: &[u8], swarm: u32) -> Result<AgentId, WireError> {
    let (a, _) = postcard::take_from_bytes::<Addressed>(bytes).map_err(WireError::Malformed)?;
    if a.version != FORMAT_VERSION {
        return Err(WireError::WrongVersion { got: a.version });
    }
    if a.swarm != swarm {
        return Err(WireError::WrongSwarm {
            got: a.swarm,
            expected: swarm,
        });
    }
    Ok(a.sender)
}

fn count(what: &'static str, n: usize, max: usize) -> Result<(), WireError> {
    if n > max {
        Err(WireError::TooMany {
            what,
            count: n,
            max,
        })
    } else {
        Ok(())
    }
}

fn finite(what: &'static str, v: &[f64]) -> Result<(), WireError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(WireError::NonFinite(what))
    }
}

fn sorted_unique(what: &'static str, ids: &[AgentId]) -> Result<(), WireError> {
    count(what, ids.len(), limits::IDS)?;
    if ids.windows(2).all(|w| w[0] < w[1]) {
        Ok(())
    } else {
        Err(WireError::Invalid(what))
    }
}

fn rows(what: &'static str, rows: &[Row]) -> Result<(), WireError> {
    count(what, rows.len(), limits::FACES)?;
    for r in rows {
        row(what, r)?;
    }
    Ok(())
}

fn row(what: &'static str, r: &Row) -> Result<(), WireError> {
    finite(what, r)?;
    let n2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3];
    if (n2 - 1.0).abs() > 1e-9 {
        return Err(WireError::Invalid("region row without a unit normal"));
    }
    Ok(())
}

/// Checks every count, float and list invariant of a decoded envelope.
pub fn validate(env: &Envelope) -> Result<(), WireError> {
    let b = &env.body;
    sorted_unique("announced members", &b.announce.members)?;
    count(
        "known summaries",
        b.announce.known_summaries.len(),
        limits::KNOWN_SUMMARIES,
    )?;
    count("digest", b.digest.len(), limits::DIGEST)?;
    if !b.digest.windows(2).all(|w| w[0].key < w[1].key) {
        return Err(WireError::Invalid("digest not sorted by key"));
    }
    count("items", b.items.len(), limits::ITEMS)?;
    count("offers", b.offers.len(), limits::OFFERS)?;
    for item in &b.items {
        validate_item(item)?;
    }
    if let Some(s) = &b.summary {
        sorted_unique("summary members", &s.members)?;
        finite("summary centroid", &s.centroid)?;
        rows("summary region", &s.rows)?;
        match &s.reference {
            WireReference::Fixed(p) => finite("reference", p)?,
            WireReference::Setpoints(points) => {
                count("setpoints", points.len(), limits::SETPOINTS)?;
                for (t, p) in points {
                    finite("reference", &[*t])?;
                    finite("reference", p)?;
                }
            }
            WireReference::Circle {
                centre,
                radius,
                speed,
                phase,
            } => {
                finite("reference", centre)?;
                finite("reference", &[*radius, *speed, *phase])?;
            }
        }
    }
    Ok(())
}

fn validate_item(item: &Item) -> Result<(), WireError> {
    match item {
        Item::Claim { .. } | Item::Stage { .. } => Ok(()),
        Item::Neighbours { list, .. } => sorted_unique("neighbour list", list),
        Item::State {
            position, velocity, ..
        } => {
            finite("state", position)?;
            finite("state", velocity)
        }
        Item::Obstacle {
            observed_at,
            vertices,
            velocity,
            ..
        } => {
            finite("obstacle", &[*observed_at])?;
            finite("obstacle", velocity)?;
            count("obstacle vertices", vertices.len(), limits::VERTICES)?;
            for v in vertices {
                finite("obstacle", v)?;
            }
            Ok(())
        }
        Item::Region { goal, original, .. } => {
            if let Some(g) = goal {
                rows("region", &g.rows)?;
                if let Some(a) = &g.additional {
                    row("additional half-space", a)?;
                }
            }
            if let Some(o) = original {
                rows("original region", o)?;
            }
            Ok(())
        }
        Item::Row { entries, .. } => {
            count("row entries", entries.len(), limits::IDS)?;
            for (_, v) in entries {
                if !(v.is_finite() && *v >= 0.0) {
                    return Err(WireError::NonFinite("intersection size"));
                }
            }
            if entries.windows(2).all(|w| w[0].0 < w[1].0) {
                Ok(())
            } else {
                Err(WireError::Invalid("row entries"))
            }
        }
        Item::Choice { candidate, .. } => {
            if let Some(c) = candidate {
                sorted_unique("candidate members", &c.members)?;
                if !(c.volume.is_finite() && c.volume >= 0.0) {
                    return Err(WireError::NonFinite("candidate volume"));
                }
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Envelope {
        Envelope {
            version: FORMAT_VERSION,
            swarm: 7,
            sender: 3,
            team: TeamId(42),
            epoch: 5,
            round: 2,
            body: Body {
                announce: Announce {
                    members: vec![1, 3],
                    next_team: Some(TeamId(9)),
                    known_summaries: vec![(TeamId(8), 4)],
                },
                digest: vec![DigestEntry {
                    key: Key::Claim { epoch: 6, agent: 3 },
                    version: Version(0, 0),
                }],
                items: vec![
                    Item::Claim {
                        agent: 3,
                        epoch: 6,
                        team: TeamId(9),
                    },
                    Item::Region {
                        agent: 3,
                        epoch: 5,
                        goal: Some(WireGoalRegion {
                            rows: vec![[1.0, 0.0, 0.0, 0.0, 2.0]],
                            additional: None,
                            action: AvoidanceAction::Left,
                        }),
                        original: None,
                    },
                ],
                summary: None,
                offers: vec![MergeOffer {
                    from: TeamId(42),
                    to: TeamId(8),
                    effective: 7,
                    peer_seen: false,
                }],
            },
        }
    }

    #[test]
    fn valid_envelope_round_trips() {
        let env = sample();
        let bytes = encode(&env).unwrap();
        assert_eq!(decode(&bytes, 7).unwrap(), env);
    }

    #[test]
    fn the_sender_is_read_without_the_body() {
        let bytes = encode(&sample()).unwrap();
        assert_eq!(peek_sender(&bytes, 7), Ok(3));
        // The body is not read: a cut envelope still names its sender.
        assert_eq!(peek_sender(&bytes[..4], 7), Ok(3));
        assert!(matches!(
            peek_sender(&bytes, 8),
            Err(WireError::WrongSwarm { .. })
        ));
        assert!(matches!(peek_sender(&[], 7), Err(WireError::Malformed(_))));
    }

    #[test]
    fn header_is_checked_before_the_body() {
        let mut env = sample();
        let bytes = encode(&env).unwrap();
        assert_eq!(
            decode(&bytes, 8),
            Err(WireError::WrongSwarm {
                got: 7,
                expected: 8
            })
        );
        env.version = 2;
        let bytes = encode(&env).unwrap();
        assert_eq!(decode(&bytes, 7), Err(WireError::WrongVersion { got: 2 }));
        let big = vec![0u8; MAX_MESSAGE_BYTES + 1];
        assert!(matches!(decode(&big, 7), Err(WireError::Oversized { .. })));
    }

    #[test]
    fn non_finite_and_non_unit_rows_are_malformed() {
        let mut env = sample();
        if let Item::Region { goal: Some(g), .. } = &mut env.body.items[1] {
            g.rows[0][4] = f64::NAN;
        }
        let bytes = encode(&env).unwrap();
        assert_eq!(
            decode(&bytes, 7).map_err(|e| e.drop_reason()),
            Err(DropReason::Malformed)
        );
        let mut env = sample();
        if let Item::Region { goal: Some(g), .. } = &mut env.body.items[1] {
            g.rows[0][0] = 2.0;
        }
        let bytes = encode(&env).unwrap();
        assert!(decode(&bytes, 7).is_err());
    }

    #[test]
    fn trailing_bytes_are_malformed() {
        let mut bytes = encode(&sample()).unwrap();
        bytes.push(0);
        assert_eq!(decode(&bytes, 7), Err(WireError::TrailingBytes(1)));
        assert_eq!(
            WireError::TrailingBytes(1).drop_reason(),
            DropReason::Malformed
        );
    }

    /// Three stage items, encoded by the format as it was when a stage was a `u8`.
    const STAGES_GOLDEN: &str = "010703bcb5e2b3c5c604aa0211000000000307bcb5e2b3c5c6042aac020107bcb5e2b3c5c6042aac020207bcb5e2b3c5c6042aac02030000";

    fn stages_envelope() -> Envelope {
        let team = TeamId(0x1234_5678_9abc);
        let items = [Stage::Proposed, Stage::PeerOffered, Stage::PeerSeen]
            .into_iter()
            .map(|stage| Item::Stage {
                from: team,
                to: TeamId(42),
                effective: 300,
                stage,
            })
            .collect();
        Envelope {
            version: FORMAT_VERSION,
            swarm: 7,
            sender: 3,
            team,
            epoch: 298,
            round: 17,
            body: Body {
                items,
                ..Body::default()
            },
        }
    }

    fn hex(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    #[test]
    fn a_merge_stage_travels_as_the_byte_of_its_number() {
        for (n, stage) in [
            (1u8, Stage::Proposed),
            (2, Stage::PeerOffered),
            (3, Stage::PeerSeen),
        ] {
            assert_eq!(
                postcard::to_stdvec(&stage).unwrap(),
                postcard::to_stdvec(&n).unwrap()
            );
            assert_eq!(postcard::from_bytes::<Stage>(&[n]), Ok(stage));
            assert_eq!(u64::from(stage.number()), u64::from(n));
        }
        // A whole envelope: the bytes of the format with `stage: u8`.
        let bytes = encode(&stages_envelope()).unwrap();
        assert_eq!(hex(&bytes), STAGES_GOLDEN);
        assert_eq!(decode(&bytes, 7), Ok(stages_envelope()));
    }

    #[test]
    fn an_unknown_merge_stage_is_malformed() {
        let bytes = encode(&stages_envelope()).unwrap();
        // The last item's stage, before the absent summary and the empty offers.
        let at = bytes.len() - 3;
        assert_eq!(bytes[at], 3);
        for n in [0u8, 4, 0x7f, 0x80, 0xff] {
            let mut b = bytes.clone();
            b[at] = n;
            let e = decode(&b, 7).unwrap_err();
            assert!(matches!(e, WireError::Malformed(_)), "stage {n}: {e:?}");
            assert!(std::error::Error::source(&e).is_some(), "stage {n}");
            assert_eq!(e.drop_reason(), DropReason::Malformed);
        }
    }
}
