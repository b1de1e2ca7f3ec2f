//! The dual active-set QP solver against clarabel on random problems of the shapes the
//! formation solver produces (4 and 7 variables, tens to hundreds of rows, many of them
//! redundant, some problems infeasible).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use formation::{DualActiveSetQp, QpStatus};
use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn csc_dense(
    rows: usize,
    cols: usize,
    at: impl Fn(usize, usize) -> f64,
    upper_only: bool,
) -> CscMatrix<f64> {
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for c in 0..cols {
        for r in 0..rows {
            if upper_only && r > c {
                continue;
            }
            let v = at(r, c);
            if v != 0.0 {
                rowval.push(r);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows, cols, colptr, rowval, nzval)
}

/// clarabel's answer: `Some(x)` when solved, `None` when primal infeasible.
fn clarabel<const N: usize>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    rows: &[(SVector<f64, N>, f64)],
) -> Option<Vec<f64>> {
    let p = csc_dense(N, N, |r, c| h[(r, c)], true);
    let a = csc_dense(rows.len(), N, |r, c| rows[r].0[c], false);
    let b: Vec<f64> = rows.iter().map(|r| r.1).collect();
    let cones = [NonnegativeConeT(rows.len())];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-11,
        tol_gap_rel: 1e-11,
        tol_feas: 1e-11,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, g.as_slice(), &a, &b, &cones, settings).unwrap();
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Some(solver.solution.x.clone()),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => None,
        other => panic!("clarabel: {other:?}"),
    }
}

fn objective<const N: usize>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    x: &SVector<f64, N>,
) -> f64 {
    0.5 * x.dot(&(h * x)) + g.dot(x)
}

type Problem<const N: usize> = (
    SMatrix<f64, N, N>,
    SVector<f64, N>,
    Vec<(SVector<f64, N>, f64)>,
);

fn random_problem<const N: usize>(rng: &mut ChaCha8Rng, m: usize, diagonal: bool) -> Problem<N> {
    let h = if diagonal {
        SMatrix::<f64, N, N>::from_diagonal(&SVector::from_fn(|_, _| rng.random_range(0.2..5.0)))
    } else {
        let a = SMatrix::<f64, N, N>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        a * a.transpose() + SMatrix::identity() * 0.3
    };
    let g = SVector::<f64, N>::from_fn(|_, _| rng.random_range(-10.0..10.0));
    // Rows around a random point, pushed in or out: a mix of feasible, degenerate
    // (duplicated, scaled) and infeasible problems.
    let centre = SVector::<f64, N>::from_fn(|_, _| rng.random_range(-3.0..3.0));
    let mut rows = Vec::with_capacity(m);
    for k in 0..m {
        let c = SVector::<f64, N>::from_fn(|_, _| rng.random_range(-1.0..1.0)).normalize();
        let d = c.dot(&centre) + rng.random_range(-0.3..2.0);
        rows.push((c, d));
        if k % 7 == 3 {
            rows.push((c * 2.0, 2.0 * d));
        }
    }
    (h, g, rows)
}

fn compare<const N: usize>(seed: u64, cases: usize, m_max: usize, diagonal: bool) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut qp = DualActiveSetQp::<N>::new(1e-11);
    let (mut feasible, mut infeasible) = (0, 0);
    for case in 0..cases {
        let m = rng.random_range(1..=m_max);
        let (h, g, rows) = random_problem::<N>(&mut rng, m, diagonal);
        let ours = qp.solve(&h, &g, &rows).unwrap();
        match (ours, clarabel(&h, &g, &rows)) {
            (QpStatus::Optimal, Some(xc)) => {
                feasible += 1;
                let xc = SVector::<f64, N>::from_column_slice(&xc);
                let x = *qp.solution();
                let scale = 1.0 + xc.norm();
                assert!(
                    (x - xc).norm() < 1e-6 * scale,
                    "case {case}: ours {x:?} clarabel {xc:?}"
                );
                let (fo, fc) = (objective(&h, &g, &x), objective(&h, &g, &xc));
                assert!(
                    fo <= fc + 1e-7 * (1.0 + fc.abs()),
                    "case {case}: {fo} vs {fc}"
                );
                for (c, d) in &rows {
                    assert!(
                        c.dot(&x) - d <= 1e-9 * (1.0 + c.norm()),
                        "case {case}: row violated"
                    );
                }
                assert!(qp.multipliers().iter().all(|&u| u >= -1e-12));
            }
            (QpStatus::Infeasible, None) => infeasible += 1,
            (o, c) => panic!(
                "case {case}: ours {o:?}, clarabel {}",
                if c.is_some() { "solved" } else { "infeasible" }
            ),
        }
    }
    assert!(
        feasible > cases / 5 && infeasible > cases / 20,
        "feasible {feasible} infeasible {infeasible}"
    );
}

#[test]
fn four_variable_diagonal_qps_match_clarabel() {
    compare::<4>(1, 400, 60, true);
}

#[test]
fn four_variable_dense_qps_match_clarabel() {
    compare::<4>(2, 300, 40, false);
}

#[test]
fn seven_variable_qps_match_clarabel() {
    compare::<7>(3, 300, 120, false);
}

#[test]
fn formation_shaped_qp_matches_clarabel() {
    // The (t, s) problem of a square in a box: rows a_i . t + h_i s <= b_i and s >= s_min.
    let h = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([1.0, 1.0, 1.0, 2.0]));
    let g = SVector::<f64, 4>::from([-10.0, 0.0, 0.0, -3.0]);
    let mut rows = Vec::new();
    for k in 0..3 {
        let mut e = SVector::<f64, 4>::zeros();
        e[k] = 1.0;
        e[3] = if k < 2 { 0.5 } else { 0.0 };
        rows.push((e, 2.0));
        let mut e2 = -e;
        e2[3] = e[3];
        rows.push((e2, 2.0));
    }
    rows.push((SVector::from([0.0, 0.0, 0.0, -1.0]), -0.5));
    let mut qp = DualActiveSetQp::<4>::default();
    assert_eq!(qp.solve(&h, &g, &rows).unwrap(), QpStatus::Optimal);
    let xc = clarabel(&h, &g, &rows).unwrap();
    let xc = SVector::<f64, 4>::from_column_slice(&xc);
    assert!(
        (qp.solution() - xc).norm() < 1e-7,
        "{:?} {:?}",
        qp.solution(),
        xc
    );
}
