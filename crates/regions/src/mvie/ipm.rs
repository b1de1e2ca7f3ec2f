//! Primal-dual interior-point method for the maximum-volume inscribed ellipsoid:
//! Mehrotra's predictor-corrector with Nesterov-Todd scaling on second-order cones.
//!
//! Primal, on normalised faces (see the parent module):
//!
//! ```text
//!     minimise  f(C, d) = -log det C    s.t.  u_i = (b_i - a_i.d, C a_i)  in  K
//! ```
//!
//! with `K = {(s, w) : |w| <= s}` the second-order cone in `R x R^D`. The unknowns `x`
//! are the `D (D + 1) / 2` upper-triangle entries of `C` and the `D` entries of `d`
//! (`N = 14` for `D = 4`); `u_i = h_i + L_i x` is affine in them. With dual variables
//! `z_i = (sigma_i, y_i)` in `K` the optimality conditions are
//!
//! ```text
//!     grad f(x) = sum_i L_i^T z_i,      u_i o z_i = mu e,  mu -> 0,
//! ```
//!
//! `o` being the Jordan product of the cone. The iterates keep `u_i` and `z_i` strictly
//! inside `K` (the primal start is strictly feasible; the dual equation is reached along
//! the way). Each iteration linearises the conditions with the Nesterov-Todd scaling
//! `W_i` of `(u_i, z_i)` and reduces them to one `N x N` positive definite system
//! `(hess f + sum_i L_i^T W_i^{-2} L_i) dx = r`. Since `W_i^{-2} = beta_i^{-2}
//! (2 p_i p_i^T - J)` is a rank-one term plus the cone metric `J = diag(1, -I)`, the
//! matrix costs one rank-one update per face plus a `D x D` weighted moment of the
//! normals. One Cholesky factorisation serves the two solves of an iteration, the
//! affine-scaling predictor and the centred, second-order-corrected direction.
//!
//! References: Mehrotra 1992 (predictor-corrector); Nesterov & Todd 1997 (scaling);
//! Alizadeh & Goldfarb 2003 (second-order cone programming); Vandenberghe, "The CVXOPT
//! linear and quadratic cone program solvers" (the scaling formulas and the treatment of
//! a nonlinear objective, as in CVXOPT's `cp`); Vandenberghe, Boyd & Wu 1998
//! (determinant maximisation), whose dual gives the stopping certificate.
//!
//! Stopping: the dual of the problem is `max D + log det G - sum_i sigma_i b_i` over
//! `z_i` in `K` with `sum_i sigma_i a_i = 0` and `G = -sym(sum_i a_i y_i^T) > 0`. The
//! iterates satisfy the equality only approximately, so it is restored exactly by a
//! small change of the `sigma_i`, spread over the faces whose `z_i` have room in the
//! cone; the resulting dual value is a rigorous lower bound and the method stops when
//! the certified gap to `-log det C` is below the tolerance.

use nalgebra::{SMatrix, SVector};

use super::MvieError;

/// Fraction of the distance to the cone boundary a step may cover.
const STEP_FRACTION: f64 = 0.99;

/// What the method returns, in normalised coordinates.
pub(super) struct Outcome<const D: usize> {
    pub c: SMatrix<f64, D, D>,
    pub d: SVector<f64, D>,
    pub log_det: f64,
    pub gap: f64,
    pub iterations: usize,
}

/// A vector `(s, w)` of the cone's space `R x R^D`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Soc<const D: usize> {
    s: f64,
    w: SVector<f64, D>,
}

impl<const D: usize> Default for Soc<D> {
    fn default() -> Self {
        Self {
            s: 0.0,
            w: SVector::zeros(),
        }
    }
}

