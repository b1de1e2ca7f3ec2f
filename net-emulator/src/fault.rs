//! The fault timeline of a scenario (`[[faults]]`) and partitions.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::NodeId;
use crate::config::{Latency, RadioError, invalid, probability, validate_latency};

/// One entry of the fault timeline: `fault` takes effect at simulated time `at` (seconds).
///
/// In TOML: `[[faults]]` with `at = 5.0`, `kind = "partition"`, `groups = [[0, 1], [2, 3]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// Time (s) from which the fault applies.
    pub at: f64,
    /// What happens.
    #[serde(flatten)]
    pub fault: Fault,
}

/// A change to the radio, from the timeline or injected live.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Fault {
    /// Only nodes of the same group talk. All nodes not listed in any group together form one
    /// further group. Replaces any earlier partition.
    Partition {
        /// Disjoint groups of nodes.
        groups: Vec<Vec<NodeId>>,
    },
    /// Frames from a node of a listed group reach only the nodes of that group, while the
    /// group still hears everyone: the links out of the group are cut one way. Groups may
    /// overlap; a node in several groups reaches only the nodes in all of them. Replaces any
    /// earlier one-way partition and applies together with a [`Fault::Partition`] (a frame
    /// must pass both).
    OneWayPartition {
        /// Groups of nodes heard only within their group.
        groups: Vec<Vec<NodeId>>,
    },
    /// Remove the partition and the one-way partition: everyone talks again (range, loss and
    /// crashes still apply).
    Heal,
    /// Replace the random loss model by Bernoulli loss with probability `p`.
    Loss {
        /// Loss probability.
        p: f64,
    },
    /// Replace the latency model for the frames sent from then on (frames on their way keep
    /// their arrival time).
    Latency {
        /// The new latency distribution.
        latency: Latency,
    },
    /// The node neither sends nor receives until restarted.
    Crash {
        /// The crashed node.
        node: NodeId,
    },
    /// A crashed node sends and receives again.
    Restart {
        /// The restarted node.
        node: NodeId,
    },
}

/// Checks a timeline; errors name `faults[i].<key>`.
pub(crate) fn validate_faults(faults: &[FaultEvent]) -> Result<(), RadioError> {
    for (i, event) in faults.iter().enumerate() {
        if !event.at.is_finite() {
            return Err(invalid(
                &format!("faults[{i}].at"),
                event.at,
                "a finite time",
            ));
        }
        match &event.fault {
            Fault::Loss { p } => probability(&format!("faults[{i}].p"), *p)?,
            Fault::Partition { groups } => {
                let mut seen = BTreeSet::new();
                for node in groups.iter().flatten() {
                    if !seen.insert(*node) {
                        return Err(RadioError::NodeListedTwice {
                            key: format!("faults[{i}].groups"),
                            node: *node,
                        });
                    }
                }
            }
            Fault::Latency { latency } => {
                validate_latency(&format!("faults[{i}].latency"), "at least its lo", latency)?
            }
            Fault::OneWayPartition { .. }
            | Fault::Heal
            | Fault::Crash { .. }
            | Fault::Restart { .. } => {}
        }
    }
    Ok(())
}

/// Group index of every listed node; a node listed twice keeps its first group.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Partition {
    group_of: BTreeMap<NodeId, usize>,
}

impl Partition {
    pub(crate) fn new(groups: &[Vec<NodeId>]) -> Self {
        let mut group_of = BTreeMap::new();
        for (g, group) in groups.iter().enumerate() {
            for node in group {
                group_of.entry(*node).or_insert(g);
            }
        }
        Partition { group_of }
    }

    /// Unlisted nodes share the implicit group `usize::MAX`.
    fn group(&self, node: NodeId) -> usize {
        self.group_of.get(&node).copied().unwrap_or(usize::MAX)
    }

    pub(crate) fn same_group(&self, a: NodeId, b: NodeId) -> bool {
        self.group(a) == self.group(b)
    }
}

/// The groups of a one-way partition ([`Fault::OneWayPartition`]).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct OneWayPartition {
    groups: Vec<BTreeSet<NodeId>>,
}

impl OneWayPartition {
    pub(crate) fn new(groups: &[Vec<NodeId>]) -> Self {
        OneWayPartition {
            groups: groups.iter().map(|g| g.iter().copied().collect()).collect(),
        }
    }

