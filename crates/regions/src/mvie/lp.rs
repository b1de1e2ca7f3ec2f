//! A small dense simplex method for the two linear programs that guard the MVIE:
//! the Chebyshev centre (largest inscribed ball) and the positive-spanning test of the
//! face normals (boundedness).
//!
//! Both programs have the standard form `min c.lambda  s.t.  M lambda = e_last,
//! lambda >= 0` with only `D + 1` equality rows, one column per face. A tableau with
//! `D + 1` rows is therefore tiny, and the two-phase tableau method (Dantzig's rule,
//! Bland's rule once pivots stall, which excludes cycling) solves it in a few
//! microseconds without any allocation once the buffer has grown.

/// Largest number of pivots before giving up; far above what `D + 1` rows need.
const MAX_PIVOTS: usize = 2000;
/// Pivots after which the entering rule switches from Dantzig's to Bland's.
const BLAND_AFTER: usize = 100;
/// Entries below this are treated as zero when pivoting.
const PIVOT_EPS: f64 = 1e-11;

/// Why the simplex method stopped without an optimum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LpStatus {
    /// `M lambda = e_last, lambda >= 0` has no solution.
    Infeasible,
    /// The objective decreases without bound.
    Unbounded,
    /// The pivot cap was hit (only on numerically pathological input).
    PivotCap,
}

/// Tableau storage for `rows` equality rows and `cols` structural columns, reused
/// across calls. Layout: `rows + 1` rows (the last is the reduced-cost row) of width
/// `cols + rows + 1` (structural, artificial, right-hand side).
#[derive(Debug, Clone, Default)]
pub(crate) struct Tableau {
    t: Vec<f64>,
    basis: Vec<usize>,
    rows: usize,
    cols: usize,
}

impl Tableau {
    fn width(&self) -> usize {
        self.cols + self.rows + 1
    }

    fn at(&self, r: usize, j: usize) -> f64 {
        self.t[r * self.width() + j]
    }

    /// Resets to an `rows x cols` problem with right-hand side `e_last`; the buffer only
    /// grows. Columns must then be filled with [`Tableau::set`].
    pub(crate) fn reset(&mut self, rows: usize, cols: usize) {
        self.rows = rows;
        self.cols = cols;
        let w = self.width();
        self.t.clear();
        self.t.resize((rows + 1) * w, 0.0);
        self.basis.clear();
        self.basis.extend((0..rows).map(|r| cols + r));
        for r in 0..rows {
            self.t[r * w + cols + r] = 1.0;
        }
        self.t[(rows - 1) * w + w - 1] = 1.0;
    }

    /// Sets entry `(r, j)` of the structural matrix `M`.
    pub(crate) fn set(&mut self, r: usize, j: usize, v: f64) {
        let w = self.width();
        self.t[r * w + j] = v;
    }

    fn pivot(&mut self, pr: usize, pc: usize) {
        let w = self.width();
        let inv = 1.0 / self.t[pr * w + pc];
        for j in 0..w {
            self.t[pr * w + j] *= inv;
        }
        for r in 0..=self.rows {
            if r == pr {
                continue;
            }
            let f = self.t[r * w + pc];
            if f != 0.0 {
                for j in 0..w {
                    self.t[r * w + j] -= f * self.t[pr * w + j];
                }
                // Exact zero in the pivot column keeps later ratio tests clean.
                self.t[r * w + pc] = 0.0;
            }
        }
        self.basis[pr] = pc;
    }

    /// Simplex iterations on the current reduced-cost row; columns `0..enter_limit`
    /// may enter the basis.
    fn iterate(&mut self, enter_limit: usize, cost_eps: f64) -> Result<(), LpStatus> {
        let w = self.width();
        let obj = self.rows * w;
        for it in 0..MAX_PIVOTS {
            let bland = it >= BLAND_AFTER;
            let mut enter = None;
            let mut best = -cost_eps;
            for j in 0..enter_limit {
                let dj = self.t[obj + j];
                if dj < best {
                    enter = Some(j);
                    if bland {
                        break;
                    }
                    best = dj;
                }
            }
            let Some(pc) = enter else {
                return Ok(());
            };
            let mut leave: Option<(usize, f64)> = None;
            for r in 0..self.rows {
                let arc = self.at(r, pc);
                if arc > PIVOT_EPS {
                    let ratio = self.at(r, w - 1).max(0.0) / arc;
                    let better = match leave {
                        None => true,
                        Some((lr, lratio)) => {
                            ratio < lratio || (ratio == lratio && self.basis[r] < self.basis[lr])
                        }
                    };
                    if better {
                        leave = Some((r, ratio));
                    }
                }
            }
            let Some((pr, _)) = leave else {
                return Err(LpStatus::Unbounded);
            };
            self.pivot(pr, pc);
        }
        Err(LpStatus::PivotCap)
    }

