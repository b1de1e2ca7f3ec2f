//! The maximum-volume inscribed ellipsoid on polytopes whose answer is known in closed
//! form (boxes, rotated boxes, regular simplices and their affine images), its
//! invariances (translation, redundant faces, warm starts, workspace reuse), and the
//! typed errors of degenerate input.

use fixtures::polytopes::{bench_polytope, bench_polytope_4d};
use geom::{Ellipsoid, HPolytope};
use nalgebra::{SMatrix, SVector, Vector2, Vector3, Vector4};
use regions::mvie::{MvieError, MvieOptions, MvieWorkspace, chebyshev_centre, mvie, mvie_with};

/// A fixed orthogonal matrix: Gram-Schmidt on a well-conditioned integer matrix.
fn rotation<const D: usize>() -> SMatrix<f64, D, D> {
    let mut q = SMatrix::<f64, D, D>::from_fn(|i, j| ((3 * i + 5 * j + 1) % 7) as f64 - 3.0);
    q += SMatrix::<f64, D, D>::identity() * 7.0;
    for k in 0..D {
        let mut v = q.column(k).into_owned();
        for j in 0..k {
            let qj = q.column(j).into_owned();
            v -= qj * qj.dot(&v);
        }
        q.set_column(k, &v.normalize());
    }
    q
}

/// `{A y + t : y in P}` for `P = {y : a_i . y <= b_i}`, as an H-polytope.
fn affine_image<const D: usize>(
    p: &HPolytope<D>,
    a: &SMatrix<f64, D, D>,
    t: &SVector<f64, D>,
) -> HPolytope<D> {
    let a_inv_t = a.try_inverse().unwrap().transpose();
    HPolytope::from_rows(p.faces().map(|(n, b)| {
        let m = a_inv_t * n;
        (m, b + m.dot(t))
    }))
    .unwrap()
}

/// The regular simplex `{x : u_i . x <= rho}` with unit normals `u_i`, `u_i . u_j = -1/D`:
/// its maximum-volume inscribed ellipsoid is the inscribed ball of radius `rho`.
fn regular_simplex<const D: usize>(rho: f64) -> HPolytope<D> {
    // Centred standard basis of R^{D+1}, expressed in an orthonormal basis of 1-perp.
    let n = D + 1;
    let centred: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| f64::from(i == j) - 1.0 / n as f64).collect())
        .collect();
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for v in &centred {
        let mut w = v.clone();
        for e in &basis {
            let dot: f64 = w.iter().zip(e).map(|(x, y)| x * y).sum();
            w.iter_mut().zip(e).for_each(|(x, y)| *x -= dot * y);
        }
        let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-9 && basis.len() < D {
            basis.push(w.iter().map(|x| x / norm).collect());
        }
    }
    HPolytope::from_rows(centred.iter().map(|v| {
        let u = SVector::<f64, D>::from_fn(|k, _| basis[k].iter().zip(v).map(|(x, y)| x * y).sum());
        (u, rho * u.norm())
    }))
    .unwrap()
}

fn assert_close(x: f64, y: f64, tol: f64, what: &str) {
    assert!(
        (x - y).abs() <= tol,
        "{what}: {x} vs {y} (diff {:e})",
        (x - y).abs()
    );
}

fn assert_mat_close<const D: usize>(x: &SMatrix<f64, D, D>, y: &SMatrix<f64, D, D>, tol: f64) {
    assert!(
        (x - y).norm() <= tol,
        "matrices differ by {:e}:\n{x}\n{y}",
        (x - y).norm()
    );
}

/// The ellipsoid lies in the polytope: support values at most the offsets.
fn assert_inscribed<const D: usize>(p: &HPolytope<D>, e: &Ellipsoid<D>) {
    for (a, b) in p.faces() {
        assert!(
            e.support(a) <= b + 1e-9,
            "face violated by {:e}",
            e.support(a) - b
        );
    }
}

#[test]
fn box_3d_gives_the_axis_aligned_ellipsoid_of_half_widths() {
    let lo = Vector3::new(-1.0, 2.0, 0.5);
    let hi = Vector3::new(3.0, 2.5, 4.0);
    let p = HPolytope::from_box(lo, hi).unwrap();
    let mut ws = MvieWorkspace::new();
    let r = mvie(&p, &mut ws, None).unwrap();
    let half = (hi - lo) / 2.0;
    assert_mat_close(&r.ellipsoid.c, &SMatrix::from_diagonal(&half), 1e-6);
    assert!((r.ellipsoid.d - (lo + hi) / 2.0).norm() < 1e-6);
    assert_close(
        r.log_det,
        half.iter().map(|h| h.ln()).sum(),
        1e-8,
        "log det",
    );
    assert!(r.gap <= 1e-9);
    assert_inscribed(&p, &r.ellipsoid);
}

