use std::sync::Arc;

use nalgebra::{Matrix3, Point3};

use crate::{GeomError, HPolytope, MinNormWorkspace, Vec3};

/// Relative tolerance (times the point set's radius) below which two points are the
/// same, a point lies on a face plane, or the set is considered flat.
pub(crate) const REL_TOL: f64 = 1e-9;

/// A bounded convex polytope in R^3 with at least 4 affinely independent points, held in
/// both representations: its vertices (V) and its faces `a_i . x <= b_i` (H, thesis
/// (2-8) in 3D). The obstacles `O_i` and `D_i|j(t)` of thesis 2-1-2 are such polytopes.
///
/// The H-representation is an outer description: every face offset is the support value
/// of the input points in the face's normal direction, so all input points satisfy every
/// face exactly, whatever rounding the hull computation made. Coplanar triangles of the
/// hull are merged into one face, so a cube has 6 faces, not 12.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolytope3 {
    vertices: Vec<Vec3>,
    hpolytope: HPolytope<3>,
}

impl ConvexPolytope3 {
    /// The convex hull of `points`. Interior points, points on edges or faces and
    /// duplicates are dropped from the vertex list.
    ///
    /// Tolerances are relative to `L`, the largest distance of a point from the points'
    /// mean: points closer than `1e-9 L` are duplicates, triangles whose corners lie
    /// within `1e-9 L` of a face's plane belong to that face, and a point within `1e-9 L`
    /// of the hull of the others is not a vertex (so `conv(vertices)` may fall short of
    /// the H-description by that much, never the other way round).
    ///
    /// Errors: [`GeomError::Empty`] for no points, [`GeomError::NonFinite`] for NaN or
    /// infinite coordinates, [`GeomError::Flat`] if the points do not span 3 dimensions
    /// (fewer than 4 affinely independent points, or zero volume), and
    /// [`GeomError::Hull`] if the hull computation returned an inconsistent surface
    /// ([`GeomError::HullAlgorithm`] if it returned none).
    pub fn from_vertices(points: &[Vec3]) -> Result<Self, GeomError> {
        const WHAT: &str = "polytope vertices";
        if points.is_empty() {
            return Err(GeomError::Empty { what: WHAT });
        }
        if !points.iter().all(|p| p.iter().all(|v| v.is_finite())) {
            return Err(GeomError::NonFinite { what: WHAT });
        }
        let scale = radius_about_mean(points);
        let tol = REL_TOL * scale;
        let unique = deduplicate(points, tol);
        let rank = affine_rank(&unique, tol);
        if rank < 3 {
            return Err(GeomError::Flat {
                what: WHAT,
                rank,
                dim: 3,
            });
        }

        // parry's quickhull declares a set flat when a covariance eigenvalue is below 1e-7
        // of its bounding box, which loses thin obstacles such as walls, and it can fail
        // on near-coplanar points. The hull's combinatorics are invariant under affine
        // maps, so when the hull of the points as given fails the checks, it is computed
        // again on the points whitened to unit covariance.
        let as_given: Vec<Point3<f64>> = unique.iter().map(|p| Point3::from(*p)).collect();
        let faces = match hull_faces(&unique, &as_given, scale) {
            Ok(faces) => faces,
            Err(_) => hull_faces(&unique, &whiten(&unique, scale), scale)?,
        };

        let mut hpolytope = HPolytope::with_capacity(faces.len());
        for normal in &faces {
            let support = unique
                .iter()
                .map(|p| normal.dot(p))
                .fold(f64::NEG_INFINITY, f64::max);
            hpolytope.push_unit(*normal, support);
        }

        // Only points on the boundary can be vertices; the hull test decides among them.
        let mut workspace = MinNormWorkspace::default();
        let vertices: Vec<Vec3> = (0..unique.len())
            .filter(|&k| hpolytope.max_violation(&unique[k]) >= -tol)
            .filter(|&k| is_vertex(&unique, k, tol, &mut workspace))
            .map(|k| unique[k])
            .collect();
        if vertices.len() < 4 {
            return Err(GeomError::Hull(format!(
                "only {} of the hull points are vertices",
                vertices.len()
            )));
        }
        Ok(Self {
            vertices,
            hpolytope,
        })
    }

