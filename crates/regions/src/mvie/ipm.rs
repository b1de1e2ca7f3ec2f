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

use nalgebra::{Cholesky, Const, SMatrix, SVector};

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
    fn dot(&self, o: &Self) -> f64 {
        let mut acc = self.s * o.s;
        for i in 0..D {
            acc += self.w[i] * o.w[i];
        }
        acc
    }
    /// `x^T J y`.
    fn jdot(&self, o: &Self) -> f64 {
        let mut acc = self.s * o.s;
        for i in 0..D {
            acc -= self.w[i] * o.w[i];
        }
        acc
    }
    fn j(&self) -> Self {
        let mut r = *self;
        for i in 0..D {
            r.w[i] = -r.w[i];
        }
        r
    }
    fn scale(&self, f: f64) -> Self {
        let mut r = *self;
        r.s *= f;
        for i in 0..D {
            r.w[i] *= f;
        }
        r
    }
    /// `self + f o`.
    fn axpy(&self, f: f64, o: &Self) -> Self {
        let mut r = *self;
        r.s += f * o.s;
        for i in 0..D {
            r.w[i] += f * o.w[i];
        }
        r
    }
    /// `a self - b J o`, the shape of every scaling product below.
    fn lin_j(&self, a: f64, b: f64, o: &Self) -> Self {
        let mut r = Self {
            s: a * self.s - b * o.s,
            w: self.w,
        };
        for i in 0..D {
            r.w[i] = a * self.w[i] + b * o.w[i];
        }
        r
    }
    fn interior(&self) -> bool {
        self.s > 0.0 && self.jdot(self) > 0.0
    }
    /// Jordan product `x o y = (x.y, x_0 y_1 + y_0 x_1)`.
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
    fn jordan_solve(&self, r: &Self) -> Self {
        let q0 = (self.s * r.s - (self.dot(r) - self.s * r.s)) / self.jdot(self);
        let inv = 1.0 / self.s;
        let mut q = Self { s: q0, w: r.w };
        for i in 0..D {
            q.w[i] = (r.w[i] - self.w[i] * q0) * inv;
        }
        q
    }
    /// `min(cap, largest alpha with self + alpha dir in K)`; `self` strictly inside.
    fn max_step(&self, dir: &Self, cap: f64) -> f64 {
        // K is convex: if the end point is inside, so is the whole segment. This is
        // the common case and needs no square root.
        if self.axpy(cap, dir).interior() {
            return cap;
        }
        // Otherwise the first root of q(alpha) = (x + alpha dx)^T J (x + alpha dx)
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
    /// Nesterov-Todd scaling `W = beta (2 v v^T - J)` with `v^T J v = 1`.
    beta: f64,
    v: Soc<D>,
    /// `W^{-2} = beta^{-2} (2 p p^T - J)`.
    p: Soc<D>,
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
    /// scaling point (`Q_w z_n = u_n`), `beta^2 = sqrt(u^T J u / z^T J z)`, and
    /// `v = (w + e) / sqrt(2 (w_0 + 1))` its square root (`v o v = w`).
    fn scale(&mut self) -> bool {
        let (nu, nz) = (self.u.jdot(&self.u), self.z.jdot(&self.z));
        if !(nu > 0.0 && nz > 0.0 && self.u.s > 0.0 && self.z.s > 0.0) {
            return false;
        }
        let (ru, rz) = (nu.sqrt(), nz.sqrt());
        let un = self.u.scale(1.0 / ru);
        let zn = self.z.scale(1.0 / rz);
        let w = un
            .axpy(1.0, &zn.j())
            .scale(1.0 / (2.0 * (1.0 + un.dot(&zn))).sqrt());
        self.beta = (ru / rz).sqrt();
        self.v = Soc {
            s: w.s + 1.0,
            w: w.w,
        }
        .scale(1.0 / (2.0 * (w.s + 1.0)).sqrt());
        self.p = w.j();
        self.lam = self.w_apply(&self.z);
        true
    }
    /// `W x = beta (2 v (v.x) - J x)`.
    fn w_apply(&self, x: &Soc<D>) -> Soc<D> {
        self.v.lin_j(2.0 * self.beta * self.v.dot(x), self.beta, x)
    }
    /// `W^{-1} x = beta^{-1} (2 J v (J v . x) - J x)`.
    fn w_inv_apply(&self, x: &Soc<D>) -> Soc<D> {
        let jv = self.v.j();
        jv.lin_j(2.0 * jv.dot(x) / self.beta, 1.0 / self.beta, x)
    }
    #[cfg(test)]
    fn h_apply(&self, x: &Soc<D>) -> Soc<D> {
        let ib2 = 1.0 / (self.beta * self.beta);
        self.p.lin_j(2.0 * ib2 * self.p.dot(x), ib2, x)
    }
}

