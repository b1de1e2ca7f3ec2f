//! Velocity constraints from convex obstacles, static or translating.
//!
//! Let `O` be the obstacle as sensed, `w` its velocity, `p` the agent's position, `r` its
//! radius, and `K = (O - p) (+) B(r)` the obstacle dilated by the agent's ball, relative
//! to the agent. The velocity obstacle truncated at the horizon `tau` is
//!
//! ```text
//! VO = { y : t y in K for some t in (0, tau] } = K / tau (+) cone(K)
//! ```
//!
//! (relative velocities `y = v - w` that bring the agent's centre into `K` within
//! `tau`). It is convex because `K` is. Every unit vector `m` with `h(m) <= 0`, where
//! `h(m) = max_{x in K} m . x = max_i m . (vertex_i - p) + r`, gives a supporting
//! half-space of `VO`: `sup_{y in VO} m . y = h(m) / tau`, so
//!
//! ```text
//! m . (v - w) >= h(m) / tau                                  (obstacle plane)
//! ```
//!
//! excludes all of `VO`. `h` is evaluated exactly on the vertices for every plane
//! emitted, so the guarantee below does not depend on how `m` was found. Since
//! `h(m) <= 0`, `v = w` always satisfies the plane: for static obstacles `v = 0`
//! satisfies all obstacle planes at once.
//!
//! Candidates for `m`:
//!
//! - the normal of the supporting plane of `O` at its point closest to `p` (found with
//!   Wolfe's min-norm-point algorithm): `h = r - d` for the distance `d`, the plane
//!   `n . (v - w) <= (d - r) / tau` of the half-space that contains `O`. It bounds the
//!   approach speed toward the obstacle and is the cap of `VO`;
//! - the tangent planes through `p` of `K` inside two pencils of planes containing the
//!   relative preferred direction (one toward the side of the obstacle the agent is on,
//!   one across it): `h = 0`, the sides of the cone of `VO`. They allow any speed along
//!   the obstacle's silhouette, which is what lets the agent go around it instead of
//!   stopping in front of it.
//!
//! The cap is used while the (relative) preferred velocity satisfies it; once it binds,
//! the side exit that the preferred velocity violates least is used (the cap if no side
//! exit exists, e.g. when the obstacle surrounds half the agent's view). The choice only
//! affects how the agent gets around; every candidate carries the guarantee.
//!
//! When the agent already overlaps `K` (`d <= r`, or `p` inside `O`), ORCA's collision
//! case is used instead: move away along the closest point's normal (or the outward
//! normal of the least-penetrated face) fast enough to clear the overlap within one
//! time step. This plane does not contain `v = w`.
//!
//! Obstacles so far away that `VO` misses every velocity the agent can take (`d - r >
//! tau (max_speed + |w|)`) add no plane.

use geom::{MinNormWorkspace, Vec3};

use crate::lp::Plane;
use crate::{PlannerObstacle, PlannerParams};

/// Relative enlargement of the radius in the tangent construction, so that rounding
/// leaves the tangent plane outside `K` (checked exactly afterwards anyway).
const TANGENT_MARGIN: f64 = 1e-9;

/// Lengths below this (metres, or m/s) count as zero in directions.
const TINY: f64 = 1e-12;

/// Why an obstacle gave no constraint.
pub(crate) enum ObstacleConstraint {
    /// The obstacle's velocity obstacle misses all reachable velocities.
    Irrelevant,
    /// The plane to add.
    Plane(Plane),
    /// A non-finite vertex or velocity.
    Invalid,
}

/// The constraint of one obstacle (module docs). `preferred` must already be inside the
/// speed-limit ball.
pub(crate) fn obstacle_constraint(
    workspace: &mut MinNormWorkspace<3>,
    params: &PlannerParams,
    position: &Vec3,
    preferred: &Vec3,
    obstacle: &PlannerObstacle<'_>,
) -> ObstacleConstraint {
    let w = obstacle.velocity;
    if !w.iter().all(|x| x.is_finite()) {
        return ObstacleConstraint::Invalid;
    }
    let vertices = obstacle.shape.vertices();
    let closest = match workspace.solve_mapped(vertices, |v| v - position) {
        Ok(c) => c,
        Err(_) => return ObstacleConstraint::Invalid,
    };
    let r = params.radius;
    let support = |m: &Vec3| {
        vertices
            .iter()
            .map(|v| m.dot(&(v - position)))
            .fold(f64::NEG_INFINITY, f64::max)
            + r
    };

    // Signed distance of the agent's centre to O and the direction away from O.
    let (distance, away) = if closest.origin_inside || closest.distance <= TINY {
        least_penetrated_face(obstacle, position)
    } else {
        (closest.distance, -closest.point / closest.distance)
    };
    if distance <= r {
        return ObstacleConstraint::Plane(collision_plane(params, &w, &away, distance));
    }
    let tau = params.obstacle_time_horizon;
    if distance - r > tau * (params.max_speed + w.norm()) {
        return ObstacleConstraint::Irrelevant;
    }

    // Cap: the supporting plane of O at its closest point.
    let h_cap = support(&away);
    if h_cap > 0.0 {
        // Only by rounding with d barely above r: treat as touching.
        return ObstacleConstraint::Plane(collision_plane(params, &w, &away, r - h_cap));
    }
    let relative_preferred = preferred - w;
    let cap_offset = h_cap / tau;
    let cap_margin = away.dot(&relative_preferred) - cap_offset;
    if cap_margin >= 0.0 {
        // The preferred velocity respects the cap: nothing to go around yet.
        return ObstacleConstraint::Plane(Plane {
            point: w + cap_offset * away,
            normal: away,
        });
    }
    let mut best: Option<(Vec3, f64, f64)> = None;

    // Sides: tangent planes of K through p in two pencils around the preferred
    // direction.
    let pref_norm = relative_preferred.norm();
    if pref_norm > TINY {
        let g = relative_preferred / pref_norm;
        // The side the agent is on, from a static obstacle's point closest to it: from
        // the centroid, a tall column seen from mid-height gives a tilted side, whose
        // pencil projects the column's whole height and finds no tangent. A moving
        // obstacle keeps its centroid: its closest point can lie on a thin face (the
        // top of a flat box), whose tangent a drone cannot follow at the relative speed.
        let from = if w.norm() > TINY {
            position - obstacle.shape.centroid()
        } else {
            -closest.point
        };
        let side = side_direction(&g, &from);
        let across = g.cross(&side);
        for e1 in [side, across] {
            for m in tangent_normals(vertices, position, &closest.point, &e1, &g, r) {
                let h = support(&m);
                if h > 0.0 {
                    // Not a supporting half-space of VO (rounding or a wrap-around of
                    // the angular extent): unsafe, skip.
                    continue;
                }
                let offset = h / tau;
                let margin = m.dot(&relative_preferred) - offset;
                if best.is_none_or(|(_, _, b)| margin > b) {
                    best = Some((m, offset, margin));
                }
            }
        }
    }
    // The cap binds: go around along the side exit the preferred velocity violates
    // least. Slowing down on the cap instead would stop the agent in front of any
    // obstacle wider than its distance.
    let (normal, offset) = best.map_or((away, cap_offset), |(m, c, _)| (m, c));
    ObstacleConstraint::Plane(Plane {
        point: w + offset * normal,
        normal,
    })
}

