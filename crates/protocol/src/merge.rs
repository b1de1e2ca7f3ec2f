//! Merging (thesis 4-3-2): the candidate of one agent (Alg. 7), the team's agreement
//! on it (Alg. 8) and the request/accept handshake with the other team (Alg. 6).
//!
//! **Candidate (Alg. 7).** From the summary of every other team it received directly
//! (so condition (3-1), a pair in range, holds), an agent keeps the teams with
//! the same reference, centroids at most `d_c,max` apart (3-2) and a common region of
//! size `V^kl = det C(MVIE(P^k ∩ P^l)) >= V_t,min n_kl` (3-3); the largest `V^kl`
//! wins, ties to the lower team id. A summary of the previous epoch is moved to this
//! epoch's time axis (`t' = t - 1 / f_f`).
//!
//! The common regions compared are those of the split check, `P~^k = ∩ P~_i` with
//! `P~_i = P_i ∩ A_i,add` (4-16), not the bare `P^k` the thesis writes in 3-2. With the
//! bare regions two halves that just split left and right of an obstacle still share
//! the space behind them and merge again at once, to split again in the next
//! iteration. With the clipped ones, `V^kl > 0` means that every pair across the two
//! teams has a non-empty `P~_i ∩ P~_j` (it contains `P~^kl`), so the merged team passes
//! its own split check on the same regions: no split/merge oscillation.
//!
//! **Agreement (Alg. 8).** The candidates are flooded; every member takes the same
//! maximum over the members' candidates (largest `V^kl`, ties to the lower team id),
//! which is the fixed point of the thesis's max-consensus.
//!
//! **Handshake (Alg. 6) under loss.** A team that agreed on `l` in epoch `k` proposes a
//! merge effective at the start of epoch `k + 2` and holds a [`Pending`] merge whose
//! stage only grows: 1 proposed, 2 the peer's matching offer received (the peer wants
//! us too), 3 an offer with `peer_seen` received (the peer knows we want it). Every
//! member adjacent to the peer sends a [`crate::wire::MergeOffer`] every round (with
//! `peer_seen` = stage >= 2) until the decision point of epoch `k + 1`; the stage floods
//! within the team. At that decision point each member commits — claims the merged
//! team `team_id(k + 2, members_k ∪ members_l)` for `k + 2` — if and only if its stage is
//! 3, and otherwise aborts. So (a) a merge takes effect at an agreed boundary, (b) a
//! side commits only after the other side confirmed, before that boundary. Two-generals
//! says no finite exchange makes both commit-or-abort certain: if every message between
//! the teams is lost from the moment one side reaches stage 3 until the decision point
//! (about one iteration of rounds with a retransmission in each), that side commits
//! alone. (c) Then the membership claims reconcile (see `team`): the merged team's view
//! holds only the agents that claimed it, so it is the committed side under a new name,
//! the other side is unchanged, no agent is in two teams, and at the next decision
//! point the merged team renames itself to its confirmed members; views agree again
//! within two iterations. The same holds for a member that learnt stage 3 too late.

use geom::HPolytope;
use regions::intersection::region_size;
use regions::mvie::MvieWorkspace;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::api::{AgentId, Reference, TeamId};
use crate::wire::{Candidate, Row, TeamSummary};

/// How far the handshake of a [`Pending`] merge has come (module doc). It only grows:
/// the variants are ordered.
///
/// On the wire (flooded as [`crate::wire::Item::Stage`]) a stage is the byte of its
/// number, 1 to 3; any other byte makes the message malformed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(into = "u8", try_from = "u8")]
pub enum Stage {
    /// 1: the team agreed to propose.
    Proposed,
    /// 2: the peer's matching offer was received (the peer wants us too).
    PeerOffered,
    /// 3: the peer has seen our offer (the peer knows we want it); commit at the
    /// decision point.
    PeerSeen,
}

impl Stage {
    /// The stage's number, as it travels.
    pub fn number(self) -> u8 {
        match self {
            Stage::Proposed => 1,
            Stage::PeerOffered => 2,
            Stage::PeerSeen => 3,
        }
    }
}

impl From<Stage> for u8 {
    fn from(s: Stage) -> u8 {
        s.number()
    }
}

/// A stage number that is not 1, 2 or 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("merge stage {0} is not 1, 2 or 3")]
pub struct UnknownStage(pub u8);

impl TryFrom<u8> for Stage {
    type Error = UnknownStage;

