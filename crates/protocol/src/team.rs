//! Team identity and membership (design: "Team identity").
//!
//! **Names.** A team is named by [`team_id`]: FNV-1a 64 of the epoch it starts in and
//! its sorted member set. Every agent that computes the same split, merge or
//! reconciliation from the same data names the new team identically, without a leader;
//! equal ids imply equal member sets (up to a 64-bit hash collision).
//!
//! **Claims and views.** Membership is by self-confirmation. Before epoch `k` starts,
//! each agent makes one irrevocable *claim* "in epoch `k` I am in team `T`" (at its
//! decision point of epoch `k - 1`, or on entering `k` if it missed that) and floods it
//! with every round's message; in epoch `k` it is in exactly the team it claimed. The
//! agent's *view* of its team in epoch `k` is itself plus every member of the team's
//! set whose claim for `k` names the team. So a view contains another agent only while
//! that agent itself confirms the membership, and two views of different teams can
//! never contain the same agent: if `c` is in the views of `T` and `T'` for the same
//! epoch, both hold `c`'s unique claim for that epoch, so `T = T'`. Lost claims only
//! leave an agent out of a view for a while (the claim is re-sent every round); they
//! never put it into two.
//!
//! **Reconciliation.** When the view at the decision point differs from the team's
//! member set — a member crashed, the radio graph fell apart, a member took a different
//! decision after losing messages, a merge committed on one side only — the team renames
//! itself to `team_id(k + 1, view)`: it continues as the agents that confirmed it, and
//! every member of that view, holding the same claims, computes the same name.

use std::collections::BTreeMap;

use crate::api::{AgentId, TeamId};

/// FNV-1a 64 offset basis.
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a 64 prime.
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// FNV-1a 64 over `bytes`, continuing from `state`.
fn fnv1a(mut state: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        state ^= u64::from(b);
        state = state.wrapping_mul(FNV_PRIME);
    }
    state
}

/// The id of the team formed at the start of `epoch` by `members` (any order,
/// duplicates ignored): FNV-1a 64 of the epoch (8 bytes little-endian) followed by the
/// sorted, deduplicated member ids (4 bytes little-endian each).
pub fn team_id(epoch: u64, members: &[AgentId]) -> TeamId {
    let mut sorted = members.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut h = fnv1a(FNV_OFFSET, &epoch.to_le_bytes());
    for m in &sorted {
        h = fnv1a(h, &m.to_le_bytes());
    }
    TeamId(h)
}

/// A team as an agent knows it: its id and the member set the id was derived from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Team {
    pub id: TeamId,
    /// Sorted.
    pub members: Vec<AgentId>,
}

impl Team {
    pub fn new(epoch: u64, members: &[AgentId]) -> Self {
        let mut m = members.to_vec();
        m.sort_unstable();
        m.dedup();
        Self {
            id: team_id(epoch, &m),
            members: m,
        }
    }

    pub fn contains(&self, a: AgentId) -> bool {
        self.members.binary_search(&a).is_ok()
    }
}

/// Why the agent's team changes at the next epoch.
#[derive(Debug, Clone, PartialEq)]
pub enum Change {
    /// The intersection graph split the team (4-3-1) into `into` (the group of the
    /// lowest id first).
    Split { from: TeamId, into: [TeamId; 2] },
    /// The merge handshake committed (4-3-2).
    Merge { from: [TeamId; 2] },
    /// The confirmed view differs from the member set (module doc).
    Reconcile,
}

/// The claims an agent holds, by epoch and agent.
#[derive(Debug, Clone, Default)]
pub struct Claims {
    by_epoch: BTreeMap<u64, BTreeMap<AgentId, TeamId>>,
}

impl Claims {
    /// Records a claim; the first claim of an agent for an epoch stands.
    pub fn insert(&mut self, epoch: u64, agent: AgentId, team: TeamId) -> bool {
        let e = self.by_epoch.entry(epoch).or_default();
        if e.contains_key(&agent) {
            return false;
        }
        e.insert(agent, team);
        true
    }

    pub fn get(&self, epoch: u64, agent: AgentId) -> Option<TeamId> {
        self.by_epoch.get(&epoch)?.get(&agent).copied()
    }

    /// Forgets the epochs before `epoch`.
    pub fn prune_before(&mut self, epoch: u64) {
        self.by_epoch = self.by_epoch.split_off(&epoch);
    }

    /// The view of `team` in `epoch`: `me` and every member whose claim names the team.
    pub fn view(&self, epoch: u64, team: &Team, me: AgentId, out: &mut Vec<AgentId>) {
        out.clear();
        let claims = self.by_epoch.get(&epoch);
        for &m in &team.members {
            if m == me || claims.and_then(|c| c.get(&m)) == Some(&team.id) {
                out.push(m);
            }
        }
        if !out.contains(&me) {
            out.push(me);
            out.sort_unstable();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn team_ids_depend_on_epoch_and_member_set_only() {
        assert_eq!(team_id(3, &[4, 1, 2]), team_id(3, &[1, 2, 4, 2]));
        assert_ne!(team_id(3, &[1, 2, 4]), team_id(4, &[1, 2, 4]));
        assert_ne!(team_id(3, &[1, 2, 4]), team_id(3, &[1, 2]));
        // FNV-1a 64 of the empty input is its offset basis.
        assert_eq!(fnv1a(FNV_OFFSET, &[]), FNV_OFFSET);
        // Known FNV-1a 64 value of "a".
        assert_eq!(fnv1a(FNV_OFFSET, b"a"), 0xaf63_dc4c_8601_ec8c);
    }

    #[test]
    fn views_contain_only_confirming_members() {
        let t = Team::new(0, &[1, 2, 3]);
        let mut c = Claims::default();
        c.insert(5, 2, t.id);
        c.insert(5, 3, TeamId(99));
        // A second claim for the same epoch does not replace the first.
        assert!(!c.insert(5, 3, t.id));
        let mut v = Vec::new();
        c.view(5, &t, 1, &mut v);
        assert_eq!(v, vec![1, 2]);
        c.view(6, &t, 1, &mut v);
        assert_eq!(v, vec![1]);
    }
}
