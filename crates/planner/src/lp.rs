//! The linear programs of ORCA in 3D velocity space (van den Berg et al., "Reciprocal
//! n-body collision avoidance", section 5.2, and the structure of RVO2-3D).
//!
//! The constraints are closed half-spaces `(v - point) . normal >= 0` with unit normals
//! (the ORCA planes). The program finds the velocity closest to the preferred velocity
//! inside the speed-limit ball that satisfies all of them, by Seidel's randomised
//! incremental algorithm run in the given order: the 3D step ([`linear_program3`]) adds
//! one plane at a time and, when the current optimum violates it, re-optimises on that
//! plane (2D step, [`linear_program2`]), which in turn re-optimises on the line where it
//! meets an earlier plane (1D step, [`linear_program1`]). The objective is strictly
//! convex, so the optimum is unique and does not depend on the order.
//!
//! When the planes and the ball have no common point, the fallback
//! ([`linear_program4`]) minimises the largest violation `max_i normal_i . (point_i - v)`
//! over the ball: a 4D program solved by projecting, for each plane that is violated
//! more than the current optimum, all earlier planes onto it as bisector planes and
//! running the 3D step with the plane's normal as the objective direction. A prefix of
//! the planes can be declared hard: they are kept as they are in the projected problems
//! and so stay satisfied while the others are relaxed.

use geom::Vec3;

/// Squared sine of the angle below which two unit vectors count as parallel.
const PARALLEL_EPS: f64 = 1e-12;

/// A plane counts as violated only beyond this distance (m/s), so that the rounding of
/// an earlier projection does not trigger a spurious lower-dimensional solve. Results
/// may violate a plane by about this much.
pub const VIOLATION_TOL: f64 = 1e-10;

/// The closed half-space `(v - point) . normal >= 0` of velocity space; `normal` has unit
/// length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub point: Vec3,
    pub normal: Vec3,
}

impl Plane {
    /// Signed violation of `v`: positive outside the half-space, its distance to the
    /// plane.
    pub fn violation(&self, v: &Vec3) -> f64 {
        self.normal.dot(&(self.point - v))
    }

    fn is_finite(&self) -> bool {
        self.point
            .iter()
            .chain(self.normal.iter())
            .all(|x| x.is_finite())
    }
}

/// How the last program was solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LpStatus {
    /// All planes are satisfied; the velocity is the closest feasible one to the
    /// preferred velocity.
    Feasible,
    /// The hard planes are satisfied; the largest violation of the others is minimised.
    /// `first_failed` is the first plane the 3D step could not satisfy.
    SoftRelaxed { first_failed: usize },
    /// Even the hard planes had no common point in the ball: the largest violation of
    /// all planes is minimised.
    HardRelaxed { first_failed: usize },
    /// A non-finite plane, preferred velocity or speed limit; the velocity is zero.
    InvalidInput,
}

/// The result of [`VelocityLp::solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LpSolution {
    pub velocity: Vec3,
    pub status: LpStatus,
}

/// The velocity program with its scratch buffer (the projected planes of the fallback),
/// kept between calls so that solving allocates nothing once warm.
#[derive(Debug, Clone, Default)]
pub struct VelocityLp {
    projected: Vec<Plane>,
}

impl VelocityLp {
    pub fn new() -> Self {
        Self::default()
    }

