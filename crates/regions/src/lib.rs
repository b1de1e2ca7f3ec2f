//! Goal-directed obstacle-free convex regions in position-time space, thesis 4-2 and
//! the region parts of 4-3 and 4-4.
//!
//! For one agent: the collision check along the direct path (4-2-1), the intermediate
//! goal with its avoidance action (4-2-2), the seed points (4-10)-(4-12) and the IRIS-style
//! inflation of the GDOFCR with its relaxations (4-2-3, 4-13); plain IRIS from given seed
//! points (the "original approach" of the thesis's comparisons); the reachability
//! constraints of 4-4; the additional half-space (4-15) and the size of region
//! intersections used by the intersection graph (Alg. 5).
//!
//! It deliberately knows nothing of teams, messages or time beyond the horizon `[0, tau]`:
//! the protocol crate decides whose regions to intersect and when.

pub mod gdofcr;
pub mod goal;
pub mod inflation;
pub mod intersection;
pub mod mvie;
pub mod problem;
pub mod reachability;
pub mod separation;

pub use goal::{
    AvoidanceAction, GoalError, GoalInput, GoalParams, IntermediateGoal, intermediate_goal,
    preferred_velocity, seed_points,
};
pub use mvie::{
    ChebyshevBall, Mvie, MvieError, MvieOptions, MvieWorkspace, chebyshev_centre, mvie, mvie_with,
};