// Plain index loops: for these 5-vectors they compile to straight-line code, which
// nalgebra's generic arithmetic does not (measured: a third of the solve time).
#[allow(clippy::needless_range_loop)]
impl<const D: usize> Soc<D> {
    #[inline(always)]
    fn dot(&self, o: &Self) -> f64 {
        let mut acc = self.s * o.s;
        for i in 0..D {
            acc += self.w[i] * o.w[i];
        }
        acc
    }
    /// `x^T J y`.
    #[inline(always)]
    fn jdot(&self, o: &Self) -> f64 {
        let mut acc = self.s * o.s;
        for i in 0..D {
            acc -= self.w[i] * o.w[i];
        }
        acc
    }
    /// `w . o_w`, the dot product of the vector parts.
    #[inline(always)]
    fn wdot(&self, o: &Self) -> f64 {
        let mut acc = 0.0;
        for i in 0..D {
            acc += self.w[i] * o.w[i];
        }
        acc
    }
    #[inline(always)]
    fn scale(&self, f: f64) -> Self {
        let mut r = *self;
        r.s *= f;
        for i in 0..D {
            r.w[i] *= f;
        }
        r
    }
    fn j(&self) -> Self {
        let mut r = *self;
        for i in 0..D {
            r.w[i] = -r.w[i];
        }
        r
    }
    /// `self + f o`.
    #[inline(always)]
    fn axpy(&self, f: f64, o: &Self) -> Self {
        let mut r = *self;
        r.s += f * o.s;
        for i in 0..D {
            r.w[i] += f * o.w[i];
        }
        r
    }
    /// `f self + g J o`.
    #[inline(always)]
    fn lin_j(&self, f: f64, g: f64, o: &Self) -> Self {
        let mut r = *self;
        r.s = f * self.s + g * o.s;
        for i in 0..D {
            r.w[i] = f * self.w[i] - g * o.w[i];
        }
        r
    }
    #[inline(always)]
    fn interior(&self) -> bool {
        self.s > 0.0 && self.jdot(self) > 0.0
    }
    /// Jordan product `x o y = (x.y, x_0 y_1 + y_0 x_1)`.
    #[inline(always)]
    fn jordan(&self, o: &Self) -> Self {
        let mut r = Self {
            s: self.dot(o),
            w: self.w,
        };
        for i in 0..D {
            r.w[i] = self.s * o.w[i] + o.s * self.w[i];
        }
        r
    }
    /// The `q` with `self o q = r` (the inverse arrow matrix; `self` inside `K`).
    #[inline(always)]
    fn jordan_solve(&self, r: &Self) -> Self {
        let q0 = (self.s * r.s - self.wdot(r)) / self.jdot(self);
        let inv = 1.0 / self.s;
        let mut q = Self { s: q0, w: r.w };
        for i in 0..D {
            q.w[i] = (r.w[i] - self.w[i] * q0) * inv;
        }
        q
    }
    /// `min(cap, largest alpha with self + alpha dir in K)`; `self` strictly inside.
    #[inline(always)]
    fn max_step(&self, dir: &Self, cap: f64) -> f64 {
        // K is convex: if the end point is inside, so is the whole segment. This is
        // the common case and needs no square root.
        if self.axpy(cap, dir).interior() {
            return cap;
        }
        self.boundary_step(dir, cap)
    }
    /// The slow path of [`Soc::max_step`], kept out of line.
    #[inline(never)]
    fn boundary_step(&self, dir: &Self, cap: f64) -> f64 {
        // The first root of q(alpha) = (x + alpha dx)^T J (x + alpha dx)
        // = qa alpha^2 + 2 qb alpha + qc, qc > 0, in (0, cap].
        let qa = dir.jdot(dir);
        let qb = self.jdot(dir);
        let qc = self.jdot(self);
        let disc = (qb * qb - qa * qc).max(0.0);
        // Stable roots of the quadratic: t / qa and qc / t.
        let t = -(qb + qb.signum() * disc.sqrt());
        let mut best = cap;
        for root in [t / qa, qc / t] {
            if root > 0.0 && root < best {
                best = root;
            }
        }
        // q can only vanish where the line leaves K, but also guard the axis entry.
        if dir.s < 0.0 {
            best.min(-self.s / dir.s)
        } else {
            best
        }
    }
}

/// Per-face state of one iteration, kept in the workspace so that repeated calls
/// allocate nothing.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct FaceState<const D: usize> {
    u: Soc<D>,
    z: Soc<D>,
    /// Nesterov-Todd scaling `W = beta Wbar` with `Wbar = [[w_0, w_1^T], [w_1, I +
    /// w_1 w_1^T / (1 + w_0)]]`, `w^T J w = 1`; `Wbar^{-1} = J Wbar J`.
    beta: f64,
    inv_beta: f64,
    /// `beta^{-2}`, the weight of the face in the reduced matrix.
    inv_beta2: f64,
    w: Soc<D>,
    /// `1 / (1 + w_0)`.
    inv_w1: f64,
    /// Scaled point `lambda = W z = W^{-1} u`.
    lam: Soc<D>,
    /// Scaled directions `W^{-1} du` and `W dz`.
    du: Soc<D>,
    dz: Soc<D>,
    /// `lambda \ r_c` for the current complementarity right-hand side.
    tz: Soc<D>,
}

