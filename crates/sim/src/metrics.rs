//! The thesis's performance measures (5-1) of one run and their summary over runs.
//!
//! - inter-agent distance: over the samples (at the trace rate), the distances of every
//!   pair of agents in the same team (by the agents' own view of their team);
//! - time split: time with more than one team; max teams;
//! - time broken: time during which some agent's latest target says its team's targets
//!   are not all in the team's region (`Target::in_region` false);
//! - success and time to goal, deadlock: see [`crate::scenario::GoalCriteria`];
//! - collisions: events of entering collision (see [`crate::collision`]), not samples;
//! - compute time per agent iteration: wall clock around the agent's `handle` calls,
//!   summed per iteration (the only clock the simulator reads; it varies run to run and
//!   is therefore kept out of every other measure);
//! - messages and bytes sent per agent iteration;
//! - decision delay per agent iteration: shared-clock time from the epoch start to the
//!   decision (three floods and the computations; in the embedded simulator the floods
//!   cost the modelled radio latency and the computations no simulated time);
//! - separations: teams that went on without some members (crash, radio partition),
//!   beside the splits by the intersection graph.

use protocol::Method;
use serde::{Deserialize, Serialize};

/// Collision events of a run (or their sum over runs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Collisions {
    pub robot_robot: u64,
    pub robot_obstacle: u64,
}

/// Statistics of a set of distances; all `None` without samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DistanceStats {
    pub mean: Option<f64>,
    pub max: Option<f64>,
    pub min: Option<f64>,
    /// Population standard deviation.
    pub std: Option<f64>,
    pub samples: u64,
}

/// Running sums behind [`DistanceStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DistanceAccumulator {
    n: u64,
    sum: f64,
    sum_sq: f64,
    min: f64,
    max: f64,
}

impl DistanceAccumulator {
    pub fn push(&mut self, d: f64) {
        if self.n == 0 {
            self.min = d;
            self.max = d;
        } else {
            self.min = self.min.min(d);
            self.max = self.max.max(d);
        }
        self.n += 1;
        self.sum += d;
        self.sum_sq += d * d;
    }

    /// Adds another accumulator's samples (pooled statistics).
    pub fn merge(&mut self, stats: &DistanceStats) {
        let (Some(mean), Some(std), Some(min), Some(max)) =
            (stats.mean, stats.std, stats.min, stats.max)
        else {
            return;
        };
        let n = stats.samples as f64;
        if self.n == 0 {
            self.min = min;
            self.max = max;
        } else {
            self.min = self.min.min(min);
            self.max = self.max.max(max);
        }
        self.n += stats.samples;
        self.sum += mean * n;
        self.sum_sq += n * (std * std + mean * mean);
    }

    pub fn stats(&self) -> DistanceStats {
        if self.n == 0 {
            return DistanceStats::default();
        }
        let n = self.n as f64;
        let mean = self.sum / n;
        let var = (self.sum_sq / n - mean * mean).max(0.0);
        DistanceStats {
            mean: Some(mean),
            max: Some(self.max),
            min: Some(self.min),
            std: Some(var.sqrt()),
            samples: self.n,
        }
    }
}

/// Median and 99th percentile (nearest rank) of a set of values.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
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

/// The measures of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunMetrics {
    pub scenario: String,
    pub variant: usize,
    pub label: String,
    pub method: Method,
    pub obstacle_consensus: bool,
    pub start_offset: [f64; 3],
    pub seed: u64,
    pub duration_s: f64,
    pub success: bool,
    /// First time the goal criterion held; `None` without success.
    pub time_to_goal_s: Option<f64>,
    pub collisions: Collisions,
    pub inter_agent_distance_m: DistanceStats,
    pub time_split_s: f64,
    pub max_teams: usize,
    pub time_broken_s: f64,
    /// Distinct splits (a split reported by several members counts once).
    pub splits: u64,
    /// Distinct merges.
    pub merges: u64,
    /// Distinct teams that separated (went on without members they could not reach).
    pub separations: u64,
    pub deadlock: bool,
    pub compute_us_per_agent_iteration: Percentiles,
    /// Milliseconds of the shared clock from an epoch start to its decision.
    pub decision_delay_ms: Percentiles,
    pub messages_per_agent_iteration: f64,
    pub bytes_per_agent_iteration: f64,
    /// Iterations summed over the agents.
    pub agent_iterations: u64,
    /// Teams at the end.
    pub final_teams: usize,
    /// The radio's frame counters over the run.
    pub radio: net_emulator::Counters,
    /// Every agent iteration's compute time (us), for the pooled summary.
    #[serde(skip)]
    pub compute_samples_us: Vec<f64>,
    /// Every agent iteration's decision delay (ms), for the pooled summary.
    #[serde(skip)]
    pub decision_samples_ms: Vec<f64>,
}

