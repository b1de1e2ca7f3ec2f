//! The velocity program against an independent exact reference: enumeration of the
//! active sets of the KKT conditions (at most three independent planes, with or without
//! the speed sphere), and bisection on the violation level for the fallback.

use nalgebra::{Matrix2, Matrix3};
use planner::{LpStatus, Plane, Vec3, VelocityLp};
use proptest::prelude::*;

/// `(normal, offset)`: the half-space `normal . v >= offset`.
type Row = (Vec3, f64);

const FEAS_TOL: f64 = 1e-9;

/// Projection of `q` onto `{v : n_s . v = c_s for s in subset}`, `None` if the normals
/// are (nearly) dependent.
fn project_affine(rows: &[Row], subset: &[usize], q: &Vec3) -> Option<Vec3> {
    match subset.len() {
        0 => Some(*q),
        1 => {
            let (n, c) = rows[subset[0]];
            Some(q - n * ((n.dot(q) - c) / n.norm_squared()))
        }
        2 => {
            let (n1, c1) = rows[subset[0]];
            let (n2, c2) = rows[subset[1]];
            let gram = Matrix2::new(n1.dot(&n1), n1.dot(&n2), n2.dot(&n1), n2.dot(&n2));
            if gram.determinant().abs() < 1e-10 {
                return None;
            }
            let inv = gram.try_inverse()?;
            let res = nalgebra::Vector2::new(n1.dot(q) - c1, n2.dot(q) - c2);
            let lambda = inv * res;
            Some(q - n1 * lambda.x - n2 * lambda.y)
        }
        3 => {
            let (n1, c1) = rows[subset[0]];
            let (n2, c2) = rows[subset[1]];
            let (n3, c3) = rows[subset[2]];
            let m = Matrix3::from_rows(&[n1.transpose(), n2.transpose(), n3.transpose()]);
            if m.determinant().abs() < 1e-5 {
                return None;
            }
            Some(m.try_inverse()? * Vec3::new(c1, c2, c3))
        }
        _ => None,
    }
}

fn feasible(rows: &[Row], radius: f64, v: &Vec3) -> bool {
    v.norm() <= radius * (1.0 + FEAS_TOL) + FEAS_TOL
        && rows.iter().all(|(n, c)| n.dot(v) >= c - FEAS_TOL)
}

fn subsets(n: usize) -> Vec<Vec<usize>> {
    let mut out = vec![vec![]];
    for a in 0..n {
        out.push(vec![a]);
        for b in a + 1..n {
            out.push(vec![a, b]);
            for c in b + 1..n {
                out.push(vec![a, b, c]);
            }
        }
    }
    out
}

/// The point of `{rows} ∩ B(radius)` closest to `q`, exactly (KKT active sets).
fn closest_feasible(rows: &[Row], radius: f64, q: &Vec3) -> Option<Vec3> {
    let mut best: Option<Vec3> = None;
    let mut consider = |v: Vec3| {
        if feasible(rows, radius, &v) && best.is_none_or(|b| (v - q).norm() < (b - q).norm()) {
            best = Some(v);
        }
    };
    for subset in subsets(rows.len()) {
        let Some(on_affine) = project_affine(rows, &subset, q) else {
            continue;
        };
        if on_affine.norm() <= radius {
            consider(on_affine);
            continue;
        }
        // The ball is active too: the closest point of sphere ∩ affine set.
        let Some(centre) = project_affine(rows, &subset, &Vec3::zeros()) else {
            continue;
        };
        let rho_sq = radius * radius - centre.norm_squared();
        if rho_sq < 0.0 {
            continue;
        }
        let dir = on_affine - centre;
        consider(centre + dir * (rho_sq.sqrt() / dir.norm()));
    }
    best
}

fn rows_of(planes: &[Plane], num_hard: usize, t: f64) -> Vec<Row> {
    planes
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let relax = if i < num_hard { 0.0 } else { t };
            (p.normal, p.normal.dot(&p.point) - relax)
        })
        .collect()
}

