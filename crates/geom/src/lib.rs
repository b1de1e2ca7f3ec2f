//! Geometry of the formation swarm: convex polytopes in H- and V-representation,
//! ellipsoids, the dilation of obstacles by the robot's shape, the lifting of static
//! and moving obstacles into position-time space R^4, segment clipping, and the
//! closest point of a convex hull to the origin.
//!
//! Thesis sections 2-1-2 (obstacles, workspace, obstacle-free convex space) and 4-2-1
//! (collision check); the min-norm point is the inner step of the region inflation
//! (4-10..4-13). Everything here is pure computation on fixed-size nalgebra types; it
//! does no I/O and knows nothing of agents, teams or solvers' set-up.

mod clipping;
mod dilation;
mod ellipsoid;
mod error;
mod hpolytope;
mod lifting;
mod min_norm;
mod minkowski;
mod polytope3;
mod sensed;
#[cfg(test)]
mod test_support;

pub use clipping::{CLIP_TOL, clip_segment, clip_segment_with_tol, entry_distance};
pub use dilation::{
    DEFAULT_POLYGON_SIDES, RobotShape, circumscribed_prism, dilate, dilate_with_sides,
};
pub use ellipsoid::Ellipsoid;
pub use error::GeomError;
pub use hpolytope::HPolytope;
pub use lifting::LiftedObstacle;
pub use min_norm::{MinNormPoint, MinNormSettings, MinNormWorkspace, min_norm_point};
pub use minkowski::{minkowski_sum, minkowski_sum_segment};
pub use polytope3::ConvexPolytope3;
pub use sensed::SensedObstacle;

/// Points and vectors in 3D space.
pub type Vec3 = nalgebra::Vector3<f64>;
/// Points in position-time space `(x, y, z, t)`.
pub type Vec4 = nalgebra::Vector4<f64>;
