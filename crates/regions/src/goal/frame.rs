//! The body coordinate system `S_b` of thesis 4-2-2 ("Intersection Static Obstacle").

use geom::Vec3;
use nalgebra::Matrix3;

/// Below this `|x_b x z_world|` (the sine of the angle between the forward axis and the
/// world vertical) the world z axis no longer defines "up" reliably and world x is used
/// as the up-reference instead.
pub const VERTICAL_SINE_TOL: f64 = 1e-6;

/// A right-handed orthonormal frame with origin at the robot: `x_b` forward (toward the
/// reference), `z_b` up, `y_b = z_b x x_b` to the LEFT (x forward, y left, z up).
///
/// `z_b` is the world `z` axis made orthogonal to `x_b` (Gram-Schmidt), so for any
/// non-vertical `x_b` the frame is the yaw frame of the direction of travel tilted by its
/// pitch, and `x_b - z_b` is the vertical plane through the direct path. When `x_b` is
/// (nearly) vertical, `|x_b x z| < VERTICAL_SINE_TOL`, the world `x` axis is used as the
/// up-reference instead, which keeps the frame well defined and deterministic (the
/// "left/right" and "above/below" labels then refer to that substitute up direction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyFrame {
    origin: Vec3,
    /// Columns `x_b, y_b, z_b` in world coordinates: `world = origin + rot * body`.
    rot: Matrix3<f64>,
}

impl BodyFrame {
    /// The frame at `origin` whose `x_b` points along `forward`, or `None` if `forward`
    /// is zero or not finite.
    pub fn new(origin: Vec3, forward: Vec3) -> Option<Self> {
        let n = forward.norm();
        if !(n.is_finite() && n > f64::EPSILON) {
            return None;
        }
        let x = forward / n;
        let world_z = Vec3::z();
        let up_ref = if x.cross(&world_z).norm() < VERTICAL_SINE_TOL {
            Vec3::x()
        } else {
            world_z
        };
        // up_ref is not parallel to x (either |x x z| >= tol, or x is nearly vertical and
        // then nearly orthogonal to world x), so the projection has a non-zero length.
        let z = (up_ref - x * up_ref.dot(&x)).normalize();
        let y = z.cross(&x);
        Some(Self {
            origin,
            rot: Matrix3::from_columns(&[x, y, z]),
        })
    }

    /// [`Self::new`], or the world-aligned frame at `origin` if `forward` is zero or
    /// not finite.
    pub fn new_or_world(origin: Vec3, forward: Vec3) -> Self {
        Self::new(origin, forward).unwrap_or(Self {
            origin,
            rot: Matrix3::identity(),
        })
    }

    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    /// The forward axis `x_b` (toward the reference).
    pub fn x(&self) -> Vec3 {
        self.rot.column(0).into_owned()
    }

    /// The left axis `y_b`.
    pub fn y(&self) -> Vec3 {
        self.rot.column(1).into_owned()
    }

    /// The up axis `z_b`.
    pub fn z(&self) -> Vec3 {
        self.rot.column(2).into_owned()
    }

    /// The rotation from body to world coordinates (columns `x_b, y_b, z_b`).
    pub fn rotation(&self) -> Matrix3<f64> {
        self.rot
    }

    /// A world point in body coordinates.
    pub fn to_body(&self, world: &Vec3) -> Vec3 {
        self.rot.tr_mul(&(world - self.origin))
    }

    /// A body point in world coordinates.
    pub fn to_world(&self, body: &Vec3) -> Vec3 {
        self.origin + self.rot * body
    }

    /// A body-frame linear map expressed in world coordinates, `R_b M R_b^T`; with a
    /// level `x_b` this is thesis, `R_yaw^T R_int R_yaw`.
    pub fn conjugate(&self, body_map: &Matrix3<f64>) -> Matrix3<f64> {
        self.rot * body_map * self.rot.transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_forward_gives_flu_frame_with_left_positive_y() {
        let f = BodyFrame::new(Vec3::new(1.0, 2.0, 3.0), Vec3::new(2.0, 0.0, 0.0)).unwrap();
        assert!((f.x() - Vec3::x()).norm() < 1e-15);
        assert!((f.y() - Vec3::y()).norm() < 1e-15);
        assert!((f.z() - Vec3::z()).norm() < 1e-15);
        let b = f.to_body(&Vec3::new(1.0, 3.0, 3.0));
        assert!((b - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-15);
        assert!((f.to_world(&b) - Vec3::new(1.0, 3.0, 3.0)).norm() < 1e-15);
    }

    #[test]
    fn climbing_forward_keeps_z_in_the_vertical_plane_and_is_right_handed() {
        let f = BodyFrame::new(Vec3::zeros(), Vec3::new(1.0, 1.0, 1.0)).unwrap();
        let r = f.rotation();
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!(f.y().z.abs() < 1e-15, "y_b must be horizontal");
        assert!(f.z().z > 0.0);
    }

    #[test]
    fn vertical_forward_uses_world_x_as_up_reference() {
        let f = BodyFrame::new(Vec3::zeros(), Vec3::new(0.0, 0.0, -3.0)).unwrap();
        assert!((f.x() + Vec3::z()).norm() < 1e-15);
        assert!((f.z() - Vec3::x()).norm() < 1e-15);
        assert!((f.rotation().determinant() - 1.0).abs() < 1e-12);
        assert!(BodyFrame::new(Vec3::zeros(), Vec3::zeros()).is_none());
        assert!(BodyFrame::new(Vec3::zeros(), Vec3::new(f64::NAN, 0.0, 0.0)).is_none());
    }
}
