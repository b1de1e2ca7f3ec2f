//! A small dense strictly convex QP solver: the dual active-set method of Goldfarb and
//! Idnani (1983) for `min 1/2 x'Hx + g'x  s.t.  c_i . x <= d_i`, with `N` fixed at
//! compile time.
//!
//! The formation subproblems (thesis (4-18) for a fixed rotation, and the linearised
//! step of the full-rotation SCP) have 4 or 7 variables and tens to hundreds of
//! inequality rows, most of them redundant. A dual method suits them: it starts at the
//! unconstrained minimum, which needs no feasible point, adds the most violated row at
//! a time and usually stops after a handful of rows have become active; an empty
//! feasible set shows up as a dual ray, so infeasibility is a result, not a failure.
//!
//! The state is a factorisation `J = L^-T Q`, `J' N_A = [R; 0]` of the active normals
//! `N_A`, updated by Givens rotations when a row is added or dropped. All of it lives
//! in fixed-size nalgebra types inside the solver, so a solve allocates nothing.

use nalgebra::{Cholesky, SMatrix, SVector};

use crate::FormationError;

/// The outcome of a solve that ran to the end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// `solution()` satisfies every row to within the tolerance and is optimal.
    Optimal,
    /// The rows have no common point (a dual ray was found).
    Infeasible,
}

/// The Goldfarb-Idnani dual active-set solver with its reusable state.
#[derive(Debug, Clone)]
pub struct DualActiveSetQp<const N: usize> {
    x: SVector<f64, N>,
    j: SMatrix<f64, N, N>,
    r: SMatrix<f64, N, N>,
    active: [usize; N],
    u: [f64; N],
    n_active: usize,
    iterations: usize,
    tolerance: f64,
}

impl<const N: usize> Default for DualActiveSetQp<N> {
    fn default() -> Self {
        Self::new(1e-11)
    }
}

impl<const N: usize> DualActiveSetQp<N> {
    /// A solver that accepts a row as satisfied when `c . x - d <= tolerance`. Rows are
    /// compared unscaled, so callers should pass rows whose normals are of order one.
    pub fn new(tolerance: f64) -> Self {
        Self {
            x: SVector::zeros(),
            j: SMatrix::identity(),
            r: SMatrix::zeros(),
            active: [0; N],
            u: [0.0; N],
            n_active: 0,
            iterations: 0,
            tolerance,
        }
    }

    /// The minimiser of the last successful solve.
    pub fn solution(&self) -> &SVector<f64, N> {
        &self.x
    }

    /// Indices of the rows active at the solution, in the order they were added.
    pub fn active_set(&self) -> &[usize] {
        &self.active[..self.n_active]
    }

    /// Lagrange multipliers of `active_set()`, all non-negative at an optimum.
    pub fn multipliers(&self) -> &[f64] {
        &self.u[..self.n_active]
    }