/// Aggregates of a set of runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aggregate {
    pub runs: usize,
    pub success_rate: f64,
    pub collisions: Collisions,
    pub deadlocks: usize,
    /// Mean over the successful runs.
    pub time_to_goal_s: Option<f64>,
    /// Pooled over every sample of every run.
    pub inter_agent_distance_m: DistanceStats,
    /// Mean over runs.
    pub time_split_s: f64,
    /// Largest over runs.
    pub max_teams: usize,
    /// Mean over runs.
    pub time_broken_s: f64,
    /// Sums over runs.
    pub splits: u64,
    pub merges: u64,
    pub separations: u64,
    /// Pooled over every agent iteration of every run.
    pub compute_us_per_agent_iteration: Percentiles,
    pub decision_delay_ms: Percentiles,
    /// Means over runs.
    pub messages_per_agent_iteration: f64,
    pub bytes_per_agent_iteration: f64,
}

/// The aggregate of one method and consensus setting.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    pub method: Method,
    pub obstacle_consensus: bool,
    #[serde(flatten)]
    pub aggregate: Aggregate,
}

/// `summary` of metrics.json: the aggregate over all runs and one per group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    #[serde(flatten)]
    pub all: Aggregate,
    pub groups: Vec<Group>,
}

/// The whole metrics.json document.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricsReport {
    pub runs: Vec<RunMetrics>,
    pub summary: Summary,
}

impl MetricsReport {
    pub fn new(runs: Vec<RunMetrics>) -> Self {
        let summary = summarize(&runs);
        Self { runs, summary }
    }
}

fn mean_of(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, s) = values.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v));
    (n > 0).then(|| s / n as f64)
}

/// Aggregates a set of runs.
pub fn aggregate<'a>(runs: impl Iterator<Item = &'a RunMetrics> + Clone) -> Aggregate {
    let n = runs.clone().count();
    let mut distances = DistanceAccumulator::default();
    let mut compute = Vec::new();
    let mut decision = Vec::new();
    let mut collisions = Collisions::default();
    for r in runs.clone() {
        distances.merge(&r.inter_agent_distance_m);
        compute.extend_from_slice(&r.compute_samples_us);
        decision.extend_from_slice(&r.decision_samples_ms);
        collisions.robot_robot += r.collisions.robot_robot;
        collisions.robot_obstacle += r.collisions.robot_obstacle;
    }
    let successes = runs.clone().filter(|r| r.success).count();
    Aggregate {
        runs: n,
        success_rate: if n == 0 {
            0.0
        } else {
            successes as f64 / n as f64
        },
        collisions,
        deadlocks: runs.clone().filter(|r| r.deadlock).count(),
        time_to_goal_s: mean_of(runs.clone().filter_map(|r| r.time_to_goal_s)),
        inter_agent_distance_m: distances.stats(),
        time_split_s: mean_of(runs.clone().map(|r| r.time_split_s)).unwrap_or(0.0),
        max_teams: runs.clone().map(|r| r.max_teams).max().unwrap_or(0),
        time_broken_s: mean_of(runs.clone().map(|r| r.time_broken_s)).unwrap_or(0.0),
        splits: runs.clone().map(|r| r.splits).sum(),
        merges: runs.clone().map(|r| r.merges).sum(),
        separations: runs.clone().map(|r| r.separations).sum(),
        compute_us_per_agent_iteration: Percentiles::of(&compute),
        decision_delay_ms: Percentiles::of(&decision),
        messages_per_agent_iteration: mean_of(runs.clone().map(|r| r.messages_per_agent_iteration))
            .unwrap_or(0.0),
        bytes_per_agent_iteration: mean_of(runs.map(|r| r.bytes_per_agent_iteration))
            .unwrap_or(0.0),
    }
}

/// The summary: everything, then each (method, consensus) group in order of appearance.
pub fn summarize(runs: &[RunMetrics]) -> Summary {
    let mut keys: Vec<(Method, bool)> = Vec::new();
    for r in runs {
        let k = (r.method, r.obstacle_consensus);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let groups = keys
        .into_iter()
        .map(|(method, cons)| Group {
            method,
            obstacle_consensus: cons,
            aggregate: aggregate(
                runs.iter()
                    .filter(move |r| r.method == method && r.obstacle_consensus == cons),
            ),
        })
        .collect();
    Summary {
        all: aggregate(runs.iter()),
        groups,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_statistics_pool_exactly() {
        let xs = [1.0, 2.0, 4.0];
        let ys = [3.0, 5.0];
        let mut a = DistanceAccumulator::default();
        let mut b = DistanceAccumulator::default();
        let mut all = DistanceAccumulator::default();
        for x in xs {
            a.push(x);
            all.push(x);
        }
        for y in ys {
            b.push(y);
            all.push(y);
        }
        let mut pooled = DistanceAccumulator::default();
        pooled.merge(&a.stats());
        pooled.merge(&b.stats());
        let (p, e) = (pooled.stats(), all.stats());
        assert_eq!(p.samples, 5);
        assert!((p.mean.unwrap() - 3.0).abs() < 1e-12);
        assert!((p.std.unwrap() - e.std.unwrap()).abs() < 1e-12);
        assert_eq!(p.min, Some(1.0));
        assert_eq!(p.max, Some(5.0));
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let p = Percentiles::of(&v);
        assert_eq!(p.median, Some(50.0));
        assert_eq!(p.p99, Some(99.0));
        assert_eq!(Percentiles::of(&[]).median, None);
    }
}
