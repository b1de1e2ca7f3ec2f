//! The embedded, deterministic simulation of a formation swarm in one process (thesis
//! chapter 5): a world of static and moving convex obstacles, what each drone senses of it
//! within `r_B`, a drone motion model with speed and acceleration limits behind a trait,
//! the local planner on every drone, the radio model between the agents, and a
//! discrete-event loop on simulated time that drives every [`protocol::Agent`] with its
//! observations, radio messages and wake-ups. It reads scenarios from TOML (every key
//! checked, errors naming the key path), runs one variant or a sweep of them over worker
//! threads, and computes the thesis's measures (success, inter-agent distances, time
//! split, time broken, splits and merges, collisions, deadlock) plus compute and message
//! costs, with a per-sample trace and the event log of every run.
//!
//! It does not do full quadrotor dynamics or a tracking controller yet (the motion model
//! is a point mass; [`motion::DroneModel`] is where they plug in), it implements no part
//! of the method itself (that is the `protocol` crate's), and it writes no files and
//! prints nothing: the `swarm run` command turns a [`RunResult`] into `metrics.json` and
//! trace CSVs. Everything but the measured compute time is a function of the scenario,
//! the variant and the seed.

pub mod collision;
mod error;
pub mod metrics;
pub mod motion;
pub mod scenario;
mod simulation;
pub mod trace;
pub mod world;

pub use error::{ScenarioError, SimError};
pub use metrics::{MetricsReport, RunMetrics, Summary};
pub use protocol::Method;
pub use scenario::{Scenario, Variant};
pub use simulation::{
    LoggedEvent, RunResult, TeamEvents, agent_config, centroid, deadlocked, run_scenario,
    run_variants, team_at_goal,
};
