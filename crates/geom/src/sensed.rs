//! What a drone's perception reports of an obstacle: the record the world's sensing
//! produces and the agent consumes, so that both sides share one type.

use serde::{Deserialize, Serialize};

use crate::Vec3;

/// An obstacle as the agent's sensing reports it. `id` is the obstacle's identity as
/// the perception layer tracks it (the simulator knows it exactly); consensus merges
/// reports of the same id, the newest observation winning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensedObstacle {
    pub id: u32,
    /// Vertices of its convex hull now.
    pub vertices: Vec<Vec3>,
    /// Its velocity (zero when static).
    pub velocity: Vec3,
}
