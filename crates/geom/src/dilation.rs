use serde::{Deserialize, Serialize};

use crate::{ConvexPolytope3, GeomError, HPolytope, Vec3, minkowski_sum};

/// Sides of the polygon that replaces the robot's circular cross-section by default.
pub const DEFAULT_POLYGON_SIDES: usize = 8;

/// The robot's volume `A(p)` of thesis 2-1-2: the upright cylinder
/// `{q : |q_xy - p_xy| <= radius, |q_z - p_z| <= half_height}` around its centre `p`
/// (thesis 2-1-1). The defaults fit a Parrot Bebop 2 (about 0.5 m across with its hull,
/// about 0.2 m tall); a settings table that gives only one dimension keeps the default
/// of the other.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotShape {
    pub radius: f64,
    pub half_height: f64,
}

impl Default for RobotShape {
    fn default() -> Self {
        Self {
            radius: 0.25,
            half_height: 0.1,
        }
    }
}

impl RobotShape {
    /// A validated shape; both dimensions must be positive and finite.
    pub fn new(radius: f64, half_height: f64) -> Result<Self, GeomError> {
        let shape = Self {
            radius,
            half_height,
        };
        shape.validate()?;
        Ok(shape)
    }

    /// Checks that both dimensions are positive and finite.
    pub fn validate(&self) -> Result<(), GeomError> {
        for (what, value) in [
            ("robot radius", self.radius),
            ("robot half height", self.half_height),
        ] {
            if !value.is_finite() {
                return Err(GeomError::NonFinite { what });
            }
            if value <= 0.0 {
                return Err(GeomError::NotPositive { what, value });
            }
        }
        Ok(())
    }

    /// The shape enlarged by the dilation factor `alpha_d` (thesis 2-1-2:
    /// `r_d = alpha_d r`, `h_d = alpha_d h`).
    pub fn scaled(&self, alpha_d: f64) -> Self {
        Self {
            radius: alpha_d * self.radius,
            half_height: alpha_d * self.half_height,
        }
    }

    /// `2 max(r, h)`, the lower bound on `s d_0` in (4-18).
    pub fn clearance(&self) -> f64 {
        2.0 * self.radius.max(self.half_height)
    }
}

/// The dilated obstacle of thesis (2-4) and (2-5): a polyhedral outer approximation of
/// `{p : A_d(p) ∩ O != ∅}`, the robot centres at which the robot, enlarged by `alpha_d`,
/// touches `obstacle`. Uses a regular octagon ([`DEFAULT_POLYGON_SIDES`]); see
/// [`dilate_with_sides`].
pub fn dilate(
    obstacle: &ConvexPolytope3,
    robot: RobotShape,
    alpha_d: f64,
) -> Result<ConvexPolytope3, GeomError> {
    dilate_with_sides(obstacle, robot, alpha_d, DEFAULT_POLYGON_SIDES)
}

/// [`dilate`] with a regular `sides`-gon (at least 3) for the robot's cross-section.
///
/// Why the result contains the exact set: the robot cylinder `A_d(0)` is symmetric about
/// its centre, so `{p : A_d(p) ∩ O != ∅} = O ⊕ A_d(0)` (Minkowski sum). The prism over
/// the regular `sides`-gon whose edges are tangent to the circle of radius `r_d`
/// (vertex radius `r_d / cos(pi / sides)`) and whose height is `2 h_d` contains `A_d(0)`,
/// and the Minkowski sum is monotone, so `O ⊕ prism ⊇ O ⊕ A_d(0)`. For convex
/// polytopes `conv(V_O) ⊕ conv(V_prism) = conv(V_O + V_prism)`, the hull of all pairwise
/// vertex sums. It is built by [`minkowski_sum`] from the facets and edges of both, not
/// by a generic hull of those sums: they are highly coplanar (each side of the prism
/// meets whole faces and edges of the obstacle), where quickhull is fragile. The excess is bounded: every vertex of the
/// result lies within `sqrt((r_d / cos(pi/sides))^2 + h_d^2)` of the obstacle, and the
/// horizontal over-approximation is at most `r_d (1 / cos(pi / sides) - 1)` (8.2 % of
/// `r_d` for an octagon).
///
/// `alpha_d` must be at least 1: the thesis asks for `alpha_d > 1` when adding margin,
/// and 1 means the robot's own size.
pub fn dilate_with_sides(
    obstacle: &ConvexPolytope3,
    robot: RobotShape,
    alpha_d: f64,
    sides: usize,
) -> Result<ConvexPolytope3, GeomError> {
    robot.validate()?;
    if !alpha_d.is_finite() {
        return Err(GeomError::NonFinite {
            what: "dilation factor alpha_d",
        });
    }
    if alpha_d < 1.0 {
        return Err(GeomError::TooSmall {
            what: "dilation factor alpha_d",
            value: alpha_d,
            min: 1.0,
        });
    }
    if sides < 3 {
        return Err(GeomError::TooSmall {
            what: "dilation polygon sides",
            value: sides as f64,
            min: 3.0,
        });
    }
    let prism = prism_polytope(robot.scaled(alpha_d), sides);
    minkowski_sum(obstacle, &prism)
}

