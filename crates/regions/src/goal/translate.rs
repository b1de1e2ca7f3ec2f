//! The translated intermediate goal (4-10) with the rotations of Appendix A, and the
//! seed points (4-11), (4-12) of the initial ellipsoid.

use geom::{Vec3, Vec4};
use nalgebra::Matrix3;

use super::frame::BodyFrame;
use super::{AvoidanceAction, IntermediateGoal};

/// The rotation `R_int` of (4-10) in body coordinates of `S_b`: by `alpha_r` in the
/// avoidance plane of `action`, turning `x_b` further toward the avoidance side, i.e.
/// away from the obstacle.
///
/// - Left / right, (A-1): about `z_b`. with `k_l,r = -1` for left and `+1` for
///   right is `R_z(-k alpha_R)`, which turns `x_b` toward `+y_b` (left) or `-y_b`.
/// - Above / below, (A-2): printed as a rotation about `x`, which leaves a vector along
///   `x_b` unchanged and so cannot tilt the direct path up or down. It is read as the
///   same matrix pattern about `y_b`: `R_y(-k alpha_R)` with `k = +1` above (turns `x_b`
///   toward `+z_b`) and `-1` below.
/// - Direct: identity.
pub fn body_rotation(action: AvoidanceAction, alpha_r: f64) -> Matrix3<f64> {
    let (s, c) = alpha_r.sin_cos();
    match action {
        AvoidanceAction::Direct => Matrix3::identity(),
        AvoidanceAction::Left => Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        AvoidanceAction::Right => Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0),
        AvoidanceAction::Above => Matrix3::new(c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c),
        AvoidanceAction::Below => Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
    }
}

/// `R_int` in world coordinates: the body rotation conjugated with `S_b`,
/// `R_b R_body R_b^T` ((A-3), `R_yaw^T R_int R_yaw`, for a level `x_b`).
pub fn intermediate_goal_rotation(
    frame: &BodyFrame,
    action: AvoidanceAction,
    alpha_r: f64,
) -> Matrix3<f64> {
    frame.conjugate(&body_rotation(action, alpha_r))
}

/// The translated intermediate goal (4-10):
/// `p_dir = R_int (p_int - p)`, `p~_int = p + p_dir + f_int p_dir / |p_dir|`.
///
/// The rotation keeps `|p_dir| = |p_int - p|`, so `p~_int` lies at the distance
/// `|p_int - p| + f_int` from `p`. Returns `p_int` itself if `p_int = p` (no direction).
pub fn translated_intermediate_goal(
    frame: &BodyFrame,
    action: AvoidanceAction,
    p_int: &Vec3,
    alpha_r: f64,
    f_int: f64,
) -> Vec3 {
    let p = frame.origin();
    let p_dir = intermediate_goal_rotation(frame, action, alpha_r) * (p_int - p);
    let n = p_dir.norm();
    if n <= f64::EPSILON {
        return *p_int;
    }
    p + p_dir + p_dir * (f_int / n)
}

/// The two defining points of the initial ellipsoid in position-time, (4-11) and (4-12):
/// `p_E,1 = [p, 0]` and `p_E,2 = [p~_int, tau]` (no obstacle or a static one) or
/// `[p~_int, t_min]` (a dynamic one); the time is [`IntermediateGoal::seed_time`].
///
/// With a dynamic obstacle `t_min` may be 0, which puts both points at `t = 0`; the
/// caller that builds the ellipsoid from them must give it extent in time itself.
pub fn seed_points(position: &Vec3, goal: &IntermediateGoal) -> [Vec4; 2] {
    let g = goal.p_int_translated;
    [
        Vec4::new(position.x, position.y, position.z, 0.0),
        Vec4::new(g.x, g.y, g.z, goal.seed_time),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_rotations_turn_forward_toward_the_avoidance_side() {
        let a = 0.3f64;
        let x = Vec3::x();
        let cases = [
            (AvoidanceAction::Left, Vec3::new(a.cos(), a.sin(), 0.0)),
            (AvoidanceAction::Right, Vec3::new(a.cos(), -a.sin(), 0.0)),
            (AvoidanceAction::Above, Vec3::new(a.cos(), 0.0, a.sin())),
            (AvoidanceAction::Below, Vec3::new(a.cos(), 0.0, -a.sin())),
            (AvoidanceAction::Direct, x),
        ];
        for (action, expected) in cases {
            let r = body_rotation(action, a);
            assert!((r * x - expected).norm() < 1e-15, "{action:?}");
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-15);
            assert!((r.determinant() - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn world_rotation_follows_the_yawed_body_frame() {
        // Heading along world +y: left is world -x.
        let frame = BodyFrame::new(Vec3::new(1.0, 1.0, 1.0), Vec3::y()).unwrap();
        let r = intermediate_goal_rotation(&frame, AvoidanceAction::Left, 0.5);
        let d = r * Vec3::y();
        assert!((d - Vec3::new(-(0.5f64).sin(), 0.5f64.cos(), 0.0)).norm() < 1e-15);
        let p_int = Vec3::new(1.0, 3.0, 1.0);
        let g = translated_intermediate_goal(&frame, AvoidanceAction::Above, &p_int, 0.5, 1.0);
        assert!(((g - frame.origin()).norm() - 3.0).abs() < 1e-12);
        assert!(g.z > 1.0);
    }
}
