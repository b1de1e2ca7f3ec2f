use nalgebra::{SMatrix, SVector};

use crate::GeomError;

/// Tolerances of [`MinNormWorkspace`], all relative to the size of the point set
/// (`max |p|`, squared where the quantity is squared).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinNormSettings {
    /// Wolfe's stopping test `|x|^2 - min_p x . p <= optimality_tol * max |p|^2`.
    pub optimality_tol: f64,
    /// The origin counts as inside the hull when `|x| <= zero_tol * max |p|`.
    pub zero_tol: f64,
    /// Barycentric weights at or below this are dropped from the corral.
    pub weight_tol: f64,
    /// Cap on minor cycles (one affine minimisation each) before giving up.
    pub max_iterations: usize,
}

impl Default for MinNormSettings {
    fn default() -> Self {
        Self {
            optimality_tol: 1e-12,
            zero_tol: 1e-10,
            weight_tol: 1e-14,
            max_iterations: 1000,
        }
    }
}

/// The point of `conv(points)` closest to the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinNormPoint<const D: usize> {
    pub point: SVector<f64, D>,
    /// `|point|`.
    pub distance: f64,
    /// Whether the origin is in the hull (to within [`MinNormSettings::zero_tol`]); then
    /// `point` is (numerically) zero.
    pub origin_inside: bool,
    /// Minor cycles used.
    pub iterations: usize,
}

/// Wolfe's min-norm-point algorithm ("Finding the nearest point in a polytope", 1976):
/// the closest point of the convex hull of finitely many points in R^D to the origin.
/// It is exact and finite: it keeps a "corral" of at most `D + 1` affinely independent
/// points whose affine hull's closest point to the origin lies in their relative
/// interior, and adds the point most opposed to the current estimate until none is.
///
/// This is the inner step of the IRIS-style inflation (thesis 4-10..4-13): with the
/// obstacle's vertices mapped into the coordinates of the current ellipsoid, the
/// closest obstacle point gives the separating hyperplane. The workspace keeps every
/// buffer between calls, so repeated solves with at most as many points allocate nothing.
#[derive(Debug, Clone)]
pub struct MinNormWorkspace<const D: usize> {
    pub settings: MinNormSettings,
    mapped: Vec<SVector<f64, D>>,
    corral: Corral<D>,
}

#[derive(Debug, Clone)]
struct Corral<const D: usize> {
    /// Indices into the point set, at most `D + 1`.
    indices: Vec<usize>,
    /// Barycentric weights of `indices`, positive, summing to 1.
    weights: Vec<f64>,
    /// Affine coefficients of the affine hull's closest point (scratch).
    affine: Vec<f64>,
}

impl<const D: usize> Default for MinNormWorkspace<D> {
    fn default() -> Self {
        Self::new(MinNormSettings::default())
    }
}

impl<const D: usize> MinNormWorkspace<D> {
    pub fn new(settings: MinNormSettings) -> Self {
        Self {
            settings,
            mapped: Vec::new(),
            corral: Corral {
                indices: Vec::with_capacity(D + 2),
                weights: Vec::with_capacity(D + 2),
                affine: Vec::with_capacity(D + 2),
            },
        }
    }

    /// The closest point of `conv(points)` to the origin.
    ///
    /// Errors: [`GeomError::Empty`] for no points, [`GeomError::NonFinite`] for a
    /// non-finite coordinate, [`GeomError::NoConvergence`] if the iteration cap is hit
    /// (not expected in practice; the algorithm is finite).
    pub fn solve(&mut self, points: &[SVector<f64, D>]) -> Result<MinNormPoint<D>, GeomError> {
        self.corral.solve(points, &self.settings)
    }