/// Index tables for the upper triangle of `C`: entry `p < D (D + 1) / 2` is `C[k][l]`
/// with `k <= l`, and `E_p` is `e_k e_l^T + e_l e_k^T` (or `e_k e_k^T` on the diagonal).
struct Sym<const N: usize> {
    k: [usize; N],
    l: [usize; N],
    nc: usize,
}

impl<const N: usize> Sym<N> {
    fn new(dim: usize) -> Self {
        let (mut k, mut l) = ([0; N], [0; N]);
        let mut p = 0;
        for i in 0..dim {
            for j in i..dim {
                k[p] = i;
                l[p] = j;
                p += 1;
            }
        }
        Self { k, l, nc: p }
    }

    /// The ordered index pairs `(i, j)` with `E_p = sum e_i e_j^T`.
    fn pairs(&self, p: usize) -> ([(usize, usize); 2], usize) {
        let (k, l) = (self.k[p], self.l[p]);
        if k == l {
            ([(k, k), (k, k)], 1)
        } else {
            ([(k, l), (l, k)], 2)
        }
    }

    fn unpack<const D: usize>(&self, x: &SVector<f64, N>) -> (SMatrix<f64, D, D>, SVector<f64, D>) {
        let mut c = SMatrix::<f64, D, D>::zeros();
        for p in 0..self.nc {
            c[(self.k[p], self.l[p])] = x[p];
            c[(self.l[p], self.k[p])] = x[p];
        }
        (c, SVector::<f64, D>::from_fn(|i, _| x[self.nc + i]))
    }

    fn pack<const D: usize>(&self, c: &SMatrix<f64, D, D>, d: &SVector<f64, D>) -> SVector<f64, N> {
        let mut x = SVector::<f64, N>::zeros();
        for p in 0..self.nc {
            x[p] = c[(self.k[p], self.l[p])];
        }
        for i in 0..D {
            x[self.nc + i] = d[i];
        }
        x
    }

    /// `out += L^T r` for the face with normal `a`: `(E_p a).r_w` on the C-part and
    /// `-r_s a` on the d-part.
    fn add_lt<const D: usize>(&self, a: &SVector<f64, D>, r: &Soc<D>, out: &mut SVector<f64, N>) {
        for p in 0..self.nc {
            let (k, l) = (self.k[p], self.l[p]);
            out[p] += if k == l {
                r.w[k] * a[k]
            } else {
                r.w[k] * a[l] + r.w[l] * a[k]
            };
        }
        for j in 0..D {
            out[self.nc + j] -= r.s * a[j];
        }
    }

    /// Gradient of `-log det C`: `-tr(Z E_p)` on the C-part, 0 on the d-part.
    fn objective_gradient<const D: usize>(&self, z: &SMatrix<f64, D, D>) -> SVector<f64, N> {
        let mut g = SVector::<f64, N>::zeros();
        for p in 0..self.nc {
            let (k, l) = (self.k[p], self.l[p]);
            g[p] = if k == l { -z[(k, k)] } else { -2.0 * z[(k, l)] };
        }
        g
    }

    /// Adds, on the lower triangle (all a Cholesky factorisation reads), the Hessian of
    /// `-log det C`, `tr(Z E_p Z E_q)`, and the `-J` part of `sum_i beta_i^{-2} L_i^T
    /// (2 p_i p_i^T - J) L_i` carried by `S = sum_i beta_i^{-2} a_i a_i^T`:
    /// `(E_p a).(E_q a)` on the C-block and `-a a^T` on the d-block.
    fn add_structured<const D: usize>(
        &self,
        mat: &mut SMatrix<f64, N, N>,
        s_mat: &SMatrix<f64, D, D>,
        z: &SMatrix<f64, D, D>,
    ) {
        let nc = self.nc;
        for q in 0..nc {
            let (pq, nq) = self.pairs(q);
            for p in q..nc {
                let (pp, np) = self.pairs(p);
                let mut add = 0.0;
                for &(i, j) in &pp[..np] {
                    for &(u, v) in &pq[..nq] {
                        add += z[(v, i)] * z[(j, u)];
                        if i == u {
                            add += s_mat[(j, v)];
                        }
                    }
                }
                mat[(p, q)] += add;
            }
        }
        for j in 0..D {
            for i in j..D {
                mat[(nc + i, nc + j)] -= s_mat[(i, j)];
            }
        }
    }
}

