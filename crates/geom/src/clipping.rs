use nalgebra::SVector;

use crate::HPolytope;

/// Distance by which [`clip_segment`] loosens every face, so that a segment grazing a
/// face, an edge or a vertex counts as touching despite rounding: 1 nm for metres.
pub const CLIP_TOL: f64 = 1e-9;

/// Below this `|a . d| / |d|` (the cosine between face normal and segment) a face is
/// treated as parallel to the segment.
const PARALLEL_COS: f64 = 1e-12;

/// The analytic (Cyrus-Beck) line clipping of thesis 4-2-1: the parameters
/// `0 <= t_in <= t_out <= 1` of the part of the segment `p0 + t (p1 - p0)` inside `poly`,
/// or `None` if the segment misses it. Faces are loosened by [`CLIP_TOL`]; see
/// [`clip_segment_with_tol`].
pub fn clip_segment<const D: usize>(
    poly: &HPolytope<D>,
    p0: &SVector<f64, D>,
    p1: &SVector<f64, D>,
) -> Option<(f64, f64)> {
    clip_segment_with_tol(poly, p0, p1, CLIP_TOL)
}

/// [`clip_segment`] against `poly` with every face moved outward by the distance `tol`.
///
/// A face parallel to the segment (including every face when `p0 == p1`) either keeps
/// the whole segment or rejects it, by the side `p0` is on. A segment tangent to the
/// polytope gives `t_in == t_out` (or a short interval of length about `tol / |d|`).
/// An empty description (the whole space) gives `(0, 1)`. A non-finite endpoint gives
/// `Some((0, 1))`: a corrupted path is reported as colliding from its start, never free.
pub fn clip_segment_with_tol<const D: usize>(
    poly: &HPolytope<D>,
    p0: &SVector<f64, D>,
    p1: &SVector<f64, D>,
    tol: f64,
) -> Option<(f64, f64)> {
    if !p0.iter().chain(p1.iter()).all(|v| v.is_finite()) {
        return Some((0.0, 1.0));
    }
    let d = p1 - p0;
    let length = d.norm();
    let (mut t_in, mut t_out) = (0.0f64, 1.0f64);
    for (a, b) in poly.faces() {
        // Signed slack of p0 and rate of approach: inside this face while slack >= rate t.
        let slack = b + tol - a.dot(p0);
        let rate = a.dot(&d);
        if rate.abs() <= PARALLEL_COS * length {
            if slack < 0.0 {
                return None;
            }
            continue;
        }
        let t = slack / rate;
        if rate > 0.0 {
            t_out = t_out.min(t); // leaving through this face
        } else {
            t_in = t_in.max(t); // entering through this face
        }
        if t_in > t_out {
            return None;
        }
    }
    Some((t_in, t_out))
}