#[test]
fn box_4d_gives_the_axis_aligned_ellipsoid_of_half_widths() {
    // Position-time box: 10 m x 4 m x 3 m x 2 s, far from the origin.
    let lo = Vector4::new(100.0, -50.0, 0.0, 3.0);
    let hi = Vector4::new(110.0, -46.0, 3.0, 5.0);
    let p = HPolytope::from_box(lo, hi).unwrap();
    let r = mvie(&p, &mut MvieWorkspace::new(), None).unwrap();
    let half = (hi - lo) / 2.0;
    assert_mat_close(&r.ellipsoid.c, &SMatrix::from_diagonal(&half), 1e-6);
    assert!((r.ellipsoid.d - (lo + hi) / 2.0).norm() < 1e-6);
    assert_close(
        r.log_det,
        half.iter().map(|h| h.ln()).sum(),
        1e-8,
        "log det",
    );
    assert_close(
        r.ellipsoid.log_det().unwrap(),
        r.log_det,
        1e-10,
        "reported log det",
    );
}

#[test]
fn rotated_box_gives_the_rotated_ellipsoid() {
    let q = rotation::<4>();
    let half = Vector4::new(2.0, 0.5, 1.0, 3.0);
    let centre = Vector4::new(1.0, -2.0, 0.5, 4.0);
    let unit_box = HPolytope::from_box(-Vector4::repeat(1.0), Vector4::repeat(1.0)).unwrap();
    let a = q * SMatrix::from_diagonal(&half);
    let p = affine_image(&unit_box, &a, &centre);
    let r = mvie(&p, &mut MvieWorkspace::new(), None).unwrap();
    let expected_c = q * SMatrix::from_diagonal(&half) * q.transpose();
    assert_mat_close(&r.ellipsoid.c, &expected_c, 1e-6);
    assert!((r.ellipsoid.d - centre).norm() < 1e-6);
    assert_close(
        r.log_det,
        half.iter().map(|h| h.ln()).sum(),
        1e-8,
        "log det",
    );
}

#[test]
fn regular_simplex_gives_its_inscribed_ball() {
    for rho in [0.3, 1.0, 7.5] {
        let p3 = regular_simplex::<3>(rho);
        let r3 = mvie(&p3, &mut MvieWorkspace::new(), None).unwrap();
        assert_mat_close(
            &r3.ellipsoid.c,
            &(SMatrix::<f64, 3, 3>::identity() * rho),
            1e-6 * rho,
        );
        assert!(r3.ellipsoid.d.norm() < 1e-6 * rho);
        assert_close(r3.log_det, 3.0 * rho.ln(), 1e-8, "log det 3D");

        let p4 = regular_simplex::<4>(rho);
        let r4 = mvie(&p4, &mut MvieWorkspace::new(), None).unwrap();
        assert_mat_close(
            &r4.ellipsoid.c,
            &(SMatrix::<f64, 4, 4>::identity() * rho),
            1e-6 * rho,
        );
        assert_close(r4.log_det, 4.0 * rho.ln(), 1e-8, "log det 4D");
    }
}

#[test]
fn general_simplex_maps_affinely() {
    // MVIE(A P + t) = A MVIE(P) + t, so C C^T = rho^2 A A^T, d = t and
    // log det C = D log rho + log |det A|.
    let rho = 0.8;
    let a = SMatrix::<f64, 4, 4>::new(
        2.0, 0.3, -0.5, 0.0, //
        0.1, 1.0, 0.2, 0.4, //
        0.0, -0.7, 0.5, 0.1, //
        0.6, 0.0, 0.2, 3.0,
    );
    let t = Vector4::new(5.0, -1.0, 2.0, 0.5);
    let p = affine_image(&regular_simplex::<4>(rho), &a, &t);
    let r = mvie(&p, &mut MvieWorkspace::new(), None).unwrap();
    let c = r.ellipsoid.c;
    // Near the optimum log det is quadratic in C, so C is accurate to about the square
    // root of the gap while log det is accurate to the gap.
    assert_mat_close(&(c * c.transpose()), &(a * a.transpose() * rho * rho), 1e-4);
    assert!((r.ellipsoid.d - t).norm() < 1e-4);
    assert_close(
        r.log_det,
        4.0 * rho.ln() + a.determinant().abs().ln(),
        1e-8,
        "log det",
    );
    assert_inscribed(&p, &r.ellipsoid);
}