impl<const D: usize> FaceState<D> {
    /// Sets the Nesterov-Todd scaling of `(u, z)`: with `u_n = u / sqrt(u^T J u)` and
    /// `z_n` alike, `w = (u_n + J z_n) / sqrt(2 (1 + u_n.z_n))` is the normalised
    /// scaling point (`Wbar z_n = Wbar^{-1} u_n`) and `beta^2 = sqrt(u^T J u / z^T J z)`.
    #[inline(always)]
    fn scale(&mut self) -> bool {
        let (nu, nz) = (self.u.jdot(&self.u), self.z.jdot(&self.z));
        if !(nu > 0.0 && nz > 0.0 && self.u.s > 0.0 && self.z.s > 0.0) {
            return false;
        }
        let (ru, rz) = (nu.sqrt(), nz.sqrt());
        let (iu, iz) = (1.0 / ru, 1.0 / rz);
        // u_n . z_n >= 1 for points of K with unit J-norm.
        let g = 1.0 / (2.0 * (1.0 + self.u.dot(&self.z) * iu * iz)).sqrt();
        self.w = self.u.lin_j(iu * g, iz * g, &self.z);
        self.inv_w1 = 1.0 / (1.0 + self.w.s);
        self.inv_beta2 = rz * iu;
        self.beta = (ru * iz).sqrt();
        self.inv_beta = 1.0 / self.beta;
        self.lam = self.w_apply(&self.z);
        true
    }
    /// `W x = beta (w_0 x_0 + w_1.x_1, x_1 + (x_0 + w_1.x_1 / (1 + w_0)) w_1)`.
    #[inline(always)]
    fn w_apply(&self, x: &Soc<D>) -> Soc<D> {
        let t = self.w.wdot(x);
        let f = self.beta * (x.s + t * self.inv_w1);
        let mut r = Soc {
            s: self.beta * (self.w.s * x.s + t),
            w: x.w,
        };
        for i in 0..D {
            r.w[i] = self.beta * x.w[i] + f * self.w.w[i];
        }
        r
    }
    /// `W^{-1} x = beta^{-1} (w_0 x_0 - w_1.x_1, x_1 + (w_1.x_1 / (1 + w_0) - x_0) w_1)`.
    #[inline(always)]
    fn w_inv_apply(&self, x: &Soc<D>) -> Soc<D> {
        let t = self.w.wdot(x);
        let f = self.inv_beta * (t * self.inv_w1 - x.s);
        let mut r = Soc {
            s: self.inv_beta * (self.w.s * x.s - t),
            w: x.w,
        };
        for i in 0..D {
            r.w[i] = self.inv_beta * x.w[i] + f * self.w.w[i];
        }
        r
    }
    /// `W^{-2} x = beta^{-2} (2 p (p.x) - J x)` with `p = J w`.
    #[cfg(test)]
    fn h_apply(&self, x: &Soc<D>) -> Soc<D> {
        let p = self.w.j();
        let ib2 = self.inv_beta2;
        p.lin_j(2.0 * ib2 * p.dot(x), -ib2, x)
    }
}

/// The packing of `x = (C, d)`: entry `p < D (D + 1) / 2` is `C[k][l]` with `k <= l`
/// (row by row), the last `D` entries are `d`. With `E_p = s_p (e_k e_l^T + e_l e_k^T)`,
/// `s_p = 1/2` on the diagonal and `1` off it, `C = sum_p x_p E_p`. The tables are
/// compile-time constants, so the loops over `p` unroll into straight-line code.
struct Pack<const D: usize, const N: usize>;

// Index loops over the compile-time tables: fully unrolled, constant indices.
#[allow(clippy::needless_range_loop, clippy::manual_memcpy)]
impl<const D: usize, const N: usize> Pack<D, N> {
    /// Number of entries of the upper triangle of `C`.
    const NC: usize = D * (D + 1) / 2;
    /// `(k, l)` of entry `p`; the tables stop at `N` so that every instantiation (also
    /// the never-run arms with a mismatched `N`) evaluates.
    const KL: [(usize, usize); N] = {
        let mut t = [(0, 0); N];
        let (mut k, mut p) = (0, 0);
        while k < D {
            let mut l = k;
            while l < D {
                if p < N {
                    t[p] = (k, l);
                }
                p += 1;
                l += 1;
            }
            k += 1;
        }
        t
    };
    /// Whether `N` matches `D` (the caller's dimension dispatch guarantees it).
    const VALID: bool = N == D * (D + 1) / 2 + D;

    #[inline(always)]
    fn unpack(x: &[f64; N]) -> ([[f64; D]; D], [f64; D]) {
        let mut c = [[0.0; D]; D];
        for p in 0..Self::NC {
            let (k, l) = Self::KL[p];
            c[k][l] = x[p];
            c[l][k] = x[p];
        }
        let mut d = [0.0; D];
        for i in 0..D {
            d[i] = x[Self::NC + i];
        }
        (c, d)
    }

    fn pack(c: &SMatrix<f64, D, D>, d: &SVector<f64, D>) -> [f64; N] {
        let mut x = [0.0; N];
        for p in 0..Self::NC {
            let (k, l) = Self::KL[p];
            x[p] = c[(k, l)];
        }
        for i in 0..D {
            x[Self::NC + i] = d[i];
        }
        x
    }