    /// The closest point to the origin of `conv(map(p) for p in points)`, e.g. with
    /// `map = |p| p - x` (distance from `x`) or `|p| L^{-1} (p - d)` (ellipsoid
    /// coordinates). The mapped points are kept in the workspace.
    pub fn solve_mapped(
        &mut self,
        points: &[SVector<f64, D>],
        map: impl Fn(&SVector<f64, D>) -> SVector<f64, D>,
    ) -> Result<MinNormPoint<D>, GeomError> {
        self.mapped.clear();
        self.mapped.extend(points.iter().map(map));
        self.corral.solve(&self.mapped, &self.settings)
    }

    /// Indices (into the last solve's points) of the points carrying the solution.
    pub fn support(&self) -> &[usize] {
        &self.corral.indices
    }

    /// Barycentric weights of [`Self::support`]: positive, summing to 1, and
    /// `sum_k weights[k] * points[support[k]]` is the solution.
    pub fn weights(&self) -> &[f64] {
        &self.corral.weights
    }
}

/// The closest point of `conv(points)` to the origin with a one-off workspace.
pub fn min_norm_point<const D: usize>(
    points: &[SVector<f64, D>],
) -> Result<MinNormPoint<D>, GeomError> {
    MinNormWorkspace::default().solve(points)
}

impl<const D: usize> Corral<D> {
    fn solve(
        &mut self,
        points: &[SVector<f64, D>],
        settings: &MinNormSettings,
    ) -> Result<MinNormPoint<D>, GeomError> {
        const WHAT: &str = "min-norm point set";
        if points.is_empty() {
            return Err(GeomError::Empty { what: WHAT });
        }
        if !points.iter().all(|p| p.iter().all(|v| v.is_finite())) {
            return Err(GeomError::NonFinite { what: WHAT });
        }
        let scale2 = points.iter().map(|p| p.norm_squared()).fold(0.0, f64::max);
        let zero2 = settings.zero_tol * settings.zero_tol * scale2;
        let gap_tol = settings.optimality_tol * scale2;

        // Step 0: start from the input point of least norm.
        let first = argmin(points.iter().map(|p| p.norm_squared()));
        self.indices.clear();
        self.weights.clear();
        self.indices.push(first);
        self.weights.push(1.0);
        let mut x = points[first];
        let mut iterations = 0;

        loop {
            if x.norm_squared() <= zero2 {
                break;
            }
            // Major cycle: the point most opposed to x; x is optimal if none improves.
            let j = argmin(points.iter().map(|p| x.dot(p)));
            if x.norm_squared() - x.dot(&points[j]) <= gap_tol
                || self.indices.contains(&j)
                || self.indices.len() > D
            {
                break;
            }
            self.indices.push(j);
            self.weights.push(0.0);

            // Minor cycles: move towards the affine hull's closest point while it lies
            // outside the corral's hull, dropping the points whose weight reaches zero.
            loop {
                iterations += 1;
                if iterations > settings.max_iterations {
                    return Err(GeomError::NoConvergence {
                        what: WHAT,
                        iterations,
                    });
                }
                let Some(y) = self.affine_minimiser(points) else {
                    // The new point lies (numerically) in the corral's affine hull, so the
                    // improvement it offered is below rounding: x is as good as it gets.
                    self.indices.pop();
                    self.weights.pop();
                    return Ok(self.finish(x, zero2, iterations));
                };
                if self.affine.iter().all(|&a| a > settings.weight_tol) {
                    self.weights.copy_from_slice(&self.affine);
                    x = y;
                    break;
                }
                // Largest step from x towards y keeping all weights non-negative; the
                // blocking point is one whose affine coefficient is not positive (there is
                // one, else the test above would have accepted y).
                let mut theta = f64::INFINITY;
                let mut blocking = 0;
                for (k, (&w, &a)) in self.weights.iter().zip(&self.affine).enumerate() {
                    if a <= settings.weight_tol {
                        let step = if w - a > 0.0 { w / (w - a) } else { 0.0 };
                        if step < theta {
                            theta = step;
                            blocking = k;
                        }
                    }
                }
                let theta = theta.min(1.0);
                if theta <= 0.0 {
                    // Only the new point can have zero weight: its affine coefficient is
                    // (numerically) non-positive, so it cannot improve x.
                    self.indices.pop();
                    self.weights.pop();
                    return Ok(self.finish(x, zero2, iterations));
                }
                for (w, &a) in self.weights.iter_mut().zip(&self.affine) {
                    *w = (1.0 - theta) * *w + theta * a;
                }
                self.weights[blocking] = 0.0;
                self.drop_zero_weights(settings.weight_tol);
                x = self.combination(points);
            }
        }
        Ok(self.finish(x, zero2, iterations))
    }