    fn try_from(n: u8) -> Result<Self, UnknownStage> {
        match n {
            1 => Ok(Stage::Proposed),
            2 => Ok(Stage::PeerOffered),
            3 => Ok(Stage::PeerSeen),
            _ => Err(UnknownStage(n)),
        }
    }
}

/// A merge this team has proposed.
#[derive(Debug, Clone, PartialEq)]
pub struct Pending {
    pub from: TeamId,
    pub to: TeamId,
    pub effective: u64,
    /// The peer's member set, which with ours names the merged team.
    pub peer_members: Vec<AgentId>,
    pub stage: Stage,
}

/// The thresholds of the merge conditions of 3-2.
#[derive(Debug, Clone, Copy)]
pub struct MergeConditions {
    /// `V_t,min`, per robot.
    pub min_volume_per_robot: f64,
    /// `d_c,max` (3-2).
    pub max_centroid_distance: f64,
    /// Largest team a template exists for.
    pub max_team_size: usize,
}

/// What Alg. 7 needs of the agent's own team.
pub struct OwnTeam<'a> {
    pub id: TeamId,
    pub members: &'a [AgentId],
    pub size: usize,
    pub centroid: geom::Vec3,
    pub reference: &'a Reference,
    /// `P^k` in this epoch's time axis.
    pub region: &'a HPolytope<4>,
    pub epoch: u64,
}

/// Alg. 7: the best team to merge with according to this agent.
pub fn best_candidate<'s>(
    own: &OwnTeam<'_>,
    summaries: impl Iterator<Item = &'s TeamSummary>,
    conditions: &MergeConditions,
    epoch_duration: f64,
    scratch: &mut HPolytope<4>,
    ws: &mut MvieWorkspace<4>,
) -> Option<Candidate> {
    let mut best: Option<Candidate> = None;
    for s in summaries {
        if s.team == own.id
            || s.epoch > own.epoch
            || s.epoch.saturating_add(1) < own.epoch
            || s.members
                .iter()
                .any(|m| own.members.binary_search(m).is_ok())
        {
            continue;
        }
        let n_kl = own.size.saturating_add(s.size as usize);
        if n_kl > conditions.max_team_size {
            continue;
        }
        if Reference::from(&s.reference) != *own.reference {
            continue;
        }
        let centroid = geom::Vec3::from(s.centroid);
        if (centroid - own.centroid).norm() > conditions.max_centroid_distance {
            continue;
        }
        let shift = (own.epoch - s.epoch) as f64 * epoch_duration;
        scratch.clear();
        scratch.extend_from(own.region);
        push_shifted(&s.rows, shift, scratch);
        let volume = match region_size(scratch, ws) {
            Ok(v) => v,
            Err(e) => {
                tracing::debug!(error = %e, "size of a merge region failed");
                continue;
            }
        };
        if volume < conditions.min_volume_per_robot * n_kl as f64 {
            continue;
        }
        let better = match &best {
            None => true,
            Some(b) => volume > b.volume || (volume == b.volume && s.team < b.team),
        };
        if better {
            best = Some(Candidate {
                team: s.team,
                volume,
                members: s.members.clone(),
            });
        }
    }
    best
}

/// Appends rows given in an epoch `shift` seconds earlier, moved to this epoch's time
/// axis: `a_x x + a_t (t + shift) <= b`.
fn push_shifted(rows: &[Row], shift: f64, out: &mut HPolytope<4>) {
    for r in rows {
        out.push_unit(geom::Vec4::new(r[0], r[1], r[2], r[3]), r[4] - r[3] * shift);
    }
}

/// Alg. 8: the team's agreed candidate among the members' candidates.
pub fn agree<'c>(candidates: impl Iterator<Item = &'c Candidate>) -> Option<&'c Candidate> {
    let mut best: Option<&Candidate> = None;
    for c in candidates {
        let better = match best {
            None => true,
            Some(b) => c.volume > b.volume || (c.volume == b.volume && c.team < b.team),
        };
        if better {
            best = Some(c);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreement_takes_the_largest_region_then_the_lower_id() {
        let c = |t: u64, v: f64| Candidate {
            team: TeamId(t),
            volume: v,
            members: vec![],
        };
        let cs = [c(5, 1.0), c(3, 2.0), c(4, 2.0)];
        assert_eq!(agree(cs.iter()).map(|c| c.team), Some(TeamId(3)));
        assert_eq!(agree([].iter()), None);
    }
}
