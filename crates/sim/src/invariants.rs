//! The membership invariants of the design ("Team identity"), checked during every
//! embedded run, so that any scenario, variant and seed is also a test of the protocol:
//!
//! * **no agent in two teams**: after every motion step, no live agent is in the views
//!   of two different teams;
//! * **merges both or neither**: every merge into a team is reported from both of the
//!   teams it joins, unless one of them had no live member left to report it.
//!
//! A violation names the time and the agents; the run that found it carries its
//! scenario, variant and seed, so `swarm run SCENARIO --only N --seed S` replays it.
//! (Views that disagree within a team are not a violation here: under loss they do for
//! a while; the protocol's own tests check that they agree once messages flow again.)

use std::collections::{BTreeMap, BTreeSet};

use protocol::{AgentId, Event, TeamId};
use serde::Serialize;

/// One broken invariant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Violation {
    pub time: f64,
    pub what: String,
}

/// Watches a run's views and events (module doc).
#[derive(Debug, Clone, Default)]
pub struct MembershipWatch {
    violations: Vec<Violation>,
    /// Per agent, its team as it last reported it.
    team_of: BTreeMap<AgentId, TeamId>,
    /// Per merged team: the teams it joined, when, and the teams that reported it.
    merges: BTreeMap<TeamId, ([TeamId; 2], f64, BTreeSet<TeamId>)>,
    /// Every agent's team changes, crashes and restarts, in time order.
    history: Vec<(f64, AgentId, Change)>,
    /// The claims of the step being checked: (member, team, holder of the view); a
    /// buffer reused from step to step.
    claims: Vec<(AgentId, TeamId, AgentId)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Change {
    Team(TeamId),
    Down,
    Up,
}

/// Violations are kept up to this many (the first ones tell the story).
const MAX_VIOLATIONS: usize = 32;

impl MembershipWatch {
    /// The views after a motion step at `t`: `(agent, team, members)` of every live
    /// agent; `alive(a)` whether agent `a` is up.
    pub fn views<'v>(
        &mut self,
        t: f64,
        views: impl Iterator<Item = (AgentId, TeamId, &'v [AgentId])>,
        alive: impl Fn(AgentId) -> bool,
    ) {
        self.claims.clear();
        for (holder, team, members) in views {
            self.claims.extend(
                members
                    .iter()
                    .filter(|&&m| alive(m))
                    .map(|&m| (m, team, holder)),
            );
        }
        self.claims
            .sort_unstable_by_key(|&(m, team, holder)| (m, team.0, holder));
        // Sorted by member, then team: two teams claiming one member stand side by side.
        let conflicts: Vec<String> = self
            .claims
            .windows(2)
            .filter(|w| w[0].0 == w[1].0 && w[0].1 != w[1].1)
            .map(|w| {
                let ((m, a, ha), (_, b, hb)) = (w[0], w[1]);
                format!(
                    "agent {m} is in the view of team {:x} (agent {ha}) and of team {:x} \
                     (agent {hb})",
                    a.0, b.0
                )
            })
            .collect();
        for what in conflicts {
            self.violate(t, what);
        }
    }

    /// An event agent `agent` reported at `t`.
    pub fn event(&mut self, t: f64, agent: AgentId, event: &Event) {
        match event {
            Event::TeamChanged { team, .. } => {
                self.team_of.insert(agent, *team);
                self.history.push((t, agent, Change::Team(*team)));
            }
            Event::Merged { from, into } => {
                let entry = self
                    .merges
                    .entry(*into)
                    .or_insert_with(|| (*from, t, BTreeSet::new()));
                if let Some(&before) = self.team_of.get(&agent) {
                    entry.2.insert(before);
                }
            }
            _ => {}
        }
    }

    /// Agent `agent` crashed at `t`.
    pub fn down(&mut self, t: f64, agent: AgentId) {
        self.history.push((t, agent, Change::Down));
    }

    /// Agent `agent` restarted at `t` (with a fresh memory: its team follows as an event).
    pub fn up(&mut self, t: f64, agent: AgentId) {
        self.team_of.remove(&agent);
        self.history.push((t, agent, Change::Up));
    }

    /// Whether some agent was up and in `team` just before `t`.
    fn alive_in(&self, team: TeamId, t: f64) -> bool {
        let mut state: BTreeMap<AgentId, (Option<TeamId>, bool)> = BTreeMap::new();
        for &(_, agent, change) in self.history.iter().take_while(|h| h.0 < t) {
            let e = state.entry(agent).or_insert((None, true));
            match change {
                Change::Team(k) => e.0 = Some(k),
                Change::Down => e.1 = false,
                Change::Up => *e = (None, true),
            }
        }
        state.values().any(|&(k, up)| up && k == Some(team))
    }

    /// The violations of the run that ended.
    pub fn finish(mut self) -> Vec<Violation> {
        let merges = std::mem::take(&mut self.merges);
        for (into, (from, t, sides)) in merges {
            let reported = |f: TeamId| sides.contains(&f) || !self.alive_in(f, t);
            if !(reported(from[0]) && reported(from[1])) {
                self.violate(
                    t,
                    format!(
                        "the merge of teams {:x} and {:x} into {:x} was reported only from {:x?}",
                        from[0].0,
                        from[1].0,
                        into.0,
                        sides.iter().map(|s| s.0).collect::<Vec<_>>()
                    ),
                );
            }
        }
        self.violations
    }

    fn violate(&mut self, time: f64, what: String) {
        if self.violations.len() < MAX_VIOLATIONS {
            self.violations.push(Violation { time, what });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agent_in_two_views_and_a_one_sided_merge_are_violations() {
        let (a, b, c) = (TeamId(1), TeamId(2), TeamId(3));
        let mut w = MembershipWatch::default();
        // Agents 0 and 1 in team a, 2 in team b: fine.
        let views = [(0, a, &[0, 1][..]), (1, a, &[0, 1][..]), (2, b, &[2][..])];
        w.views(1.0, views.iter().copied(), |_| true);
        // Agent 1 claimed by both teams.
        let views = [(0, a, &[0, 1][..]), (2, b, &[1, 2][..])];
        w.views(2.0, views.iter().copied(), |_| true);
        // ... unless it is down.
        w.views(3.0, views.iter().copied(), |m| m != 1);
        for (agent, team) in [(0, a), (1, a), (2, b)] {
            w.event(
                0.0,
                agent,
                &Event::TeamChanged {
                    team,
                    members: vec![],
                },
            );
        }
        // Team a reports its merge with b into c; b never does.
        w.event(
            4.0,
            0,
            &Event::Merged {
                from: [a, b],
                into: c,
            },
        );
        let found = w.clone().finish();
        assert_eq!(found.len(), 2, "{found:?}");
        assert_eq!(found[0].time, 2.0);
        assert!(found[1].what.contains("reported only from"));
        // A side with nobody left alive to report it is no violation.
        w.down(3.5, 2);
        assert_eq!(w.finish().len(), 1);
    }
}