    /// The velocity closest to `preferred` in the ball `|v| <= max_speed` satisfying all
    /// `planes`; if there is none, the velocity minimising the largest violation, with
    /// the first `num_hard` planes kept satisfied if they can be (see [`LpStatus`]).
    pub fn solve(
        &mut self,
        planes: &[Plane],
        num_hard: usize,
        max_speed: f64,
        preferred: &Vec3,
    ) -> LpSolution {
        let valid = max_speed.is_finite()
            && max_speed > 0.0
            && preferred.iter().all(|x| x.is_finite())
            && planes.iter().all(Plane::is_finite);
        if !valid {
            return LpSolution {
                velocity: Vec3::zeros(),
                status: LpStatus::InvalidInput,
            };
        }
        let num_hard = num_hard.min(planes.len());
        let mut velocity = Vec3::zeros();
        let failed = linear_program3(planes, max_speed, preferred, false, &mut velocity);
        let status = if failed == planes.len() {
            LpStatus::Feasible
        } else if failed >= num_hard {
            linear_program4(
                planes,
                num_hard,
                failed,
                max_speed,
                &mut velocity,
                &mut self.projected,
            );
            LpStatus::SoftRelaxed {
                first_failed: failed,
            }
        } else {
            linear_program4(
                planes,
                0,
                failed,
                max_speed,
                &mut velocity,
                &mut self.projected,
            );
            LpStatus::HardRelaxed {
                first_failed: failed,
            }
        };
        LpSolution { velocity, status }
    }
}

/// A line `point + t direction` of velocity space, `direction` of unit length.
struct Line {
    point: Vec3,
    direction: Vec3,
}

/// 1D step: the optimum on `line` (the meet of two planes) inside the ball and the
/// half-spaces `planes`; `None` if that segment is empty.
///
/// With `direction_opt` the objective is to go as far as possible along `opt` (a unit
/// vector); otherwise it is to be as close as possible to `opt`.
fn linear_program1(
    planes: &[Plane],
    line: &Line,
    radius: f64,
    opt: &Vec3,
    direction_opt: bool,
) -> Option<Vec3> {
    let dot = line.point.dot(&line.direction);
    let discriminant = dot * dot + radius * radius - line.point.norm_squared();
    if discriminant < 0.0 {
        // The speed-limit ball misses the line.
        return None;
    }
    let root = discriminant.sqrt();
    let mut t_left = -dot - root;
    let mut t_right = -dot + root;
    for plane in planes {
        let numerator = (plane.point - line.point).dot(&plane.normal);
        let denominator = line.direction.dot(&plane.normal);
        if denominator * denominator <= PARALLEL_EPS {
            // The line is (almost) parallel to the plane: all of it or none of it.
            if numerator > VIOLATION_TOL {
                return None;
            }
            continue;
        }
        let t = numerator / denominator;
        if denominator >= 0.0 {
            t_left = t_left.max(t);
        } else {
            t_right = t_right.min(t);
        }
        if t_left > t_right {
            return None;
        }
    }
    let t = if direction_opt {
        if opt.dot(&line.direction) > 0.0 {
            t_right
        } else {
            t_left
        }
    } else {
        line.direction
            .dot(&(opt - line.point))
            .clamp(t_left, t_right)
    };
    Some(line.point + t * line.direction)
}

/// 2D step: the optimum on plane `planes[plane_no]` inside the ball and the half-spaces
/// `planes[..plane_no]`, written to `result`; `false` if there is none.
fn linear_program2(
    planes: &[Plane],
    plane_no: usize,
    radius: f64,
    opt: &Vec3,
    direction_opt: bool,
    result: &mut Vec3,
) -> bool {
    let plane = planes[plane_no];
    let plane_dist = plane.point.dot(&plane.normal);
    let plane_dist_sq = plane_dist * plane_dist;
    let radius_sq = radius * radius;
    if plane_dist_sq > radius_sq {
        // The plane misses the ball (it is only visited when it is violated, so the
        // half-space excludes the ball).
        return false;
    }
    let plane_radius_sq = radius_sq - plane_dist_sq;
    let plane_centre = plane_dist * plane.normal;

    if direction_opt {
        // Farthest point of the plane's disc along the projection of `opt`.
        let plane_opt = opt - opt.dot(&plane.normal) * plane.normal;
        let len_sq = plane_opt.norm_squared();
        *result = if len_sq <= PARALLEL_EPS {
            plane_centre
        } else {
            plane_centre + (plane_radius_sq / len_sq).sqrt() * plane_opt
        };
    } else {
        // Projection of `opt` on the plane, pulled back onto the disc if outside.
        *result = opt + (plane.point - opt).dot(&plane.normal) * plane.normal;
        if result.norm_squared() > radius_sq {
            let from_centre = *result - plane_centre;
            let len_sq = from_centre.norm_squared();
            *result = plane_centre + (plane_radius_sq / len_sq).sqrt() * from_centre;
        }
    }

    for i in 0..plane_no {
        let other = planes[i];
        if other.violation(result) > VIOLATION_TOL {
            let cross = other.normal.cross(&plane.normal);
            if cross.norm_squared() <= PARALLEL_EPS {
                // Parallel planes, and `other` excludes all of this one.
                return false;
            }
            let direction = cross.normalize();
            let line_normal = direction.cross(&plane.normal);
            let point = plane.point
                + ((other.point - plane.point).dot(&other.normal) / line_normal.dot(&other.normal))
                    * line_normal;
            match linear_program1(
                &planes[..i],
                &Line { point, direction },
                radius,
                opt,
                direction_opt,
            ) {
                Some(v) => *result = v,
                None => return false,
            }
        }
    }
    true
}

