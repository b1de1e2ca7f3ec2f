//! Region intersections and their size (thesis 4-3-1, Alg. 5) and the additional
//! half-space (4-15) that clips a region behind its agent for the split check.

use geom::{HPolytope, Vec3, Vec4};

use crate::mvie::{MvieError, MvieWorkspace, mvie};

/// The additional half-space `A_add` of (4-15): the points of position-time whose spatial
/// part lies ahead of `p` along `p~_int - p`, i.e. `(p~_int - p) . (x - p) >= 0`.
///
/// The printed (4-15) normalises `b` but not `a`; both are normalised here, which is the
/// half-space the text and Figure 4-7 describe. `None` when `p~_int` is within
/// `min_distance` of `p` (the robot's radius at the call): an agent at its goal has no
/// side ahead, and the direction of a few millimetres of hover error would cut its
/// region through itself at random, which once split a team hovering at its reference.
pub fn additional_halfspace(
    p: &Vec3,
    p_int_translated: &Vec3,
    min_distance: f64,
) -> Option<(Vec4, f64)> {
    let dir = p_int_translated - p;
    let len = dir.norm();
    if !len.is_finite() || len <= min_distance.max(1e-12) {
        return None;
    }
    let u = dir / len;
    Some((Vec4::new(-u.x, -u.y, -u.z, 0.0), -u.dot(p)))
}

/// The size `V_ij = det C` of the maximum-volume ellipsoid inscribed in `a ∩ b`
/// (Alg. 5, lines 6-7); 0 when the intersection is empty or has no interior.
///
/// `scratch` holds the intersection's description between calls so that building the
/// intersection graph allocates nothing once warm.
pub fn intersection_size(
    a: &HPolytope<4>,
    b: &HPolytope<4>,
    scratch: &mut HPolytope<4>,
    ws: &mut MvieWorkspace<4>,
) -> Result<f64, MvieError> {
    scratch.clear();
    scratch.extend_from(a);
    scratch.extend_from(b);
    region_size(scratch, ws)
}

/// The intersection size relative to the regions' own: `V_ij / sqrt(V_i V_j)`, in
/// `[0, 1]` (an ellipsoid in the intersection fits in both regions), 0 when the
/// intersection is empty. The split check of the protocol compares this against a
/// threshold instead of `V_ij = 0` (Alg. 5, line 9): regions grown by IRIS in the whole
/// view box keep a sliver of common space in front of agents that avoid on different
/// sides, which the relative size tells from the large overlap of agents that agree.
pub fn relative_intersection_size(
    a: &HPolytope<4>,
    b: &HPolytope<4>,
    scratch: &mut HPolytope<4>,
    ws: &mut MvieWorkspace<4>,
) -> Result<f64, MvieError> {
    RelativeSizes::new(a).with(b, scratch, ws)
}

/// [`relative_intersection_size`] of one region with several others (an agent's row of
/// the intersection graph, Alg. 5): the region's own size `V_i`, the same in every
/// entry, is computed once, when an entry first needs it, instead of once per entry.
#[derive(Debug, Clone)]
pub struct RelativeSizes<'a> {
    a: &'a HPolytope<4>,
    size_a: Option<Result<f64, MvieError>>,
}

impl<'a> RelativeSizes<'a> {
    pub fn new(a: &'a HPolytope<4>) -> Self {
        Self { a, size_a: None }
    }

    /// `V_ab / sqrt(V_a V_b)` as [`relative_intersection_size`] gives it, bit for bit
    /// (the MVIE without warm start depends on its polytope alone).
    pub fn with(
        &mut self,
        b: &HPolytope<4>,
        scratch: &mut HPolytope<4>,
        ws: &mut MvieWorkspace<4>,
    ) -> Result<f64, MvieError> {
        let v_ab = intersection_size(self.a, b, scratch, ws)?;
        if v_ab <= 0.0 {
            return Ok(0.0);
        }
        let a = self.a;
        let v_a = self
            .size_a
            .get_or_insert_with(|| region_size(a, ws))
            .clone()?;
        let v_b = region_size(b, ws)?;
        if v_a <= 0.0 || v_b <= 0.0 {
            return Ok(0.0);
        }
        Ok((v_ab / (v_a * v_b).sqrt()).min(1.0))
    }
}

