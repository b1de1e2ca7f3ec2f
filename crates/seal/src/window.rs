//! The replay window of one sender: which `(boot, seq)` it has already been believed
//! for.
//!
//! A sender numbers its frames from 1 in every boot, and its boot grows across restarts.
//! The window keeps the newest boot, the highest number seen in it and a bitmap of the
//! [`WINDOW`] numbers below: a frame of an older boot, one below the window, or one whose
//! bit is set is a replay. Frames may arrive out of order within the window (the radio
//! reorders), and a sender that restarts is believed again at once.
//!
//! The window is only moved by frames whose signature verified (see
//! [`crate::Opener`]): a forger cannot push it forward to silence a sender.

/// Numbers below the highest seen that are still told apart.
pub const WINDOW: u64 = 64;

/// Whether a `(boot, seq)` is new to the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    New,
    /// Seen before, or older than the window or the boot.
    Replay,
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    boot: u64,
    highest: u64,
    /// Bit `i` set: `highest - i` has been seen (bit 0 is `highest` itself).
    seen: u64,
}

impl ReplayWindow {
    /// A window that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether `(boot, seq)` would be new, without recording it.
    pub fn check(&self, boot: u64, seq: u64) -> Verdict {
        if seq == 0 || boot < self.boot {
            return Verdict::Replay;
        }
        if boot > self.boot || seq > self.highest {
            return Verdict::New;
        }
        let behind = self.highest - seq;
        if behind >= WINDOW || self.seen & (1 << behind) != 0 {
            Verdict::Replay
        } else {
            Verdict::New
        }
    }

    /// Records `(boot, seq)`; returns what [`Self::check`] would have said.
    pub fn accept(&mut self, boot: u64, seq: u64) -> Verdict {
        let verdict = self.check(boot, seq);
        if verdict == Verdict::Replay {
            return verdict;
        }
        if boot > self.boot {
            *self = Self {
                boot,
                highest: seq,
                seen: 1,
            };
        } else if seq > self.highest {
            let shift = seq - self.highest;
            self.seen = if shift >= WINDOW {
                0
            } else {
                self.seen << shift
            } | 1;
            self.highest = seq;
        } else {
            self.seen |= 1 << (self.highest - seq);
        }
        verdict
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use proptest::prelude::*;

    use super::*;

    #[test]
    fn duplicates_old_numbers_and_old_boots_are_replays() {
        let mut w = ReplayWindow::new();
        assert_eq!(w.accept(5, 0), Verdict::Replay, "numbers start at 1");
        for seq in 1..=10 {
            assert_eq!(w.accept(5, seq), Verdict::New);
        }
        assert_eq!(w.accept(5, 10), Verdict::Replay);
        assert_eq!(w.accept(5, 3), Verdict::Replay);
        assert_eq!(w.accept(4, 11), Verdict::Replay, "an older boot");
        assert_eq!(w.accept(5, 200), Verdict::New);
        assert_eq!(
            w.accept(5, 200 - WINDOW),
            Verdict::Replay,
            "below the window"
        );
        assert_eq!(w.accept(5, 201 - WINDOW), Verdict::New, "the window's last");
        assert_eq!(
            w.accept(6, 1),
            Verdict::New,
            "a restart is believed at once"
        );
        assert_eq!(
            w.accept(5, 202),
            Verdict::Replay,
            "and its old boot no more"
        );
    }

    #[test]
    fn reordering_within_the_window_is_not_a_replay() {
        let mut w = ReplayWindow::new();
        for seq in [3, 1, 2, 7, 5, 4, 6] {
            assert_eq!(w.accept(1, seq), Verdict::New, "{seq}");
        }
        for seq in 1..=7 {
            assert_eq!(w.check(1, seq), Verdict::Replay, "{seq}");
        }
    }

    proptest! {
        /// Against an independent model (every pair ever accepted, in a set): within the
        /// window a pair is new exactly when it was never accepted, and nothing is ever
        /// accepted twice.
        #[test]
        fn agrees_with_a_set_of_everything_seen(
            frames in proptest::collection::vec((0u64..3, 1u64..150), 1..400)
        ) {
            let mut w = ReplayWindow::new();
            let mut seen = BTreeSet::new();
            let (mut boot, mut highest) = (0u64, 0u64);
            for (b, s) in frames {
                let verdict = w.accept(b, s);
                let in_window = b == boot && s <= highest && highest - s < WINDOW;
                if b > boot || (b == boot && s > highest) {
                    prop_assert_eq!(verdict, Verdict::New);
                } else if in_window {
                    prop_assert_eq!(verdict == Verdict::New, !seen.contains(&(b, s)));
                } else {
                    prop_assert_eq!(verdict, Verdict::Replay);
                }
                if verdict == Verdict::New {
                    prop_assert!(seen.insert((b, s)), "accepted twice: {:?}", (b, s));
                    if b > boot { boot = b; highest = s; } else { highest = highest.max(s); }
                }
            }
        }
    }
}