    /// Steps taken by the last solve (each addition, partial step or drop counts one).
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Solves `min 1/2 x'Hx + g'x s.t. c_i . x <= d_i` for `rows = [(c_i, d_i)]`.
    ///
    /// `h` must be symmetric positive definite. Ties in "most violated row" go to the
    /// lowest index, so the result is a deterministic function of the inputs.
    // Index loops mirror the triangular algebra of the method.
    #[allow(clippy::needless_range_loop)]
    pub fn solve(
        &mut self,
        h: &SMatrix<f64, N, N>,
        g: &SVector<f64, N>,
        rows: &[(SVector<f64, N>, f64)],
    ) -> Result<QpStatus, FormationError> {
        let chol = Cholesky::new(*h).ok_or(FormationError::QpNotPositiveDefinite)?;
        self.x = -chol.solve(g);
        // J = L^-T: the unconstrained metric, before any row is active.
        let l_inv = chol
            .l()
            .solve_lower_triangular(&SMatrix::<f64, N, N>::identity())
            .ok_or(FormationError::QpNotPositiveDefinite)?;
        self.j = l_inv.transpose();
        self.r = SMatrix::zeros();
        self.n_active = 0;
        self.iterations = 0;
        let max_iterations = 10 * (rows.len() + N) + 50;

        loop {
            // Step 1: the most violated inactive row; none means optimal.
            let mut p = usize::MAX;
            let mut worst = self.tolerance;
            for (i, (c, d)) in rows.iter().enumerate() {
                let v = c.dot(&self.x) - d;
                if v > worst && !self.active_set().contains(&i) {
                    worst = v;
                    p = i;
                }
            }
            if p == usize::MAX {
                return Ok(QpStatus::Optimal);
            }
            // In Goldfarb-Idnani's convention the row reads n'x >= b with n = -c.
            let n_p = -rows[p].0;
            let d_p = rows[p].1;
            let mut u_p = 0.0;

            // Step 2: move towards satisfying row p, dropping rows that would get a
            // negative multiplier on the way.
            loop {
                self.iterations += 1;
                if self.iterations > max_iterations {
                    return Err(FormationError::QpNotConverged {
                        iterations: self.iterations,
                    });
                }
                let d = self.j.transpose() * n_p;
                let mut z = SVector::<f64, N>::zeros();
                for k in self.n_active..N {
                    z += self.j.column(k) * d[k];
                }
                let mut r = [0.0; N];
                for l in (0..self.n_active).rev() {
                    let mut acc = d[l];
                    for m in l + 1..self.n_active {
                        acc -= self.r[(l, m)] * r[m];
                    }
                    r[l] = acc / self.r[(l, l)];
                }
                // Partial (dual) step length: the first active multiplier to reach zero.
                let mut t1 = f64::INFINITY;
                let mut drop = usize::MAX;
                for l in 0..self.n_active {
                    if r[l] > 0.0 {
                        let t = self.u[l] / r[l];
                        if t < t1 {
                            t1 = t;
                            drop = l;
                        }
                    }
                }
                // Full (primal) step length: z'n_p = |d_2|^2; a vanishing d_2 means
                // n_p lies in the span of the active normals.
                let z_np = z.dot(&n_p);
                let t2 = if z_np > 1e-20 * d.norm_squared() && z_np > 0.0 {
                    (rows[p].0.dot(&self.x) - d_p) / z_np
                } else {
                    f64::INFINITY
                };
                if t1.is_infinite() && t2.is_infinite() {
                    return Ok(QpStatus::Infeasible);
                }
                let t = t1.min(t2);
                if t2.is_finite() {
                    self.x += z * t;
                }
                for l in 0..self.n_active {
                    self.u[l] -= t * r[l];
                }
                u_p += t;
                if t2 <= t1 {
                    self.add_row(p, d, u_p);
                    break;
                }
                self.drop_row(drop);
            }
        }
    }