    fn finish(&self, x: SVector<f64, D>, zero2: f64, iterations: usize) -> MinNormPoint<D> {
        let origin_inside = x.norm_squared() <= zero2;
        let point = if origin_inside { SVector::zeros() } else { x };
        MinNormPoint {
            point,
            distance: point.norm(),
            origin_inside,
            iterations,
        }
    }

    fn combination(&self, points: &[SVector<f64, D>]) -> SVector<f64, D> {
        self.indices
            .iter()
            .zip(&self.weights)
            .map(|(&i, &w)| points[i] * w)
            .sum()
    }

    fn drop_zero_weights(&mut self, weight_tol: f64) {
        let mut k = 0;
        while k < self.indices.len() {
            if self.weights[k] <= weight_tol {
                self.indices.swap_remove(k);
                self.weights.swap_remove(k);
            } else {
                k += 1;
            }
        }
        let total: f64 = self.weights.iter().sum();
        self.weights.iter_mut().for_each(|w| *w /= total);
    }

    /// The closest point to the origin of the corral's affine hull, with its affine
    /// coefficients in `self.affine`; `None` if the corral is affinely dependent.
    ///
    /// With `q_k = s_k - s_0`, minimises `|s_0 + sum mu_k q_k|^2`: the normal equations
    /// `(Q^T Q) mu = -Q^T s_0` are solved by an in-place Cholesky factorisation of at most
    /// `D x D`, so nothing is allocated.
    fn affine_minimiser(&mut self, points: &[SVector<f64, D>]) -> Option<SVector<f64, D>> {
        let s0 = points[self.indices[0]];
        let m = self.indices.len() - 1;
        self.affine.clear();
        if m == 0 {
            self.affine.push(1.0);
            return Some(s0);
        }
        // m <= D because the corral never exceeds D + 1 points (checked before a push).
        let q = |k: usize| points[self.indices[k + 1]] - s0;
        let mut gram = SMatrix::<f64, D, D>::zeros();
        let mut rhs = SVector::<f64, D>::zeros();
        for r in 0..m {
            let qr = q(r);
            for c in 0..=r {
                gram[(r, c)] = qr.dot(&q(c));
            }
            rhs[r] = -qr.dot(&s0);
        }
        // Cholesky, lower triangle in place; a pivot small against its diagonal entry
        // means q_r is (numerically) in the span of the earlier ones.
        for r in 0..m {
            let diagonal = gram[(r, r)];
            for c in 0..=r {
                let mut v = gram[(r, c)];
                for k in 0..c {
                    v -= gram[(r, k)] * gram[(c, k)];
                }
                if c == r {
                    if v <= 1e-13 * diagonal || v <= 0.0 {
                        return None;
                    }
                    gram[(r, r)] = v.sqrt();
                } else {
                    gram[(r, c)] = v / gram[(c, c)];
                }
            }
        }
        for r in 0..m {
            let mut v = rhs[r];
            for k in 0..r {
                v -= gram[(r, k)] * rhs[k];
            }
            rhs[r] = v / gram[(r, r)];
        }
        for r in (0..m).rev() {
            let mut v = rhs[r];
            for k in r + 1..m {
                v -= gram[(k, r)] * rhs[k];
            }
            rhs[r] = v / gram[(r, r)];
        }
        let mut y = s0;
        let mut mu_sum = 0.0;
        for r in 0..m {
            y += q(r) * rhs[r];
            mu_sum += rhs[r];
        }
        self.affine.push(1.0 - mu_sum);
        self.affine.extend(rhs.iter().take(m));
        Some(y)
    }
}