    /// Solves `min c.lambda s.t. M lambda = e_last, lambda >= 0` by the two-phase
    /// method and returns the optimal value. Afterwards [`Tableau::dual`] gives the
    /// simplex multipliers `y` (the solution of the dual `max y_last s.t. M^T y <= c`)
    /// and [`Tableau::basic_values`] the basic primal values.
    pub(crate) fn solve(&mut self, cost: impl Fn(usize) -> f64) -> Result<f64, LpStatus> {
        let (rows, cols, w) = (self.rows, self.cols, self.width());
        let obj = rows * w;
        // Phase I: minimise the sum of the artificials.
        for j in 0..w {
            self.t[obj + j] = 0.0;
        }
        for r in 0..rows {
            for j in 0..cols {
                self.t[obj + j] -= self.t[r * w + j];
            }
            self.t[obj + w - 1] -= self.t[r * w + w - 1];
        }
        self.iterate(cols + rows, 1e-12)?;
        // The right-hand side sums to 1, so this is a relative infeasibility.
        if -self.t[obj + w - 1] > 1e-9 {
            return Err(LpStatus::Infeasible);
        }
        // Drive artificials at level zero out of the basis where a structural column
        // can replace them; rows where none can are redundant and stay inert.
        for r in 0..rows {
            if self.basis[r] >= cols {
                let mut best: Option<(usize, f64)> = None;
                for j in 0..cols {
                    let v = self.at(r, j).abs();
                    if v > 1e-9 && best.is_none_or(|(_, bv)| v > bv) {
                        best = Some((j, v));
                    }
                }
                if let Some((j, _)) = best {
                    self.pivot(r, j);
                }
            }
        }
        // Phase II: reduced costs of `c`, artificials excluded from entering.
        let mut cmax: f64 = 1.0;
        for j in 0..w {
            self.t[obj + j] = 0.0;
        }
        for j in 0..cols {
            let cj = cost(j);
            cmax = cmax.max(cj.abs());
            self.t[obj + j] = cj;
        }
        for r in 0..rows {
            let b = self.basis[r];
            if b < cols {
                let cb = cost(b);
                if cb != 0.0 {
                    for j in 0..w {
                        self.t[obj + j] -= cb * self.t[r * w + j];
                    }
                }
            }
        }
        self.iterate(cols, 1e-13 * cmax)?;
        Ok(-self.t[obj + w - 1])
    }

    /// Simplex multiplier `y_r` of row `r` at the last optimum.
    pub(crate) fn dual(&self, r: usize) -> f64 {
        -self.at(self.rows, self.cols + r)
    }

    /// `(column, value)` of each basic variable; artificials report `column >= cols`.
    pub(crate) fn basic_values(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        let w = self.width();
        (0..self.rows).map(move |r| (self.basis[r], self.at(r, w - 1)))
    }

    pub(crate) fn cols(&self) -> usize {
        self.cols
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_standard_form_lp() {
        // min x0 + 2 x1 + 3 x2  s.t.  x0 - x1 = 0, x0 + x1 + x2 = 1.
        let mut t = Tableau::default();
        t.reset(2, 3);
        for (r, j, v) in [
            (0, 0, 1.0),
            (0, 1, -1.0),
            (1, 0, 1.0),
            (1, 1, 1.0),
            (1, 2, 1.0),
        ] {
            t.set(r, j, v);
        }
        let c = [1.0, 2.0, 3.0];
        let v = t.solve(|j| c[j]).unwrap();
        assert!((v - 1.5).abs() < 1e-12, "{v}");
        // Dual: max y1 s.t. y0 + y1 <= 1, -y0 + y1 <= 2, y1 <= 3  ->  y = (-0.5, 1.5).
        assert!((t.dual(0) + 0.5).abs() < 1e-12);
        assert!((t.dual(1) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn reports_infeasible() {
        // x0 = 0 and x0 = 1 with x0 >= 0: row 0 says x0 = 0, row 1 says x0 = 1.
        let mut t = Tableau::default();
        t.reset(2, 1);
        t.set(0, 0, 1.0);
        t.set(1, 0, 1.0);
        assert_eq!(t.solve(|_| 0.0), Err(LpStatus::Infeasible));
    }

    #[test]
    fn reports_unbounded() {
        // min -x1  s.t.  x0 - x1 = 0 ... plus x0 - x1 + x2 = 1: x1 = x0 grows freely.
        let mut t = Tableau::default();
        t.reset(2, 3);
        for (r, j, v) in [
            (0, 0, 1.0),
            (0, 1, -1.0),
            (1, 0, 1.0),
            (1, 1, -1.0),
            (1, 2, 1.0),
        ] {
            t.set(r, j, v);
        }
        assert_eq!(
            t.solve(|j| if j == 1 { -1.0 } else { 0.0 }),
            Err(LpStatus::Unbounded)
        );
    }
}