    /// Assembles a polytope whose two descriptions are already known to agree (every
    /// offset a support value of `vertices`, every vertex on three independent faces), as
    /// produced by the Minkowski-sum construction.
    pub(crate) fn from_parts(vertices: Vec<Vec3>, hpolytope: HPolytope<3>) -> Self {
        Self {
            vertices,
            hpolytope,
        }
    }

    /// The axis-aligned box `lo <= x <= hi` (all of `hi - lo` positive).
    pub fn from_box(lo: Vec3, hi: Vec3) -> Result<Self, GeomError> {
        let corners: Vec<Vec3> = (0..8)
            .map(|k| {
                Vec3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                )
            })
            .collect();
        Self::from_vertices(&corners)
    }

    /// The vertices of the hull, each exactly one of the input points.
    pub fn vertices(&self) -> &[Vec3] {
        &self.vertices
    }

    /// The faces `a_i . x <= b_i` with unit normals, one per planar face of the hull.
    pub fn hpolytope(&self) -> &HPolytope<3> {
        &self.hpolytope
    }

    /// The mean of the vertices. This is a point strictly inside the polytope but not
    /// its centre of mass; it serves as the obstacle centroid `p_o,j` of thesis 2-1-2.
    pub fn centroid(&self) -> Vec3 {
        self.vertices.iter().sum::<Vec3>() / self.vertices.len() as f64
    }

    /// Whether `x` satisfies every face to within the distance `tol`.
    pub fn contains(&self, x: &Vec3, tol: f64) -> bool {
        self.hpolytope.contains(x, tol)
    }

    /// The support value `max_{x in P} dir . x`.
    pub fn support(&self, dir: &Vec3) -> f64 {
        self.vertices
            .iter()
            .map(|v| dir.dot(v))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The polytope moved by `offset`; faces keep their normals, offsets shift by
    /// `a_i . offset`.
    pub fn translated(&self, offset: &Vec3) -> Self {
        let mut hpolytope = HPolytope::with_capacity(self.hpolytope.len());
        for (a, b) in self.hpolytope.faces() {
            hpolytope.push_unit(*a, b + a.dot(offset));
        }
        Self {
            vertices: self.vertices.iter().map(|v| v + offset).collect(),
            hpolytope,
        }
    }

    /// The radius of the smallest ball about `centre` that contains the polytope.
    pub fn bounding_radius_about(&self, centre: &Vec3) -> f64 {
        self.vertices
            .iter()
            .map(|v| (v - centre).norm())
            .fold(0.0, f64::max)
    }
}