#[test]
fn translation_and_redundant_faces_leave_the_ellipsoid_unchanged() {
    let mut ws = MvieWorkspace::new();
    let p = bench_polytope_4d(20, 7);
    let base = mvie(&p, &mut ws, None).unwrap();

    let shift = Vector4::new(30.0, -12.0, 4.0, 100.0);
    let moved = affine_image(&p, &SMatrix::identity(), &shift);
    let r = mvie(&moved, &mut ws, None).unwrap();
    assert_close(r.log_det, base.log_det, 1e-8, "translated log det");
    assert!((r.ellipsoid.d - base.ellipsoid.d - shift).norm() < 1e-5);
    assert_mat_close(&r.ellipsoid.c, &base.ellipsoid.c, 1e-5);

    // Faces far outside, and a duplicate of an existing face.
    let mut nested = p.clone();
    for k in 0..4 {
        let mut e = Vector4::zeros();
        e[k] = 1.0;
        nested.push_unit(e, 1e3);
    }
    let (a0, b0) = (p.normals()[0], p.offsets()[0]);
    nested.push_unit(a0, b0);
    let r = mvie(&nested, &mut ws, None).unwrap();
    assert_close(r.log_det, base.log_det, 1e-8, "nested log det");
    assert_mat_close(&r.ellipsoid.c, &base.ellipsoid.c, 1e-5);
}

#[test]
fn shrinking_the_polytope_shrinks_the_ellipsoid() {
    // A polytope inside another has a smaller MVIE; the outer MVIE is not inscribed.
    let mut ws = MvieWorkspace::new();
    let outer =
        HPolytope::from_box(Vector3::new(0.0, 0.0, 0.0), Vector3::new(4.0, 2.0, 2.0)).unwrap();
    let mut inner = outer.clone();
    inner.try_push(Vector3::new(1.0, 1.0, 0.0), 3.0).unwrap();
    let ro = mvie(&outer, &mut ws, None).unwrap();
    let ri = mvie(&inner, &mut ws, None).unwrap();
    assert!(ri.log_det < ro.log_det - 1e-3);
    assert_inscribed(&inner, &ri.ellipsoid);
}

#[test]
fn warm_starts_give_the_same_optimum() {
    let mut ws = MvieWorkspace::new();
    for seed in 0..5 {
        let p = bench_polytope_4d(24, seed);
        let cold = mvie(&p, &mut ws, None).unwrap();
        // The optimum itself touches faces: it is shrunk and used.
        let touching = mvie(&p, &mut ws, Some(&cold.ellipsoid)).unwrap();
        assert_close(touching.log_det, cold.log_det, 1e-8, "warm from optimum");
        // A small ellipsoid strictly inside (an earlier region-growth iterate).
        let small = Ellipsoid {
            c: cold.ellipsoid.c * 0.3,
            d: cold.ellipsoid.d,
        };
        let inner = mvie(&p, &mut ws, Some(&small)).unwrap();
        assert_close(inner.log_det, cold.log_det, 1e-8, "warm from inside");
        // An unusable one (centre outside) is ignored.
        let outside = Ellipsoid::ball(Vector4::repeat(50.0), 1.0);
        let ignored = mvie(&p, &mut ws, Some(&outside)).unwrap();
        assert_close(ignored.log_det, cold.log_det, 1e-8, "warm start ignored");
    }
}

#[test]
fn workspace_reuse_across_sizes_matches_fresh_workspaces() {
    let mut ws = MvieWorkspace::new();
    for (n, seed) in [(64, 1), (8, 2), (33, 3), (12, 4)] {
        let p = bench_polytope_4d(n, seed);
        let reused = mvie(&p, &mut ws, None).unwrap();
        let fresh = mvie(&p, &mut MvieWorkspace::new(), None).unwrap();
        assert_eq!(reused, fresh);
    }
}

#[test]
fn results_are_certified_and_inscribed_on_benchmark_polytopes() {
    let mut ws3 = MvieWorkspace::new();
    let mut ws4 = MvieWorkspace::new();
    for seed in 0..40 {
        for n in [8, 16, 40, 64] {
            let p = bench_polytope_4d(n, seed);
            let r = mvie(&p, &mut ws4, None).unwrap();
            assert!(r.gap <= 1e-9 && r.gap >= 0.0, "gap {:e}", r.gap);
            assert_inscribed(&p, &r.ellipsoid);
            let p3 = bench_polytope::<3>(n, seed);
            let r3 = mvie(&p3, &mut ws3, None).unwrap();
            assert_inscribed(&p3, &r3.ellipsoid);
        }
    }
}