/// ORCA's collision case for an obstacle: `away . (v - w) >= (r - distance) / time_step`.
fn collision_plane(params: &PlannerParams, w: &Vec3, away: &Vec3, distance: f64) -> Plane {
    let speed = (params.radius - distance).max(0.0) / params.time_step;
    Plane {
        point: w + speed * away,
        normal: *away,
    }
}

/// For a centre inside `O` (or on it): the face with the largest signed distance
/// `a . p - b <= 0` and its outward normal.
fn least_penetrated_face(obstacle: &PlannerObstacle<'_>, position: &Vec3) -> (f64, Vec3) {
    let mut best = (f64::NEG_INFINITY, Vec3::x());
    for (a, b) in obstacle.shape.hpolytope().faces() {
        let s = a.dot(position) - b;
        if s > best.0 {
            best = (s, *a);
        }
    }
    // A polytope has at least 4 faces, so `best` was set; keep the sign convention of
    // a signed distance (negative inside).
    (best.0.min(0.0), best.1)
}

/// Unit vector perpendicular to `g` toward `offset` (from the obstacle to the agent);
/// when the agent is dead ahead, the horizontal direction to the right of `g` (or any
/// perpendicular for a vertical `g`), so that the choice is deterministic.
fn side_direction(g: &Vec3, offset: &Vec3) -> Vec3 {
    let lateral = offset - g.dot(offset) * g;
    let len = lateral.norm();
    if len > 1e-9 * (1.0 + offset.norm()) {
        return lateral / len;
    }
    let right = g.cross(&Vec3::z());
    if right.norm() > 0.1 {
        right.normalize()
    } else {
        g.cross(&Vec3::x()).normalize()
    }
}

/// Normals `m` (unit, in the span of the orthonormal `e1`, `e2`) of the two planes
/// through the agent that contain the direction `e1 x e2` and touch the obstacle
/// dilated by `r`, pointing away from it; none if the agent's projection on the pencil
/// lies in the projected dilated obstacle or the obstacle subtends half a turn or more.
///
/// In the pencil's coordinates the condition `max_i m . q_i <= -r` on the vertices
/// `q_i` only involves their projections, so this is the 2D problem of the tangents
/// from the origin to a set of discs of radius `r` around the projected vertices.
fn tangent_normals(
    vertices: &[Vec3],
    position: &Vec3,
    closest: &Vec3,
    e1: &Vec3,
    e2: &Vec3,
    r: f64,
) -> impl Iterator<Item = Vec3> {
    let radius = r * (1.0 + TANGENT_MARGIN);
    let project = |q: &Vec3| (e1.dot(q), e2.dot(q));
    // Reference direction: the projected closest point, which is in the projected set.
    let (rx, ry) = project(closest);
    let rn = rx.hypot(ry);
    let mut found = None;
    if rn > TINY {
        let (ux, uy) = (rx / rn, ry / rn);
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        let mut blocked = false;
        for v in vertices {
            let (x, y) = project(&(v - position));
            let len = x.hypot(y);
            if len <= radius {
                blocked = true;
                break;
            }
            let angle = (ux * y - uy * x).atan2(ux * x + uy * y);
            let half = (radius / len).asin();
            lo = lo.min(angle - half);
            hi = hi.max(angle + half);
        }
        if !blocked && hi - lo < std::f64::consts::PI {
            let base = uy.atan2(ux);
            let at = |theta: f64| {
                let (s, c) = (base + theta).sin_cos();
                c * e1 + s * e2
            };
            found = Some([
                at(hi + std::f64::consts::FRAC_PI_2),
                at(lo - std::f64::consts::FRAC_PI_2),
            ]);
        }
    }
    found.into_iter().flatten()
}
