use crate::{ConvexPolytope3, GeomError, HPolytope, Vec3, Vec4, minkowski_sum_segment};

/// A dilated obstacle lifted into position-time space over the horizon `[0, tau]`,
/// one term of thesis (2-6): `{(x, t) : t in [0, tau], x - v t in base}`.
///
/// A static obstacle has `velocity = 0` and lifts to the prism `O~ x [0, tau]`; a dynamic
/// one is predicted at constant velocity (thesis 2-1-2) and lifts to the sheared prism
/// `U_t D~(t) x {t}`. Both are convex: the set is the image of the prism
/// `base x [0, tau]` under the invertible linear map `(y, t) -> (y + v t, t)`, and a
/// linear image of a polytope is the hull of its vertices' images. So the hull of the
/// base vertices at `t = 0` and the base vertices moved by `v tau` at `t = tau` is
/// EXACTLY the swept set, not an approximation.
#[derive(Debug, Clone, PartialEq)]
pub struct LiftedObstacle {
    base: ConvexPolytope3,
    velocity: Vec3,
    tau: f64,
}

impl LiftedObstacle {
    /// `base` is the dilated obstacle at `t = 0`; `tau` must be positive and finite.
    pub fn new(base: ConvexPolytope3, velocity: Vec3, tau: f64) -> Result<Self, GeomError> {
        if !tau.is_finite() {
            return Err(GeomError::NonFinite {
                what: "time horizon tau",
            });
        }
        if tau <= 0.0 {
            return Err(GeomError::NotPositive {
                what: "time horizon tau",
                value: tau,
            });
        }
        if !velocity.iter().all(|v| v.is_finite()) {
            return Err(GeomError::NonFinite {
                what: "obstacle velocity",
            });
        }
        Ok(Self {
            base,
            velocity,
            tau,
        })
    }

    /// A static obstacle, `O~ x [0, tau]`.
    pub fn stationary(base: ConvexPolytope3, tau: f64) -> Result<Self, GeomError> {
        Self::new(base, Vec3::zeros(), tau)
    }

    pub fn base(&self) -> &ConvexPolytope3 {
        &self.base
    }

    pub fn velocity(&self) -> &Vec3 {
        &self.velocity
    }

    pub fn tau(&self) -> f64 {
        self.tau
    }

    pub fn is_static(&self) -> bool {
        self.velocity == Vec3::zeros()
    }

    /// Replaces the contents of `out` by the lifted vertices: `(b_i, 0)` for every base
    /// vertex, then `(b_i + v tau, tau)`. Their hull is the lifted set. Allocates only if
    /// `out` has less capacity than twice the base's vertex count.
    pub fn fill_vertices4(&self, out: &mut Vec<Vec4>) {
        out.clear();
        let shift = self.velocity * self.tau;
        let base = self.base.vertices();
        out.extend(base.iter().map(|v| Vec4::new(v.x, v.y, v.z, 0.0)));
        out.extend(base.iter().map(|v| {
            let w = v + shift;
            Vec4::new(w.x, w.y, w.z, self.tau)
        }));
    }

    /// [`Self::fill_vertices4`] into a new vector.
    pub fn vertices4(&self) -> Vec<Vec4> {
        let mut out = Vec::with_capacity(2 * self.base.vertices().len());
        self.fill_vertices4(&mut out);
        out
    }

    /// Exact membership: `t in [0, tau]` and `x - v t in base`, each to within `tol`
    /// (a time for the first, a distance for the second).
    pub fn contains4(&self, p: &Vec4, tol: f64) -> bool {
        let t = p.w;
        if !(t >= -tol && t <= self.tau + tol) {
            return false; // also rejects a NaN time
        }
        let t = t.clamp(0.0, self.tau);
        let x = Vec3::new(p.x, p.y, p.z) - self.velocity * t;
        self.base.contains(&x, tol)
    }

    /// The H-description of the lifted set in R^4, exact: each base face `a . y <= b`
    /// becomes `a . x - (a . v) t <= b`, plus `-t <= 0` and `t <= tau`. Rows are unit.
    pub fn hpolytope4(&self) -> HPolytope<4> {
        let base = self.base.hpolytope();
        let mut poly = HPolytope::with_capacity(base.len() + 2);
        for (a, b) in base.faces() {
            let row = Vec4::new(a.x, a.y, a.z, -a.dot(&self.velocity));
            // |row| >= |a| = 1, so the normalisation below never divides by zero.
            let norm = row.norm();
            poly.push_unit(row / norm, b / norm);
        }
        poly.push_unit(Vec4::new(0.0, 0.0, 0.0, -1.0), 0.0);
        poly.push_unit(Vec4::new(0.0, 0.0, 0.0, 1.0), self.tau);
        poly
    }

    /// The set occupied at some time in `[0, tau]`, `U_t (base + v t)`, as used by the
    /// collision check of thesis 4-2-1 ("the convex hull of their occupied volume within
    /// `[0, tau]`"). It is `base ⊕ [0, v tau]`, already convex, and equal to the hull of
    /// the start and end sets; for a static obstacle it is the base. It is built by
    /// [`minkowski_sum_segment`] from the base's faces and edges, because the start and
    /// end vertices are highly coplanar (every face parallel to `v` holds both copies of
    /// its vertices), where a generic hull is fragile.
    pub fn swept_hull3(&self) -> Result<ConvexPolytope3, GeomError> {
        if self.is_static() {
            return Ok(self.base.clone());
        }
        minkowski_sum_segment(&self.base, &(self.velocity * self.tau))
    }