    /// Appends row `p` (with `d = J' n_p` for the current `J`) to the active set.
    fn add_row(&mut self, p: usize, mut d: SVector<f64, N>, u_p: f64) {
        let q = self.n_active;
        for k in (q + 1..N).rev() {
            let (a, b) = (d[k - 1], d[k]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (c, s) = (a / h, b / h);
            d[k - 1] = h;
            d[k] = 0.0;
            self.rotate_j(k - 1, c, s);
        }
        for l in 0..=q {
            self.r[(l, q)] = d[l];
        }
        self.active[q] = p;
        self.u[q] = u_p;
        self.n_active += 1;
    }

    /// Removes the active row at position `l` and restores the triangular `R`.
    fn drop_row(&mut self, l: usize) {
        let q = self.n_active;
        for m in l..q - 1 {
            for row in 0..N {
                self.r[(row, m)] = self.r[(row, m + 1)];
            }
            self.active[m] = self.active[m + 1];
            self.u[m] = self.u[m + 1];
        }
        for row in 0..N {
            self.r[(row, q - 1)] = 0.0;
        }
        self.n_active -= 1;
        for m in l..self.n_active {
            let (a, b) = (self.r[(m, m)], self.r[(m + 1, m)]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (c, s) = (a / h, b / h);
            for col in m..self.n_active {
                let (r1, r2) = (self.r[(m, col)], self.r[(m + 1, col)]);
                self.r[(m, col)] = c * r1 + s * r2;
                self.r[(m + 1, col)] = -s * r1 + c * r2;
            }
            self.rotate_j(m, c, s);
        }
    }

    /// Rotates columns `k` and `k + 1` of `J` by the Givens pair `(c, s)`.
    fn rotate_j(&mut self, k: usize, c: f64, s: f64) {
        for row in 0..N {
            let (a, b) = (self.j[(row, k)], self.j[(row, k + 1)]);
            self.j[(row, k)] = c * a + s * b;
            self.j[(row, k + 1)] = -s * a + c * b;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Vector4};

    #[test]
    fn unconstrained_minimum_when_no_row_binds() {
        let mut qp = DualActiveSetQp::<4>::default();
        let h = Matrix4::from_diagonal(&Vector4::new(1.0, 2.0, 3.0, 4.0));
        let g = Vector4::new(-1.0, -2.0, -3.0, -4.0);
        let rows = [(Vector4::new(1.0, 0.0, 0.0, 0.0), 10.0)];
        assert_eq!(qp.solve(&h, &g, &rows).unwrap(), QpStatus::Optimal);
        assert!((qp.solution() - Vector4::repeat(1.0)).norm() < 1e-14);
        assert!(qp.active_set().is_empty());
    }

    #[test]
    fn projection_onto_a_half_space() {
        let mut qp = DualActiveSetQp::<4>::default();
        let h = Matrix4::identity();
        let g = -Vector4::new(2.0, 2.0, 0.0, 0.0);
        let a = Vector4::new(1.0, 1.0, 0.0, 0.0) / 2f64.sqrt();
        let rows = [(a, 0.0)];
        assert_eq!(qp.solve(&h, &g, &rows).unwrap(), QpStatus::Optimal);
        assert!(qp.solution().norm() < 1e-14);
        assert_eq!(qp.active_set(), &[0]);
        assert!((qp.multipliers()[0] - 8f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn contradictory_rows_are_infeasible() {
        let mut qp = DualActiveSetQp::<4>::default();
        let e = Vector4::new(0.0, 0.0, 1.0, 0.0);
        let rows = [(e, -1.0), (-e, -1.0)];
        let status = qp
            .solve(&Matrix4::identity(), &Vector4::zeros(), &rows)
            .unwrap();
        assert_eq!(status, QpStatus::Infeasible);
    }

    #[test]
    fn duplicate_and_dependent_rows_are_handled() {
        let mut qp = DualActiveSetQp::<4>::default();
        let e0 = Vector4::new(1.0, 0.0, 0.0, 0.0);
        let e1 = Vector4::new(0.0, 1.0, 0.0, 0.0);
        let rows = [
            (e0, -1.0),
            (e0, -1.0),
            (e1, -1.0),
            ((e0 + e1) / 2f64.sqrt(), -2f64.sqrt()),
        ];
        let status = qp
            .solve(&Matrix4::identity(), &Vector4::zeros(), &rows)
            .unwrap();
        assert_eq!(status, QpStatus::Optimal);
        assert!((qp.solution() - Vector4::new(-1.0, -1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn non_positive_definite_hessian_is_an_error() {
        let mut qp = DualActiveSetQp::<4>::default();
        let h = Matrix4::from_diagonal(&Vector4::new(1.0, 0.0, 1.0, 1.0));
        assert!(matches!(
            qp.solve(&h, &Vector4::zeros(), &[]),
            Err(FormationError::QpNotPositiveDefinite)
        ));
    }
}
