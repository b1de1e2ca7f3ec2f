//! Minkowski sums of convex polytopes built from the operands' structure.
//!
//! The hull of all pairwise vertex sums is the Minkowski sum, but those sums are highly
//! degenerate (every face of the sum holds a whole face of one operand translated by the
//! vertices of a face or edge of the other, so many points are coplanar), which is where
//! a generic quickhull is fragile. The facets of `A ⊕ B` are known in advance to be among
//! a small set of candidate normals: the facet normals of `A`, those of `B`, and the
//! normalised cross products of an edge direction of `A` with one of `B`. Each candidate
//! `n` gives the supporting plane `n . x <= h_A(n) + h_B(n)`; it is a facet exactly when
//! the sums of the operands' support sets in `n` span a plane. Because every offset is a
//! support value of the vertex sums, all sums satisfy every face by construction, and no
//! incremental hull state can become inconsistent.

use crate::polytope3::{REL_TOL, affine_rank, radius_about_mean};
use crate::{ConvexPolytope3, GeomError, HPolytope, Vec3};

/// Edge directions closer than this (sine of the angle between them) are one direction:
/// the cross products they give differ by less than the face tolerance over the operand.
const PARALLEL_SIN: f64 = 1e-12;

/// Unit normals closer than this are one facet's normal computed two ways (rounding
/// only); distinct facets of thin or finely faceted sets may be much closer in angle
/// than any tolerance on the plane distance would suggest, so this is kept tiny.
const SAME_NORMAL: f64 = 1e-12;

/// Facet normals at a point are linearly independent when each is farther than this
/// (sine of an angle) from the span of the previous ones.
const INDEPENDENT_SIN: f64 = 1e-9;

/// One operand's structure: vertices, outward unit facet normals (none for a segment)
/// and unit edge directions, each direction once up to sign.
struct Operand<'a> {
    vertices: &'a [Vec3],
    normals: &'a [Vec3],
    edges: Vec<Vec3>,
}

impl<'a> Operand<'a> {
    /// Edges of a polytope are the vertex pairs sharing at least two facets (two facets
    /// meet in an edge, whose only vertices are its two endpoints). Over-inclusion under
    /// the tolerance only adds candidate normals, which the facet test then discards.
    fn polytope(p: &'a ConvexPolytope3, tol: f64) -> Self {
        let vertices = p.vertices();
        let poly = p.hpolytope();
        let incidence: Vec<Vec<usize>> = vertices
            .iter()
            .map(|v| {
                poly.faces()
                    .enumerate()
                    .filter(|(_, (a, b))| (a.dot(v) - b).abs() <= tol)
                    .map(|(k, _)| k)
                    .collect()
            })
            .collect();
        let mut edges: Vec<Vec3> = Vec::new();
        for i in 0..vertices.len() {
            for j in i + 1..vertices.len() {
                let shared = incidence[i]
                    .iter()
                    .filter(|f| incidence[j].contains(f))
                    .count();
                if shared >= 2 {
                    push_direction(&mut edges, vertices[j] - vertices[i]);
                }
            }
        }
        Self {
            vertices,
            normals: poly.normals(),
            edges,
        }
    }

    /// The support value `h(n)` and which vertices attain it to within `tol`, appended
    /// to `on` as flags.
    fn support(&self, n: &Vec3, tol: f64, on: &mut Vec<bool>) -> f64 {
        let h = self
            .vertices
            .iter()
            .map(|v| n.dot(v))
            .fold(f64::NEG_INFINITY, f64::max);
        on.extend(self.vertices.iter().map(|v| n.dot(v) >= h - tol));
        h
    }
}

/// Adds the unit direction of `d` unless it is parallel to one already present.
fn push_direction(edges: &mut Vec<Vec3>, d: Vec3) {
    let norm = d.norm();
    if norm == 0.0 || !norm.is_finite() {
        return; // distinct vertices never give this; a guard, not a case
    }
    let d = d / norm;
    if !edges.iter().any(|e| e.cross(&d).norm() <= PARALLEL_SIN) {
        edges.push(d);
    }
}

