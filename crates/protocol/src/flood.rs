//! Flooding with anti-entropy: the store behind Alg. 1, 4, 5 and 8.
//!
//! The thesis floods deltas: in each round every agent sends what it learnt in the
//! round before, and after `d_G` rounds everyone in a connected team knows everything.
//! That holds without loss. With loss a delta that is lost is never sent again, so here
//! every item is kept in a store under its [`Key`] with a [`Version`] (newer wins), and
//!
//! * **deltas:** an item is sent in the first round after the agent learnt it, exactly
//!   as in the thesis (without loss nothing else is sent);
//! * **anti-entropy:** every message also carries the sender's digest — the sorted
//!   `(key, version)` pairs of all it holds. A receiver that holds an item which is
//!   missing or older in a team mate's digest, and that it sent before the mate built
//!   that message, sends it again in its next round.
//!
//! So after any loss pattern, once messages flow again, every connected member holds
//! every item of the epoch within `d_G` rounds of the first round in which a digest
//! gets through: the store is a grow-only map joined by "newer version wins", and a
//! difference between neighbours is repaired as soon as one message in each direction
//! arrives.

use std::collections::BTreeMap;

use crate::wire::{DigestEntry, Item, Key, Version};

/// One stored item with its send state.
#[derive(Debug, Clone)]
pub struct Entry {
    pub item: Item,
    pub version: Version,
    /// The global round in which it was last sent.
    pub sent: Option<u64>,
    /// A neighbour's digest showed it missing.
    pub resend: bool,
}

/// What [`Store::offer`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offered {
    New,
    Updated,
    Known,
}

#[derive(Debug, Clone, Default)]
pub struct Store {
    entries: BTreeMap<Key, Entry>,
}

impl Store {
    /// Stores `item` if it is new or newer than the one held.
    pub fn offer(&mut self, item: Item) -> Offered {
        let key = item.key();
        let version = item.version();
        match self.entries.get_mut(&key) {
            Some(e) if e.version >= version => Offered::Known,
            Some(e) => {
                e.item = item;
                e.version = version;
                e.sent = None;
                e.resend = false;
                Offered::Updated
            }
            None => {
                self.entries.insert(
                    key,
                    Entry {
                        item,
                        version,
                        sent: None,
                        resend: false,
                    },
                );
                Offered::New
            }
        }
    }

