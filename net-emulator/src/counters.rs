//! Counters for the fate of every frame, in total and per node.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::NodeId;

/// Counts of what happened to frames.
///
/// An *attempt* is one (broadcast, receiver) pair: every node present in the positions of the
/// broadcast except the sender. A surviving attempt may be duplicated, adding one copy. Every
/// attempt and every copy ends in exactly one fate, or is still in flight:
///
/// `attempts + duplicated == delivered + lost_range + lost_random + lost_burst + lost_partition
///  + lost_crashed + dropped_queue + in_flight` (see [`Counters::is_balanced`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// Broadcasts (per node: broadcasts by this node).
    pub sent: u64,
    /// Broadcasts ignored because their time was not finite (not in `sent`).
    pub rejected: u64,
    /// (Broadcast, receiver) pairs considered (per node: with this node as receiver).
    pub attempts: u64,
    /// Extra copies created by duplication.
    pub duplicated: u64,
    /// Copies handed out by `poll_delivery`.
    pub delivered: u64,
    /// Receiver beyond `range` at send time, sender without a position, or lost in the loss band.
    pub lost_range: u64,
    /// Lost by Bernoulli loss, or by Gilbert-Elliott loss in the good state.
    pub lost_random: u64,
    /// Lost by Gilbert-Elliott loss in the bad state.
    pub lost_burst: u64,
    /// Sender and receiver in different partition groups at send time, or the link cut by a
    /// one-way partition.
    pub lost_partition: u64,
    /// Sender crashed at send time, or receiver crashed at send or at delivery time.
    pub lost_crashed: u64,
    /// Dropped because the directed link's queue was full.
    pub dropped_queue: u64,
    /// Copies scheduled but not yet delivered (a gauge, not a counter).
    pub in_flight: u64,
}

impl Counters {
    /// Copies whose fate is decided: delivered or lost for any reason.
    pub fn settled(&self) -> u64 {
        self.delivered
            + self.lost_range
            + self.lost_random
            + self.lost_burst
            + self.lost_partition
            + self.lost_crashed
            + self.dropped_queue
    }

    /// The conservation law: every attempt and duplicate is settled or in flight.
    pub fn is_balanced(&self) -> bool {
        self.attempts + self.duplicated == self.settled() + self.in_flight
    }

    fn bump(&mut self, fate: Fate) {
        match fate {
            Fate::Sent => self.sent += 1,
            Fate::Rejected => self.rejected += 1,
            Fate::Attempt => self.attempts += 1,
            Fate::Duplicated => self.duplicated += 1,
            Fate::Scheduled => self.in_flight += 1,
            Fate::Delivered => {
                self.delivered += 1;
                self.in_flight = self.in_flight.saturating_sub(1);
            }
            Fate::CrashedOnArrival => {
                self.lost_crashed += 1;
                self.in_flight = self.in_flight.saturating_sub(1);
            }
            Fate::LostRange => self.lost_range += 1,
            Fate::LostRandom => self.lost_random += 1,
            Fate::LostBurst => self.lost_burst += 1,
            Fate::LostPartition => self.lost_partition += 1,
            Fate::LostCrashed => self.lost_crashed += 1,
            Fate::DroppedQueue => self.dropped_queue += 1,
        }
    }
}

/// Totals and per-node counters. Per node, `sent` and `rejected` count broadcasts by the node;
/// every other field counts attempts and copies addressed to the node, so each node's counters
/// balance on their own and the totals are their sum.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct RadioCounters {
    /// Over all nodes.
    #[serde(flatten)]
    pub total: Counters,
    /// Per node, in node order.
    pub per_node: BTreeMap<NodeId, Counters>,
}

impl RadioCounters {
    pub(crate) fn record(&mut self, node: NodeId, fate: Fate) {
        self.total.bump(fate);
        self.per_node.entry(node).or_default().bump(fate);
    }
}

/// One event in the life of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Fate {
    Sent,
    Rejected,
    Attempt,
    Duplicated,
    Scheduled,
    Delivered,
    CrashedOnArrival,
    LostRange,
    LostRandom,
    LostBurst,
    LostPartition,
    LostCrashed,
    DroppedQueue,
}