/// The Minkowski sum `a ⊕ b = {x + y : x in a, y in b}` of two convex polytopes,
/// computed from their facets and edges rather than by a hull of the pairwise vertex
/// sums (see the module documentation for why).
///
/// The result's facet offsets are the support values `h_a(n) + h_b(n)` of the vertex
/// sums, so every pairwise sum of vertices satisfies every face, and its vertices are
/// exactly those pairwise sums lying on three facets with independent normals. The
/// tolerance for "on a plane" is `1e-9` times the sums' radius about their mean, as in
/// [`ConvexPolytope3::from_vertices`].
///
/// Errors: [`GeomError::Hull`] only if the tolerances leave fewer than 4 facets or 4
/// vertices, which a full-dimensional sum cannot have.
pub fn minkowski_sum(
    a: &ConvexPolytope3,
    b: &ConvexPolytope3,
) -> Result<ConvexPolytope3, GeomError> {
    let tol = sum_tolerance(a.vertices(), b.vertices());
    let a_op = Operand::polytope(a, tol);
    let b_op = Operand::polytope(b, tol);
    sum(&a_op, &b_op, tol)
}

/// The Minkowski sum `a ⊕ [0, d]` of a convex polytope and the segment from the origin
/// to `d`: the set swept by `a` translated along `d`. For `d = 0` it is `a` itself.
///
/// Errors: [`GeomError::NonFinite`] for a non-finite `d`, otherwise as
/// [`minkowski_sum`].
pub fn minkowski_sum_segment(a: &ConvexPolytope3, d: &Vec3) -> Result<ConvexPolytope3, GeomError> {
    if !d.iter().all(|x| x.is_finite()) {
        return Err(GeomError::NonFinite {
            what: "Minkowski segment",
        });
    }
    if *d == Vec3::zeros() {
        return Ok(a.clone());
    }
    let ends = [Vec3::zeros(), *d];
    let tol = sum_tolerance(a.vertices(), &ends);
    let a_op = Operand::polytope(a, tol);
    let mut edges = Vec::with_capacity(1);
    push_direction(&mut edges, *d);
    let b_op = Operand {
        vertices: &ends,
        normals: &[],
        edges,
    };
    sum(&a_op, &b_op, tol)
}

/// `1e-9` times the radius of the vertex sums about their mean. The sums' mean is the
/// sum of the means and their radius at most the sum of the radii, so the sum of radii
/// bounds it without forming all sums; it is at least the larger radius, so the
/// tolerance stays within a factor 2 of the sums' own.
fn sum_tolerance(a: &[Vec3], b: &[Vec3]) -> f64 {
    REL_TOL * (radius_about_mean(a) + radius_about_mean(b))
}

