//! What a run reports: the `zenoh` part of `metrics.json`, beside the embedded mode's
//! `runs` and `summary`.

use std::collections::BTreeMap;

use protocol::AgentId;
use serde::Serialize;
use sim::metrics::{MetricsReport, RunMetrics};
use swarm_sim::Lateness;

use crate::CpuReport;

/// The `zenoh` part of one run in metrics.json.
#[derive(Debug, Clone, Serialize)]
pub struct ZenohRun {
    pub variant: usize,
    pub label: String,
    pub endpoint: String,
    pub time_scale: f64,
    /// Wall seconds from the first process started to the last one stopped.
    pub wall_s: f64,
    /// Wall seconds the world's clock ran.
    pub world_wall_s: f64,
    /// The fixed radio latency (s) the emulator modelled instead of the scenario's.
    pub radio_latency_override_s: Option<f64>,
    /// Relay latency of the radio (ms of wall time): `radio/<a>/out` to `radio/<b>/in`.
    pub radio_hop_latency_ms: LatencyStats,
    /// How late the world's steps were against their wall schedule.
    pub world_lateness_ms: WorldLateness,
    /// Whether the world kept real time: its 99th percentile of lateness below one
    /// motion step.
    pub real_time: bool,
    /// CPU time of every process of the run.
    pub cpu: CpuReport,
    /// Peak resident memory (KiB, `VmHWM`) of every process: the world's from its
    /// record, the others' when the world had finished.
    pub peak_rss_kib: BTreeMap<String, u64>,
    /// Per agent id, over all its incarnations.
    pub agents: BTreeMap<AgentId, AgentCost>,
    pub telemetry_received: u64,
    pub telemetry_malformed: u64,
    pub setpoints: u64,
    pub malformed_setpoints: u64,
    /// The emulator's `emulator/counters` answer at the end of the run.
    pub emulator: Option<serde_json::Value>,
    /// Children that were not running any more when the run ended, with their status.
    pub exited_early: BTreeMap<String, String>,
}

#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LatencyStats {
    pub median: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
    pub samples: u64,
}

/// The world's lateness against its wall schedule (ms of wall time), from its record.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct WorldLateness {
    pub median: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
    /// One motion step in wall time.
    pub motion_step: f64,
    /// Steps measured.
    pub steps: u64,
    /// Steps more than one motion step late.
    pub late_steps: u64,
}

impl From<&Lateness> for WorldLateness {
    fn from(l: &Lateness) -> Self {
        Self {
            median: l.median_ms,
            p99: l.p99_ms,
            max: l.max_ms,
            motion_step: l.step_ms,
            steps: l.steps,
            late_steps: l.late_steps,
        }
    }
}

/// One agent's costs (sums over its incarnations: a restart resets its counters).
#[derive(Debug, Clone, Default, Serialize)]
pub struct AgentCost {
    pub iterations: u64,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    pub messages_received: u64,
    pub bytes_per_iteration: f64,
    pub messages_per_iteration: f64,
    /// Incarnations seen (2 after one restart).
    pub incarnations: u64,
    /// The latest telemetry's drop counters of each incarnation, summed.
    pub dropped: BTreeMap<String, u64>,
}

/// One variant run over Zenoh: the measures of the embedded mode and the `zenoh` extras.
#[derive(Debug, Clone)]
pub struct VariantReport {
    pub metrics: RunMetrics,
    pub zenoh: ZenohRun,
}

/// `metrics.json` of the Zenoh mode: the embedded mode's `runs` and `summary`, and
/// `zenoh`, one entry per run.
#[derive(Debug, Serialize)]
pub struct Report {
    #[serde(flatten)]
    pub metrics: MetricsReport,
    pub zenoh: Vec<ZenohRun>,
}

impl Report {
    pub fn new(runs: Vec<VariantReport>) -> Self {
        let (metrics, zenoh) = runs.into_iter().map(|r| (r.metrics, r.zenoh)).unzip();
        Self {
            metrics: MetricsReport::new(metrics),
            zenoh,
        }
    }
}