#[test]
fn tighter_tolerance_agrees_with_the_certified_gap() {
    let p = bench_polytope_4d(32, 11);
    let mut ws = MvieWorkspace::new();
    let loose = mvie_with(
        &p,
        &mut ws,
        None,
        &MvieOptions {
            gap_tol: 1e-5,
            ..Default::default()
        },
    )
    .unwrap();
    let tight = mvie(&p, &mut ws, None).unwrap();
    assert!(loose.gap <= 1e-5);
    assert!(tight.log_det >= loose.log_det - 1e-12);
    assert!(tight.log_det - loose.log_det <= loose.gap + 1e-12);
}

#[test]
fn bench_polytopes_are_deterministic_and_have_the_requested_faces() {
    assert_eq!(bench_polytope_4d(16, 3), bench_polytope_4d(16, 3));
    assert_ne!(bench_polytope_4d(16, 3), bench_polytope_4d(16, 4));
    assert_eq!(bench_polytope_4d(16, 3).len(), 16);
    assert_eq!(bench_polytope_4d(64, 3).len(), 64);
    assert_eq!(bench_polytope_4d(3, 3).len(), 8);
}

#[test]
fn low_dimensions_work() {
    let p2 = HPolytope::from_box(Vector2::new(0.0, 0.0), Vector2::new(2.0, 6.0)).unwrap();
    let r2 = mvie(&p2, &mut MvieWorkspace::new(), None).unwrap();
    assert_close(r2.log_det, 3.0_f64.ln(), 1e-8, "2D box");
    let p1 = HPolytope::from_rows([
        (SVector::<f64, 1>::new(1.0), 5.0),
        (SVector::<f64, 1>::new(-1.0), -1.0),
    ])
    .unwrap();
    let r1 = mvie(&p1, &mut MvieWorkspace::new(), None).unwrap();
    assert_close(r1.log_det, 2.0_f64.ln(), 1e-8, "interval");
    assert_close(r1.ellipsoid.d[0], 3.0, 1e-6, "interval centre");
}

#[test]
fn unsupported_dimension_is_a_typed_error() {
    let p = HPolytope::from_box(SVector::<f64, 5>::repeat(-1.0), SVector::repeat(1.0)).unwrap();
    assert_eq!(
        mvie(&p, &mut MvieWorkspace::new(), None),
        Err(MvieError::UnsupportedDimension(5))
    );
}

#[test]
fn unbounded_inputs_are_reported() {
    let mut ws = MvieWorkspace::<4>::new();
    assert_eq!(
        mvie(&HPolytope::new(), &mut ws, None),
        Err(MvieError::Unbounded)
    );
    let e0 = Vector4::new(1.0, 0.0, 0.0, 0.0);
    let half_space = HPolytope::from_rows([(e0, 1.0)]).unwrap();
    assert_eq!(mvie(&half_space, &mut ws, None), Err(MvieError::Unbounded));
    let slab = HPolytope::from_rows([(e0, 1.0), (-e0, 1.0)]).unwrap();
    assert_eq!(mvie(&slab, &mut ws, None), Err(MvieError::Unbounded));
    // A box missing one face, and a box in three of the four coordinates (a cylinder).
    let full = HPolytope::from_box(Vector4::repeat(-1.0), Vector4::repeat(1.0)).unwrap();
    let open_box = HPolytope::from_rows(full.faces().skip(1).map(|(a, b)| (*a, b))).unwrap();
    assert_eq!(mvie(&open_box, &mut ws, None), Err(MvieError::Unbounded));
    let cylinder = HPolytope::from_rows(full.faces().take(6).map(|(a, b)| (*a, b))).unwrap();
    assert_eq!(mvie(&cylinder, &mut ws, None), Err(MvieError::Unbounded));
    // A cone: bounded on one side only, with normals spanning R^4.
    let cone = HPolytope::from_rows((0..4).map(|k| {
        let mut a = Vector4::repeat(0.2);
        a[k] = -1.0;
        (a, 0.0)
    }))
    .unwrap();
    assert_eq!(mvie(&cone, &mut ws, None), Err(MvieError::Unbounded));
    // Also with a warm start, which skips the Chebyshev LP.
    let warm = Ellipsoid::ball(Vector4::zeros(), 0.5);
    assert_eq!(
        mvie(&cylinder, &mut ws, Some(&warm)),
        Err(MvieError::Unbounded)
    );
}

