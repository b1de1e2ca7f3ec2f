//! How the core measures the compute time of the agent's work.

use std::time::Instant;

/// A monotonic reading in microseconds; only differences matter.
pub trait Stopwatch {
    fn now_us(&mut self) -> f64;
}

/// The wall clock (the default): what a drone's computer really spends.
#[derive(Debug, Clone, Copy)]
pub struct WallStopwatch {
    origin: Instant,
}

impl Default for WallStopwatch {
    fn default() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Stopwatch for WallStopwatch {
    fn now_us(&mut self) -> f64 {
        self.origin.elapsed().as_secs_f64() * 1e6
    }
}
