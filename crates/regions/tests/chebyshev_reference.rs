//! The Chebyshev LP (the emptiness test in front of every MVIE, and so of every
//! intersection size of the split check) against an independent computation (vertex
//! enumeration), on polytopes with the near-degenerate faces that regions in flight have:
//! normals a hair off an axis, offsets of a few metres.

use geom::{HPolytope, Vec4};
use nalgebra::{Matrix5, Vector5};
use proptest::prelude::*;
use regions::intersection::{region_size, relative_intersection_size};
use regions::mvie::{MvieWorkspace, chebyshev_centre};

/// `max r  s.t.  a_i . x + r |a_i| <= b_i` by enumerating the vertices of the LP in
/// `(x, r)`: every choice of five faces whose system is regular gives a candidate, the
/// feasible candidate of largest `r` is the optimum (the feasible set is pointed, so
/// an optimal vertex exists). Exponential, exact, and shares no code with the simplex.
fn reference_radius(rows: &[[f64; 5]]) -> f64 {
    let unit: Vec<([f64; 5], f64)> = rows
        .iter()
        .map(|r| {
            let n = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]).sqrt();
            ([r[0], r[1], r[2], r[3], n], r[4])
        })
        .collect();
    let scale = rows.iter().fold(1.0f64, |s, r| s.max(r[4].abs()));
    let m = unit.len();
    let mut best = f64::NEG_INFINITY;
    let mut pick = [0usize; 5];
    fn next(pick: &mut [usize; 5], m: usize) -> bool {
        for i in (0..5).rev() {
            if pick[i] < m - 5 + i {
                pick[i] += 1;
                for j in i + 1..5 {
                    pick[j] = pick[j - 1] + 1;
                }
                return true;
            }
        }
        false
    }
    for (i, p) in pick.iter_mut().enumerate() {
        *p = i;
    }
    loop {
        let a = Matrix5::from_fn(|r, c| unit[pick[r]].0[c]);
        let b = Vector5::from_fn(|r, _| unit[pick[r]].1);
        if let Some(z) = a.lu().solve(&b)
            && z.iter().all(|v| v.is_finite())
            && unit.iter().all(|(a, b)| {
                a.iter().zip(z.iter()).map(|(x, y)| x * y).sum::<f64>() <= b + 1e-9 * scale
            })
        {
            best = best.max(z[4]);
        }
        if !next(&mut pick, m) {
            return best;
        }
    }
}

fn polytope(rows: &[[f64; 5]]) -> HPolytope<4> {
    let mut p = HPolytope::new();
    for r in rows {
        p.push_unit(Vec4::new(r[0], r[1], r[2], r[3]), r[4]);
    }
    p
}

/// The region an agent hovering at its reference grew at one iteration, as flooded: the
/// last row is the additional half-space (4-15), whose normal has a `z` component of
/// 4.6e-6. The simplex once pivoted on a cancelled 1.7e-11 here and called the region
/// empty (radius -0.02), which emptied every intersection with it and split a team
/// that had hovered for 54 s.
const HOVER_REGION: [[f64; 5]; 11] = [
    [
        -0.36915901512166194,
        0.8498641142458557,
        -0.3761018597022778,
        -4.752826926601908e-17,
        2.5144864550941284,
    ],
    [
        -0.9999865534849743,
        0.005185831586424154,
        -1.3741486347741664e-16,
        3.657797202263558e-16,
        -11.769370754136736,
    ],
    [1.0, 0.0, 0.0, 0.0, 15.75],
    [-1.0, 0.0, 0.0, 0.0, -8.750226447922937],
    [0.0, 1.0, 0.0, 0.0, 13.249958881302604],
    [0.0, -1.0, 0.0, 0.0, -1.2499588813026028],
    [0.0, 0.0, 1.0, 0.0, 9.9],
    [0.0, 0.0, -1.0, 0.0, -0.1],
    [0.0, 0.0, 0.0, 1.0, 3.0],
    [0.0, 0.0, 0.0, -1.0, 0.0],
    [
        0.7071941252369122,
        -0.7070194263311357,
        4.559654528547514e-06,
        0.0,
        5.305439078651567,
    ],
];

/// A teammate's region of the same iteration, as flooded (its own additional
/// half-space last).
const TEAMMATE_REGION: [[f64; 5]; 11] = [
    [
        -0.40742179924480737,
        0.8345105294539256,
        -0.3709442730797345,
        7.195626357005254e-16,
        1.8501500798075063,
    ],
    [
        -0.9999291733271239,
        0.011901610367284052,
        -1.0590344305827164e-16,
        -1.7282475298695994e-16,
        -11.72923352558482,
    ],
    [1.0, 0.0, 0.0, 0.0, 15.75],
    [-1.0, 0.0, 0.0, 0.0, -7.250529599493191],
    [0.0, 1.0, 0.0, 0.0, 13.25006646591018],
    [0.0, -1.0, 0.0, 0.0, -1.250066465910181],
    [0.0, 0.0, 1.0, 0.0, 9.9],
    [0.0, 0.0, -1.0, 0.0, -0.1],
    [0.0, 0.0, 0.0, 1.0, 3.0],
    [0.0, 0.0, 0.0, -1.0, 0.0],
    [
        -0.7068883362867949,
        -0.7073251563770231,
        5.637292712996963e-05,
        0.0,
        -14.494460979316283,
    ],
];

