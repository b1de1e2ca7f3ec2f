//! The local planner of each drone (thesis 4-5-2): reciprocal collision avoidance in 3D
//! after ORCA (van den Berg, Guy, Lin and Manocha, "Reciprocal n-body collision
//! avoidance", 2011), in the structure of RVO2-3D. Given the agent's position, velocity
//! and preferred velocity (toward its formation slot, [`preferred_velocity_to`]), its
//! neighbours and the obstacles it senses, [`Planner::plan`] returns the velocity to fly
//! for the next step: the closest one to the preferred velocity within the speed-limit
//! sphere that satisfies one half-space per neighbour (ORCA, responsibility 1/2,
//! [`orca`]) and one per nearby obstacle (a supporting plane of the obstacle's truncated
//! velocity obstacle, [`obstacle`](crate::obstacle)), by the linear programs of [`lp`].
//!
//! It does not model the vehicle's dynamics (acceleration limits, attitude): the
//! velocity is a reference for a tracking controller, and the guarantees below assume it
//! is flown exactly for one step. It does no global planning: behind a wide obstacle the
//! agent can stop (safely) where a purely local method has no way around; the
//! obstacle-free regions of the `regions` crate keep the targets reachable. It does not
//! predict neighbours beyond constant velocity, and it does no I/O and keeps no clock.
//!
//! # Guarantees
//!
//! Let every agent move at its planned velocity for one time step `dt`, obstacles
//! translate at their stated velocities, and the agent start outside every obstacle
//! dilated by its radius `r` and apart from its neighbours by the sum of the radii.
//!
//! - **Speed:** `|v| <= max_speed` always (zero on invalid input).
//! - **Obstacles:** while the obstacle planes are jointly feasible (outcome not
//!   [`PlanOutcome::ObstaclesRelaxed`]), the agent's centre does not enter any obstacle
//!   dilated by `r` within the step: every obstacle plane excludes the obstacle's whole
//!   velocity obstacle over `obstacle_time_horizon >= dt`. For static obstacles the
//!   planes are always jointly feasible (they all admit `v = 0`), so an agent among
//!   static obstacles only never enters one, whatever its neighbours do; it may stop in
//!   front of one instead of getting around it. A moving obstacle's plane is infeasible
//!   only if the obstacle closes in faster than the agent can retreat at `max_speed`.
//!   The contact is closed: the agent may graze the dilated boundary (distance exactly
//!   `r`, up to rounding of about 1e-9 m).
//! - **Neighbours:** ORCA's guarantee: if all agents run this planner with the same
//!   parameters and all their programs are feasible, no two come closer than the sum of
//!   their radii. When a program is infeasible ([`PlanOutcome::NeighboursRelaxed`]), the
//!   velocity minimises the largest violation of the ORCA planes and pairs can come
//!   closer; an existing overlap is resolved within about one step when possible.
//! - **Invalid input** (NaN or infinite coordinates, negative radius): zero velocity and
//!   `last_plan_was_feasible() == false`, never a panic.
//!
//! Head-on encounters, where the relative velocity lies on the axis of a velocity
//! obstacle, are resolved by passing on the right (in the horizontal plane); both
//! agents compute mirrored constraints, so they pick opposite sides. Mirror-symmetric
//! crowds (a ring of agents swapping sides) would otherwise lock, because the optimum
//! is unique and stays on each agent's mirror plane: with constraints present, the
//! preferred velocity is perturbed by at most [`DITHER`]` x max_speed` per axis, a
//! pseudo-random function of the agent's position (reproducible, like the random
//! perturbation of RVO2's examples). Without constraints the preferred velocity is
//! returned unchanged (clamped to `max_speed`).
//!
//! In dense crowds some programs are infeasible (an agent squeezed between neighbours
//! whose planes point in opposite directions); in a ring of 16 agents swapping to the
//! antipodes the closest pair then reached 0.567 m for 2r = 0.6 m.
//!
//! Determinism: the result is a pure function of the inputs and their order; on the
//! same architecture it is bit-identical. Across architectures, `sin`, `atan2` and
//! fused multiply-adds may differ in the last bits, which can change the result in
//! degenerate cases only.

mod error;
pub mod lp;
pub mod obstacle;
pub mod orca;
mod params;
mod planner;
mod preferred;

pub use error::PlannerError;
pub use geom::Vec3;
pub use lp::{LpSolution, LpStatus, Plane, VelocityLp};
pub use params::PlannerParams;
pub use planner::{DITHER, Neighbour, PlanOutcome, Planner, PlannerObstacle};
pub use preferred::preferred_velocity_to;
