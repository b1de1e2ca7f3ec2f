//! Reachability constraints of thesis 4-4: the set `||x - p_i|| <= q_max t` of positions
//! the robot can reach by time `t` without exceeding `q_max`, as an inner polyhedral
//! approximation so that it can be intersected with the convex regions.

use geom::{HPolytope, Vec3, Vec4};

/// The golden ratio, which places the icosahedron's vertices.
const PHI: f64 = 1.618_033_988_749_895;

/// Inradius over circumradius of the regular dodecahedron, `sqrt((5 + 2 sqrt 5) / 15)`.
/// Scaling the dodecahedron's face offsets by this puts its vertices on the unit sphere,
/// so the polytope lies inside the ball: an inner approximation.
pub const DODECAHEDRON_INRADIUS_RATIO: f64 = 0.794_654_472_291_766_1;

/// Unit face normals of the regular dodecahedron: the directions of the icosahedron's
/// twelve vertices `(0, ±1, ±phi)` and their cyclic permutations.
pub fn dodecahedron_normals() -> [Vec3; 12] {
    let mut out = [Vec3::zeros(); 12];
    let mut k = 0;
    for s1 in [1.0, -1.0] {
        for s2 in [1.0, -1.0] {
            let (a, b) = (s1, s2 * PHI);
            for v in [
                Vec3::new(0.0, a, b),
                Vec3::new(a, b, 0.0),
                Vec3::new(b, 0.0, a),
            ] {
                out[k] = v.normalize();
                k += 1;
            }
        }
    }
    out
}

/// Inner polyhedral approximation of the reachability cone
/// `{(x, t) : ||x - p|| <= q_max t}` with apex `(p, 0)`: twelve half-spaces
/// `n_k . (x - p) <= rho q_max t` (thesis 4-4, feasibility constraints).
///
/// Every point it admits is reachable; it misses at most the `1 - rho` (about 21 %)
/// outermost shell of the ball at each time.
pub fn reachability_constraints(p: &Vec3, q_max: f64) -> HPolytope<4> {
    let mut out = HPolytope::with_capacity(12);
    append_reachability_constraints(p, q_max, &mut out);
    out
}

/// As [`reachability_constraints`], appending to an existing description.
pub fn append_reachability_constraints(p: &Vec3, q_max: f64, out: &mut HPolytope<4>) {
    let slope = DODECAHEDRON_INRADIUS_RATIO * q_max;
    let norm = (1.0 + slope * slope).sqrt();
    for n in dodecahedron_normals() {
        // n . x - slope t <= n . p, normalised over the 4D row.
        let a = Vec4::new(n.x, n.y, n.z, -slope) / norm;
        out.push_unit(a, n.dot(p) / norm);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    /// The vertices of `{y : n_k . y <= rho}` by brute force over triples of faces,
    /// independent of the closed form for rho.
    fn dodecahedron_vertices(rho: f64) -> Vec<Vec3> {
        let normals = dodecahedron_normals();
        let mut verts = Vec::new();
        for i in 0..12 {
            for j in i + 1..12 {
                for k in j + 1..12 {
                    let m = Matrix3::from_rows(&[
                        normals[i].transpose(),
                        normals[j].transpose(),
                        normals[k].transpose(),
                    ]);
                    let Some(inv) = m.try_inverse() else { continue };
                    let v = inv * Vec3::new(rho, rho, rho);
                    if normals.iter().all(|n| n.dot(&v) <= rho + 1e-9) {
                        verts.push(v);
                    }
                }
            }
        }
        verts
    }

    #[test]
    fn dodecahedron_is_inscribed_in_the_unit_ball() {
        let verts = dodecahedron_vertices(DODECAHEDRON_INRADIUS_RATIO);
        assert!(verts.len() >= 20, "found {} vertices", verts.len());
        let max = verts.iter().map(|v| v.norm()).fold(0.0, f64::max);
        assert!((max - 1.0).abs() < 1e-9, "circumradius {max}");
    }

    #[test]
    fn admitted_points_are_reachable_and_the_apex_is_tight() {
        let p = Vec3::new(1.0, -2.0, 3.0);
        let q_max = 2.0;
        let cone = reachability_constraints(&p, q_max);
        assert!(cone.contains(&Vec4::new(p.x, p.y, p.z, 0.0), 1e-12));
        // Any point admitted lies within q_max t (sampled on a grid around p).
        for t in [0.5, 1.0, 3.0] {
            for i in -10..=10 {
                for j in -10..=10 {
                    for k in -10..=10 {
                        let x = p + Vec3::new(i as f64, j as f64, k as f64) * 0.1 * q_max * t;
                        let pt = Vec4::new(x.x, x.y, x.z, t);
                        if cone.contains(&pt, 0.0) {
                            assert!((x - p).norm() <= q_max * t * (1.0 + 1e-9));
                        }
                    }
                }
            }
            // The inner approximation covers the ball of radius rho q_max t.
            for n in dodecahedron_normals() {
                let x = p + n * DODECAHEDRON_INRADIUS_RATIO * q_max * t * 0.999;
                assert!(cone.contains(&Vec4::new(x.x, x.y, x.z, t), 0.0));
            }
        }
        // Nothing is reachable before t = 0.
        assert!(!cone.contains(&Vec4::new(p.x, p.y, p.z, -0.1), 0.0));
    }
}
