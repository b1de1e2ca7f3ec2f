//! The multi-process orchestrator of `swarm run --zenoh`: one variant of a scenario as a
//! swarm of processes talking over Zenoh on loopback.
//!
//! Per variant ([`Launcher::run`]): a free loopback port; the world (`swarm-sim`,
//! listening on it, recording, holding its clock until every agent is alive), the radio
//! emulator (`net-emulator`) and one `swarm-agent` per drone, all connecting to it
//! ([`Binaries`] finds them next to the running executable); this process is a Zenoh
//! peer too and subscribes to every agent's telemetry and to the radio keys. When the
//! world reaches the scenario's duration it writes its record ([`swarm_sim::Record`],
//! read back as the world peer's own type) and exits; the emulator's counters are
//! queried, every child is stopped (SIGTERM, then SIGKILL after [`GRACE`]; also on error
//! and when the caller's shutdown future resolves, e.g. on Ctrl-C or SIGTERM), and the
//! measures are computed as the embedded run computes them ([`compute_metrics`]):
//! positions, collisions and the goal from the world's record, teams, splits, merges,
//! formation broken, compute and message costs from the telemetry.
//!
//! What a run reports beside the embedded measures ([`ZenohRun`], the `zenoh` part of
//! `metrics.json`): the wall time, the relay latency of the radio (from an agent's
//! `radio/<a>/out` to a receiver's `radio/<b>/in`, as seen by this peer: both stamped on
//! arrival in Zenoh's receiving thread), each agent's bytes and messages per iteration
//! and drop counters, the emulator's counters, how late the world's steps were against
//! their wall schedule (`world_lateness_ms`; the run kept real time when the 99th
//! percentile stays below one motion step) and the CPU time of every process
//! ([`CpuReport`]): read from `/proc/<pid>/stat` ([`swarm_sim::cpu`]) of each child when
//! the world's clock starts and when it has finished, right before the children are
//! stopped; the world, which exits by itself, reports its own in its record.
//! `DIR/processes-<variant>.json` (written once everything is started) names the
//! endpoint and the children's pids, `DIR/logs-<variant>/` holds their standard error,
//! `DIR/record-<variant>.json` the world's record.
//!
//! It does not parse command lines, write `metrics.json` or print: the `swarm` command
//! does. It does not model anything: the peers do.

mod binaries;
mod children;
mod cpu_report;
mod error;
mod hops;
mod metrics;
mod report;
mod run;

pub use binaries::Binaries;
pub use children::GRACE;
pub use cpu_report::{CpuReport, KindCpu, ProcessCpu, cpu_report};
pub use error::LaunchError;
pub use metrics::{agent_costs, compute_metrics};
pub use report::{AgentCost, LatencyStats, Report, VariantReport, WorldLateness, ZenohRun};
pub use run::{Launcher, Options, STARTUP};
