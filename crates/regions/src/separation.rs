//! The first step of each IRIS iteration: hyperplanes that separate the current
//! ellipsoid from every obstacle in position-time (thesis 4-2-3; Deits and Tedrake,
//! "Computing large convex regions of obstacle-free space through semidefinite
//! programming", 2015).

use geom::{Ellipsoid, GeomError, HPolytope, MinNormWorkspace, Vec4};
use nalgebra::Matrix4;
use thiserror::Error;

/// The obstacles of one problem as the inflation sees them: the position-time vertices
/// of every lifted, dilated obstacle, stored flat so that a problem is one allocation.
#[derive(Debug, Clone, Default)]
pub struct ObstacleVertices {
    points: Vec<Vec4>,
    ranges: Vec<(usize, usize)>,
}

impl ObstacleVertices {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn clear(&mut self) {
        self.points.clear();
        self.ranges.clear();
    }

    /// Adds one obstacle given by (a superset of) its vertices.
    pub fn push(&mut self, vertices: impl IntoIterator<Item = Vec4>) {
        let start = self.points.len();
        self.points.extend(vertices);
        self.ranges.push((start, self.points.len()));
    }

    pub fn len(&self) -> usize {
        self.ranges.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// The vertices of obstacle `i`.
    pub fn get(&self, i: usize) -> &[Vec4] {
        let (s, e) = self.ranges[i];
        &self.points[s..e]
    }
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum SeparationError {
    /// The ellipsoid's centre lies in obstacle `obstacle`: no hyperplane through the
    /// closest point exists. The seed ellipsoid was in collision.
    #[error("the ellipsoid's centre lies inside obstacle {obstacle}")]
    CentreInObstacle { obstacle: usize },
    /// The ellipsoid's shape matrix is not positive definite.
    #[error("the ellipsoid is degenerate")]
    DegenerateEllipsoid,
    #[error("closest point of obstacle {obstacle}: {source}")]
    ClosestPoint { obstacle: usize, source: GeomError },
}

/// Buffers reused across calls so that an inflation allocates nothing once warm.
#[derive(Debug, Default)]
pub struct SeparationWorkspace {
    /// Obstacle vertices mapped into the ellipsoid's unit-ball coordinates.
    unit_coords: Vec<Vec4>,
    /// `(lower bound on the ellipsoid distance, obstacle index)`, nearest first.
    order: Vec<(f64, usize)>,
    min_norm: MinNormWorkspace<4>,
}

impl SeparationWorkspace {
    pub fn new() -> Self {
        Self::default()
    }
}

/// Appends to `out` one hyperplane per obstacle that the hyperplanes found so far do not
/// already exclude, nearest obstacle first (IRIS, Alg. 2 of Deits and Tedrake).
///
/// Each hyperplane is tangent to the scaled ellipsoid `{C u + d : ||u|| <= r}` at the
/// obstacle's closest point in ellipsoid coordinates `y* = argmin ||C^{-1}(x - d)||`:
/// in unit coordinates it is `y* . y <= ||y*||^2`, which in position-time reads
/// `(C^{-1} y*) . x <= (C^{-1} y*) . d + ||y*||^2`. Ordering by distance means a near
/// obstacle's plane often excludes farther ones, which then need no closest-point solve.
pub fn separating_hyperplanes(
    ellipsoid: &Ellipsoid<4>,
    obstacles: &ObstacleVertices,
    out: &mut HPolytope<4>,
    ws: &mut SeparationWorkspace,
) -> Result<(), SeparationError> {
    let c_inv: Matrix4<f64> = ellipsoid
        .c
        .cholesky()
        .ok_or(SeparationError::DegenerateEllipsoid)?
        .inverse();
    let d = ellipsoid.d;

    ws.unit_coords.clear();
    ws.unit_coords
        .extend(obstacles.points.iter().map(|v| c_inv * (v - d)));
    ws.order.clear();
    for (i, &(s, e)) in obstacles.ranges.iter().enumerate() {
        // The nearest vertex bounds the hull's distance from above; as an ordering key
        // it is what IRIS uses, and it is cheap.
        let nearest = ws.unit_coords[s..e]
            .iter()
            .map(|y| y.norm_squared())
            .fold(f64::INFINITY, f64::min);
        ws.order.push((nearest, i));
    }
    // Ties by index keep the result independent of the sort's stability.
    ws.order
        .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));

    let first_new = out.len();
    for k in 0..ws.order.len() {
        let i = ws.order[k].1;
        let (s, e) = obstacles.ranges[i];
        let vertices = &obstacles.points[s..e];
        let excluded = out
            .faces()
            .skip(first_new)
            .any(|(a, b)| vertices.iter().all(|v| a.dot(v) >= b));
        if excluded {
            continue;
        }
        let closest = ws.min_norm.solve(&ws.unit_coords[s..e]).map_err(|source| {
            SeparationError::ClosestPoint {
                obstacle: i,
                source,
            }
        })?;
        let y = closest.point;
        let dist2 = y.norm_squared();
        if dist2 <= 1e-18 {
            return Err(SeparationError::CentreInObstacle { obstacle: i });
        }
        let a = c_inv * y; // C is symmetric, so C^{-T} = C^{-1}.
        let norm = a.norm();
        if norm <= f64::EPSILON || !norm.is_finite() {
            return Err(SeparationError::DegenerateEllipsoid);
        }
        out.push_unit(a / norm, (a.dot(&d) + dist2) / norm);
    }
    Ok(())
}

/// The distance in position-time from the segment `p1 p2` to the nearest obstacle,
/// `min_j dist(segment, conv V_j)`: the min-norm point of `conv{v - p1, v - p2 : v in V_j}`
/// (the hull minus the segment). The seed ellipsoid of [`crate::inflation::seed_ellipsoid`]
/// lies within its half-width of the segment, so a half-width below this clearance keeps
/// it obstacle-free, as IRIS requires of its first ellipsoid. `+inf` without obstacles.
pub fn segment_clearance(
    p1: &Vec4,
    p2: &Vec4,
    obstacles: &ObstacleVertices,
    ws: &mut SeparationWorkspace,
) -> Result<f64, SeparationError> {
    let mut clearance = f64::INFINITY;
    for (i, &(s, e)) in obstacles.ranges.iter().enumerate() {
        ws.unit_coords.clear();
        for v in &obstacles.points[s..e] {
            ws.unit_coords.push(v - p1);
            ws.unit_coords.push(v - p2);
        }
        let closest =
            ws.min_norm
                .solve(&ws.unit_coords)
                .map_err(|source| SeparationError::ClosestPoint {
                    obstacle: i,
                    source,
                })?;
        clearance = clearance.min(closest.distance);
    }
    Ok(clearance)
}