/// `det C` of the MVIE of `poly`, 0 when it is empty or flat.
pub fn region_size(poly: &HPolytope<4>, ws: &mut MvieWorkspace<4>) -> Result<f64, MvieError> {
    match mvie(poly, ws, None) {
        Ok(m) => Ok(m.ellipsoid.det()),
        Err(MvieError::Empty { .. }) => Ok(0.0),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box4(lo: [f64; 4], hi: [f64; 4]) -> HPolytope<4> {
        HPolytope::from_box(Vec4::from(lo), Vec4::from(hi)).expect("box")
    }

    #[test]
    fn disjoint_regions_have_size_zero() {
        let mut ws = MvieWorkspace::default();
        let mut scratch = HPolytope::new();
        let a = box4([0.0; 4], [1.0; 4]);
        let b = box4([2.0, 0.0, 0.0, 0.0], [3.0, 1.0, 1.0, 1.0]);
        assert_eq!(
            intersection_size(&a, &b, &mut scratch, &mut ws).unwrap(),
            0.0
        );
        // Touching along a face has no interior either.
        let c = box4([1.0, 0.0, 0.0, 0.0], [2.0, 1.0, 1.0, 1.0]);
        assert_eq!(
            intersection_size(&a, &c, &mut scratch, &mut ws).unwrap(),
            0.0
        );
    }

    #[test]
    fn nested_regions_give_the_inner_regions_mvie() {
        let mut ws = MvieWorkspace::default();
        let mut scratch = HPolytope::new();
        let outer = box4([-5.0; 4], [5.0; 4]);
        let inner = box4([0.0, 0.5, 1.0, 0.0], [1.0, 2.5, 1.5, 3.0]);
        let nested = intersection_size(&outer, &inner, &mut scratch, &mut ws).unwrap();
        let alone = region_size(&inner, &mut ws).unwrap();
        // A box's MVIE has the half-widths as semi-axes: det C = 0.5 * 1 * 0.25 * 1.5.
        let analytic = 0.5 * 1.0 * 0.25 * 1.5;
        assert!(
            (alone - analytic).abs() < 1e-6 * analytic,
            "{alone} vs {analytic}"
        );
        assert!((nested - alone).abs() < 1e-6 * alone, "{nested} vs {alone}");
    }

    #[test]
    fn overlapping_boxes_give_the_overlaps_mvie() {
        let mut ws = MvieWorkspace::default();
        let mut scratch = HPolytope::new();
        let a = box4([0.0; 4], [2.0; 4]);
        let b = box4([1.0, 1.5, -1.0, 0.0], [4.0, 4.0, 4.0, 4.0]);
        // The overlap is [1,2] x [1.5,2] x [0,2] x [0,2].
        let analytic = 0.5 * 0.25 * 1.0 * 1.0;
        let got = intersection_size(&a, &b, &mut scratch, &mut ws).unwrap();
        assert!(
            (got - analytic).abs() < 1e-6 * analytic,
            "{got} vs {analytic}"
        );
    }

    #[test]
    fn relative_size_is_one_for_identical_regions_and_the_overlap_share_otherwise() {
        let mut ws = MvieWorkspace::default();
        let mut scratch = HPolytope::new();
        let a = box4([0.0; 4], [2.0; 4]);
        let same = relative_intersection_size(&a, &a, &mut scratch, &mut ws).unwrap();
        assert!((same - 1.0).abs() < 1e-6, "{same}");
        // Half of the box along x: det C halves, so V_ab / sqrt(V_a V_b) = 0.5 / sqrt(0.5).
        let half = box4([0.0; 4], [1.0, 2.0, 2.0, 2.0]);
        let r = relative_intersection_size(&a, &half, &mut scratch, &mut ws).unwrap();
        assert!((r - 0.5f64.sqrt()).abs() < 1e-6, "{r}");
        let far = box4([5.0; 4], [6.0; 4]);
        assert_eq!(
            relative_intersection_size(&a, &far, &mut scratch, &mut ws).unwrap(),
            0.0
        );
    }

    #[test]
    fn one_regions_sizes_with_several_others_match_the_pairwise_ones_bit_for_bit() {
        let mut ws = MvieWorkspace::default();
        let mut scratch = HPolytope::new();
        let a = box4([0.0; 4], [2.0, 2.0, 1.5, 3.0]);
        let others = [
            box4([1.0, 0.5, -1.0, 0.0], [4.0, 4.0, 4.0, 4.0]),
            box4([5.0; 4], [6.0; 4]),
            box4([-1.0, -1.0, 0.25, 0.5], [1.5, 3.0, 1.0, 2.0]),
            a.clone(),
        ];
        let mut sizes = RelativeSizes::new(&a);
        for b in &others {
            let pairwise = relative_intersection_size(&a, b, &mut scratch, &mut ws).unwrap();
            let shared = sizes.with(b, &mut scratch, &mut ws).unwrap();
            assert_eq!(shared.to_bits(), pairwise.to_bits());
        }
        assert!(matches!(sizes.size_a, Some(Ok(v)) if v > 0.0));
    }

    #[test]
    fn additional_halfspace_keeps_the_side_ahead() {
        let p = Vec3::new(1.0, 2.0, 3.0);
        let ahead = Vec3::new(4.0, 2.0, 3.0);
        let (a, b) = additional_halfspace(&p, &ahead, 0.25).unwrap();
        let at = |x: Vec3, t: f64| a.dot(&Vec4::new(x.x, x.y, x.z, t)) <= b + 1e-12;
        assert!(at(p, 0.0), "the agent itself is on the boundary");
        assert!(at(Vec3::new(2.0, -5.0, 9.0), 2.0));
        assert!(!at(Vec3::new(0.5, 2.0, 3.0), 1.0));
        assert!((a.norm() - 1.0).abs() < 1e-12 && a.w == 0.0);
        assert!(additional_halfspace(&p, &p, 0.0).is_none());
        // Within the robot's radius of its goal there is no side ahead.
        let hover = p + Vec3::new(0.003, -0.002, 0.0);
        assert!(additional_halfspace(&p, &hover, 0.25).is_none());
        assert!(additional_halfspace(&p, &hover, 0.0).is_some());
    }
}
