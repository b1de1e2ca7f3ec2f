//! Avoidance action for a dynamic obstacle from a linearised velocity obstacle, thesis
//! (4-5)-(4-9).

use geom::{LiftedObstacle, Vec3};

use super::AvoidanceAction;
use super::frame::BodyFrame;
use super::projection::{ProjectedVertex, Side, plane_extremes};

/// Two constraint values (4-6) closer than this (times `max(1, |q_pref - q_o|)`) are
/// equal, and the fixed order left, right, above, below decides.
const CHOICE_REL_TOL: f64 = 1e-12;

/// The four linear constraints (4-5), `n_i . (q - q_o) <= b_i`, in the order left,
/// right, above, below ([`AvoidanceAction::DYNAMIC_ORDER`]).
///
/// Construction (after the velocity-obstacle linearisation of Alonso-Mora et al. 2015,
/// the thesis's reference \[50\]): the dilated obstacle is bounded by the ball of radius
/// `R` (the largest distance of a vertex from the centroid) around its centroid `p_o`.
/// The relative velocities `q - q_o` that lead into that ball, over an unlimited horizon,
/// form the cone with apex 0, axis `p_rel = p_o - p` and half-angle
/// `theta = asin(min(1, R / |p_rel|))`. In the cone frame (`e_a` along the axis, `e_l`
/// left and `e_u` up, built like `S_b` with the world vertical as up-reference), the
/// cone's left generator is `cos(theta) e_a + sin(theta) e_l`; the plane through the
/// apex that contains it and is tangent to the cone along it has the normal
/// `sin(theta) e_a - cos(theta) e_l`, oriented so that the avoiding side (left of the
/// cone) is `n . v <= 0`. Likewise right `sin e_a + cos e_l`, above `sin e_a - cos e_u`,
/// below `sin e_a + cos e_u`.
///
/// `b_i = 0` for all four: each half-space excludes the whole cone, not only its
/// truncation by the horizon, so a velocity satisfying any one of them avoids the
/// bounding ball for all time. This is conservative, as (4-5) requires ("once `q - q_o`
/// satisfies one of the linear constraints, it also complies to the original").
/// When the robot is inside the bounding ball (`theta = pi/2`) all four normals equal
/// `e_a` ("move away"), and the choice falls to the fixed order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearisedVelocityObstacle {
    pub normals: [Vec3; 4],
    pub offsets: [f64; 4],
    /// The cone's half-angle `theta` (rad).
    pub half_angle: f64,
}

impl LinearisedVelocityObstacle {
    /// The constraints for an obstacle bounded by the ball `(p_o, radius)` seen from `p`.
    /// If `p_o` coincides with `p` the axis is undefined; `fallback_axis` (the direction
    /// of travel `x_b`) is used, with `theta = pi/2`.
    pub fn new(p: Vec3, p_o: Vec3, radius: f64, fallback_axis: Vec3) -> Self {
        let p_rel = p_o - p;
        let dist = p_rel.norm();
        let (cone, half_angle) = match BodyFrame::new(p, p_rel) {
            Some(f) if dist > radius => (f, (radius / dist).clamp(0.0, 1.0).asin()),
            Some(f) => (f, std::f64::consts::FRAC_PI_2),
            None => (
                BodyFrame::new_or_world(p, fallback_axis),
                std::f64::consts::FRAC_PI_2,
            ),
        };
        let (s, c) = half_angle.sin_cos();
        let (ea, el, eu) = (cone.x(), cone.y(), cone.z());
        Self {
            normals: [
                ea * s - el * c,
                ea * s + el * c,
                ea * s - eu * c,
                ea * s + eu * c,
            ],
            offsets: [0.0; 4],
            half_angle,
        }
    }

    /// `n_i . (q - q_o) - b_i` for each constraint: negative means satisfied with margin.
    pub fn values(&self, q: &Vec3, q_o: &Vec3) -> [f64; 4] {
        let v = q - q_o;
        std::array::from_fn(|i| self.normals[i].dot(&v) - self.offsets[i])
    }

    /// The avoidance action (4-6): `argmin_i n_i . (q_pref - q_o) - b_i`, the constraint
    /// the preferred velocity satisfies best. Ties (within a relative 1e-12) go to the
    /// first of left, right, above, below.
    pub fn avoidance_action(&self, q_pref: &Vec3, q_o: &Vec3) -> AvoidanceAction {
        let values = self.values(q_pref, q_o);
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        let tol = CHOICE_REL_TOL * (q_pref - q_o).norm().max(1.0);
        let i = values.iter().position(|&v| v <= min + tol).unwrap_or(0);
        AvoidanceAction::DYNAMIC_ORDER[i]
    }
}

/// Time of closest approach (4-7)/(4-8) between the robot moving at `q_pref` and the
/// obstacle moving at `q_o`: `t_min = -(p_rel . q_rel) / (q_rel . q_rel)` with
/// `p_rel = p_o - p` and `q_rel = q_o - q_pref`, clipped to `[0, tau]`. Without relative
/// motion (`|q_rel|^2 <= eps`) the distance is constant and the answer is 0 (now).
pub fn closest_approach_time(p_rel: &Vec3, q_rel: &Vec3, tau: f64) -> f64 {
    let qq = q_rel.dot(q_rel);
    if qq <= f64::EPSILON {
        return 0.0;
    }
    (-p_rel.dot(q_rel) / qq).clamp(0.0, tau.max(0.0))
}