fn sum(a: &Operand<'_>, b: &Operand<'_>, tol: f64) -> Result<ConvexPolytope3, GeomError> {
    let (na, nb) = (a.vertices.len(), b.vertices.len());
    let mut candidates: Vec<Vec3> =
        Vec::with_capacity(a.normals.len() + b.normals.len() + 2 * a.edges.len() * b.edges.len());
    candidates.extend_from_slice(a.normals);
    candidates.extend_from_slice(b.normals);
    for ea in &a.edges {
        for eb in &b.edges {
            let c = ea.cross(eb);
            let norm = c.norm();
            // Parallel edges span no facet together; each is covered by other pairs.
            if norm > PARALLEL_SIN {
                candidates.push(c / norm);
                candidates.push(-c / norm);
            }
        }
    }

    // Accepted facets: normal, offset, and which vertices of a and of b are on it.
    let mut normals: Vec<Vec3> = Vec::new();
    let mut offsets: Vec<f64> = Vec::new();
    let mut on_a: Vec<bool> = Vec::new();
    let mut on_b: Vec<bool> = Vec::new();
    let mut face_points: Vec<Vec3> = Vec::new();
    for n in &candidates {
        let start_a = on_a.len();
        let start_b = on_b.len();
        let h = a.support(n, tol, &mut on_a) + b.support(n, tol, &mut on_b);
        let (fa, fb) = (&on_a[start_a..], &on_b[start_b..]);
        // The same facet arises from several candidates (a facet normal shared by both
        // operands, or several edge pairs in one plane): same support sets, or normals
        // equal to rounding.
        let duplicate = (0..normals.len()).any(|k| {
            (normals[k] - n).norm() <= SAME_NORMAL
                || (normals[k].dot(n) > 0.0
                    && on_a[k * na..(k + 1) * na] == *fa
                    && on_b[k * nb..(k + 1) * nb] == *fb)
        });
        face_points.clear();
        if !duplicate {
            for (va, _) in a.vertices.iter().zip(fa).filter(|(_, on)| **on) {
                face_points.extend(
                    b.vertices
                        .iter()
                        .zip(fb)
                        .filter(|(_, on)| **on)
                        .map(|(vb, _)| va + vb),
                );
            }
        }
        if duplicate || face_points.len() < 3 || affine_rank(&face_points, tol) < 2 {
            on_a.truncate(start_a);
            on_b.truncate(start_b);
            continue;
        }
        normals.push(*n);
        offsets.push(h);
    }
    if normals.len() < 4 {
        return Err(GeomError::Hull(format!(
            "Minkowski sum has only {} facets",
            normals.len()
        )));
    }

    // A boundary point is a vertex exactly when the facets through it have normals
    // spanning R^3; the facets through a + b are those holding both a and b.
    let mut vertices: Vec<Vec3> = Vec::new();
    let mut through: Vec<Vec3> = Vec::new();
    for (i, va) in a.vertices.iter().enumerate() {
        for (j, vb) in b.vertices.iter().enumerate() {
            through.clear();
            through.extend(
                (0..normals.len())
                    .filter(|&k| on_a[k * na + i] && on_b[k * nb + j])
                    .map(|k| normals[k]),
            );
            if !spans_space(&through) {
                continue;
            }
            let v = va + vb;
            if !vertices.iter().any(|w| (w - v).norm() <= tol) {
                vertices.push(v);
            }
        }
    }
    if vertices.len() < 4 {
        return Err(GeomError::Hull(format!(
            "Minkowski sum has only {} vertices",
            vertices.len()
        )));
    }
    let mut hpolytope = HPolytope::with_capacity(normals.len());
    for (n, h) in normals.iter().zip(&offsets) {
        hpolytope.push_unit(*n, *h);
    }
    Ok(ConvexPolytope3::from_parts(vertices, hpolytope))
}

