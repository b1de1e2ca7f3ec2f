//! Per-sender rate limits: a token bucket for each sender, refilled at `rate` per second
//! up to `burst`. A flooding sender only spends its own bucket, so honest senders keep
//! theirs; and what is over the rate is refused before any signature is checked, so a
//! flood costs the receiver a header read per frame, not a verification.

use std::collections::BTreeMap;

/// How many frames a sender may have believed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateLimit {
    /// Frames per second, sustained.
    pub rate: f64,
    /// Frames at once, after a quiet time.
    pub burst: f64,
}

impl Default for RateLimit {
    /// Well above what the protocol sends (an agent broadcasts once per flooding round,
    /// a few tens per second at most) and far below a flood.
    fn default() -> Self {
        Self {
            rate: 200.0,
            burst: 100.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Bucket {
    tokens: f64,
    last: f64,
}

/// Buckets by sender; the caller bounds the senders (only a roster's members get one).
#[derive(Debug, Clone, PartialEq)]
pub struct RateLimiter {
    limit: RateLimit,
    buckets: BTreeMap<u32, Bucket>,
}

impl RateLimiter {
    pub fn new(limit: RateLimit) -> Self {
        Self {
            limit,
            buckets: BTreeMap::new(),
        }
    }

    pub fn limit(&self) -> RateLimit {
        self.limit
    }

    /// Takes a token of `sender`'s at time `now` (s); false if it has none. A clock that
    /// goes back refills nothing.
    pub fn try_take(&mut self, sender: u32, now: f64) -> bool {
        let limit = self.limit;
        let bucket = self.buckets.entry(sender).or_insert(Bucket {
            tokens: limit.burst,
            last: now,
        });
        let elapsed = (now - bucket.last).max(0.0);
        if elapsed.is_finite() {
            bucket.tokens = (bucket.tokens + elapsed * limit.rate).min(limit.burst);
        }
        bucket.last = bucket.last.max(now);
        if bucket.tokens >= 1.0 {
            bucket.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_gets_the_rate_and_the_burst_and_no_more() {
        let limit = RateLimit {
            rate: 100.0,
            burst: 20.0,
        };
        let mut limiter = RateLimiter::new(limit);
        // 10 000 frames per second for two seconds from sender 3.
        let taken = (0..20_000)
            .filter(|i| limiter.try_take(3, f64::from(*i) * 1e-4))
            .count();
        let expected = 20.0 + 2.0 * 100.0;
        assert!(
            (taken as f64 - expected).abs() <= 2.0,
            "{taken} taken, {expected} expected"
        );
        // Sender 4 was never touched by it.
        assert!((0..20).all(|_| limiter.try_take(4, 2.0)));
        assert!(!limiter.try_take(4, 2.0));
    }

    #[test]
    fn a_clock_going_back_or_nan_refills_nothing() {
        let mut limiter = RateLimiter::new(RateLimit {
            rate: 10.0,
            burst: 1.0,
        });
        assert!(limiter.try_take(1, 5.0));
        assert!(!limiter.try_take(1, 1.0));
        assert!(!limiter.try_take(1, f64::NAN));
        assert!(!limiter.try_take(1, 5.05));
        assert!(limiter.try_take(1, 5.1 + 1e-9));
    }
}