    /// Whether a frame from `from` reaches `to`: `to` is in every group `from` is in.
    pub(crate) fn passes(&self, from: NodeId, to: NodeId) -> bool {
        self.groups
            .iter()
            .all(|g| !g.contains(&from) || g.contains(&to))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unlisted_nodes_form_one_group_together() {
        let p = Partition::new(&[vec![0, 1], vec![2]]);
        assert!(p.same_group(0, 1));
        assert!(!p.same_group(1, 2));
        assert!(p.same_group(7, 9));
        assert!(!p.same_group(7, 0));
    }

    #[test]
    fn one_way_groups_are_heard_only_within_but_hear_everyone() {
        let p = OneWayPartition::new(&[vec![0, 1], vec![1, 2]]);
        // 0 is in the first group only: it reaches 1, not 2 or an unlisted node.
        assert!(p.passes(0, 1));
        assert!(!p.passes(0, 2));
        assert!(!p.passes(0, 7));
        // 1 is in both: it reaches no one else (no other node is in both).
        assert!(!p.passes(1, 0));
        assert!(!p.passes(1, 2));
        // Everyone reaches the groups from outside, and unlisted nodes each other.
        assert!(p.passes(7, 0));
        assert!(p.passes(7, 1));
        assert!(p.passes(2, 1));
        assert!(p.passes(7, 9));
    }

    #[test]
    fn timeline_parses_from_toml() {
        #[derive(Deserialize)]
        struct Scenario {
            faults: Vec<FaultEvent>,
        }
        let s: Scenario = toml::from_str(
            r#"
            [[faults]]
            at = 5.0
            kind = "partition"
            groups = [[0, 1], [2, 3]]
            [[faults]]
            at = 8
            kind = "heal"
            [[faults]]
            at = 9.5
            kind = "crash"
            node = 3
            [[faults]]
            at = 10.0
            kind = "loss"
            p = 0.2
            [[faults]]
            at = 11.0
            kind = "one_way_partition"
            groups = [[0, 1], [1, 2]]
            [[faults]]
            at = 12
            kind = "latency"
            latency = { kind = "uniform", lo = 0.002, hi = 0.01 }
            "#,
        )
        .expect("valid timeline");
        assert_eq!(
            s.faults,
            vec![
                FaultEvent {
                    at: 5.0,
                    fault: Fault::Partition {
                        groups: vec![vec![0, 1], vec![2, 3]]
                    }
                },
                FaultEvent {
                    at: 8.0,
                    fault: Fault::Heal
                },
                FaultEvent {
                    at: 9.5,
                    fault: Fault::Crash { node: 3 }
                },
                FaultEvent {
                    at: 10.0,
                    fault: Fault::Loss { p: 0.2 }
                },
                FaultEvent {
                    at: 11.0,
                    fault: Fault::OneWayPartition {
                        groups: vec![vec![0, 1], vec![1, 2]]
                    }
                },
                FaultEvent {
                    at: 12.0,
                    fault: Fault::Latency {
                        latency: Latency::Uniform {
                            lo: 0.002,
                            hi: 0.01
                        }
                    }
                },
            ]
        );
        assert!(validate_faults(&s.faults).is_ok());
    }

    #[test]
    fn invalid_timelines_name_the_entry() {
        let bad_p = [
            FaultEvent {
                at: 1.0,
                fault: Fault::Heal,
            },
            FaultEvent {
                at: 2.0,
                fault: Fault::Loss { p: -0.1 },
            },
        ];
        assert_eq!(
            validate_faults(&bad_p).map_err(|e| e.key().to_owned()),
            Err("faults[1].p".into())
        );
        let bad_latency = [FaultEvent {
            at: 1.0,
            fault: Fault::Latency {
                latency: Latency::Uniform { lo: 0.01, hi: 0.0 },
            },
        }];
        assert_eq!(
            validate_faults(&bad_latency).map_err(|e| e.key().to_owned()),
            Err("faults[0].latency.hi".into())
        );
        let bad_at = [FaultEvent {
            at: f64::NAN,
            fault: Fault::Heal,
        }];
        assert_eq!(
            validate_faults(&bad_at).map_err(|e| e.key().to_owned()),
            Err("faults[0].at".into())
        );
        let twice = [FaultEvent {
            at: 0.0,
            fault: Fault::Partition {
                groups: vec![vec![1, 2], vec![2]],
            },
        }];
        assert_eq!(
            validate_faults(&twice),
            Err(RadioError::NodeListedTwice {
                key: "faults[0].groups".into(),
                node: 2
            })
        );
    }
}