fn argmin(values: impl Iterator<Item = f64>) -> usize {
    let mut best = (0, f64::INFINITY);
    for (k, v) in values.enumerate() {
        if v < best.1 {
            best = (k, v);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::qp_min_norm_distance;
    use nalgebra::{Vector2, Vector4};
    use proptest::prelude::*;

    #[test]
    fn segment_and_triangle_cases_match_analytic_answers() {
        // Segment from (1, -1) to (1, 2): closest point (1, 0).
        let r = min_norm_point(&[Vector2::new(1.0, -1.0), Vector2::new(1.0, 2.0)]).unwrap();
        assert!((r.point - Vector2::new(1.0, 0.0)).norm() < 1e-12 && !r.origin_inside);
        // A vertex is closest.
        let r = min_norm_point(&[Vector2::new(2.0, 1.0), Vector2::new(3.0, 5.0)]).unwrap();
        assert!((r.point - Vector2::new(2.0, 1.0)).norm() < 1e-12);
        // Triangle around the origin.
        let tri = [
            Vector2::new(-1.0, -1.0),
            Vector2::new(2.0, -1.0),
            Vector2::new(-1.0, 3.0),
        ];
        let r = min_norm_point(&tri).unwrap();
        assert!(r.origin_inside && r.distance == 0.0);
        // Face of a 4D simplex: the hull of the unit vectors e_1..e_4 is closest at 1/4.
        let simplex: Vec<Vector4<f64>> = (0..4).map(|k| Vector4::ith(k, 1.0)).collect();
        let mut ws = MinNormWorkspace::default();
        let r = ws.solve(&simplex).unwrap();
        assert!((r.point - Vector4::repeat(0.25)).norm() < 1e-12);
        assert_eq!(ws.support().len(), 4);
        assert!(ws.weights().iter().all(|w| (w - 0.25).abs() < 1e-12));
    }

    #[test]
    fn degenerate_inputs() {
        assert!(matches!(
            min_norm_point::<3>(&[]),
            Err(GeomError::Empty { .. })
        ));
        let bad = [Vector2::new(1.0, f64::NAN)];
        assert!(matches!(
            min_norm_point(&bad),
            Err(GeomError::NonFinite { .. })
        ));
        let origin = min_norm_point(&[Vector2::zeros()]).unwrap();
        assert!(origin.origin_inside);
        // Many duplicates and collinear points.
        let pts: Vec<Vector2<f64>> = (0..20)
            .map(|k| Vector2::new(1.0, (k % 5) as f64 - 2.0))
            .collect();
        let r = min_norm_point(&pts).unwrap();
        assert!((r.point - Vector2::new(1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn workspace_reuse_does_not_reallocate() {
        let mut ws = MinNormWorkspace::<4>::default();
        let pts: Vec<Vector4<f64>> = (0..30)
            .map(|k| {
                let a = k as f64;
                Vector4::new(a.sin() + 2.0, a.cos(), (2.0 * a).sin(), (3.0 * a).cos())
            })
            .collect();
        ws.solve_mapped(&pts, |p| p - Vector4::new(0.1, 0.0, 0.0, 0.0))
            .unwrap();
        let capacities = (ws.mapped.capacity(), ws.corral.indices.capacity());
        let before = (ws.mapped.as_ptr(), ws.corral.indices.as_ptr());
        for k in 0..10 {
            let shift = Vector4::new(0.1 * k as f64, 0.0, 0.0, 0.0);
            ws.solve_mapped(&pts, |p| p - shift).unwrap();
        }
        assert_eq!(
            (ws.mapped.capacity(), ws.corral.indices.capacity()),
            capacities
        );
        assert_eq!((ws.mapped.as_ptr(), ws.corral.indices.as_ptr()), before);
    }

    fn point4(range: f64) -> impl Strategy<Value = Vector4<f64>> {
        (-range..range, -range..range, -range..range, -range..range)
            .prop_map(|(a, b, c, d)| Vector4::new(a, b, c, d))
    }

    /// The QP's point is feasible, so its distance bounds the exact one from above; the
    /// two must agree to 1e-7. Near zero the square root amplifies the QP's objective
    /// error (1e-12 becomes 1e-6), so there the squared distances are compared.
    fn assert_close_to_qp(wolfe: f64, qp: f64) -> Result<(), TestCaseError> {
        prop_assert!(
            wolfe <= qp + 1e-9,
            "wolfe {} above feasible qp {}",
            wolfe,
            qp
        );
        if qp > 1e-4 {
            prop_assert!(qp - wolfe < 1e-7, "wolfe {} qp {}", wolfe, qp);
        } else {
            prop_assert!(qp * qp - wolfe * wolfe < 1e-10, "wolfe {} qp {}", wolfe, qp);
        }
        Ok(())
    }

    fn check_against_qp(pts: &[Vector4<f64>]) -> Result<(), TestCaseError> {
        let mut ws = MinNormWorkspace::default();
        let r = ws.solve(pts).unwrap();
        let qp = qp_min_norm_distance(pts);
        assert_close_to_qp(r.distance, qp)?;
        let scale2 = pts.iter().map(|p| p.norm_squared()).fold(0.0, f64::max);
        for p in pts {
            prop_assert!(r.point.dot(p) >= r.point.norm_squared() - 1e-10 * scale2);
        }
        let total: f64 = ws.weights().iter().sum();
        prop_assert!((total - 1.0).abs() < 1e-12 && ws.weights().iter().all(|w| *w > 0.0));
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        /// Degenerate sets (small integer lattice: duplicates, collinear and coplanar
        /// points, the origin often on a face or vertex) against the QP.
        #[test]
        fn min_norm_on_lattice_points_matches_qp(
            pts in prop::collection::vec((-2..3i32, -2..3i32, -2..3i32, -1..3i32), 1..20),
        ) {
            let pts: Vec<Vector4<f64>> = pts
                .iter()
                .map(|&(a, b, c, d)| Vector4::new(a as f64, b as f64, c as f64, d as f64))
                .collect();
            check_against_qp(&pts)?;
        }

        /// Against an independent QP (clarabel) over the barycentric weights; plus the
        /// optimality certificate `x . p >= |x|^2` for every point, and the support
        /// weights reproducing the point.
        #[test]
        fn min_norm_matches_qp_and_certifies_optimality(
            pts in prop::collection::vec(point4(3.0), 1..40),
            shift in point4(3.0),
        ) {
            let pts: Vec<Vector4<f64>> = pts.iter().map(|p| p + shift).collect();
            let mut ws = MinNormWorkspace::default();
            let r = ws.solve(&pts).unwrap();
            let qp = qp_min_norm_distance(&pts);
            assert_close_to_qp(r.distance, qp)?;
            let scale2 = pts.iter().map(|p| p.norm_squared()).fold(0.0, f64::max);
            for p in &pts {
                prop_assert!(r.point.dot(p) >= r.point.norm_squared() - 1e-10 * scale2);
            }
            let total: f64 = ws.weights().iter().sum();
            prop_assert!((total - 1.0).abs() < 1e-12 && ws.weights().iter().all(|w| *w > 0.0));
            let rebuilt: Vector4<f64> =
                ws.support().iter().zip(ws.weights()).map(|(&i, &w)| pts[i] * w).sum();
            prop_assert!((rebuilt - r.point).norm() < 1e-9 * scale2.sqrt().max(1.0));
        }
    }
}