    /// `L x` for the face with normal `a`: `(-a.d, C a)` (without the offset `b`).
    /// `C a` is summed column by column (`C` is symmetric), as vector updates.
    #[inline(always)]
    fn l_apply(a: &[f64; D], c: &[[f64; D]; D], d: &[f64; D]) -> Soc<D> {
        let mut w = [0.0; D];
        let mut s = 0.0;
        for l in 0..D {
            s -= a[l] * d[l];
            for (wk, ck) in w.iter_mut().zip(&c[l]) {
                *wk += ck * a[l];
            }
        }
        Soc {
            s,
            w: SVector::from(w),
        }
    }

    /// `out += r ⊗ a` in the form [`Pack::lt_from_moments`] reads: `y[k][l] += r_w[k]
    /// a[l]` and `sa[l] += r_s a[l]`.
    #[inline(always)]
    fn add_moments(a: &[f64; D], r: &Soc<D>, y: &mut [[f64; D]; D], sa: &mut [f64; D]) {
        for (k, row) in y.iter_mut().enumerate() {
            let rk = r.w[k];
            for (v, al) in row.iter_mut().zip(a) {
                *v += rk * al;
            }
        }
        for (v, al) in sa.iter_mut().zip(a) {
            *v += r.s * al;
        }
    }

    /// `sum_i L_i^T r_i` from the moments `y = sum_i r_w,i a_i^T` and
    /// `sa = sum_i r_s,i a_i`: `y_kl + y_lk` (`y_kk` on the diagonal) and `-sa`.
    fn lt_from_moments(y: &[[f64; D]; D], sa: &[f64; D]) -> [f64; N] {
        let mut out = [0.0; N];
        for p in 0..Self::NC {
            let (k, l) = Self::KL[p];
            out[p] = if k == l { y[k][k] } else { y[k][l] + y[l][k] };
        }
        for j in 0..D {
            out[Self::NC + j] = -sa[j];
        }
        out
    }

    /// `L^T r` for the face with normal `a`: `(E_p a).r_w` on the C-part and `-r_s a`
    /// on the d-part.
    #[inline(always)]
    fn lt(a: &[f64; D], r: &Soc<D>) -> [f64; N] {
        let mut out = [0.0; N];
        for p in 0..Self::NC {
            let (k, l) = Self::KL[p];
            out[p] = if k == l {
                r.w[k] * a[k]
            } else {
                r.w[k] * a[l] + r.w[l] * a[k]
            };
        }
        for j in 0..D {
            out[Self::NC + j] = -r.s * a[j];
        }
        out
    }

    /// `out += L^T r`.
    #[inline(always)]
    fn add_lt(a: &[f64; D], r: &Soc<D>, out: &mut [f64; N]) {
        let q = Self::lt(a, r);
        for (o, v) in out.iter_mut().zip(q) {
            *o += v;
        }
    }

    /// Gradient of `-log det C`: `-tr(Z E_p)` on the C-part, 0 on the d-part.
    fn objective_gradient(z: &[[f64; D]; D]) -> [f64; N] {
        let mut g = [0.0; N];
        for p in 0..Self::NC {
            let (k, l) = Self::KL[p];
            g[p] = if k == l { -z[k][k] } else { -2.0 * z[k][l] };
        }
        g
    }

    /// Adds, on the lower triangle (all the factorisation reads), the Hessian of
    /// `-log det C`, `tr(Z E_p Z E_q) = 2 s_p s_q (Z_lm Z_nk + Z_ln Z_mk)`, and the
    /// `-J` part of `sum_i beta_i^{-2} L_i^T (2 p_i p_i^T - J) L_i` carried by
    /// `S = sum_i beta_i^{-2} a_i a_i^T`: `(E_p a).(E_q a)` weighted, that is
    /// `s_p s_q ([k=m] S_ln + [k=n] S_lm + [l=m] S_kn + [l=n] S_km)`, on the C-block
    /// and `-S` on the d-block (`p = (k, l)`, `q = (m, n)`).
    fn add_structured(mat: &mut [[f64; N]; N], s_mat: &[[f64; D]; D], z: &[[f64; D]; D]) {
        let nc = Self::NC;
        for p in 0..nc {
            let (k, l) = Self::KL[p];
            let sp = if k == l { 0.5 } else { 1.0 };
            for q in 0..=p {
                let (m, n) = Self::KL[q];
                let sq = if m == n { 0.5 } else { 1.0 };
                let mut add = 2.0 * (z[l][m] * z[n][k] + z[l][n] * z[m][k]);
                if k == m {
                    add += s_mat[l][n];
                }
                if k == n {
                    add += s_mat[l][m];
                }
                if l == m {
                    add += s_mat[k][n];
                }
                if l == n {
                    add += s_mat[k][m];
                }
                mat[p][q] += sp * sq * add;
            }
        }
        for i in 0..D {
            for j in 0..=i {
                mat[nc + i][nc + j] -= s_mat[i][j];
            }
        }
    }
}