/// The prism of [`circumscribed_prism`] with its faces written down directly (side `k`
/// between vertex columns `k` and `k + 1` faces the angle `(k + 1) step`, plus top and
/// bottom), so that no hull computation is needed. Offsets are support values of the
/// vertices, the invariant of [`ConvexPolytope3`].
fn prism_polytope(shape: RobotShape, sides: usize) -> ConvexPolytope3 {
    let vertices = circumscribed_prism(shape, sides);
    let step = std::f64::consts::TAU / sides as f64;
    let normals = (0..sides)
        .map(|k| {
            let (s, c) = (k as f64 * step).sin_cos();
            Vec3::new(c, s, 0.0)
        })
        .chain([Vec3::z(), -Vec3::z()]);
    let mut hpolytope = HPolytope::with_capacity(sides + 2);
    for n in normals {
        let support = vertices
            .iter()
            .map(|v| n.dot(v))
            .fold(f64::NEG_INFINITY, f64::max);
        hpolytope.push_unit(n, support);
    }
    ConvexPolytope3::from_parts(vertices, hpolytope)
}

/// The vertices of the prism over the regular `sides`-gon circumscribing the circle of
/// radius `shape.radius`, from `-half_height` to `+half_height`. Vertices sit at half-step
/// angles so that for 4 and 8 sides the faces are normal to the coordinate axes.
pub fn circumscribed_prism(shape: RobotShape, sides: usize) -> Vec<Vec3> {
    let step = std::f64::consts::TAU / sides as f64;
    let vertex_radius = shape.radius / (std::f64::consts::PI / sides as f64).cos();
    let mut vertices = Vec::with_capacity(2 * sides);
    for k in 0..sides {
        let angle = (k as f64 + 0.5) * step;
        let (s, c) = angle.sin_cos();
        for z in [-shape.half_height, shape.half_height] {
            vertices.push(Vec3::new(vertex_radius * c, vertex_radius * s, z));
        }
    }
    vertices
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{cylinder_gauge, hull_contains};
    use proptest::prelude::*;

    fn robot() -> RobotShape {
        RobotShape::new(0.25, 0.1).unwrap()
    }

    #[test]
    fn dilated_box_has_octagonal_prism_extents() {
        let obstacle = ConvexPolytope3::from_box(Vec3::zeros(), Vec3::new(1.0, 2.0, 3.0)).unwrap();
        let dilated = dilate(&obstacle, robot(), 2.0).unwrap();
        // The octagon's 8 normals (axes and diagonals) plus top and bottom; the box adds
        // none, and no edge pair makes a new one since all edges are axis or diagonal.
        assert_eq!(dilated.hpolytope().len(), 10);
        let (r_d, h_d) = (0.5, 0.2);
        assert!((dilated.support(&Vec3::x()) - (1.0 + r_d)).abs() < 1e-12);
        assert!((dilated.support(&-Vec3::y()) - r_d).abs() < 1e-12);
        assert!((dilated.support(&Vec3::z()) - (3.0 + h_d)).abs() < 1e-12);
        let diagonal = Vec3::new(1.0, 1.0, 0.0).normalize();
        assert!((dilated.support(&diagonal) - (3.0 / 2f64.sqrt() + r_d)).abs() < 1e-12);
        // Top and bottom are rectangles rounded by the octagon: 8 corners each.
        assert_eq!(dilated.vertices().len(), 16);
    }

    #[test]
    fn bad_parameters_give_typed_errors() {
        let obstacle = ConvexPolytope3::from_box(Vec3::zeros(), Vec3::repeat(1.0)).unwrap();
        assert!(matches!(
            RobotShape::new(0.0, 0.1),
            Err(GeomError::NotPositive { .. })
        ));
        assert!(matches!(
            RobotShape::new(0.2, f64::NAN),
            Err(GeomError::NonFinite { .. })
        ));
        let raw = RobotShape {
            radius: -1.0,
            half_height: 0.1,
        };
        assert!(matches!(
            dilate(&obstacle, raw, 1.0),
            Err(GeomError::NotPositive { .. })
        ));
        assert!(matches!(
            dilate(&obstacle, robot(), 0.9),
            Err(GeomError::TooSmall { .. })
        ));
        assert!(matches!(
            dilate(&obstacle, robot(), f64::NAN),
            Err(GeomError::NonFinite { .. })
        ));
        assert!(matches!(
            dilate_with_sides(&obstacle, robot(), 1.0, 2),
            Err(GeomError::TooSmall { .. })
        ));
        assert!(dilate(&obstacle, robot(), 1.0).is_ok());
    }

    fn point3(range: f64) -> impl Strategy<Value = Vec3> {
        (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    fn obstacle() -> impl Strategy<Value = ConvexPolytope3> {
        prop::collection::vec(point3(1.0), 4..12)
            .prop_filter_map("flat", |pts| ConvexPolytope3::from_vertices(&pts).ok())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Sandwich against the exact collision test (a second-order cone program solved
        /// by clarabel, independent of the hull code): a centre whose cylinder touches the
        /// obstacle is inside the dilated polytope, and a centre strictly inside the
        /// dilated polytope collides with the cylinder scaled by 1 / cos(pi / n).
        #[test]
        fn dilation_contains_exact_collision_set_and_no_more_than_the_polygon_excess(
            obstacle in obstacle(),
            probes in prop::collection::vec(point3(2.0), 24),
            radius in 0.05..0.6f64,
            half_height in 0.05..0.6f64,
            alpha_d in 1.0..1.5f64,
            sides in 3usize..12,
        ) {
            let shape = RobotShape::new(radius, half_height).unwrap();
            let dilated = dilate_with_sides(&obstacle, shape, alpha_d, sides).unwrap();
            let grown = shape.scaled(alpha_d);
            let excess = 1.0 / (std::f64::consts::PI / sides as f64).cos();
            for p in &probes {
                let gauge = cylinder_gauge(obstacle.vertices(), p, grown);
                if gauge <= 1.0 - 1e-6 {
                    prop_assert!(dilated.contains(p, 1e-9), "colliding centre {p:?} outside");
                }
                if dilated.hpolytope().max_violation(p) <= -1e-6 {
                    prop_assert!(gauge <= excess + 1e-6, "gauge {gauge} > {excess} at {p:?}");
                }
                // The H-description agrees with membership in the hull of all pairwise
                // vertex sums, computed by the min-norm-point algorithm without any hull.
                let margin = dilated.hpolytope().max_violation(p);
                if margin.abs() > 1e-6 {
                    let prism = circumscribed_prism(grown, sides);
                    let sums: Vec<Vec3> = obstacle.vertices().iter()
                        .flat_map(|o| prism.iter().map(move |q| o + q)).collect();
                    prop_assert_eq!(margin < 0.0, hull_contains(&sums, p));
                }
            }
            let reach = grown.radius * excess + grown.half_height;
            for v in dilated.vertices() {
                let nearest = obstacle.vertices().iter().map(|o| (v - o).norm()).fold(f64::INFINITY, f64::min);
                prop_assert!(nearest <= reach + 1e-9, "vertex {v:?} is {nearest} away");
            }
        }
    }
}