/// The outward unit normals of the hull's faces, coplanar triangles merged, from the
/// hull of `coords` (the points `unique` in some affine image). Checks that the surface
/// is closed, encloses volume, and has every point on its inner side.
fn hull_faces(unique: &[Vec3], coords: &[Point3<f64>], scale: f64) -> Result<Vec<Vec3>, GeomError> {
    let tol = REL_TOL * scale;
    let (hull_coords, triangles) = parry3d_f64::transformation::try_convex_hull(coords)
        .map_err(|e| GeomError::HullAlgorithm(Arc::new(e)))?;
    // parry returns copies of its input points, reordered: recover the originals exactly.
    let hull_points = hull_coords
        .iter()
        .map(|w| {
            coords
                .iter()
                .position(|u| u == w)
                .map(|k| unique[k])
                .ok_or_else(|| GeomError::Hull("hull point is not an input point".into()))
        })
        .collect::<Result<Vec<Vec3>, GeomError>>()?;
    if hull_points.len() < 4 {
        return Err(GeomError::Hull(format!(
            "hull of a full-dimensional set has only {} points",
            hull_points.len()
        )));
    }
    // The mean of the hull points is strictly inside a full-dimensional hull, so it
    // orients every facet normal outward regardless of the triangles' winding.
    let inner = hull_points.iter().sum::<Vec3>() / hull_points.len() as f64;

    // (unit normal, plane offset, twice the area) of each face's largest triangle
    let mut faces: Vec<(Vec3, f64, f64)> = Vec::new();
    let mut closure = Vec3::zeros(); // sum of area vectors, zero for a closed surface
    let mut volume6 = 0.0; // six times the enclosed volume
    let mut total_area2 = 0.0;
    for tri in &triangles {
        let [a, b_, c] = tri.map(|i| hull_points[i as usize]);
        let mut area_vector = (b_ - a).cross(&(c - a));
        if area_vector.dot(&(a - inner)) < 0.0 {
            area_vector = -area_vector;
        }
        closure += area_vector;
        volume6 += area_vector.dot(&(a - inner));
        let area2 = area_vector.norm();
        total_area2 += area2;
        if area2 <= tol * scale {
            continue; // a sliver has no reliable normal; its neighbours carry the face
        }
        let normal = area_vector / area2;
        // A missed point beyond this triangle's plane means the hull is wrong.
        let offset = normal.dot(&a);
        if unique.iter().any(|p| normal.dot(p) - offset > 1e-7 * scale) {
            return Err(GeomError::Hull(
                "an input point lies outside the hull".into(),
            ));
        }
        // Coplanar means the triangle's corners lie on the face's plane. Comparing normals
        // alone would merge distinct faces of thin sets, whose normals differ very little.
        let on_plane = |face: &(Vec3, f64, f64)| {
            face.0.dot(&normal) > 0.0
                && [a, b_, c]
                    .iter()
                    .all(|p| (face.0.dot(p) - face.1).abs() <= tol)
        };
        match faces.iter().position(on_plane) {
            Some(k) if faces[k].2 < area2 => faces[k] = (normal, offset, area2),
            Some(_) => {}
            None => faces.push((normal, offset, area2)),
        }
    }
    if volume6 <= tol * scale * scale {
        return Err(GeomError::Flat {
            what: "polytope vertices",
            rank: 2,
            dim: 3,
        });
    }
    if closure.norm() > 1e-6 * total_area2 {
        return Err(GeomError::Hull(format!(
            "hull surface is not closed (area vector sum {:.3e})",
            closure.norm()
        )));
    }
    Ok(faces.into_iter().map(|(n, _, _)| n).collect())
}

/// `points` mapped affinely to zero mean and unit covariance.
fn whiten(points: &[Vec3], scale: f64) -> Vec<Point3<f64>> {
    let mean = points.iter().sum::<Vec3>() / points.len() as f64;
    let covariance = points
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix3<f64>>()
        / points.len() as f64;
    let eigen = covariance.symmetric_eigen();
    // The floor only guards the division; sets this thin were already rejected as flat.
    let floor = (1e-12 * scale).powi(2);
    let inverse_sqrt = eigen.eigenvalues.map(|l| 1.0 / l.max(floor).sqrt());
    let map = Matrix3::from_diagonal(&inverse_sqrt) * eigen.eigenvectors.transpose();
    points
        .iter()
        .map(|p| Point3::from(map * (p - mean)))
        .collect()
}

/// The largest distance of a point from the points' mean, the length scale of all
/// tolerances here.
pub(crate) fn radius_about_mean(points: &[Vec3]) -> f64 {
    let mean = points.iter().sum::<Vec3>() / points.len() as f64;
    points.iter().map(|p| (p - mean).norm()).fold(0.0, f64::max)
}

fn deduplicate(points: &[Vec3], tol: f64) -> Vec<Vec3> {
    let mut unique: Vec<Vec3> = Vec::with_capacity(points.len());
    for p in points {
        if !unique.iter().any(|q| (p - q).norm() <= tol) {
            unique.push(*p);
        }
    }
    unique
}