/// `mat += f q q^T` on the lower triangle (row-major, so each row update is a
/// contiguous axpy).
#[inline(always)]
fn rank_one_lower<const N: usize>(mat: &mut [[f64; N]; N], f: f64, q: &[f64; N]) {
    for (i, row) in mat.iter_mut().enumerate() {
        let fi = f * q[i];
        for (m, &qj) in row[..=i].iter_mut().zip(q) {
            *m += fi * qj;
        }
    }
}

/// `mat += f q q^T + g r r^T` on the lower triangle: two faces per pass over `mat`
/// halve its loads and stores.
#[inline(always)]
fn rank_two_lower<const N: usize>(
    mat: &mut [[f64; N]; N],
    f: f64,
    q: &[f64; N],
    g: f64,
    r: &[f64; N],
) {
    for (i, row) in mat.iter_mut().enumerate() {
        let (fi, gi) = (f * q[i], g * r[i]);
        for ((m, &qj), &rj) in row[..=i].iter_mut().zip(q).zip(r) {
            *m += fi * qj + gi * rj;
        }
    }
}

/// Cholesky factor `L` (lower, row-major) of a symmetric positive definite matrix of
/// which only the lower triangle is read, with the reciprocals of its diagonal.
struct Chol<const N: usize> {
    l: [[f64; N]; N],
    inv_diag: [f64; N],
}

// Triangular index loops of fixed length; the compiler unrolls them.
#[allow(clippy::needless_range_loop)]
impl<const N: usize> Chol<N> {
    /// `None` unless every pivot of `mat + shift I` is positive (as nalgebra's).
    #[inline(always)]
    fn new(mat: &[[f64; N]; N], shift: f64) -> Option<Self> {
        let mut l = [[0.0; N]; N];
        let mut inv_diag = [0.0; N];
        for j in 0..N {
            let mut djj = mat[j][j] + shift;
            for k in 0..j {
                djj -= l[j][k] * l[j][k];
            }
            if djj.is_nan() || djj <= 0.0 {
                return None;
            }
            let r = djj.sqrt();
            l[j][j] = r;
            let inv = 1.0 / r;
            inv_diag[j] = inv;
            for i in j + 1..N {
                let mut s = mat[i][j];
                for k in 0..j {
                    s -= l[i][k] * l[j][k];
                }
                l[i][j] = s * inv;
            }
        }
        Some(Self { l, inv_diag })
    }

    /// `(L L^T)^{-1} b`.
    #[inline(always)]
    fn solve(&self, b: &[f64; N]) -> [f64; N] {
        let mut y = *b;
        for i in 0..N {
            let mut s = y[i];
            for k in 0..i {
                s -= self.l[i][k] * y[k];
            }
            y[i] = s * self.inv_diag[i];
        }
        // Backward substitution by columns of L^T, i.e. rows of L: contiguous.
        for i in (0..N).rev() {
            let xi = y[i] * self.inv_diag[i];
            y[i] = xi;
            for k in 0..i {
                y[k] -= self.l[i][k] * xi;
            }
        }
        y
    }

    fn log_det(&self) -> f64 {
        2.0 * (0..N).map(|i| self.l[i][i].ln()).sum::<f64>()
    }

    /// `(L L^T)^{-1}`, symmetric.
    fn inverse(&self) -> [[f64; N]; N] {
        let mut out = [[0.0; N]; N];
        for j in 0..N {
            let mut e = [0.0; N];
            e[j] = 1.0;
            let col = self.solve(&e);
            for i in 0..N {
                out[i][j] = col[i];
            }
        }
        out
    }
}

/// Cholesky factor of the lower triangle of `mat`, with a growing diagonal shift if
/// rounding made it numerically indefinite (only extremely close to the optimum).
fn factor<const N: usize>(mat: &[[f64; N]; N]) -> Option<Chol<N>> {
    if let Some(ch) = Chol::new(mat, 0.0) {
        return Some(ch);
    }
    let scale = (0..N).map(|i| mat[i][i].abs()).fold(0.0, f64::max);
    let mut shift = 1e-14 * scale;
    for _ in 0..6 {
        if let Some(ch) = Chol::new(mat, shift) {
            return Some(ch);
        }
        shift *= 100.0;
    }
    None
}

