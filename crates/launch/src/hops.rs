//! The radio's relay latency as the launching peer sees it.

use std::collections::HashMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::sync::Mutex;
use std::time::Instant;

/// The radio's hop latency as this peer sees it: every `radio/<a>/out` and `radio/<b>/in`
/// sample is stamped on arrival, in Zenoh's receiving thread (a callback subscriber), so
/// that a burst queued behind this peer's own work does not count as latency.
#[derive(Default)]
pub(crate) struct HopTimer {
    /// Hash of the payload (the envelope names its sender) of recent `out` samples and
    /// when they arrived.
    outs: HashMap<u64, Instant>,
    pub(crate) latency_ms: Vec<f64>,
}

impl HopTimer {
    pub(crate) fn on_out(&mut self, payload: &[u8], at: Instant) {
        self.outs.insert(payload_hash(payload), at);
    }

    pub(crate) fn on_in(&mut self, payload: &[u8], at: Instant) {
        if let Some(sent) = self.outs.get(&payload_hash(payload)) {
            self.latency_ms
                .push(at.saturating_duration_since(*sent).as_secs_f64() * 1e3);
        }
    }

    /// Forgets the `out` samples that arrived before `before`.
    pub(crate) fn prune(&mut self, before: Instant) {
        self.outs.retain(|_, at| *at >= before);
    }
}

/// Locks the hop timer, also after a panic in a callback (its data stays usable).
pub(crate) fn lock(timer: &Mutex<HopTimer>) -> std::sync::MutexGuard<'_, HopTimer> {
    timer.lock().unwrap_or_else(|e| e.into_inner())
}

fn payload_hash(bytes: &[u8]) -> u64 {
    let mut h = DefaultHasher::new();
    bytes.hash(&mut h);
    h.finish()
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[test]
    fn hops_are_timed_from_the_out_sample_of_the_same_payload() {
        let t0 = Instant::now();
        let ms = |x: u64| t0 + Duration::from_millis(x);
        let mut h = HopTimer::default();
        h.on_out(b"a", ms(0));
        h.on_out(b"b", ms(1));
        h.on_in(b"a", ms(2));
        h.on_in(b"b", ms(4));
        h.on_in(b"a", ms(5));
        // Never seen going out: not a hop.
        h.on_in(b"c", ms(5));
        assert_eq!(h.latency_ms, vec![2.0, 3.0, 5.0]);
        h.prune(ms(1));
        h.on_in(b"a", ms(6));
        h.on_in(b"b", ms(6));
        assert_eq!(h.latency_ms, vec![2.0, 3.0, 5.0, 5.0]);
    }
}
