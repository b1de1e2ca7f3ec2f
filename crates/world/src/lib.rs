//! The simulated world of the formation swarm: convex obstacles that stand still or move
//! by translation, what a drone senses of them within `r_B` (thesis 2-1-1), the drone's
//! motion model behind a trait, and the exact collision tests and counting that every
//! run's safety measure rests on.
//!
//! It serves both the embedded simulation (`sim`) and the simulated world as a Zenoh peer
//! (`peers/sim`), so that the two fly and judge drones identically. It knows nothing of
//! the method: no agent, no region, no radio; it depends on `geom` alone.

pub mod collision;
pub mod motion;
pub mod obstacles;
pub mod stats;

pub use collision::{CollisionCounter, Collisions, Contact};
pub use motion::{DroneModel, DroneState, PointMass};
pub use obstacles::{ObstacleMotion, ObstacleSpec, World, WorldObstacle};
pub use stats::Percentiles;

/// Why a world could not be built.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("obstacle {index}: {source}")]
    Obstacle {
        index: usize,
        #[source]
        source: geom::GeomError,
    },
}
