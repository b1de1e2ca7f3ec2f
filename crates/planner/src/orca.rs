//! ORCA half-spaces for neighbouring agents (van den Berg et al., "Reciprocal n-body
//! collision avoidance", section 4; RVO2-3D's `Agent::computeNewVelocity`).
//!
//! For agents A and B with relative position `p = p_B - p_A`, relative velocity
//! `x = v_A - v_B` and combined radius `R`, the velocity obstacle truncated at `tau` is
//! the cone from the origin over the ball `B(p / tau, R / tau)`. Let `u` be the vector
//! from `x` to the closest point of the obstacle's boundary and `n` the boundary's
//! outward normal there. A takes half of the responsibility:
//!
//! ```text
//! ORCA_A = { v : (v - (v_A + u / 2)) . n >= 0 }
//! ```
//!
//! and when B does the same with the mirrored quantities, their new velocities are
//! collision-free for `tau`. When the agents already overlap, the obstacle is the ball
//! `B(p / dt, R / dt)` of the time step `dt` instead, so that the overlap is resolved
//! within one step.

use geom::Vec3;

use crate::Neighbour;
use crate::lp::Plane;

/// Relative length of `ww` (below) under which the relative velocity counts as lying on
/// the cone's axis, where the closest boundary point is a whole circle.
const AXIS_TOL: f64 = 1e-9;

/// The ORCA plane of the agent at `position` moving at `velocity` induced by
/// `neighbour`. `radius` is the agent's own, `time_horizon` is `tau`, `time_step` is
/// `dt`.
pub(crate) fn neighbour_plane(
    position: &Vec3,
    velocity: &Vec3,
    radius: f64,
    neighbour: &Neighbour,
    time_horizon: f64,
    time_step: f64,
) -> Plane {
    let rel_pos = neighbour.position - position;
    let rel_vel = velocity - neighbour.velocity;
    let dist_sq = rel_pos.norm_squared();
    let combined = radius + neighbour.radius;
    let combined_sq = combined * combined;
    let inv_tau = 1.0 / time_horizon;

    let (normal, u) = if dist_sq > combined_sq {
        // No collision yet. `w` is the relative velocity seen from the centre of the
        // cut-off ball.
        let w = rel_vel - inv_tau * rel_pos;
        let w_len_sq = w.norm_squared();
        let dot = w.dot(&rel_pos);
        if dot < 0.0 && dot * dot > combined_sq * w_len_sq {
            // The closest boundary point is on the cut-off sphere. `dot < 0` implies
            // `w != 0`, so the division is safe.
            let w_len = w_len_sq.sqrt();
            let unit_w = w / w_len;
            (unit_w, (combined * inv_tau - w_len) * unit_w)
        } else {
            // The closest boundary point is on the cone: the inscribed ball of the cone
            // centred at `t p` whose normal line passes through the relative velocity.
            let a = dist_sq;
            let b = rel_pos.dot(&rel_vel);
            let c = rel_vel.norm_squared()
                - rel_pos.cross(&rel_vel).norm_squared() / (dist_sq - combined_sq);
            let t = (b + (b * b - a * c).max(0.0).sqrt()) / a;
            let ww = rel_vel - t * rel_pos;
            let ww_len = ww.norm();
            if ww_len > AXIS_TOL * combined * t {
                let unit_ww = ww / ww_len;
                (unit_ww, (combined * t - ww_len) * unit_ww)
            } else {
                // Head-on: any side will do; pass on the right (see `on_axis_normal`).
                let n = on_axis_normal(&rel_pos, dist_sq.sqrt(), combined);
                (n, combined * t * n)
            }
        }
    } else {
        // Collision: the velocity obstacle of the time step.
        let inv_dt = 1.0 / time_step;
        let w = rel_vel - inv_dt * rel_pos;
        let w_len = w.norm();
        let unit_w = if w_len > f64::EPSILON * (1.0 + inv_dt * combined) {
            w / w_len
        } else if dist_sq > 0.0 {
            -rel_pos / dist_sq.sqrt()
        } else {
            // Coincident agents at equal velocities: no direction is distinguished.
            Vec3::z()
        };
        (unit_w, (combined * inv_dt - w_len) * unit_w)
    };
    Plane {
        point: velocity + 0.5 * u,
        normal,
    }
}

/// The cone's outward normal on the side to the right of the line of sight (horizontal,
/// `p x z`; `p x x` when `p` is nearly vertical), tilted back by the cone's half-angle
/// `asin(R / |p|)`. The mirrored computation of the other agent gives the opposite side
/// in the world frame, so both pass on their right.
fn on_axis_normal(rel_pos: &Vec3, dist: f64, combined: f64) -> Vec3 {
    let axis = rel_pos / dist;
    let right = axis.cross(&Vec3::z());
    let side = if right.norm() > 0.1 {
        right.normalize()
    } else {
        axis.cross(&Vec3::x()).normalize()
    };
    let sin = (combined / dist).min(1.0);
    let cos = (1.0 - sin * sin).sqrt();
    cos * side - sin * axis
}