    pub fn get(&self, key: &Key) -> Option<&Item> {
        self.entries.get(key).map(|e| &e.item)
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Items with keys in `range`, in key order.
    pub fn range<R: std::ops::RangeBounds<Key>>(&self, range: R) -> impl Iterator<Item = &Item> {
        self.entries.range(range).map(|(_, e)| &e.item)
    }

    pub fn items(&self) -> impl Iterator<Item = (&Key, &Entry)> {
        self.entries.iter()
    }

    /// Keeps only the items `keep` accepts.
    pub fn retain(&mut self, mut keep: impl FnMut(&Key, &Item) -> bool) {
        self.entries.retain(|k, e| keep(k, &e.item));
    }

    /// The digest of everything held, sorted by key.
    pub fn digest(&self, out: &mut Vec<DigestEntry>) {
        out.clear();
        out.extend(self.entries.iter().map(|(k, e)| DigestEntry {
            key: *k,
            version: e.version,
        }));
    }

    /// Marks for resending every item `relevant` to the neighbour that is missing or
    /// older in its `digest` (sorted by key, as [`crate::wire::validate`] requires),
    /// unless it was sent in or after `digest_round`, the neighbour's round.
    pub fn mark_missing(
        &mut self,
        digest: &[DigestEntry],
        digest_round: u64,
        mut relevant: impl FnMut(&Key, &Item) -> bool,
    ) -> usize {
        let mut marked = 0;
        // Both the store and the digest are sorted by key: one merge walk finds each
        // entry's counterpart, instead of a binary search per entry (this runs for
        // every message received, and the digest holds the whole store).
        let mut rest = digest;
        for (k, e) in self.entries.iter_mut() {
            if e.resend || e.sent.is_some_and(|s| s >= digest_round) || e.sent.is_none() {
                // Already due, or in flight, or never sent (then it goes as a delta).
                continue;
            }
            // Equality first: neighbours mostly hold the same keys, and it is the
            // cheaper comparison of the two.
            let theirs = loop {
                let Some((d, after)) = rest.split_first() else {
                    break None;
                };
                if d.key == *k {
                    break Some(d.version);
                }
                if d.key > *k {
                    break None;
                }
                rest = after;
            };
            if theirs.is_none_or(|v| v < e.version) && relevant(k, &e.item) {
                e.resend = true;
                marked += 1;
            }
        }
        marked
    }

    /// Appends the items due in `round` — never sent, or marked for resending — that
    /// `relayable` accepts, in key order, at most `max`; marks them sent.
    pub fn take_outgoing(
        &mut self,
        round: u64,
        max: usize,
        mut relayable: impl FnMut(&Key, &Item) -> bool,
        out: &mut Vec<Item>,
    ) -> usize {
        let mut resent = 0;
        for (k, e) in self.entries.iter_mut() {
            if out.len() >= max {
                break;
            }
            if (e.sent.is_none() || e.resend) && relayable(k, &e.item) {
                if e.resend {
                    resent += 1;
                }
                out.push(e.item.clone());
                e.sent = Some(round);
                e.resend = false;
            }
        }
        resent
    }

    /// Forgets that these items were sent (the message carrying them was not sent).
    pub fn unsend(&mut self, keys: impl Iterator<Item = Key>) {
        for k in keys {
            if let Some(e) = self.entries.get_mut(&k) {
                e.sent = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::TeamId;

    fn claim(agent: u32, epoch: u64) -> Item {
        Item::Claim {
            agent,
            epoch,
            team: TeamId(1),
        }
    }

    #[test]
    fn deltas_are_sent_once_and_missing_items_again() {
        let mut s = Store::default();
        assert_eq!(s.offer(claim(1, 5)), Offered::New);
        assert_eq!(s.offer(claim(1, 5)), Offered::Known);
        s.offer(claim(2, 5));
        let mut out = Vec::new();
        s.take_outgoing(10, 100, |_, _| true, &mut out);
        assert_eq!(out.len(), 2);
        out.clear();
        s.take_outgoing(11, 100, |_, _| true, &mut out);
        assert!(out.is_empty(), "deltas only once");
        // A digest built in round 10 (before ours arrived) does not trigger a resend.
        assert_eq!(s.mark_missing(&[], 10, |_, _| true), 0);
        // One built in round 11 that lacks claim 2 does.
        let digest = [DigestEntry {
            key: claim(1, 5).key(),
            version: Version(0, 0),
        }];
        assert_eq!(s.mark_missing(&digest, 11, |_, _| true), 1);
        s.take_outgoing(12, 100, |_, _| true, &mut out);
        assert_eq!(out, vec![claim(2, 5)]);
    }

    #[test]
    fn the_merge_walk_marks_exactly_what_a_lookup_per_entry_would() {
        let mut s = Store::default();
        let n = |agent: u32, version: u64| Item::Neighbours {
            agent,
            version,
            list: vec![],
        };
        for a in 0..12 {
            s.offer(claim(a, 5));
            s.offer(n(a, 3));
        }
        let mut out = Vec::new();
        s.take_outgoing(10, 100, |_, _| true, &mut out);
        // Never sent: goes as a delta, not marked.
        s.offer(claim(20, 5));
        // The neighbour lacks some keys, holds older versions of others, and keys we
        // do not hold, interleaved with ours.
        let mut digest: Vec<DigestEntry> = Vec::new();
        for a in 0..14u32 {
            if a % 3 != 0 {
                digest.push(DigestEntry {
                    key: claim(a, 5).key(),
                    version: Version(0, 0),
                });
            }
            digest.push(DigestEntry {
                key: n(a, 0).key(),
                version: Version(if a % 4 == 0 { 2 } else { 3 }, 0),
            });
        }
        digest.sort_by_key(|d| d.key);
        let expected: Vec<Key> = s
            .items()
            .filter(|(k, e)| {
                e.sent.is_some()
                    && digest
                        .iter()
                        .find(|d| d.key == **k)
                        .is_none_or(|d| d.version < e.version)
            })
            .map(|(k, _)| *k)
            .collect();
        assert_eq!(expected.len(), 4 + 3, "{expected:?}");
        assert_eq!(s.mark_missing(&digest, 11, |_, _| true), expected.len());
        let marked: Vec<Key> = s
            .items()
            .filter(|(_, e)| e.resend)
            .map(|(k, _)| *k)
            .collect();
        assert_eq!(marked, expected);
    }

    #[test]
    fn newer_versions_replace_and_are_sent_again() {
        let mut s = Store::default();
        let n = |v: u64| Item::Neighbours {
            agent: 1,
            version: v,
            list: vec![2],
        };
        s.offer(n(3));
        let mut out = Vec::new();
        s.take_outgoing(1, 100, |_, _| true, &mut out);
        assert_eq!(s.offer(n(2)), Offered::Known);
        assert_eq!(s.offer(n(4)), Offered::Updated);
        out.clear();
        s.take_outgoing(2, 100, |_, _| true, &mut out);
        assert_eq!(out, vec![n(4)]);
    }
}