#[test]
fn a_near_vertical_face_does_not_empty_the_region() {
    let mut ws = MvieWorkspace::<4>::new();
    let region = polytope(&HOVER_REGION);
    let ball = chebyshev_centre(&region, &mut ws).unwrap();
    let reference = reference_radius(&HOVER_REGION);
    // The slab 0 <= t <= 3 binds: 1.5, and the enumeration agrees.
    assert!((reference - 1.5).abs() < 1e-7, "{reference}");
    assert!(
        (ball.radius - reference).abs() < 1e-7,
        "{ball:?} vs {reference}"
    );
    for (a, b) in region.faces() {
        assert!(a.dot(&ball.centre) + ball.radius * a.norm() <= b + 1e-9);
    }
    let size = region_size(&region, &mut ws).unwrap();
    assert!(size > 1.0, "{size}");
    // With a teammate's region the intersection is large, so the pair does not split.
    let mut scratch = HPolytope::new();
    let teammate = polytope(&TEAMMATE_REGION);
    let v = relative_intersection_size(&teammate, &region, &mut scratch, &mut ws).unwrap();
    assert!(v > 0.3, "{v}");
}

/// A box of half-widths `h` about `c` in position-time, plus faces whose normals are an
/// axis tilted by tiny amounts, cutting the box at a depth `depth` of its half-width.
fn near_degenerate(c: [f64; 4], h: [f64; 4], cuts: &[(usize, [f64; 4], f64)]) -> Vec<[f64; 5]> {
    let mut rows = Vec::new();
    for i in 0..4 {
        let mut a = [0.0; 4];
        a[i] = 1.0;
        rows.push([a[0], a[1], a[2], a[3], c[i] + h[i]]);
        a[i] = -1.0;
        rows.push([a[0], a[1], a[2], a[3], -(c[i] - h[i])]);
    }
    for &(axis, tilt, depth) in cuts {
        let mut a = tilt;
        let sign = if axis % 2 == 0 { 1.0 } else { -1.0 };
        a[axis / 2] = sign;
        let n = (a.iter().map(|v| v * v).sum::<f64>()).sqrt();
        let a = a.map(|v| v / n);
        // The face through the point at `depth` of the half-width along the axis.
        let mut p = c;
        p[axis / 2] += sign * h[axis / 2] * depth;
        let b = a.iter().zip(&p).map(|(x, y)| x * y).sum::<f64>();
        rows.push([a[0], a[1], a[2], a[3], b]);
    }
    rows
}

fn tiny() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        (-9.0f64..-3.0).prop_map(|e| 10f64.powf(e)),
        (-9.0f64..-3.0).prop_map(|e| -(10f64.powf(e))),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 4096,
        rng_seed: prop::test_runner::RngSeed::Fixed(0x5eed_c4eb),
        ..ProptestConfig::default()
    })]

    /// The ball lies inside every face (checked here, apart from the LP's own
    /// certificate) and its radius is within 1 % of the enumeration's optimum: never an
    /// outside ball, and never "empty" for a region that is not. Faces tilted by 1e-8
    /// against each other can leave the simplex short of the optimum (in 10^5 random
    /// cases at worst by 0.7 %, 4e-4 m); that only shrinks the interior start of the
    /// MVIE, which any inscribed ball serves. The seed is fixed, so CI sees the same
    /// cases every run.
    #[test]
    fn the_radius_matches_the_vertex_enumeration(
        c in prop::array::uniform4(-15.0f64..15.0),
        h in prop::array::uniform4(0.3f64..6.0),
        cuts in prop::collection::vec(
            (0usize..8, prop::array::uniform4(tiny()), -0.9f64..1.0),
            0..6,
        ),
    ) {
        let rows = near_degenerate(c, h, &cuts);
        let reference = reference_radius(&rows);
        let mut ws = MvieWorkspace::<4>::new();
        match chebyshev_centre(&polytope(&rows), &mut ws) {
            Ok(ball) => {
                let scale = rows.iter().fold(1.0f64, |s, r| s.max(r[4].abs()));
                for r in &rows {
                    let n = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]).sqrt();
                    let reach = (0..4).map(|k| r[k] * ball.centre[k]).sum::<f64>() + ball.radius * n;
                    prop_assert!(reach <= r[4] + 2e-7 * scale, "{ball:?} crosses {r:?}");
                }
                // Empty sets are told by the sign, which the crossing check above
                // already settles; a non-empty set's radius is near its optimum.
                if reference > 0.0 {
                    prop_assert!(
                        ball.radius >= 0.99 * reference - 2e-7 * scale,
                        "radius {} vs {reference}", ball.radius
                    );
                }
            }
            Err(e) => prop_assert!(false, "{e} (reference radius {reference})"),
        }
    }
}