/// `mat += f q q^T` on the lower triangle.
fn rank_one_lower<const N: usize>(mat: &mut SMatrix<f64, N, N>, f: f64, q: &SVector<f64, N>) {
    for j in 0..N {
        let fj = f * q[j];
        for i in j..N {
            mat[(i, j)] += fj * q[i];
        }
    }
}

fn log_det_chol<const D: usize>(ch: &Cholesky<f64, Const<D>>) -> f64 {
    2.0 * ch.l_dirty().diagonal().iter().map(|v| v.ln()).sum::<f64>()
}

/// Cholesky factor of the lower triangle of `mat`, with a growing diagonal shift if
/// rounding made it numerically indefinite (only extremely close to the optimum).
fn factor<const N: usize>(mat: &SMatrix<f64, N, N>) -> Option<Cholesky<f64, Const<N>>> {
    if let Some(ch) = Cholesky::new(*mat) {
        return Some(ch);
    }
    let scale = (0..N).map(|i| mat[(i, i)].abs()).fold(0.0, f64::max);
    let mut shift = 1e-14 * scale;
    for _ in 0..6 {
        let mut m = *mat;
        for i in 0..N {
            m[(i, i)] += shift;
        }
        if let Some(ch) = Cholesky::new(m) {
            return Some(ch);
        }
        shift *= 100.0;
    }
    None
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
    let dual = D as f64 + log_det_chol(&g.cholesky()?) - sigma_b;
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
    debug_assert_eq!(N, D * (D + 1) / 2 + D);
    let sym = Sym::<N>::new(D);
    let mf = a.len() as f64;
    let mut x = sym.pack(&c0, &d0);

    // Dual start: the log-barrier's dual estimate z_i = 2 J u_i / (t u_i^T J u_i),
    // with 1/t fitted by least squares to the dual equation.
    faces.clear();
    faces.resize(a.len(), FaceState::default());
    {
        let z_c = c0
            .cholesky()
            .ok_or(MvieError::NonFinite {
                what: "start ellipsoid",
            })?
            .inverse();
        let mut q = SVector::<f64, N>::zeros();
        for (f, (ai, &bi)) in faces.iter_mut().zip(a.iter().zip(b)) {
            f.u = Soc {
                s: bi - ai.dot(&d0),
                w: c0 * ai,
            };
            f.z = f.u.j().scale(2.0 / f.u.jdot(&f.u));
            sym.add_lt(ai, &f.z, &mut q);
        }
        let fit = q.dot(&sym.objective_gradient(&z_c)) / q.norm_squared();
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
    for iteration in 1..=max_iterations {
        let (c, d) = sym.unpack::<D>(&x);
        // Invariant: the start and every accepted step have C > 0 (checked below), so
        // this fails only on rounding pathologies.
        let ch_c = c.cholesky().ok_or(not_converged(iteration, best_gap))?;
        let z_c = ch_c.inverse();
        let grad_f = sym.objective_gradient(&z_c);

        // Scalings, reduced matrix (lower triangle), sum_i L_i^T z_i and the gap.
        let mut mat = SMatrix::<f64, N, N>::zeros();
        let mut s_mat = SMatrix::<f64, D, D>::zeros();
        let mut ltz = SVector::<f64, N>::zeros();
        let mut qv = SVector::<f64, N>::zeros();
        let mut gap = 0.0;
        for (f, (ai, &bi)) in faces.iter_mut().zip(a.iter().zip(b)) {
            f.u = Soc {
                s: bi - ai.dot(&d),
                w: c * ai,
            };
            if !f.scale() {
                return Err(not_converged(iteration, best_gap));
            }
            gap += f.u.dot(&f.z);
            let ib2 = 1.0 / (f.beta * f.beta);
            qv.fill(0.0);
            sym.add_lt(ai, &f.p, &mut qv);
            rank_one_lower(&mut mat, 2.0 * ib2, &qv);
            s_mat.ger(ib2, ai, ai, 1.0);
            sym.add_lt(ai, &f.z, &mut ltz);
        }
        sym.add_structured(&mut mat, &s_mat, &z_c);
        let resid = grad_f - ltz;
        if !gap.is_finite() || !mat.iter().all(|v| v.is_finite()) {
            return Err(MvieError::NonFinite {
                what: "interior-point system",
            });
        }

        if gap <= gap_tol
            && let Some(cg) = certificate(faces, a, b, log_det_chol(&ch_c))
        {
            best_gap = best_gap.min(cg);
            if cg <= gap_tol {
                let log_det = log_det_chol(&ch_c);
                return Ok(Outcome {
                    c,
                    d,
                    log_det,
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
        let dx_aff = ch.solve(&(-grad_f));
        let (dc, dd) = sym.unpack::<D>(&dx_aff);
        let (mut alpha_p, mut alpha_d) = (1.0_f64, 1.0_f64);
        for (f, ai) in faces.iter_mut().zip(a) {
            f.du = f.w_inv_apply(&Soc {
                s: -ai.dot(&dd),
                w: dc * ai,
            });
            f.dz = f.lam.scale(-1.0).axpy(-1.0, &f.du);
            alpha_p = f.lam.max_step(&f.du, alpha_p);
            alpha_d = f.lam.max_step(&f.dz, alpha_d);
        }
        let gap_aff: f64 = faces
            .iter()
            .map(|f| f.lam.axpy(alpha_p, &f.du).dot(&f.lam.axpy(alpha_d, &f.dz)))
            .sum();
        // Mehrotra's centring, kept from driving the gap far below the dual residual:
        // psi = r^T M^{-1} r is the residual in objective units, and a gap much below
        // it leaves the iterates at the cone boundary with vanishing steps (seen on
        // slivers, where the start is far from the optimum).
        let psi = resid.dot(&ch.solve(&resid));
        let sigma = (gap_aff / gap)
            .clamp(0.0, 1.0)
            .powi(3)
            .max((psi / gap).min(1.0));

        // Corrector: r_c = sigma mu e - lambda o lambda - du~_a o dz~_a, and
        // du~ + dz~ = lambda \ r_c =: t~; the right-hand side gains L^T W^{-1} t~.
        let mut rhs = -resid;
        for (f, ai) in faces.iter_mut().zip(a) {
            let rc = Soc {
                s: sigma * mu,
                w: SVector::zeros(),
            }
            .axpy(-1.0, &f.lam.jordan(&f.lam))
            .axpy(-1.0, &f.du.jordan(&f.dz));
            f.tz = f.lam.jordan_solve(&rc);
            sym.add_lt(ai, &f.w_inv_apply(&f.tz), &mut rhs);
        }
        let dx = ch.solve(&rhs);
        let (dc, dd) = sym.unpack::<D>(&dx);
        let cap = 1.0 / STEP_FRACTION;
        let mut alpha_max = cap;
        for (f, ai) in faces.iter_mut().zip(a) {
            f.du = f.w_inv_apply(&Soc {
                s: -ai.dot(&dd),
                w: dc * ai,
            });
            f.dz = f.tz.axpy(-1.0, &f.du);
            alpha_max = f.lam.max_step(&f.du, alpha_max);
            alpha_max = f.lam.max_step(&f.dz, alpha_max);
        }
        // One step length for primal and dual: the dual equation couples them through
        // the nonlinear objective. C must stay positive definite, which the faces
        // alone do not enforce (-C satisfies them too).
        let mut alpha = STEP_FRACTION * alpha_max;
        let mut accepted = false;
        for _ in 0..40 {
            let (cn, _) = sym.unpack::<D>(&(x + dx * alpha));
            if cn.cholesky().is_some() {
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted || alpha.is_nan() {
            return Err(not_converged(iteration, best_gap));
        }
        x += dx * alpha;
        for f in faces.iter_mut() {
            // dz = W^{-1} dz~.
            f.z = f.z.axpy(alpha, &f.w_inv_apply(&f.dz));
        }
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