/// Whether some three of the unit `normals` are linearly independent, chosen greedily:
/// the first, the one least parallel to it, the one farthest from their plane.
fn spans_space(normals: &[Vec3]) -> bool {
    let Some(first) = normals.first() else {
        return false;
    };
    let (sin12, cross) = normals
        .iter()
        .map(|n| {
            let c = first.cross(n);
            (c.norm(), c)
        })
        .fold(
            (0.0, Vec3::zeros()),
            |best, x| if x.0 > best.0 { x } else { best },
        );
    if sin12 <= INDEPENDENT_SIN {
        return false;
    }
    let plane_normal = cross / sin12;
    normals
        .iter()
        .any(|n| plane_normal.dot(n).abs() > INDEPENDENT_SIN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{RobotShape, circumscribed_prism, dilate, dilate_with_sides};
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn point3(range: f64) -> impl Strategy<Value = Vec3> {
        (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    fn polytope(range: f64) -> impl Strategy<Value = ConvexPolytope3> {
        prop::collection::vec(point3(range), 4..12)
            .prop_filter_map("flat", |pts| ConvexPolytope3::from_vertices(&pts).ok())
    }

    fn boxes() -> impl Strategy<Value = ConvexPolytope3> {
        (point3(5.0), (0.4..1.6f64, 0.4..1.6f64, 0.4..1.6f64)).prop_map(|(lo, (x, y, z))| {
            ConvexPolytope3::from_box(lo, lo + Vec3::new(x, y, z)).unwrap()
        })
    }

    fn prism_points(radius: f64, half_height: f64, sides: usize) -> Vec<Vec3> {
        circumscribed_prism(RobotShape::new(radius, half_height).unwrap(), sides)
    }

    fn pairwise_sums(a: &[Vec3], b: &[Vec3]) -> Vec<Vec3> {
        a.iter()
            .flat_map(|x| b.iter().map(move |y| x + y))
            .collect()
    }

    /// The structural invariants of any result: every offset is the support value of the
    /// vertices, every vertex is on at least three faces, every pairwise vertex sum is
    /// inside, and supports add: `h_{a⊕b}(n) = h_a(n) + h_b(n)`.
    fn check_invariants(
        sum: &ConvexPolytope3,
        a: &[Vec3],
        b: &[Vec3],
        dirs: &[Vec3],
    ) -> Result<(), TestCaseError> {
        let scale = 1.0 + sum.bounding_radius_about(&sum.centroid());
        for (n, h) in sum.hpolytope().faces() {
            prop_assert!(
                (sum.support(n) - h).abs() <= 1e-9 * scale,
                "offset {h} of {n:?}"
            );
        }
        for v in sum.vertices() {
            let on = sum
                .hpolytope()
                .faces()
                .filter(|(n, h)| (n.dot(v) - h).abs() <= 1e-8 * scale)
                .count();
            prop_assert!(on >= 3, "vertex {v:?} on {on} faces");
        }
        for p in pairwise_sums(a, b) {
            prop_assert!(sum.contains(&p, 1e-9 * scale), "sum {p:?} outside");
        }
        let support = |pts: &[Vec3], n: &Vec3| {
            pts.iter()
                .map(|p| n.dot(p))
                .fold(f64::NEG_INFINITY, f64::max)
        };
        for d in dirs.iter().filter(|d| d.norm() > 1e-3) {
            let n = d.normalize();
            let expected = support(a, &n) + support(b, &n);
            prop_assert!((sum.support(&n) - expected).abs() <= 1e-12 * scale);
        }
        Ok(())
    }

    /// Where the generic hull of the pairwise sums succeeds, it has the same faces (up
    /// to rounding of the normals) and exactly the same vertices.
    fn check_matches_hull(
        sum: &ConvexPolytope3,
        a: &[Vec3],
        b: &[Vec3],
    ) -> Result<(), TestCaseError> {
        let Ok(hull) = ConvexPolytope3::from_vertices(&pairwise_sums(a, b)) else {
            return Ok(());
        };
        let scale = 1.0 + hull.bounding_radius_about(&hull.centroid());
        prop_assert_eq!(sum.hpolytope().len(), hull.hpolytope().len());
        for (n, h) in hull.hpolytope().faces() {
            prop_assert!(
                sum.hpolytope()
                    .faces()
                    .any(|(m, g)| (m - n).norm() < 1e-6 && (g - h).abs() < 1e-9 * scale),
                "hull face {n:?} {h} missing"
            );
        }
        prop_assert_eq!(sum.vertices().len(), hull.vertices().len());
        for v in hull.vertices() {
            prop_assert!(
                sum.vertices()
                    .iter()
                    .any(|w| (w - v).norm() <= 1e-12 * scale)
            );
        }
        Ok(())
    }

    #[test]
    fn box_plus_octagonal_prism_has_10_faces_and_16_vertices() {
        let cube = ConvexPolytope3::from_box(Vec3::zeros(), Vec3::repeat(1.0)).unwrap();
        let prism = ConvexPolytope3::from_vertices(&prism_points(0.5, 0.2, 8)).unwrap();
        let sum = minkowski_sum(&cube, &prism).unwrap();
        assert_eq!(sum.hpolytope().len(), 10);
        assert_eq!(sum.vertices().len(), 16);
        assert!((sum.support(&Vec3::z()) - 1.2).abs() < 1e-12);
    }

    #[test]
    fn segment_sums_sweep_and_zero_segment_is_identity() {
        let cube = ConvexPolytope3::from_box(Vec3::zeros(), Vec3::repeat(1.0)).unwrap();
        assert_eq!(minkowski_sum_segment(&cube, &Vec3::zeros()).unwrap(), cube);
        // Along an axis the cube stretches to a box: 6 faces, 8 vertices.
        let long = minkowski_sum_segment(&cube, &Vec3::new(2.0, 0.0, 0.0)).unwrap();
        assert_eq!((long.hpolytope().len(), long.vertices().len()), (6, 8));
        assert!((long.support(&Vec3::x()) - 3.0).abs() < 1e-12);
        // Along a space diagonal: the 6 cube faces plus 6 faces parallel to the
        // diagonal through the hexagonal silhouette; vertices 8 + 6 silhouette copies.
        let skew = minkowski_sum_segment(&cube, &Vec3::repeat(1.0)).unwrap();
        assert_eq!(skew.hpolytope().len(), 12);
        assert_eq!(skew.vertices().len(), 14);
        assert!(matches!(
            minkowski_sum_segment(&cube, &Vec3::new(f64::NAN, 0.0, 0.0)),
            Err(GeomError::NonFinite { .. })
        ));
    }

    /// The generator of the safety property test's scenes (`random_boxes` in the
    /// fixtures crate), rebuilt here: boxes with half-edges 0.2..0.8 within 6 m of a
    /// point, every third moving at 0.5 m/s. Seeds 67901 and 67835 made the hull of the
    /// pairwise sums fail ("surface is not closed", "input point outside the hull").
    fn scene_boxes(n: usize, seed: u64) -> Vec<(ConvexPolytope3, Vec3)> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let position = Vec3::new(2.0, 8.0, 6.0);
        let reference = Vec3::new(14.0, 8.0, 6.0);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let centre = position + Vec3::from_fn(|_, _| rng.random_range(-6.0..6.0));
            let half = Vec3::from_fn(|_, _| rng.random_range(0.2..0.8));
            let (lo, hi) = (centre - half, centre + half);
            let outside = |p: &Vec3, margin: f64| {
                (0..3).any(|k| p[k] < lo[k] - margin || p[k] > hi[k] + margin)
            };
            if !outside(&position, 0.8) || !outside(&reference, 0.1) {
                continue;
            }
            let velocity = if out.len() % 3 == 2 {
                let dir = Vec3::from_fn(|_, _| rng.random_range(-1.0..1.0));
                if dir.norm() < 1e-3 {
                    Vec3::new(0.5, 0.0, 0.0)
                } else {
                    dir.normalize() * 0.5
                }
            } else {
                Vec3::zeros()
            };
            out.push((ConvexPolytope3::from_box(lo, hi).unwrap(), velocity));
        }
        out
    }

    fn dilate_and_sweep_all(boxes: &[(ConvexPolytope3, Vec3)]) {
        let robot = RobotShape::new(0.25, 0.1).unwrap();
        for (shape, velocity) in boxes {
            for alpha_d in [1.2, 1.1, 1.0] {
                let dilated = dilate(shape, robot, alpha_d).unwrap();
                let prism = circumscribed_prism(robot.scaled(alpha_d), 8);
                check_invariants(&dilated, shape.vertices(), &prism, &[Vec3::x()]).unwrap();
                let shift = velocity * 3.0;
                let swept = minkowski_sum_segment(&dilated, &shift).unwrap();
                check_invariants(&swept, dilated.vertices(), &[Vec3::zeros(), shift], &[]).unwrap();
            }
        }
    }

    #[test]
    fn scenes_that_broke_the_generic_hull_dilate_and_sweep() {
        for seed in [67901, 67835] {
            for n in 1..16 {
                dilate_and_sweep_all(&scene_boxes(n, seed));
            }
        }
    }

    #[test]
    fn many_random_box_scenes_dilate_and_sweep() {
        for seed in 0..400 {
            dilate_and_sweep_all(&scene_boxes(15, seed));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        #[test]
        fn polytope_sums_match_the_hull_of_pairwise_sums(
            a in polytope(1.0),
            b in polytope(0.5),
            dirs in prop::collection::vec(point3(1.0), 16),
        ) {
            let sum = minkowski_sum(&a, &b).unwrap();
            check_invariants(&sum, a.vertices(), b.vertices(), &dirs)?;
            check_matches_hull(&sum, a.vertices(), b.vertices())?;
        }

        /// Lattice hulls have many coplanar faces and parallel edges, so their sums have
        /// many coincident candidate normals and pairwise sums: the degenerate case.
        #[test]
        fn lattice_polytope_sums_match_the_hull_of_pairwise_sums(
            a in prop::collection::vec((0..4i32, 0..4i32, 0..3i32), 4..20),
            b in prop::collection::vec((0..2i32, 0..3i32, 0..2i32), 4..10),
            dirs in prop::collection::vec(point3(1.0), 8),
        ) {
            let lattice = |pts: &[(i32, i32, i32)]| {
                let pts: Vec<Vec3> =
                    pts.iter().map(|&(x, y, z)| Vec3::new(x as f64, y as f64, z as f64)).collect();
                ConvexPolytope3::from_vertices(&pts).ok()
            };
            let (Some(a), Some(b)) = (lattice(&a), lattice(&b)) else { return Ok(()) };
            let sum = minkowski_sum(&a, &b).unwrap();
            check_invariants(&sum, a.vertices(), b.vertices(), &dirs)?;
            check_matches_hull(&sum, a.vertices(), b.vertices())?;
        }

        #[test]
        fn box_plus_prism_matches_the_hull_and_dilate(
            a in boxes(),
            radius in 0.05..0.6f64,
            half_height in 0.05..0.6f64,
            sides in 3usize..12,
            dirs in prop::collection::vec(point3(1.0), 16),
        ) {
            let prism_pts = prism_points(radius, half_height, sides);
            let prism = ConvexPolytope3::from_vertices(&prism_pts).unwrap();
            let sum = minkowski_sum(&a, &prism).unwrap();
            check_invariants(&sum, a.vertices(), &prism_pts, &dirs)?;
            check_matches_hull(&sum, a.vertices(), &prism_pts)?;
            let shape = RobotShape::new(radius, half_height).unwrap();
            let dilated = dilate_with_sides(&a, shape, 1.0, sides).unwrap();
            prop_assert_eq!(dilated.vertices().len(), sum.vertices().len());
            prop_assert_eq!(dilated.hpolytope().len(), sum.hpolytope().len());
        }

        #[test]
        fn segment_sums_match_the_hull_of_both_ends(
            a in prop_oneof![polytope(1.0), boxes()],
            d in point3(3.0),
            dirs in prop::collection::vec(point3(1.0), 16),
        ) {
            let ends = [Vec3::zeros(), d];
            let sum = minkowski_sum_segment(&a, &d).unwrap();
            check_invariants(&sum, a.vertices(), &ends, &dirs)?;
            check_matches_hull(&sum, a.vertices(), &ends)?;
        }

        /// Dilating, then sweeping, a box: the two constructions composed, as the region
        /// code uses them.
        #[test]
        fn dilated_boxes_sweep_in_any_direction(
            a in boxes(),
            dir in point3(1.0),
            alpha_d in 1.0..1.3f64,
        ) {
            prop_assume!(dir.norm() > 1e-3);
            let robot = RobotShape::new(0.25, 0.1).unwrap();
            let dilated = dilate(&a, robot, alpha_d).unwrap();
            let shift = dir.normalize() * 1.5;
            let swept = minkowski_sum_segment(&dilated, &shift).unwrap();
            let ends = [Vec3::zeros(), shift];
            check_invariants(&swept, dilated.vertices(), &ends, &[dir])?;
            check_matches_hull(&swept, dilated.vertices(), &ends)?;
        }
    }
}
