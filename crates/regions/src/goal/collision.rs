//! Collision check of the direct path, thesis 4-2-1.

use geom::{HPolytope, LiftedObstacle, Vec3, clip_segment};

use super::GoalError;

/// A path whose part inside an obstacle is no longer than this (m) only touches it: the
/// robot on the boundary of a dilated obstacle moving away from it, or a path through a
/// vertex. Touching is not a collision (the dilated set is the set of contact positions).
pub const TOUCH_TOL: f64 = 1e-6;

/// The obstacle that the intermediate goal accounts for: the first one hit on the
/// direct path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    /// Index into the obstacle slice.
    pub obstacle: usize,
    /// `d_col`: distance from `p` to the first point of the path inside the obstacle
    /// (0 if `p` itself is inside its swept hull).
    pub d_col: f64,
}

/// `d_col(i)` of thesis 4-2-1 for one obstacle: where the segment `p -> p_r` first
/// enters the obstacle, or `None` if it does not.
///
/// A static obstacle is its dilated polytope. A dynamic one is, conservatively, the
/// convex hull of the volume it occupies within `[0, tau]` (its 3D swept hull), so the
/// check does not depend on when the robot would pass. The clipping is geom's
/// Cyrus-Beck ([`geom::clip_segment`], the thesis's reference \[49\]). A path whose part
/// inside is at most [`TOUCH_TOL`] long only touches the obstacle and is not a
/// collision; a path running along a face (within geom's clipping tolerance) is one.
pub fn collision_distance(
    p: &Vec3,
    p_r: &Vec3,
    obstacle: &LiftedObstacle,
) -> Result<Option<f64>, GoalError> {
    if obstacle.is_static() {
        return Ok(entry_distance_beyond_touch(
            obstacle.base().hpolytope(),
            p,
            p_r,
        ));
    }
    let swept = obstacle.swept_hull3()?;
    Ok(entry_distance_beyond_touch(swept.hpolytope(), p, p_r))
}

/// `d_col`: the distance from `p` to where the segment enters `poly`, unless the part of
/// the segment inside is at most [`TOUCH_TOL`] long.
fn entry_distance_beyond_touch(poly: &HPolytope<3>, p: &Vec3, p_r: &Vec3) -> Option<f64> {
    let (t_in, t_out) = clip_segment(poly, p, p_r)?;
    let length = (p_r - p).norm();
    ((t_out - t_in) * length > TOUCH_TOL).then_some(t_in * length)
}

/// The collision check of thesis 4-2-1: `d_col(i)` for every obstacle of the consensus
/// set, and the closest one, `argmin_i d_col(i)`. Ties (equal `d_col`) go to the lower
/// index, so every agent of a team picks the same obstacle from the same sorted set.
/// `None` if the direct path is free.
pub fn collision_check(
    p: &Vec3,
    p_r: &Vec3,
    obstacles: &[LiftedObstacle],
) -> Result<Option<Collision>, GoalError> {
    let mut closest: Option<Collision> = None;
    for (i, obstacle) in obstacles.iter().enumerate() {
        if let Some(d_col) = collision_distance(p, p_r, obstacle)?
            && closest.is_none_or(|c| d_col < c.d_col)
        {
            closest = Some(Collision { obstacle: i, d_col });
        }
    }
    Ok(closest)
}