#[test]
fn empty_and_flat_inputs_are_reported() {
    let mut ws = MvieWorkspace::<4>::new();
    let e0 = Vector4::new(1.0, 0.0, 0.0, 0.0);
    let cube = HPolytope::from_box(Vector4::repeat(-1.0), Vector4::repeat(1.0)).unwrap();
    // Two disjoint regions intersected.
    let left = cube.intersection(&HPolytope::from_rows([(e0, -0.5)]).unwrap());
    let right = cube.intersection(&HPolytope::from_rows([(-e0, -0.5)]).unwrap());
    let disjoint = left.intersection(&right);
    match mvie(&disjoint, &mut ws, None) {
        Err(MvieError::Empty { radius }) => assert!(radius < 0.0),
        other => panic!("expected Empty, got {other:?}"),
    }
    // A flat polytope: x_0 = 0.3 inside the cube.
    let flat = cube.intersection(&HPolytope::from_rows([(e0, 0.3), (-e0, -0.3)]).unwrap());
    match mvie(&flat, &mut ws, None) {
        Err(MvieError::Empty { radius }) => assert!(radius.abs() < 1e-9),
        other => panic!("expected Empty, got {other:?}"),
    }
    // Thinner than the tolerance.
    let thin = cube.intersection(&HPolytope::from_rows([(e0, 1e-10), (-e0, 0.0)]).unwrap());
    assert!(matches!(
        mvie(&thin, &mut ws, None),
        Err(MvieError::Empty { .. })
    ));
    // Thin but above the tolerance still works.
    let sliver = cube.intersection(&HPolytope::from_rows([(e0, 1e-4), (-e0, 0.0)]).unwrap());
    let r = mvie(&sliver, &mut ws, None).unwrap();
    assert_close(r.log_det, (0.5e-4_f64).ln(), 1e-7, "sliver log det");
}

#[test]
fn non_finite_inputs_are_reported() {
    let mut ws = MvieWorkspace::<4>::new();
    let e0 = Vector4::new(1.0, 0.0, 0.0, 0.0);
    let mut p = HPolytope::from_box(Vector4::repeat(-1.0), Vector4::repeat(1.0)).unwrap();
    p.push_unit(e0, f64::NAN);
    assert!(matches!(
        mvie(&p, &mut ws, None),
        Err(MvieError::NonFinite { .. })
    ));
    let mut q = HPolytope::from_box(Vector4::repeat(-1.0), Vector4::repeat(1.0)).unwrap();
    q.push_unit(e0, f64::INFINITY);
    assert!(matches!(
        mvie(&q, &mut ws, None),
        Err(MvieError::NonFinite { .. })
    ));
    let cube = HPolytope::from_box(Vector4::repeat(-1.0), Vector4::repeat(1.0)).unwrap();
    let bad = Ellipsoid {
        c: SMatrix::identity() * f64::NAN,
        d: Vector4::zeros(),
    };
    assert!(matches!(
        mvie(&cube, &mut ws, Some(&bad)),
        Err(MvieError::NonFinite { .. })
    ));
    assert!(matches!(
        chebyshev_centre(&p, &mut ws),
        Err(MvieError::NonFinite { .. })
    ));
}

#[test]
fn chebyshev_centre_of_boxes_and_empty_sets() {
    let mut ws = MvieWorkspace::<3>::new();
    let p = HPolytope::from_box(Vector3::new(0.0, 0.0, 0.0), Vector3::new(4.0, 2.0, 6.0)).unwrap();
    let ball = chebyshev_centre(&p, &mut ws).unwrap();
    assert_close(ball.radius, 1.0, 1e-12, "radius");
    assert_close(ball.centre[1], 1.0, 1e-12, "centre y");
    assert!(p.contains(&ball.centre, 0.0));
    let cube = HPolytope::from_box(Vector3::repeat(-1.0), Vector3::repeat(1.0)).unwrap();
    let e0 = Vector3::new(1.0, 0.0, 0.0);
    let empty = cube.intersection(&HPolytope::from_rows([(e0, -2.0)]).unwrap());
    let ball = chebyshev_centre(&empty, &mut ws).unwrap();
    assert!(ball.radius < 0.0, "{}", ball.radius);
    let half_space = HPolytope::from_rows([(e0, 1.0)]).unwrap();
    assert_eq!(
        chebyshev_centre(&half_space, &mut ws),
        Err(MvieError::Unbounded)
    );
    let slab = HPolytope::from_rows([(e0, 1.0), (-e0, 1.0)]).unwrap();
    assert_close(
        chebyshev_centre(&slab, &mut ws).unwrap().radius,
        1.0,
        1e-12,
        "slab radius",
    );
}