/// The obstacle position at closest approach (4-9): `p_o,min = p_o + t_min q_o`.
pub fn closest_obstacle_position(p_o: &Vec3, q_o: &Vec3, t_min: f64) -> Vec3 {
    p_o + q_o * t_min
}

/// The outcome of the dynamic rule (4-5)-(4-9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicChoice {
    pub action: AvoidanceAction,
    /// `t_min` of (4-8), clipped to `[0, tau]`.
    pub t_min: f64,
    /// `p_o,min` of (4-9): the obstacle centroid at `t_min`.
    pub p_o_min: Vec3,
    /// The tangent vertex of the obstacle at `t_min` on the side of `action`.
    pub vertex: ProjectedVertex,
    /// That vertex in world coordinates, in the plane of `action` through `p`.
    pub p_int: Vec3,
}

/// The intermediate goal for a dynamic obstacle, thesis (4-5)-(4-9).
///
/// 1. The avoidance action from the linearised velocity obstacle
///    ([`LinearisedVelocityObstacle`], the obstacle's current centroid and bounding
///    radius) by (4-6) for the preferred velocity `q_pref`.
/// 2. `t_min` (4-8) and the obstacle moved to `t_min` (4-9).
/// 3. As for a static obstacle, but in the ONE plane of the action (left/right: plane 1,
///    above/below: plane 2) and with the extreme (4-2) of that side (`max` for left and
///    above, `min` for right and below), seen from the current position `p` in `S_b`.
///
/// `None` if that plane is blocked for the moved obstacle (the robot lies on its
/// projection, e.g. the obstacle will sweep over the robot's current position).
pub fn intermediate_goal_dynamic(
    frame: &BodyFrame,
    obstacle: &LiftedObstacle,
    q_pref: &Vec3,
    tau: f64,
) -> Option<DynamicChoice> {
    let p = frame.origin();
    let base = obstacle.base();
    let q_o = *obstacle.velocity();
    let p_o = base.centroid();
    let radius = base.bounding_radius_about(&p_o);
    let vo = LinearisedVelocityObstacle::new(p, p_o, radius, frame.x());
    let action = vo.avoidance_action(q_pref, &q_o);
    let t_min = closest_approach_time(&(p_o - p), &(q_o - q_pref), tau);
    let p_o_min = closest_obstacle_position(&p_o, &q_o, t_min);
    let (plane, side) = action.plane_side()?;
    let extremes = plane_extremes(frame, base.vertices(), &(q_o * t_min), plane)?;
    let vertex = match side {
        Side::Positive => extremes.max,
        Side::Negative => extremes.min,
    };
    Some(DynamicChoice {
        action,
        t_min,
        p_o_min,
        vertex,
        p_int: vertex.to_world(frame, plane),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cone_constraints_exclude_the_cone_and_admit_the_generators() {
        let vo = LinearisedVelocityObstacle::new(
            Vec3::zeros(),
            Vec3::new(4.0, 1.0, 0.5),
            1.5,
            Vec3::x(),
        );
        assert!((vo.half_angle - (1.5 / Vec3::new(4.0, 1.0, 0.5).norm()).asin()).abs() < 1e-15);
        let axis = Vec3::new(4.0, 1.0, 0.5).normalize();
        for (i, n) in vo.normals.iter().enumerate() {
            assert!((n.norm() - 1.0).abs() < 1e-12, "constraint {i}");
            assert!(n.dot(&axis) > 0.0, "axis must violate constraint {i}");
        }
        // A velocity far to the left satisfies the left constraint only.
        let frame = BodyFrame::new(Vec3::zeros(), axis).unwrap();
        let v = frame.y() * 5.0 + axis;
        let values = vo.values(&v, &Vec3::zeros());
        assert!(values[0] < 0.0 && values[1] > 0.0);
    }

    #[test]
    fn closest_approach_time_by_hand_and_clipped() {
        // p_rel = (5, -2, 0), q_rel = (0, 1, 0) - (1, 0, 0): t = -(-5 - 2) / 2 = 3.5.
        let p_rel = Vec3::new(5.0, -2.0, 0.0);
        let q_rel = Vec3::new(-1.0, 1.0, 0.0);
        assert!((closest_approach_time(&p_rel, &q_rel, 5.0) - 3.5).abs() < 1e-15);
        assert_eq!(closest_approach_time(&p_rel, &q_rel, 2.0), 2.0);
        // Receding obstacle: unclipped -5, clipped to 0.
        assert_eq!(
            closest_approach_time(&Vec3::new(5.0, 0.0, 0.0), &Vec3::x(), 3.0),
            0.0
        );
        assert_eq!(closest_approach_time(&p_rel, &Vec3::zeros(), 3.0), 0.0);
        let p = closest_obstacle_position(&Vec3::new(5.0, -2.0, 0.0), &Vec3::y(), 3.5);
        assert!((p - Vec3::new(5.0, 1.5, 0.0)).norm() < 1e-15);
    }
}