/// 3D step: the optimum in the ball and all `planes`, written to `result`. Returns
/// `planes.len()` on success, otherwise the index of the first plane that could not be
/// satisfied, with `result` the optimum of the planes before it.
pub(crate) fn linear_program3(
    planes: &[Plane],
    radius: f64,
    opt: &Vec3,
    direction_opt: bool,
    result: &mut Vec3,
) -> usize {
    *result = if direction_opt {
        // `opt` is a unit direction: the optimum of the ball alone is on its surface.
        opt * radius
    } else if opt.norm_squared() > radius * radius {
        opt.normalize() * radius
    } else {
        *opt
    };
    for i in 0..planes.len() {
        if planes[i].violation(result) > VIOLATION_TOL {
            let before = *result;
            if !linear_program2(planes, i, radius, opt, direction_opt, result) {
                *result = before;
                return i;
            }
        }
    }
    planes.len()
}

/// Fallback for an empty feasible set: starting from the optimum `result` of
/// `planes[..begin]`, minimise `max_i violation_i(v)` over the ball for the planes from
/// `num_hard` on, keeping `planes[..num_hard]` satisfied (they must be feasible in the
/// ball and `result` must satisfy them).
pub(crate) fn linear_program4(
    planes: &[Plane],
    num_hard: usize,
    begin: usize,
    radius: f64,
    result: &mut Vec3,
    projected: &mut Vec<Plane>,
) {
    let mut distance = 0.0;
    for i in begin..planes.len() {
        let plane = planes[i];
        if plane.violation(result) <= distance {
            continue;
        }
        // The optimum now has `plane`'s violation as the maximum: every earlier soft
        // plane `j` may be violated at most as much, which is the half-space bounded by
        // the bisector of the two planes.
        projected.clear();
        projected.extend_from_slice(&planes[..num_hard]);
        for other in &planes[num_hard..i] {
            let cross = other.normal.cross(&plane.normal);
            let point = if cross.norm_squared() <= PARALLEL_EPS {
                if plane.normal.dot(&other.normal) > 0.0 {
                    // Same direction: the bisector is degenerate and `other` follows.
                    continue;
                }
                // Opposite directions: the bisector lies halfway.
                0.5 * (plane.point + other.point)
            } else {
                let line_normal = cross.cross(&plane.normal);
                plane.point
                    + ((other.point - plane.point).dot(&other.normal)
                        / line_normal.dot(&other.normal))
                        * line_normal
            };
            projected.push(Plane {
                point,
                normal: (other.normal - plane.normal).normalize(),
            });
        }
        let before = *result;
        if linear_program3(projected, radius, &plane.normal, true, result) < projected.len() {
            // In exact arithmetic `before` is feasible for the projected program, so
            // this only happens by rounding; keep the previous optimum then.
            *result = before;
        }
        distance = plane.violation(result);
    }
}