/// The dimension of the affine hull of `points` (0..=3), found greedily: the farthest
/// point from the first, then from their line, then from their plane. A set whose
/// extent in some direction is below `tol` counts as flat in that direction.
pub(crate) fn affine_rank(points: &[Vec3], tol: f64) -> usize {
    let p0 = points[0];
    let farthest = |dist: &dyn Fn(&Vec3) -> f64| {
        points
            .iter()
            .map(|p| (dist(p), *p))
            .fold((0.0, p0), |a, b| if b.0 > a.0 { b } else { a })
    };
    let (d1, p1) = farthest(&|p| (p - p0).norm());
    if d1 <= tol {
        return 0;
    }
    let axis = (p1 - p0) / d1;
    let (d2, p2) = farthest(&|p| (p - p0).cross(&axis).norm());
    if d2 <= tol {
        return 1;
    }
    let normal = axis.cross(&(p2 - p0)).normalize();
    let (d3, _) = farthest(&|p| (p - p0).dot(&normal).abs());
    if d3 <= tol {
        return 2;
    }
    3
}

/// A point is a vertex iff it is not in the hull of the other points, i.e. the closest
/// point of `conv{q - p : q != p}` to the origin is farther than `tol`. Unlike a rank
/// test on the normals of the faces through it, this also holds for thin sets, whose
/// normals at a vertex are almost parallel.
fn is_vertex(points: &[Vec3], k: usize, tol: f64, workspace: &mut MinNormWorkspace<3>) -> bool {
    let p = points[k];
    // The point itself would map to the origin; replacing it by another point leaves the
    // hull of the others unchanged (points are distinct, and there are at least 4).
    let substitute = points[if k == 0 { 1 } else { 0 }];
    workspace
        .solve_mapped(points, |q| if *q == p { substitute - p } else { q - p })
        .map_or(true, |r| r.distance > tol)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn unit_cube_with_interior() -> Vec<Vec3> {
        let mut pts = Vec::new();
        for k in 0..8 {
            pts.push(Vec3::new(
                (k & 1) as f64,
                ((k >> 1) & 1) as f64,
                ((k >> 2) & 1) as f64,
            ));
        }
        // Interior, face-centre, edge-midpoint and duplicate points must all disappear.
        pts.push(Vec3::new(0.5, 0.5, 0.5));
        pts.push(Vec3::new(0.2, 0.7, 0.4));
        pts.push(Vec3::new(0.5, 0.5, 1.0));
        pts.push(Vec3::new(0.0, 0.5, 0.5));
        pts.push(Vec3::new(1.0, 1.0, 0.5));
        pts.push(Vec3::new(1.0, 1.0, 1.0));
        pts
    }

    #[test]
    fn cube_with_interior_points_keeps_8_vertices_and_6_faces() {
        let cube = ConvexPolytope3::from_vertices(&unit_cube_with_interior()).unwrap();
        assert_eq!(cube.vertices().len(), 8);
        assert_eq!(cube.hpolytope().len(), 6);
        for (a, b) in cube.hpolytope().faces() {
            // Every face of the unit cube is an axis plane at 0 or 1.
            let axis = a.iamax();
            assert!((a[axis].abs() - 1.0).abs() < 1e-12, "normal {a:?}");
            let expected = if a[axis] > 0.0 { 1.0 } else { 0.0 };
            assert!((b - expected).abs() < 1e-12, "offset {b} for normal {a:?}");
        }
        assert!((cube.centroid() - Vec3::new(0.5, 0.5, 0.5)).norm() < 1e-12);
        assert!(cube.contains(&Vec3::new(0.99, 0.01, 0.5), 0.0));
        assert!(!cube.contains(&Vec3::new(1.01, 0.5, 0.5), 1e-9));
        assert!((cube.bounding_radius_about(&Vec3::zeros()) - 3f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn translation_moves_vertices_and_faces_together() {
        let cube = ConvexPolytope3::from_box(Vec3::zeros(), Vec3::new(1.0, 2.0, 3.0)).unwrap();
        let offset = Vec3::new(-4.0, 0.5, 10.0);
        let moved = cube.translated(&offset);
        assert!(moved.contains(&Vec3::new(-3.5, 1.5, 12.9), 0.0));
        assert!(!moved.contains(&Vec3::new(0.5, 1.0, 1.5), 1e-9));
        for v in moved.vertices() {
            assert!(moved.hpolytope().max_violation(v).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_inputs_give_typed_errors() {
        assert!(matches!(
            ConvexPolytope3::from_vertices(&[]),
            Err(GeomError::Empty { .. })
        ));
        let mut pts = unit_cube_with_interior();
        pts[3].y = f64::NAN;
        assert!(matches!(
            ConvexPolytope3::from_vertices(&pts),
            Err(GeomError::NonFinite { .. })
        ));
        pts[3].y = f64::INFINITY;
        assert!(matches!(
            ConvexPolytope3::from_vertices(&pts),
            Err(GeomError::NonFinite { .. })
        ));

        let point = [Vec3::new(1.0, 2.0, 3.0); 5];
        assert!(matches!(
            ConvexPolytope3::from_vertices(&point),
            Err(GeomError::Flat {
                rank: 0,
                dim: 3,
                ..
            })
        ));
        let line: Vec<Vec3> = (0..5)
            .map(|k| Vec3::new(1.0, 2.0, 3.0) * k as f64)
            .collect();
        assert!(matches!(
            ConvexPolytope3::from_vertices(&line),
            Err(GeomError::Flat { rank: 1, .. })
        ));
        let square: Vec<Vec3> = (0..4)
            .map(|k| Vec3::new((k & 1) as f64, (k >> 1) as f64, 0.0))
            .chain([Vec3::new(0.3, 0.3, 0.0)])
            .collect();
        assert!(matches!(
            ConvexPolytope3::from_vertices(&square),
            Err(GeomError::Flat { rank: 2, .. })
        ));
        let three = [Vec3::zeros(), Vec3::x(), Vec3::y()];
        assert!(matches!(
            ConvexPolytope3::from_vertices(&three),
            Err(GeomError::Flat { .. })
        ));
    }

    #[test]
    fn thin_wall_is_a_polytope_not_flat() {
        // 1 mm thick, 10 m long: parry alone would call this flat.
        let wall = ConvexPolytope3::from_box(Vec3::zeros(), Vec3::new(10.0, 0.001, 3.0)).unwrap();
        assert_eq!(wall.vertices().len(), 8);
        assert_eq!(wall.hpolytope().len(), 6);
        assert!(wall.contains(&Vec3::new(5.0, 0.0005, 1.0), 0.0));
        assert!(!wall.contains(&Vec3::new(5.0, 0.0015, 1.0), 1e-9));
    }

    /// Points on a sphere are all vertices of their hull.
    #[test]
    fn points_on_a_sphere_are_all_vertices() {
        use std::f64::consts::{FRAC_PI_3, FRAC_PI_6};
        let mut pts = Vec::new();
        for i in 0..6 {
            for j in 1..6 {
                let (th, ph) = (i as f64 * FRAC_PI_3, j as f64 * FRAC_PI_6);
                pts.push(Vec3::new(
                    ph.sin() * th.cos(),
                    ph.sin() * th.sin(),
                    ph.cos(),
                ));
            }
        }
        pts.push(Vec3::z());
        pts.push(-Vec3::z());
        let poly = ConvexPolytope3::from_vertices(&pts).unwrap();
        assert_eq!(poly.vertices().len(), pts.len());
    }

    fn point3() -> impl Strategy<Value = Vec3> {
        (-5.0..5.0f64, -5.0..5.0f64, -5.0..5.0f64).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    /// The vertices of an H-description by brute force: every feasible intersection of
    /// three faces with independent normals.
    fn vertex_enumeration(poly: &HPolytope<3>) -> Vec<Vec3> {
        let faces: Vec<(Vec3, f64)> = poly.faces().map(|(a, b)| (*a, b)).collect();
        let mut found: Vec<Vec3> = Vec::new();
        for i in 0..faces.len() {
            for j in i + 1..faces.len() {
                for k in j + 1..faces.len() {
                    let m = nalgebra::Matrix3::from_rows(&[
                        faces[i].0.transpose(),
                        faces[j].0.transpose(),
                        faces[k].0.transpose(),
                    ]);
                    if m.determinant().abs() < 1e-10 {
                        continue;
                    }
                    let Some(x) = m.lu().solve(&Vec3::new(faces[i].1, faces[j].1, faces[k].1))
                    else {
                        continue;
                    };
                    if poly.contains(&x, 1e-9) && !found.iter().any(|f| (f - x).norm() < 1e-7) {
                        found.push(x);
                    }
                }
            }
        }
        found
    }

    /// Brute-force enumeration is ill-conditioned where three faces have almost parallel
    /// normals, so it is only compared when the polytope's width in every face normal is
    /// at least 1 % of its diameter and no two faces are within 1e-3 rad of coplanar.
    fn assert_vertices_match_enumeration(poly: &ConvexPolytope3) -> Result<(), TestCaseError> {
        let diameter = 2.0 * poly.bounding_radius_about(&poly.centroid());
        let thin = poly
            .hpolytope()
            .faces()
            .any(|(a, b)| b + poly.support(&-a) < 0.01 * diameter);
        let normals = poly.hpolytope().normals();
        let folded = normals
            .iter()
            .enumerate()
            .any(|(i, a)| normals[i + 1..].iter().any(|b| a.dot(b) > 1.0 - 5e-7));
        if thin || folded {
            return Ok(());
        }
        let enumerated = vertex_enumeration(poly.hpolytope());
        prop_assert_eq!(enumerated.len(), poly.vertices().len());
        for v in poly.vertices() {
            prop_assert!(enumerated.iter().any(|e| (e - v).norm() < 1e-7), "{:?}", v);
        }
        Ok(())
    }

    proptest! {
        /// Degenerate inputs: subsets of an integer lattice have many coplanar and
        /// collinear points. Coplanar triangles must merge (no two faces share a normal)
        /// and the vertices must be exactly those of the H-description, found by brute
        /// force.
        #[test]
        fn lattice_hulls_merge_coplanar_faces_and_keep_only_vertices(
            pts in prop::collection::vec((0..4i32, 0..4i32, 0..3i32), 4..40),
        ) {
            let pts: Vec<Vec3> =
                pts.iter().map(|&(x, y, z)| Vec3::new(x as f64, y as f64, z as f64)).collect();
            let poly = match ConvexPolytope3::from_vertices(&pts) {
                Ok(p) => p,
                Err(GeomError::Flat { .. }) => return Ok(()),
                Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
            };
            for p in &pts {
                prop_assert!(poly.contains(p, 1e-9));
            }
            let normals = poly.hpolytope().normals();
            for i in 0..normals.len() {
                for j in i + 1..normals.len() {
                    prop_assert!(normals[i].dot(&normals[j]) < 1.0 - 1e-6);
                }
            }
            assert_vertices_match_enumeration(&poly)?;
        }

        /// Every input point is inside, every vertex is an input point on at least three
        /// faces, and points beyond a face (outside the support plane) are rejected.
        #[test]
        fn hull_contains_inputs_and_vertices_are_inputs(
            pts in prop::collection::vec(point3(), 4..40),
            probe in point3(),
        ) {
            let poly = match ConvexPolytope3::from_vertices(&pts) {
                Ok(p) => p,
                Err(GeomError::Flat { .. }) => return Ok(()),
                Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
            };
            for p in &pts {
                prop_assert!(poly.contains(p, 1e-9));
            }
            for v in poly.vertices() {
                prop_assert!(pts.iter().any(|p| p == v));
                let on = poly.hpolytope().faces().filter(|(a, b)| (a.dot(v) - b).abs() < 1e-8);
                prop_assert!(on.count() >= 3);
            }
            // The H- and V-descriptions agree on the support in every face normal, and on
            // the support in an arbitrary direction (vertices' support vs input points').
            prop_assume!(probe.norm() > 1e-3);
            let dir = probe.normalize();
            let support_inputs = pts.iter().map(|p| dir.dot(p)).fold(f64::NEG_INFINITY, f64::max);
            prop_assert!((poly.support(&dir) - support_inputs).abs() < 1e-9);
            for (a, b) in poly.hpolytope().faces() {
                prop_assert!((poly.support(a) - b).abs() < 1e-9);
            }
            assert_vertices_match_enumeration(&poly)?;
        }
    }
}