    /// The predicted occupied set `D~(t) = base + v t` (thesis 2-1-2). `t` is not
    /// restricted to `[0, tau]`.
    pub fn position_at(&self, t: f64) -> ConvexPolytope3 {
        self.base.translated(&(self.velocity * t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::hull_contains;
    use proptest::prelude::*;

    fn cube() -> ConvexPolytope3 {
        ConvexPolytope3::from_box(Vec3::zeros(), Vec3::repeat(1.0)).unwrap()
    }

    #[test]
    fn static_obstacle_lifts_to_a_prism() {
        let lifted = LiftedObstacle::stationary(cube(), 2.0).unwrap();
        let v = lifted.vertices4();
        assert_eq!(v.len(), 16);
        assert!(v[..8].iter().all(|p| p.w == 0.0) && v[8..].iter().all(|p| p.w == 2.0));
        assert!(lifted.contains4(&Vec4::new(0.5, 0.5, 0.5, 1.9), 0.0));
        assert!(!lifted.contains4(&Vec4::new(0.5, 0.5, 0.5, 2.1), 1e-9));
        assert!(!lifted.contains4(&Vec4::new(0.5, 0.5, 0.5, -0.1), 1e-9));
        assert!(!lifted.contains4(&Vec4::new(0.5, 0.5, 0.5, f64::NAN), 1e-9));
        assert_eq!(lifted.swept_hull3().unwrap(), cube());
    }

    #[test]
    fn moving_obstacle_sweeps_along_its_velocity() {
        let lifted = LiftedObstacle::new(cube(), Vec3::new(2.0, 0.0, 0.0), 1.5).unwrap();
        // At t = 1 the cube spans x in [2, 3].
        assert!(lifted.contains4(&Vec4::new(2.5, 0.5, 0.5, 1.0), 0.0));
        assert!(!lifted.contains4(&Vec4::new(0.5, 0.5, 0.5, 1.0), 1e-9));
        let swept = lifted.swept_hull3().unwrap();
        assert_eq!(swept.vertices().len(), 8);
        assert_eq!(swept.hpolytope().len(), 6);
        assert!((swept.support(&Vec3::x()) - 4.0).abs() < 1e-12);
        assert!((swept.support(&-Vec3::x()) - 0.0).abs() < 1e-12);
        let later = lifted.position_at(1.0);
        assert!(later.contains(&Vec3::new(2.5, 0.5, 0.5), 0.0));
        assert!(!later.contains(&Vec3::new(0.5, 0.5, 0.5), 1e-9));
    }

    #[test]
    fn bad_horizon_and_velocity_are_rejected() {
        assert!(matches!(
            LiftedObstacle::stationary(cube(), 0.0),
            Err(GeomError::NotPositive { .. })
        ));
        assert!(matches!(
            LiftedObstacle::stationary(cube(), f64::INFINITY),
            Err(GeomError::NonFinite { .. })
        ));
        assert!(matches!(
            LiftedObstacle::new(cube(), Vec3::new(f64::NAN, 0.0, 0.0), 1.0),
            Err(GeomError::NonFinite { .. })
        ));
    }

    #[test]
    fn filling_vertices_reuses_the_buffer() {
        let lifted = LiftedObstacle::new(cube(), Vec3::new(0.0, 1.0, 0.0), 1.0).unwrap();
        let mut buffer = Vec::with_capacity(16);
        let before = buffer.as_ptr();
        lifted.fill_vertices4(&mut buffer);
        lifted.fill_vertices4(&mut buffer);
        assert_eq!(buffer.len(), 16);
        assert_eq!(buffer.as_ptr(), before);
    }

    fn point3(range: f64) -> impl Strategy<Value = Vec3> {
        (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// `contains4` (shear-and-test) and the 4D H-description agree with membership in
        /// the hull of the lifted vertices, decided independently by the min-norm point of
        /// the vertices translated by the probe.
        #[test]
        fn membership_agrees_with_hull_of_lifted_vertices(
            pts in prop::collection::vec(point3(1.0), 4..10),
            velocity in point3(2.0),
            tau in 0.2..3.0f64,
            probes in prop::collection::vec((point3(1.3), -0.1..1.1f64), 32),
        ) {
            let Ok(base) = ConvexPolytope3::from_vertices(&pts) else { return Ok(()) };
            let centre = base.centroid();
            let lifted = LiftedObstacle::new(base, velocity, tau).unwrap();
            let vertices = lifted.vertices4();
            let h4 = lifted.hpolytope4();
            let swept = lifted.swept_hull3().unwrap();
            // Probes around the moving centroid, so that about half of them are inside.
            for (offset, s) in &probes {
                let t = &(s * tau);
                let x = &(centre + velocity * *t + offset);
                let p = Vec4::new(x.x, x.y, x.z, *t);
                let margin = h4.max_violation(&p);
                if margin.abs() < 1e-6 {
                    continue; // too close to the boundary for a tolerance-free verdict
                }
                let inside = hull_contains(&vertices, &p);
                prop_assert_eq!(lifted.contains4(&p, 0.0), inside, "at {:?}", p);
                prop_assert_eq!(margin < 0.0, inside);
                if inside {
                    prop_assert!(swept.contains(x, 1e-9));
                    prop_assert!(lifted.position_at(*t).contains(x, 1e-9));
                }
            }
        }
    }
}