/// The least `t` such that some `v` in the ball violates the planes from `num_hard` on
/// by at most `t` and the first `num_hard` not at all (`None` if the hard ones alone are
/// infeasible).
fn min_max_violation(planes: &[Plane], num_hard: usize, radius: f64) -> Option<f64> {
    let ok =
        |t: f64| closest_feasible(&rows_of(planes, num_hard, t), radius, &Vec3::zeros()).is_some();
    let mut hi = planes
        .iter()
        .map(|p| p.violation(&Vec3::zeros()).abs())
        .fold(0.0, f64::max)
        + radius
        + 1.0;
    if !ok(hi) {
        return None;
    }
    let mut lo = -hi;
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if ok(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

fn unit() -> impl Strategy<Value = Vec3> {
    (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64)
        .prop_filter("non-degenerate", |(x, y, z)| x * x + y * y + z * z > 0.01)
        .prop_map(|(x, y, z)| Vec3::new(x, y, z).normalize())
}

fn point(range: f64) -> impl Strategy<Value = Vec3> {
    (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

fn planes(max: usize) -> impl Strategy<Value = Vec<Plane>> {
    prop::collection::vec(
        (point(2.5), unit()).prop_map(|(point, normal)| Plane { point, normal }),
        1..=max,
    )
}

fn max_violation(planes: &[Plane], v: &Vec3) -> f64 {
    planes
        .iter()
        .map(|p| p.violation(v))
        .fold(f64::NEG_INFINITY, f64::max)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Feasible: all planes hold and the velocity is the closest to the preferred one;
    /// infeasible: the largest violation is minimal. Either way inside the ball.
    #[test]
    fn solves_or_minimises_the_largest_violation(
        planes in planes(8),
        radius in 0.5..3.0f64,
        preferred in point(4.0),
    ) {
        let mut lp = VelocityLp::new();
        let sol = lp.solve(&planes, 0, radius, &preferred);
        let v = sol.velocity;
        prop_assert!(v.norm() <= radius * (1.0 + 1e-12), "speed {} > {}", v.norm(), radius);
        let reference = closest_feasible(&rows_of(&planes, 0, 0.0), radius, &preferred);
        match sol.status {
            LpStatus::Feasible => {
                prop_assert!(max_violation(&planes, &v) <= 1e-7);
                if let Some(r) = reference {
                    prop_assert!(
                        (v - preferred).norm() <= (r - preferred).norm() + 1e-6,
                        "lp {:?} reference {:?}", v, r
                    );
                }
            }
            LpStatus::HardRelaxed { .. } | LpStatus::SoftRelaxed { .. } => {
                let t = min_max_violation(&planes, 0, radius).expect("no hard planes");
                prop_assert!(t >= -1e-7, "reported infeasible but reference level {}", t);
                let got = max_violation(&planes, &v);
                prop_assert!(got <= t + 1e-6, "max violation {} > optimum {}", got, t);
            }
            LpStatus::InvalidInput => prop_assert!(false, "valid input refused"),
        }
        if reference.is_some() {
            // A feasible point with margin must be found.
            let t = min_max_violation(&planes, 0, radius).expect("no hard planes");
            if t < -1e-6 {
                prop_assert_eq!(sol.status, LpStatus::Feasible);
            }
        }
    }

    /// With hard planes that admit v = 0, relaxation keeps them satisfied and minimises
    /// the largest violation of the others.
    #[test]
    fn relaxation_keeps_hard_planes(
        hard in prop::collection::vec(
            (point(2.5), unit()).prop_map(|(p, n)| {
                // Shift the plane so that the origin is inside: n . (0 - point) >= 0.
                let point = if n.dot(&p) > 0.0 { p - n * (n.dot(&p) + 0.05) } else { p };
                Plane { point, normal: n }
            }),
            1..=3,
        ),
        soft in planes(7),
        radius in 0.5..3.0f64,
        preferred in point(4.0),
    ) {
        let num_hard = hard.len();
        let all: Vec<Plane> = hard.iter().chain(soft.iter()).copied().collect();
        let mut lp = VelocityLp::new();
        let sol = lp.solve(&all, num_hard, radius, &preferred);
        let v = sol.velocity;
        prop_assert!(v.norm() <= radius * (1.0 + 1e-12));
        prop_assert!(
            max_violation(&hard, &v) <= 1e-7,
            "hard plane violated by {}", max_violation(&hard, &v)
        );
        match sol.status {
            LpStatus::Feasible => prop_assert!(max_violation(&all, &v) <= 1e-7),
            LpStatus::SoftRelaxed { .. } => {
                let t = min_max_violation(&all, num_hard, radius).expect("hard planes admit 0");
                let got = max_violation(&soft, &v);
                prop_assert!(got <= t + 1e-6, "soft max violation {} > optimum {}", got, t);
            }
            other => prop_assert!(false, "unexpected status {:?}", other),
        }
    }
}

#[test]
fn unconstrained_program_returns_the_preferred_velocity_clamped() {
    let mut lp = VelocityLp::new();
    let sol = lp.solve(&[], 0, 2.0, &Vec3::new(1.0, 0.5, 0.0));
    assert_eq!(sol.status, LpStatus::Feasible);
    assert!((sol.velocity - Vec3::new(1.0, 0.5, 0.0)).norm() < 1e-15);
    let sol = lp.solve(&[], 0, 2.0, &Vec3::new(0.0, 0.0, 4.0));
    assert!((sol.velocity - Vec3::new(0.0, 0.0, 2.0)).norm() < 1e-15);
}

#[test]
fn opposite_planes_split_the_violation() {
    // v.x >= 1 and v.x <= -1: the least largest violation is 1 at v.x = 0.
    let planes = [
        Plane {
            point: Vec3::new(1.0, 0.0, 0.0),
            normal: Vec3::x(),
        },
        Plane {
            point: Vec3::new(-1.0, 0.0, 0.0),
            normal: -Vec3::x(),
        },
    ];
    let mut lp = VelocityLp::new();
    let sol = lp.solve(&planes, 0, 2.0, &Vec3::new(0.5, 0.0, 0.0));
    assert!(matches!(
        sol.status,
        LpStatus::SoftRelaxed { first_failed: 1 }
    ));
    assert!((max_violation(&planes, &sol.velocity) - 1.0).abs() < 1e-9);
}

#[test]
fn non_finite_input_gives_zero() {
    let mut lp = VelocityLp::new();
    let bad = [Plane {
        point: Vec3::new(f64::NAN, 0.0, 0.0),
        normal: Vec3::x(),
    }];
    let sol = lp.solve(&bad, 0, 2.0, &Vec3::x());
    assert_eq!(sol.status, LpStatus::InvalidInput);
    assert_eq!(sol.velocity, Vec3::zeros());
}

/// The random plane sets above hit both regimes often (a seeded sweep with the same
/// checks, counting them).
#[test]
fn seeded_sweep_covers_feasible_and_infeasible_sets() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut lp = VelocityLp::new();
    let (mut feasible_count, mut relaxed_count) = (0, 0);
    for _ in 0..2000 {
        let n = rng.random_range(1..=8);
        let mut rand_vec = |s: f64| {
            Vec3::new(
                rng.random_range(-s..s),
                rng.random_range(-s..s),
                rng.random_range(-s..s),
            )
        };
        let planes: Vec<Plane> = (0..n)
            .map(|_| Plane {
                point: rand_vec(2.5),
                normal: rand_vec(1.0).normalize(),
            })
            .collect();
        let preferred = rand_vec(4.0);
        let radius = 2.0;
        let sol = lp.solve(&planes, 0, radius, &preferred);
        let v = sol.velocity;
        assert!(v.norm() <= radius * (1.0 + 1e-12));
        match sol.status {
            LpStatus::Feasible => {
                feasible_count += 1;
                assert!(max_violation(&planes, &v) <= 1e-7);
                let r = closest_feasible(&rows_of(&planes, 0, 0.0), radius, &preferred)
                    .expect("feasible per the program, so per the reference");
                assert!((v - preferred).norm() <= (r - preferred).norm() + 1e-6);
            }
            LpStatus::SoftRelaxed { .. } => {
                relaxed_count += 1;
                let t = min_max_violation(&planes, 0, radius).expect("no hard planes");
                assert!(t >= -1e-7);
                assert!(max_violation(&planes, &v) <= t + 1e-6);
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert!(
        feasible_count > 200 && relaxed_count > 200,
        "{feasible_count} {relaxed_count}"
    );
}
