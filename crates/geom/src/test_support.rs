//! Independent reference computations for the tests: conic programs solved by clarabel,
//! and hull membership by the min-norm point.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus,
    SupportedConeT::{NonnegativeConeT, SecondOrderConeT, ZeroConeT},
};
use nalgebra::SVector;

use crate::{MinNormWorkspace, RobotShape, Vec3};

fn settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .build()
        .unwrap()
}

fn dense(rows: &[Vec<f64>]) -> CscMatrix<f64> {
    CscMatrix::from(rows.iter().map(|r| r.iter()))
}

/// The smallest `lambda` such that the cylinder of radius `lambda r` and half height
/// `lambda h` centred at `p` meets `conv(vertices)`: the exact collision test of thesis
/// (2-4) is `gauge <= 1`. A second-order cone program over barycentric weights `w` and
/// `lambda`: `|sum w v_xy - p_xy| <= lambda r`, `|sum w v_z - p_z| <= lambda h`.
pub fn cylinder_gauge(vertices: &[Vec3], p: &Vec3, shape: RobotShape) -> f64 {
    let m = vertices.len();
    let n = m + 1;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut b = Vec::new();
    let mut row = |coeffs: Vec<f64>, rhs: f64| {
        rows.push(coeffs);
        b.push(rhs);
    };
    let with_lambda = |w: &dyn Fn(&Vec3) -> f64, lambda: f64| {
        let mut r: Vec<f64> = vertices.iter().map(w).collect();
        r.push(lambda);
        r
    };
    // Zero cone: sum w = 1.
    row(with_lambda(&|_| 1.0, 0.0), 1.0);
    // Non-negative cone: w >= 0, then the two sides of the height constraint.
    for k in 0..m {
        let mut r = vec![0.0; n];
        r[k] = -1.0;
        row(r, 0.0);
    }
    row(with_lambda(&|v| v.z, -shape.half_height), p.z);
    row(with_lambda(&|v| -v.z, -shape.half_height), -p.z);
    // Second-order cone: (lambda r, o_x - p_x, o_y - p_y).
    row(with_lambda(&|_| 0.0, -shape.radius), 0.0);
    row(with_lambda(&|v| -v.x, 0.0), -p.x);
    row(with_lambda(&|v| -v.y, 0.0), -p.y);
    let a = dense(&rows);
    let p_mat = CscMatrix::zeros((n, n));
    let mut q = vec![0.0; n];
    q[m] = 1.0;
    let cones = [ZeroConeT(1), NonnegativeConeT(m + 2), SecondOrderConeT(3)];
    let mut solver = DefaultSolver::new(&p_mat, &q, &a, &b, &cones, settings()).unwrap();
    solver.solve();
    assert!(
        matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ),
        "cylinder gauge: {:?}",
        solver.solution.status
    );
    solver.solution.x[m]
}

/// `min |sum w_j v_j|` over `w >= 0`, `sum w = 1`, as a QP solved by clarabel.
pub fn qp_min_norm_distance<const D: usize>(points: &[SVector<f64, D>]) -> f64 {
    let m = points.len();
    let gram: Vec<Vec<f64>> = points
        .iter()
        .map(|a| points.iter().map(|b| a.dot(b)).collect())
        .collect();
    let mut rows = vec![vec![1.0; m]];
    for k in 0..m {
        let mut r = vec![0.0; m];
        r[k] = -1.0;
        rows.push(r);
    }
    let mut b = vec![0.0; m + 1];
    b[0] = 1.0;
    let cones = [ZeroConeT(1), NonnegativeConeT(m)];
    let q = vec![0.0; m];
    let mut solver =
        DefaultSolver::new(&dense(&gram), &q, &dense(&rows), &b, &cones, settings()).unwrap();
    solver.solve();
    assert!(
        matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ),
        "min-norm QP: {:?}",
        solver.solution.status
    );
    // Clean the weights onto the simplex so the distance is that of a hull point.
    let w: Vec<f64> = solver.solution.x.iter().map(|w| w.max(0.0)).collect();
    let total: f64 = w.iter().sum();
    points
        .iter()
        .zip(&w)
        .map(|(p, w)| p * (w / total))
        .sum::<SVector<f64, D>>()
        .norm()
}

/// Whether `x` is in `conv(points)`: the min-norm point of `{v - x}` is the origin.
pub fn hull_contains<const D: usize>(points: &[SVector<f64, D>], x: &SVector<f64, D>) -> bool {
    MinNormWorkspace::default()
        .solve_mapped(points, |v| v - x)
        .unwrap()
        .origin_inside
}