fn dot<const N: usize>(x: &[f64; N], y: &[f64; N]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// A certified upper bound on `-log det C - (optimal value)` from the current duals,
/// or `None` if they cannot be made exactly dual feasible. The equality
/// `sum sigma_i a_i = 0` is restored by scaling each `z_i` by `1 + e_i` (which keeps it
/// in the cone for `e_i > -1`), with the least-squares choice `e_i = sigma_i a_i.q`,
/// `(sum sigma_i^2 a_i a_i^T) q = -sum sigma_i a_i`.
fn certificate<const D: usize>(
    faces: &[FaceState<D>],
    a: &[SVector<f64, D>],
    b: &[f64],
    log_det_c: f64,
) -> Option<f64> {
    let mut r = SVector::<f64, D>::zeros();
    let mut m = SMatrix::<f64, D, D>::zeros();
    for (f, ai) in faces.iter().zip(a) {
        r += ai * f.z.s;
        m.ger(f.z.s * f.z.s, ai, ai, 1.0);
    }
    let q = m.cholesky()?.solve(&(-r));
    let mut g = SMatrix::<f64, D, D>::zeros();
    let mut sigma_b = 0.0;
    for ((f, ai), &bi) in faces.iter().zip(a).zip(b) {
        let scale = 1.0 + f.z.s * ai.dot(&q);
        if scale <= 0.0 {
            return None;
        }
        sigma_b += scale * f.z.s * bi;
        // G = -sym(sum a_i y_i^T); symmetrised below.
        g.ger(-scale, ai, &f.z.w, 1.0);
    }
    let g = (g + g.transpose()) * 0.5;
    let log_det_g = 2.0
        * g.cholesky()?
            .l_dirty()
            .diagonal()
            .iter()
            .map(|v| v.ln())
            .sum::<f64>();
    let dual = D as f64 + log_det_g - sigma_b;
    Some((-log_det_c - dual).max(0.0))
}

/// Runs the method from the strictly feasible `(c0, d0)` on faces with unit normals.
/// `N` must equal `D (D + 1) / 2 + D`.
pub(super) fn solve<const D: usize, const N: usize>(
    a: &[SVector<f64, D>],
    b: &[f64],
    c0: SMatrix<f64, D, D>,
    d0: SVector<f64, D>,
    gap_tol: f64,
    max_iterations: usize,
    faces: &mut Vec<FaceState<D>>,
) -> Result<Outcome<D>, MvieError> {
    if !Pack::<D, N>::VALID {
        return Err(MvieError::UnsupportedDimension(D));
    }
    let mf = a.len() as f64;
    let mut x = Pack::<D, N>::pack(&c0, &d0);
    let normal = |ai: &SVector<f64, D>| -> [f64; D] { (*ai).into() };

    // Dual start: the log-barrier's dual estimate z_i = 2 J u_i / (t u_i^T J u_i),
    // with 1/t fitted by least squares to the dual equation.
    faces.clear();
    faces.resize(a.len(), FaceState::default());
    {
        let (c, d) = Pack::<D, N>::unpack(&x);
        let z_c = Chol::new(&c, 0.0)
            .ok_or(MvieError::NonFinite {
                what: "start ellipsoid",
            })?
            .inverse();
        let mut q = [0.0; N];
        for (f, (ai, &bi)) in faces.iter_mut().zip(a.iter().zip(b)) {
            let ai = normal(ai);
            f.u = Pack::<D, N>::l_apply(&ai, &c, &d);
            f.u.s += bi;
            f.z = f.u.j().scale(2.0 / f.u.jdot(&f.u));
            Pack::<D, N>::add_lt(&ai, &f.z, &mut q);
        }
        let fit = dot(&q, &Pack::<D, N>::objective_gradient(&z_c)) / dot(&q, &q);
        let inv_t = if fit > 0.0 && fit.is_finite() {
            fit
        } else {
            D as f64 / (2.0 * mf)
        };
        for f in faces.iter_mut() {
            f.z = f.z.scale(inv_t);
        }
    }

    let mut best_gap = f64::INFINITY;
    let not_converged = |iterations, gap| MvieError::NotConverged { iterations, gap };
    // The factor of C for the current x (the start is positive definite, checked
    // above; every accepted step is checked below).
    let mut ch_c = None;
    // Step length of the previous iteration, whose dual update is still pending.
    let mut alpha_prev = 0.0;
    for iteration in 1..=max_iterations {
        let (c, d) = Pack::<D, N>::unpack(&x);
        let ch_c_now = match ch_c.take() {
            Some(ch) => ch,
            None => Chol::new(&c, 0.0).ok_or(not_converged(iteration, best_gap))?,
        };
        let z_c = ch_c_now.inverse();
        let grad_f = Pack::<D, N>::objective_gradient(&z_c);

        // Scalings, reduced matrix (lower triangle), sum_i L_i^T z_i and the gap.
        let mut mat = [[0.0; N]; N];
        let mut s_mat = [[0.0; D]; D];
        let (mut y_z, mut sa_z) = ([[0.0; D]; D], [0.0; D]);
        let mut gap = 0.0;
        // The rank-one term of an odd face, added together with the next one.
        let mut pending: Option<(f64, [f64; N])> = None;
        for (f, (ai, &bi)) in faces.iter_mut().zip(a.iter().zip(b)) {
            let ai = normal(ai);
            if alpha_prev != 0.0 {
                // The dual step of the previous iteration, dz = W^{-1} dz~, with its
                // scaling (not yet replaced).
                f.z = f.z.axpy(alpha_prev, &f.w_inv_apply(&f.dz));
            }
            f.u = Pack::<D, N>::l_apply(&ai, &c, &d);
            f.u.s += bi;
            if !f.scale() {
                return Err(not_converged(iteration, best_gap));
            }
            gap += f.u.dot(&f.z);
            let ib2 = f.inv_beta2;
            // W^{-2} = beta^{-2} (2 p p^T - J) with p = J w.
            let q = Pack::<D, N>::lt(&ai, &f.w.j());
            match pending.take() {
                Some((f1, q1)) => rank_two_lower(&mut mat, f1, &q1, 2.0 * ib2, &q),
                None => pending = Some((2.0 * ib2, q)),
            }
            for (i, row) in s_mat.iter_mut().enumerate() {
                let fi = ib2 * ai[i];
                for (s, &aj) in row[..=i].iter_mut().zip(&ai) {
                    *s += fi * aj;
                }
            }
            Pack::<D, N>::add_moments(&ai, &f.z, &mut y_z, &mut sa_z);
        }
        if let Some((f1, q1)) = pending {
            rank_one_lower(&mut mat, f1, &q1);
        }
        let ltz = Pack::<D, N>::lt_from_moments(&y_z, &sa_z);
        // add_structured reads both triangles of S; mirror the accumulated lower one.
        for i in 0..D {
            let (upper, lower) = s_mat.split_at_mut(i);
            for (row, &v) in upper.iter_mut().zip(&lower[0]) {
                row[i] = v;
            }
        }
        Pack::<D, N>::add_structured(&mut mat, &s_mat, &z_c);
        let mut resid = grad_f;
        for (r, v) in resid.iter_mut().zip(&ltz) {
            *r -= v;
        }
        if !gap.is_finite() || !mat.iter().flatten().all(|v| v.is_finite()) {
            return Err(MvieError::NonFinite {
                what: "interior-point system",
            });
        }

        let log_det_c = ch_c_now.log_det();
        if gap <= gap_tol
            && let Some(cg) = certificate(faces, a, b, log_det_c)
        {
            best_gap = best_gap.min(cg);
            if cg <= gap_tol {
                return Ok(Outcome {
                    c: SMatrix::<f64, D, D>::from_fn(|i, j| c[i][j]),
                    d: SVector::<f64, D>::from_fn(|i, _| d[i]),
                    log_det: log_det_c,
                    gap: cg,
                    iterations: iteration,
                });
            }
        }

        let ch = factor(&mat).ok_or(not_converged(iteration, best_gap))?;
        let mu = gap / mf;

        // All cone quantities below are in the scaled space (du~ = W^{-1} du,
        // dz~ = W dz), where the linearised complementarity reads
        // lambda o (du~ + dz~) = r_c, and u + a du in K iff lambda + a du~ in K (W is
        // an automorphism of K), so step lengths need no unscaling.
        //
        // Predictor (affine scaling): r_c = -lambda o lambda, so dz~ = -lambda - du~
        // and the right-hand side reduces to -grad f.
        let dx_aff = ch.solve(&grad_f.map(|v| -v));
        let (dc, dd) = Pack::<D, N>::unpack(&dx_aff);
        let (mut alpha_p, mut alpha_d) = (1.0_f64, 1.0_f64);
        // The affine gap sum_i (lam + alpha_p du).(lam + alpha_d dz) is bilinear in the
        // step lengths; its four coefficients are summed on the way.
        let (mut g_ll, mut g_ul, mut g_lz, mut g_uz) = (0.0, 0.0, 0.0, 0.0);
        for (f, ai) in faces.iter_mut().zip(a) {
            let ai = normal(ai);
            f.du = f.w_inv_apply(&Pack::<D, N>::l_apply(&ai, &dc, &dd));
            f.dz = f.lam.scale(-1.0).axpy(-1.0, &f.du);
            alpha_p = f.lam.max_step(&f.du, alpha_p);
            alpha_d = f.lam.max_step(&f.dz, alpha_d);
            g_ll += f.lam.dot(&f.lam);
            g_ul += f.du.dot(&f.lam);
            g_lz += f.lam.dot(&f.dz);
            g_uz += f.du.dot(&f.dz);
        }
        let gap_aff = g_ll + alpha_p * g_ul + alpha_d * g_lz + alpha_p * alpha_d * g_uz;
        // Mehrotra's centring, kept from driving the gap far below the dual residual:
        // psi = r^T M^{-1} r is the residual in objective units, and a gap much below
        // it leaves the iterates at the cone boundary with vanishing steps (seen on
        // slivers, where the start is far from the optimum).
        let psi = dot(&resid, &ch.solve(&resid));
        let sigma = (gap_aff / gap)
            .clamp(0.0, 1.0)
            .powi(3)
            .max((psi / gap).min(1.0));

        // Corrector: r_c = sigma mu e - lambda o lambda - du~_a o dz~_a, and
        // du~ + dz~ = lambda \ r_c =: t~; the right-hand side gains L^T W^{-1} t~.
        let (mut y_t, mut sa_t) = ([[0.0; D]; D], [0.0; D]);
        for (f, ai) in faces.iter_mut().zip(a) {
            let ai = normal(ai);
            let mut rc = f
                .lam
                .jordan(&f.lam)
                .axpy(1.0, &f.du.jordan(&f.dz))
                .scale(-1.0);
            rc.s += sigma * mu;
            f.tz = f.lam.jordan_solve(&rc);
            Pack::<D, N>::add_moments(&ai, &f.w_inv_apply(&f.tz), &mut y_t, &mut sa_t);
        }
        let mut rhs = Pack::<D, N>::lt_from_moments(&y_t, &sa_t);
        for (r, v) in rhs.iter_mut().zip(&resid) {
            *r -= v;
        }
        let dx = ch.solve(&rhs);
        let (dc, dd) = Pack::<D, N>::unpack(&dx);
        let cap = 1.0 / STEP_FRACTION;
        let mut alpha_max = cap;
        for (f, ai) in faces.iter_mut().zip(a) {
            let ai = normal(ai);
            f.du = f.w_inv_apply(&Pack::<D, N>::l_apply(&ai, &dc, &dd));
            f.dz = f.tz.axpy(-1.0, &f.du);
            alpha_max = f.lam.max_step(&f.du, alpha_max);
            alpha_max = f.lam.max_step(&f.dz, alpha_max);
        }
        // One step length for primal and dual: the dual equation couples them through
        // the nonlinear objective. C must stay positive definite, which the faces
        // alone do not enforce (-C satisfies them too).
        let mut alpha = STEP_FRACTION * alpha_max;
        for _ in 0..40 {
            let mut cn = c;
            for (row, drow) in cn.iter_mut().zip(&dc) {
                for (v, dv) in row.iter_mut().zip(drow) {
                    *v += alpha * dv;
                }
            }
            if let Some(ch) = Chol::new(&cn, 0.0) {
                ch_c = Some(ch);
                break;
            }
            alpha *= 0.5;
        }
        if ch_c.is_none() || alpha.is_nan() {
            return Err(not_converged(iteration, best_gap));
        }
        for (xi, di) in x.iter_mut().zip(&dx) {
            *xi += alpha * di;
        }
        // The factor kept in ch_c is of c + alpha dc, which is exactly unpack(x):
        // both add alpha dx_p to x_p, entry by entry.
        // The dual update z += alpha W^{-1} dz~ is applied at the top of the next pass.
        alpha_prev = alpha;
    }
    Err(not_converged(max_iterations, best_gap))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn soc(s: f64, w: [f64; 3]) -> Soc<3> {
        Soc {
            s,
            w: Vector3::from(w),
        }
    }

    fn close(x: &Soc<3>, y: &Soc<3>) -> bool {
        (x.s - y.s).abs() < 1e-12 && (x.w - y.w).norm() < 1e-12
    }

    #[test]
    fn nesterov_todd_scaling_maps_z_and_u_to_the_same_point() {
        let mut f = FaceState::<3> {
            u: soc(2.0, [0.3, -0.5, 1.0]),
            z: soc(0.7, [0.1, 0.2, -0.4]),
            ..FaceState::default()
        };
        assert!(f.scale());
        assert!(close(&f.w_apply(&f.z), &f.w_inv_apply(&f.u)));
        assert!(close(&f.h_apply(&f.u), &f.z));
        let x = soc(0.3, [1.0, -2.0, 0.5]);
        assert!(close(&f.w_inv_apply(&f.w_apply(&x)), &x));
    }

    #[test]
    fn jordan_solve_inverts_the_jordan_product() {
        let l = soc(1.5, [0.2, -0.3, 0.4]);
        let q = soc(-0.7, [1.0, 0.5, -2.0]);
        assert!(close(&l.jordan_solve(&l.jordan(&q)), &q));
    }

    #[test]
    fn max_step_finds_the_cone_boundary() {
        let x = soc(1.0, [0.0, 0.0, 0.0]);
        let dir = soc(0.0, [1.0, 0.0, 0.0]);
        assert!((x.max_step(&dir, 10.0) - 1.0).abs() < 1e-12);
        assert_eq!(x.max_step(&dir, 0.5), 0.5);
        let back = soc(-1.0, [0.0, 0.0, 0.0]);
        assert!((x.max_step(&back, 10.0) - 1.0).abs() < 1e-12);
        assert_eq!(x.max_step(&soc(1.0, [0.5, 0.0, 0.0]), 10.0), 10.0);
    }
}
