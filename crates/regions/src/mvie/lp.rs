//! A small dense simplex method for the two linear programs that guard the MVIE:
//! the Chebyshev centre (largest inscribed ball) and the positive-spanning test of the
//! face normals (boundedness).
//!
//! Both programs have the standard form `min c.lambda  s.t.  M lambda = e_last,
//! lambda >= 0` with only `D + 1` equality rows, one column per face. A tableau with
//! `D + 1` rows is therefore tiny, and the two-phase tableau method (Dantzig's rule,
//! Bland's rule once pivots stall, which excludes cycling) solves it in a few
//! microseconds without any allocation once the buffer has grown.
//!
//! **Pivots.** The columns are unit normals, so a pivot element far below one only
//! comes from cancellation: dividing by it multiplies the rounding of the whole
//! tableau. An absolute threshold of 1e-11 once pivoted on a cancelled 1.7e-11 next to
//! a near-vertical face (a normal with a `z` component of 5e-6) and returned a
//! Chebyshev ball of radius -0.02 for a region of radius 1.5; in the sixteen-robot
//! run that rule gave 187 balls crossing a face by more than 1 mm (up to 9 m). Entries
//! at or below [`PIVOT_TOL`] are therefore never pivots, and among the rows whose
//! ratio ties the minimum within [`RATIO_TOL`] the largest pivot leaves (Harris's
//! two-pass ratio test). The caller checks every answer; a failed one is recomputed
//! by [`Tableau::reinvert`], from the data.

/// Largest number of pivots before giving up; far above what `D + 1` rows need.
const MAX_PIVOTS: usize = 2000;
/// Pivots after which the entering rule switches from Dantzig's to Bland's.
const BLAND_AFTER: usize = 100;
/// Entries at or below this are never pivots.
const PIVOT_TOL: f64 = 1e-9;
/// Basic values within this of a ratio test's minimum count as ties (the right-hand
/// side sums to 1, so this is relative).
const RATIO_TOL: f64 = 1e-12;
/// Most equality rows of a program here (`D + 1` for `D <= 4`).
const MAX_ROWS: usize = 5;
/// A redundant row's artificial leaves the basis only on an entry above this.
const DRIVE_OUT_TOL: f64 = 1e-7;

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
    /// The tableau as [`Tableau::set`] left it, for [`Tableau::reinvert`].
    original: Vec<f64>,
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

    /// Rebuilds the tableau of the current basis from the original data, eliminating
    /// the basic columns in the order of partial pivoting (largest entry first), with
    /// the phase II reduced costs of `cost`, then pivots on to the optimum. The long
    /// chain of pivots that found the basis accumulates rounding; one elimination from
    /// the data does not. Fails when the basis matrix is numerically singular.
    pub(crate) fn reinvert(&mut self, cost: impl Fn(usize) -> f64) -> Result<(), LpStatus> {
        let rows = self.rows;
        if self.original.len() != self.t.len() {
            return Err(LpStatus::PivotCap);
        }
        self.t.copy_from_slice(&self.original);
        let mut columns = [0usize; MAX_ROWS];
        if rows > MAX_ROWS {
            return Err(LpStatus::PivotCap);
        }
        columns[..rows].copy_from_slice(&self.basis);
        let mut assigned = [false; MAX_ROWS];
        for &pc in &columns[..rows] {
            let mut best: Option<(usize, f64)> = None;
            for (r, done) in assigned.iter().enumerate().take(rows) {
                let v = self.at(r, pc).abs();
                if !done && best.is_none_or(|(_, bv)| v > bv) {
                    best = Some((r, v));
                }
            }
            let Some((pr, _)) = best.filter(|&(_, v)| v > PIVOT_TOL) else {
                return Err(LpStatus::PivotCap);
            };
            assigned[pr] = true;
            self.pivot(pr, pc);
        }
        self.phase_two(cost)
    }

    /// Phase II from the current basis: the reduced costs of `cost` (artificials
    /// excluded from entering), then pivots to the optimum.
    fn phase_two(&mut self, cost: impl Fn(usize) -> f64) -> Result<(), LpStatus> {
        let (rows, cols, w) = (self.rows, self.cols, self.width());
        let obj = rows * w;
        for j in 0..w {
            self.t[obj + j] = 0.0;
        }
        let mut cmax: f64 = 1.0;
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
        self.iterate(cols, 1e-13 * cmax)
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

    /// The row that leaves when column `pc` enters, `None` if the column is unbounded.
    /// Pass one bounds the step by the smallest ratio with basic values relaxed by
    /// [`RATIO_TOL`]; pass two takes, among the rows within that bound, the largest
    /// pivot (Harris), or under Bland's rule the smallest basic index, which keeps the
    /// guarantee against cycling.
    fn leaving_row(&self, pc: usize, bland: bool) -> Option<usize> {
        let w = self.width();
        let mut bound = f64::INFINITY;
        for r in 0..self.rows {
            let arc = self.at(r, pc);
            if arc > PIVOT_TOL {
                bound = bound.min((self.at(r, w - 1).max(0.0) + RATIO_TOL) / arc);
            }
        }
        if !bound.is_finite() {
            return None;
        }
        let mut leave: Option<usize> = None;
        for r in 0..self.rows {
            let arc = self.at(r, pc);
            if arc <= PIVOT_TOL || self.at(r, w - 1).max(0.0) / arc > bound {
                continue;
            }
            let better = match leave {
                None => true,
                Some(l) if bland => self.basis[r] < self.basis[l],
                Some(l) => arc > self.at(l, pc),
            };
            if better {
                leave = Some(r);
            }
        }
        leave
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
            let Some(pr) = self.leaving_row(pc, bland) else {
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
        self.original.clear();
        self.original.extend_from_slice(&self.t);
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
                    if v > DRIVE_OUT_TOL && best.is_none_or(|(_, bv)| v > bv) {
                        best = Some((j, v));
                    }
                }
                if let Some((j, _)) = best {
                    self.pivot(r, j);
                }
            }
        }
        self.phase_two(cost)?;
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
