//! Order statistics of measured samples: what every run reports of its timings.

use serde::{Deserialize, Serialize};

/// Median and 99th percentile (nearest rank) of a set of values.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    pub median: Option<f64>,
    pub p99: Option<f64>,
}

impl Percentiles {
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| {
            let k = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
            v[k - 1]
        };
        Self {
            median: Some(rank(0.5)),
            p99: Some(rank(0.99)),
        }
    }
}