/// `d_col` of thesis 4-2-1: the Euclidean distance from `p0` to the first point of the
/// segment `p0 -> p1` inside `poly`, 0 if `p0` is inside, `None` if the segment misses.
pub fn entry_distance<const D: usize>(
    poly: &HPolytope<D>,
    p0: &SVector<f64, D>,
    p1: &SVector<f64, D>,
) -> Option<f64> {
    let (t_in, _) = clip_segment(poly, p0, p1)?;
    if t_in == 0.0 {
        return Some(0.0); // also covers the non-finite case, where |p1 - p0| is NaN
    }
    Some(t_in * (p1 - p0).norm())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;
    use proptest::prelude::*;

    fn unit_box() -> HPolytope<3> {
        HPolytope::from_box(Vec3::zeros(), Vec3::repeat(1.0)).unwrap()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-8
    }

    #[test]
    fn segment_through_a_box_enters_and_leaves_at_the_faces() {
        let (p0, p1) = (Vec3::new(-1.0, 0.5, 0.5), Vec3::new(3.0, 0.5, 0.5));
        let (t_in, t_out) = clip_segment(&unit_box(), &p0, &p1).unwrap();
        assert!(close(t_in, 0.25) && close(t_out, 0.5), "{t_in} {t_out}");
        assert!(close(entry_distance(&unit_box(), &p0, &p1).unwrap(), 1.0));
        // Diagonal through a corner region: enters at x = 0 (t = 1/4) through y = 0.
        let (p0, p1) = (Vec3::new(-0.5, -0.5, 0.5), Vec3::new(1.5, 1.5, 0.5));
        let (t_in, t_out) = clip_segment(&unit_box(), &p0, &p1).unwrap();
        assert!(close(t_in, 0.25) && close(t_out, 0.75));
        assert!(close(
            entry_distance(&unit_box(), &p0, &p1).unwrap(),
            0.5 * 2f64.sqrt()
        ));
    }

    #[test]
    fn start_inside_gives_zero_distance_and_stop_short_gives_none() {
        let (p0, p1) = (Vec3::new(0.5, 0.5, 0.5), Vec3::new(5.0, 0.5, 0.5));
        assert_eq!(entry_distance(&unit_box(), &p0, &p1), Some(0.0));
        let (t_in, t_out) = clip_segment(&unit_box(), &p0, &p1).unwrap();
        assert!(t_in == 0.0 && close(t_out, 0.5 / 4.5));
        let (p0, p1) = (Vec3::new(-3.0, 0.5, 0.5), Vec3::new(-0.5, 0.5, 0.5));
        assert_eq!(clip_segment(&unit_box(), &p0, &p1), None);
        let (p0, p1) = (Vec3::new(3.0, 0.5, 0.5), Vec3::new(5.0, 0.5, 0.5));
        assert_eq!(clip_segment(&unit_box(), &p0, &p1), None);
    }

    #[test]
    fn parallel_segments_are_kept_or_rejected_by_side() {
        // In the plane of a face, along it: touching (kept); just outside: rejected.
        let (p0, p1) = (Vec3::new(-1.0, 1.0, 0.5), Vec3::new(2.0, 1.0, 0.5));
        let (t_in, t_out) = clip_segment(&unit_box(), &p0, &p1).unwrap();
        assert!(close(t_in, 1.0 / 3.0) && close(t_out, 2.0 / 3.0));
        let (p0, p1) = (Vec3::new(-1.0, 1.001, 0.5), Vec3::new(2.0, 1.001, 0.5));
        assert_eq!(clip_segment(&unit_box(), &p0, &p1), None);
    }

    #[test]
    fn tangent_and_degenerate_segments() {
        // Touches the box only at the corner (1, 1, 1).
        let (p0, p1) = (Vec3::new(2.0, 0.0, 1.0), Vec3::new(0.0, 2.0, 1.0));
        let (t_in, t_out) = clip_segment(&unit_box(), &p0, &p1).unwrap();
        assert!(close(t_in, 0.5) && close(t_out, 0.5));
        // Misses the corner by a millimetre.
        let (p0, p1) = (Vec3::new(2.001, 0.0, 1.0), Vec3::new(0.0, 2.001, 1.0));
        assert_eq!(clip_segment(&unit_box(), &p0, &p1), None);
        // A point: inside or not.
        let p = Vec3::new(0.2, 0.3, 0.4);
        assert_eq!(clip_segment(&unit_box(), &p, &p), Some((0.0, 1.0)));
        assert_eq!(entry_distance(&unit_box(), &p, &p), Some(0.0));
        let q = Vec3::new(1.2, 0.3, 0.4);
        assert_eq!(clip_segment(&unit_box(), &q, &q), None);
    }

    #[test]
    fn whole_space_and_non_finite_input() {
        let whole = HPolytope::<3>::new();
        assert_eq!(
            clip_segment(&whole, &Vec3::zeros(), &Vec3::x()),
            Some((0.0, 1.0))
        );
        let bad = Vec3::new(f64::NAN, 0.0, 0.0);
        assert_eq!(
            clip_segment(&unit_box(), &Vec3::zeros(), &bad),
            Some((0.0, 1.0))
        );
        assert_eq!(entry_distance(&unit_box(), &bad, &Vec3::zeros()), Some(0.0));
    }

    #[test]
    fn works_in_position_time_space() {
        let lo = nalgebra::Vector4::new(0.0, 0.0, 0.0, 1.0);
        let hi = nalgebra::Vector4::new(1.0, 1.0, 1.0, 2.0);
        let slab = HPolytope::from_box(lo, hi).unwrap();
        let p0 = nalgebra::Vector4::new(0.5, 0.5, 0.5, 0.0);
        let p1 = nalgebra::Vector4::new(0.5, 0.5, 0.5, 4.0);
        let (t_in, t_out) = clip_segment(&slab, &p0, &p1).unwrap();
        assert!(close(t_in, 0.25) && close(t_out, 0.5));
    }

    fn point3(range: f64) -> impl Strategy<Value = Vec3> {
        (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    proptest! {
        /// Against brute-force sampling of the segment: every sample inside lies in
        /// `[t_in, t_out]`, and the clipped end points are on the boundary (inside within
        /// tolerance, and outside just beyond unless at the segment's ends).
        #[test]
        fn clipping_agrees_with_sampling_along_the_segment(
            rows in prop::collection::vec((point3(1.0), 0.2..1.5f64), 4..12),
            p0 in point3(3.0),
            p1 in point3(3.0),
        ) {
            let poly = HPolytope::from_rows(rows.iter().filter(|(a, _)| a.norm() > 1e-3).copied()).unwrap();
            let samples = 2000;
            let inside: Vec<f64> = (0..=samples)
                .map(|k| k as f64 / samples as f64)
                .filter(|t| poly.contains(&(p0 + (p1 - p0) * *t), 0.0))
                .collect();
            match clip_segment(&poly, &p0, &p1) {
                None => prop_assert!(inside.is_empty(), "missed samples {:?}", inside.first()),
                Some((t_in, t_out)) => {
                    prop_assert!((0.0..=1.0).contains(&t_in) && t_in <= t_out && t_out <= 1.0);
                    for t in &inside {
                        prop_assert!(t_in - 1e-9 <= *t && *t <= t_out + 1e-9);
                    }
                    let len = (p1 - p0).norm().max(1e-12);
                    for t in [t_in, t_out] {
                        prop_assert!(poly.contains(&(p0 + (p1 - p0) * t), 2.0 * CLIP_TOL));
                    }
                    // Stepping a little outside the interval leaves the polytope.
                    let step = 1e-6 / len;
                    if t_in > step {
                        prop_assert!(!poly.contains(&(p0 + (p1 - p0) * (t_in - step)), 0.0));
                    }
                    if t_out < 1.0 - step {
                        prop_assert!(!poly.contains(&(p0 + (p1 - p0) * (t_out + step)), 0.0));
                    }
                    let dist = entry_distance(&poly, &p0, &p1).unwrap();
                    prop_assert!((dist - t_in * (p1 - p0).norm()).abs() < 1e-12);
                }
            }
        }
    }
}
