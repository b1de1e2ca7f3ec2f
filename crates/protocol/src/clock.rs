//! Rounds and time (design: "Rounds and time").
//!
//! An iteration is an epoch of the shared clock: epoch `k` starts at `T_k = k / f_f`.
//! It is cut into `R = floor(1 / (f_f * round_duration))` flooding rounds; round `r`
//! starts at `T_k + r * round_duration`, which is also the deadline of round `r - 1`.
//! At each round start the agent runs the computations due then and broadcasts once.
//!
//! With `d` rounds per flooding phase (the team's diameter `d_G` plus a configurable
//! slack, at most `R / 4`), an epoch runs:
//!
//! | rounds          | floods                              | at the end                       |
//! |-----------------|-------------------------------------|----------------------------------|
//! | `0 .. d`        | positions, obstacle reports (Alg. 1)| GDOFCR and additional half-space |
//! | `d .. 2d`       | regions (Alg. 4)                    | own row of `A_a` (Alg. 5), `P^k`, merge candidate (Alg. 7) |
//! | `2d .. 3d`      | rows, candidates (Alg. 5, 8)        | decision (Alg. 2), formation, assignment, claim for `k+1` |
//! | `3d .. R`       | claims for `k + 1`, merge handshake | —                                |
//!
//! Everything keeps flooding in every round (anti-entropy), so information that misses
//! its phase is late, not lost; a round never waits for a message beyond its deadline.
//!
//! A round may also end before its deadline: rounds `1 ..= 3d` run as soon as every
//! neighbour of the own team (heard within the neighbour timeout) has broadcast the
//! round before (an alpha-synchronizer: a round-`r` message holds everything its sender
//! had from its neighbours' rounds `< r`, so `d` such rounds still flood `d` hops).
//! A flood then takes `d` radio hops instead of `d` round durations, and an iteration's
//! decision comes three floods and the computations after the epoch start, not `3d`
//! round durations. A lost message or a silent neighbour only falls back on the
//! deadline. Round 0 starts with the epoch and the rounds after the decision keep to
//! their deadlines, so the messages per epoch stay `R`; so do all rounds of the first
//! epoch an agent runs, in which it learns who its neighbours are, and of an epoch
//! whose decision commits or aborts a merge (the handshake's offers need the time).

/// One flooding round of the schedule: the epoch and the round within it. Ordered by
/// epoch, then round, which is the order the rounds run in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct RoundId {
    pub epoch: u64,
    pub round: u32,
}

/// The timing of the whole swarm (identical for every agent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    pub f_f: f64,
    pub round_duration: f64,
    pub rounds_per_epoch: u32,
}

/// Times within this of a deadline count as at the deadline (float noise in
/// `k / f_f + r * round_duration`).
const TIME_TOL: f64 = 1e-9;

/// The largest epoch the schedule reports (2^52).
pub const MAX_EPOCH: u64 = 1 << 52;

impl Schedule {
    /// `None` when fewer than 4 rounds fit into an epoch.
    pub fn new(f_f: f64, round_duration: f64) -> Option<Self> {
        if !(f_f.is_finite() && f_f > 0.0 && round_duration.is_finite() && round_duration > 0.0) {
            return None;
        }
        let r = (1.0 / (f_f * round_duration) + TIME_TOL).floor();
        if !(4.0..=1.0e6).contains(&r) {
            return None;
        }
        Some(Self {
            f_f,
            round_duration,
            rounds_per_epoch: r as u32,
        })
    }

    /// The largest number of rounds per flooding phase: four phases fit into an epoch.
    pub fn max_phase_rounds(&self) -> u32 {
        (self.rounds_per_epoch / 4).max(1)
    }

    pub fn epoch_start(&self, epoch: u64) -> f64 {
        epoch as f64 / self.f_f
    }

    /// The start of a round (the deadline of the round before).
    pub fn start(&self, s: RoundId) -> f64 {
        self.epoch_start(s.epoch) + f64::from(s.round) * self.round_duration
    }

    /// The round that is running at time `t` (times before 0 count as round 0 of epoch 0).
    pub fn round_at(&self, t: f64) -> RoundId {
        if !(t.is_finite() && t > 0.0) {
            return RoundId { epoch: 0, round: 0 };
        }
        // Beyond 2^52 epochs times have no sub-epoch resolution left; clamping there
        // keeps every `epoch + 2` of the protocol far from overflow.
        let mut epoch = ((t * self.f_f + TIME_TOL).floor() as u64).min(MAX_EPOCH);
        // Guard against the float rounding of k / f_f one way or the other.
        if self.epoch_start(epoch) > t + TIME_TOL {
            epoch = epoch.saturating_sub(1);
        }
        let into = t - self.epoch_start(epoch);
        let round =
            ((into / self.round_duration + TIME_TOL).floor() as u32).min(self.rounds_per_epoch - 1);
        RoundId { epoch, round }
    }

    /// The round after `s`.
    pub fn next(&self, s: RoundId) -> RoundId {
        if s.round + 1 >= self.rounds_per_epoch {
            RoundId {
                epoch: s.epoch.saturating_add(1),
                round: 0,
            }
        } else {
            RoundId {
                epoch: s.epoch,
                round: s.round + 1,
            }
        }
    }

    /// A global round counter (for neighbour timeouts and versions).
    pub fn global_round(&self, s: RoundId) -> u64 {
        s.epoch
            .saturating_mul(u64::from(self.rounds_per_epoch))
            .saturating_add(u64::from(s.round))
    }

    /// Whether the deadline of `s` (its start) has passed at time `t`.
    pub fn reached(&self, s: RoundId, t: f64) -> bool {
        self.start(s) <= t + TIME_TOL
    }
}

/// The rounds of one epoch's phases (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Phases {
    /// `d`: the rounds each flooding phase lasts (`d_G` plus the slack, from 1 to
    /// [`Schedule::max_phase_rounds`]).
    pub rounds_per_phase: u32,
}

impl Phases {
    /// Round at whose start the regions are computed (after the obstacle flood).
    pub fn regions(&self) -> u32 {
        self.rounds_per_phase
    }
    /// Round at whose start the intersection rows and merge candidates are computed.
    pub fn rows(&self) -> u32 {
        2 * self.rounds_per_phase
    }
    /// Round at whose start the team decides, computes its formation and claims.
    pub fn decision(&self) -> u32 {
        3 * self.rounds_per_phase
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_follow_the_shared_clock() {
        let s = Schedule::new(1.0, 0.05).unwrap();
        assert_eq!(s.rounds_per_epoch, 20);
        assert_eq!(s.max_phase_rounds(), 5);
        assert_eq!(s.round_at(0.0), RoundId { epoch: 0, round: 0 });
        assert_eq!(s.round_at(0.05), RoundId { epoch: 0, round: 1 });
        assert_eq!(s.round_at(1.0), RoundId { epoch: 1, round: 0 });
        assert_eq!(
            s.round_at(2.999),
            RoundId {
                epoch: 2,
                round: 19
            }
        );
        assert!(s.reached(RoundId { epoch: 3, round: 0 }, 3.0));
        assert_eq!(
            s.next(RoundId {
                epoch: 2,
                round: 19
            }),
            RoundId { epoch: 3, round: 0 }
        );
        // An odd rate: every round start maps back to its round.
        let s = Schedule::new(0.7, 0.11).unwrap();
        for e in 0..50 {
            for r in 0..s.rounds_per_epoch {
                let id = RoundId { epoch: e, round: r };
                assert_eq!(s.round_at(s.start(id)), id);
            }
        }
        assert!(Schedule::new(1.0, 0.3).is_none());
    }
}
