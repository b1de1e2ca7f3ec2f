//! One agent of the formation swarm as a sans-IO state machine (thesis chapters 3 and 4,
//! design: "Sans-IO protocols").
//!
//! The caller hands the [`Agent`] its inputs — ticks with the current time, its pose and
//! the obstacles it senses, reference updates and radio messages from neighbours — and
//! drains what it wants done: messages to broadcast, a new target position, events and
//! the time it next wants to be woken. Nothing in here opens a socket, reads a clock,
//! sleeps, spawns or draws unseeded randomness, so the deterministic simulator, the
//! Zenoh driver and the tests all drive the same code.
//!
//! Every `1 / f_f` (one epoch of the shared clock, cut into flooding rounds: [`clock`])
//! the agent runs the thesis's iteration with its team: consensus on the obstacles by
//! flooding (Alg. 1, [`consensus`]) for `d_G` rounds, `d_G` from the team's
//! communication graph learnt from flooded neighbour lists ([`graph`]); its
//! goal-directed region and the additional half-space (4-2, (4-15)); flooding of the
//! regions (Alg. 4) and of the upper-triangle rows of the intersection graph (Alg. 5);
//! the split by spectral bipartition ([`partition`], 4-3-1), else the merge check
//! (Alg. 7, 8) and handshake (Alg. 6, [`merge`]); the optimal formation and the
//! assignment, with the fallback on the original regions ([`formation_step`], 4-4,
//! 4-5-1); its target is its slot. Floods are deltas plus anti-entropy digests
//! ([`flood`]), so that loss delays information but views converge once messages flow
//! again; membership is by per-epoch self-confirmation with deterministic team names
//! ([`team`]), so that no agent is ever in two teams' views and a team whose radio graph
//! falls apart continues as its connected parts. Messages are postcard in a versioned
//! envelope, decoded bounded and total ([`wire`]).
//!
//! **Determinism.** All sets are ordered by agent id (`BTreeMap`, sorted `Vec`s) wherever
//! the order reaches an output, and every member computes partition, formation and
//! assignment from the same flooded numbers (regions travel as unit rows used bit for
//! bit, by the origin too), so the same inputs give bit-identical outputs. On a swarm
//! of mixed architectures the floating-point results of the solvers (MVIE, eigen,
//! formation) may differ in the last bits; a near-tie in the split, the merge choice or
//! the assignment may then be decided differently by different members, which the
//! membership reconciliation turns into an extra rename, never into an agent in two
//! teams.
//!
//! Not here: how messages travel (the radio model in `net-emulator`, Zenoh in
//! `transport`), how the drone flies to its target (the local planner), the world.

mod agent;
mod api;
pub mod clock;
pub mod consensus;
pub mod flood;
pub mod formation_step;
pub mod graph;
pub mod merge;
pub mod partition;
pub mod team;
pub mod wire;

pub use agent::{Agent, AgentConfig, AgentStats, ConfigError, Knowledge, Tuning};
pub use api::*;
