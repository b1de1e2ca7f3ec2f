//! Maximum-volume inscribed ellipsoid (MVIE) of a polytope, and its Chebyshev centre.
//!
//! The thesis measures the size of an obstacle-free convex region `P` (and of the
//! intersection of two agents' regions) by `det C` of the largest ellipsoid
//! `E = {C u + d : |u| <= 1}` inside it (section 2-1-2, "Obstacle Free Convex Space";
//! section 4-3-1, "Computation Intersection Graph"), and the IRIS-style region growth
//! alternates separating hyperplanes with this ellipsoid (section 4-2-3). With
//! `P = {x : a_i . x <= b_i}` it is the determinant-maximisation problem
//!
//! ```text
//!     maximise  log det C   s.t.  |C a_i| + a_i . d <= b_i  for every face i
//! ```
//!
//! (Boyd & Vandenberghe 2004, 8.4.2; Vandenberghe, Boyd & Wu 1998). It is the hot spot
//! of the controller, so instead of a general conic solver this module uses a
//! specialised primal-dual interior-point method on the `D (D + 1) / 2 + D` unknowns of
//! `(C, d)` with fixed-size linear algebra and a certified duality gap (submodule
//! `ipm`), preceded by two small linear programs (submodule `lp`):
//!
//! 1. the Chebyshev centre, the largest inscribed ball, whose radius decides emptiness
//!    and whose concentric ball of 0.8 times the radius is the strictly interior
//!    starting point (phase I); a usable warm start replaces this step;
//! 2. boundedness: the normals must positively span `R^D` (equivalently the recession
//!    cone is `{0}`). The Chebyshev LP usually certifies this on its own; otherwise a
//!    Stiemke-type LP (`lambda_i >= s > 0`, `sum lambda_i a_i = 0`) plus a rank test
//!    decides it.
//!
//! The interior-point method works on faces translated and scaled so that the start is
//! the origin and the nearest face is at distance about 1, which keeps its numbers of
//! order one whatever the units and the position of the region.

mod ipm;
mod lp;

use geom::{Ellipsoid, HPolytope};
use nalgebra::{SMatrix, SVector};
use thiserror::Error;

use lp::{LpStatus, Tableau};

/// Why no ellipsoid could be computed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MvieError {
    /// No faces, or faces that do not enclose a bounded set (a half-space, a slab, a
    /// cylinder, a cone): the inscribed ellipsoids have unbounded volume.
    #[error("polytope is unbounded")]
    Unbounded,
    /// Empty, or with no interior: the largest inscribed ball has radius `radius`
    /// (negative when empty), at most the tolerance. Callers treat this as size 0.
    #[error("polytope has no interior (Chebyshev radius {radius:e})")]
    Empty { radius: f64 },
    /// A NaN or infinity in the input (or, on pathological input, in the iteration).
    #[error("non-finite value in {what}")]
    NonFinite { what: &'static str },
    /// The iteration cap was reached; `gap` is the best certified duality gap found.
    #[error("not converged after {iterations} iterations (certified gap {gap:e})")]
    NotConverged { iterations: usize, gap: f64 },
    /// Only dimensions 1 to 4 are instantiated (position-time space is 4).
    #[error("dimension {0} is not supported (1 to 4 are)")]
    UnsupportedDimension(usize),
    /// The Chebyshev LP's ball crosses a face by `violation` (in the polytope's units),
    /// more than rounding explains, even after its tableau was rebuilt from the data.
    /// A wrong radius would call a region empty, so this is an error, never a size.
    #[error("Chebyshev LP not certified (violation {violation:e})")]
    Uncertified { violation: f64 },
}

/// Tolerances of [`mvie_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MvieOptions {
    /// Stop once the certified duality gap on `log det C` is at most this (absolute).
    pub gap_tol: f64,
    /// A Chebyshev radius at or below this (in the polytope's units) means
    /// [`MvieError::Empty`].
    pub min_radius: f64,
    /// Cap on iterations of the interior-point method.
    pub max_iterations: usize,
}

impl Default for MvieOptions {
    fn default() -> Self {
        Self {
            gap_tol: 1e-9,
            min_radius: 1e-9,
            max_iterations: 200,
        }
    }
}

/// The maximum-volume inscribed ellipsoid of a polytope.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mvie<const D: usize> {
    pub ellipsoid: Ellipsoid<D>,
    /// `log det C`, within `gap` below the optimum.
    pub log_det: f64,
    /// Certified upper bound on `optimal log det - log_det`.
    pub gap: f64,
    /// Iterations of the interior-point method (one factorisation each).
    pub iterations: usize,
}

/// The largest ball `{x : |x - centre| <= radius}` inside a polytope.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChebyshevBall<const D: usize> {
    pub centre: SVector<f64, D>,
    /// Negative when the polytope is empty: then `-radius` is the smallest uniform
    /// relaxation of the offsets that makes it non-empty.
    pub radius: f64,
}

/// How far the Chebyshev ball may cross a face, relative to the largest offset, and
/// how negative a weight may be, before the tableau is rebuilt from the data.
const CERTIFICATE_TOL: f64 = 1e-9;
/// A ball still crossing a face by more than this (relative to the largest offset)
/// after the rebuilds is refused rather than shrunk to fit.
const CROSSING_REFUSED: f64 = 1e-5;
/// Rebuilds of the Chebyshev tableau from the data before its answer is refused.
const REINVERSIONS: usize = 3;

/// A normalised start: translation `x0`, scale `r` and `C'` (with `d' = 0`).
type Start<const D: usize> = (SVector<f64, D>, f64, SMatrix<f64, D, D>);

/// Reusable buffers: after the first call with the largest face count, [`mvie`] and
/// [`chebyshev_centre`] allocate nothing.
#[derive(Debug, Clone, Default)]
pub struct MvieWorkspace<const D: usize> {
    a: Vec<SVector<f64, D>>,
    b: Vec<f64>,
    lp: Tableau,
    faces: Vec<ipm::FaceState<D>>,
}

impl<const D: usize> MvieWorkspace<D> {
    pub fn new() -> Self {
        Self {
            a: Vec::new(),
            b: Vec::new(),
            lp: Tableau::default(),
            faces: Vec::new(),
        }
    }

    /// Copies the faces with unit normals. Rows `0 . x <= b` are dropped when `b >= 0`
    /// (they hold everywhere) and make the set empty when `b < 0`.
    fn load(&mut self, poly: &HPolytope<D>) -> Result<(), MvieError> {
        self.a.clear();
        self.b.clear();
        for (a, b) in poly.faces() {
            if !b.is_finite() || !a.iter().all(|v| v.is_finite()) {
                return Err(MvieError::NonFinite { what: "polytope" });
            }
            let n = a.norm();
            if n <= f64::EPSILON {
                if b < 0.0 {
                    return Err(MvieError::Empty {
                        radius: f64::NEG_INFINITY,
                    });
                }
                continue;
            }
            self.a.push(a / n);
            self.b.push(b / n);
        }
        Ok(())
    }

    /// Chebyshev LP on the loaded faces, through its dual
    /// `min b.lambda s.t. sum lambda_i a_i = 0, sum lambda_i = 1, lambda >= 0`, whose
    /// simplex multipliers are `(centre, radius)`. Also returns whether the optimal
    /// basis certifies boundedness: `D + 1` strictly positive weights on affinely
    /// independent normals with `sum lambda_i a_i = 0` leave no recession direction.
    fn chebyshev(&mut self) -> Result<(ChebyshevBall<D>, bool), MvieError> {
        let m = self.a.len();
        if m == 0 {
            return Err(MvieError::Unbounded);
        }
        self.lp.reset(D + 1, m);
        for (j, aj) in self.a.iter().enumerate() {
            for r in 0..D {
                self.lp.set(r, j, aj[r]);
            }
            self.lp.set(D, j, 1.0);
        }
        let b = &self.b;
        match self.lp.solve(|j| b[j]) {
            Ok(_) => {}
            // The dual is infeasible: 0 is not in the hull of the normals, so balls of
            // any radius fit.
            Err(LpStatus::Infeasible) => return Err(MvieError::Unbounded),
            // The primal (centre, radius) is always feasible, so only rounding gets here.
            Err(LpStatus::Unbounded) => {
                return Err(MvieError::Empty {
                    radius: f64::NEG_INFINITY,
                });
            }
            Err(LpStatus::PivotCap) => {
                return Err(MvieError::NotConverged {
                    iterations: 0,
                    gap: f64::INFINITY,
                });
            }
        }
        // The certificate: the ball lies inside every face (primal feasibility) and the
        // weights are non-negative (dual feasibility). A basis found through a long
        // chain of pivots may fail it by rounding: the tableau is then rebuilt from
        // the data for that basis and pivoted on, a few times at most. A ball still
        // crossing a face by a rounding error is shrunk by it, so the ball returned is
        // inside every face; one crossing by more is refused.
        let scale = self.b.iter().fold(1.0f64, |s, b| s.max(b.abs()));
        let holds = |crossing: f64, negative: f64| {
            crossing <= CERTIFICATE_TOL * scale && negative <= CERTIFICATE_TOL
        };
        let mut ball = self.ball_and_errors();
        for _ in 0..REINVERSIONS {
            if ball.as_ref().is_ok_and(|&(_, c, n)| holds(c, n)) {
                break;
            }
            if self.lp.reinvert(|j| b[j]).is_err() {
                break;
            }
            ball = self.ball_and_errors();
        }
        let (mut ball, crossing, _) = ball?;
        if crossing > CROSSING_REFUSED * scale {
            return Err(MvieError::Uncertified {
                violation: crossing,
            });
        }
        ball.radius -= crossing.max(0.0);
        let cols = self.lp.cols();
        let certified = self.lp.basic_values().all(|(j, v)| j < cols && v > 1e-9);
        Ok((ball, certified))
    }

    /// The ball of the LP's current multipliers, how far it crosses the faces at most
    /// and how negative its most negative weight is (both `<= 0` when exact).
    fn ball_and_errors(&self) -> Result<(ChebyshevBall<D>, f64, f64), MvieError> {
        let centre = SVector::<f64, D>::from_fn(|i, _| self.lp.dual(i));
        let radius = self.lp.dual(D);
        if !radius.is_finite() || !centre.iter().all(|v| v.is_finite()) {
            return Err(MvieError::NonFinite {
                what: "Chebyshev centre",
            });
        }
        let crossing = self
            .a
            .iter()
            .zip(&self.b)
            .map(|(a, b)| a.dot(&centre) + radius - b)
            .fold(f64::NEG_INFINITY, f64::max);
        let negative = self
            .lp
            .basic_values()
            .map(|(_, v)| -v)
            .fold(f64::NEG_INFINITY, f64::max);
        Ok((ChebyshevBall { centre, radius }, crossing, negative))
    }

    /// Whether the loaded normals positively span `R^D`, i.e. the polytope (if not
    /// empty) is bounded: they span `R^D` and some `lambda > 0` has
    /// `sum lambda_i a_i = 0` (Stiemke's alternative). The LP maximises the smallest
    /// weight `s` with `lambda_i = mu_i + s`, `mu >= 0`, `sum lambda_i = 1`.
    fn positively_spanning(&mut self) -> Result<bool, MvieError> {
        let m = self.a.len();
        let gram = self
            .a
            .iter()
            .fold(SMatrix::<f64, D, D>::zeros(), |g, a| g + a * a.transpose());
        if (gram - SMatrix::<f64, D, D>::identity() * 1e-10)
            .cholesky()
            .is_none()
        {
            return Ok(false);
        }
        self.lp.reset(D + 1, m + 1);
        let mut sum = SVector::<f64, D>::zeros();
        for (j, aj) in self.a.iter().enumerate() {
            for r in 0..D {
                self.lp.set(r, j, aj[r]);
            }
            self.lp.set(D, j, 1.0);
            sum += aj;
        }
        for r in 0..D {
            self.lp.set(r, m, sum[r]);
        }
        self.lp.set(D, m, m as f64);
        match self.lp.solve(|j| if j == m { -1.0 } else { 0.0 }) {
            Ok(v) => Ok(-v > 1e-10),
            Err(LpStatus::Infeasible | LpStatus::Unbounded) => Ok(false),
            Err(LpStatus::PivotCap) => Err(MvieError::NotConverged {
                iterations: 0,
                gap: f64::INFINITY,
            }),
        }
    }

    /// Normalised start from a warm-start ellipsoid, if it is usable: returns the
    /// translation `x0`, scale `r` and the start `(C', 0)` in normalised coordinates.
    /// `E` is scaled about its centre to at most 90% of the largest feasible scale, so
    /// an ellipsoid that touches faces becomes strictly interior.
    fn warm_start(&self, e: &Ellipsoid<D>, min_radius: f64) -> Result<Option<Start<D>>, MvieError> {
        if !e.c.iter().chain(e.d.iter()).all(|v| v.is_finite()) {
            return Err(MvieError::NonFinite { what: "warm start" });
        }
        let c = (e.c + e.c.transpose()) * 0.5;
        if c.cholesky().is_none() {
            return Ok(None);
        }
        let mut r = f64::INFINITY;
        let mut theta_max = f64::INFINITY;
        for (a, &b) in self.a.iter().zip(&self.b) {
            let slack = b - a.dot(&e.d);
            r = r.min(slack);
            theta_max = theta_max.min(slack / (c * a).norm());
        }
        // The ball of radius r about the centre is inside, so r > min_radius also
        // settles emptiness; otherwise the Chebyshev path decides.
        if r <= min_radius || theta_max < 0.5 {
            return Ok(None);
        }
        let theta = (0.9 * theta_max).min(1.0);
        Ok(Some((e.d, r, c * (theta / r))))
    }
}

/// The Chebyshev centre and radius of `poly` (largest inscribed ball), by a small
/// simplex LP. It does not test boundedness: a slab has a finite radius. Errors:
/// [`MvieError::Unbounded`] when balls of any radius fit (including no faces),
/// [`MvieError::NonFinite`] on NaN or infinite input, [`MvieError::Uncertified`] when
/// the LP's ball crosses a face beyond rounding. An empty polytope gives a
/// negative radius rather than an error, so callers can use `radius <= tol` as a
/// quick emptiness test.
pub fn chebyshev_centre<const D: usize>(
    poly: &HPolytope<D>,
    ws: &mut MvieWorkspace<D>,
) -> Result<ChebyshevBall<D>, MvieError> {
    ws.load(poly)?;
    ws.chebyshev().map(|(ball, _)| ball)
}

/// The maximum-volume inscribed ellipsoid of `poly` with default [`MvieOptions`]
/// (`log det C` within `1e-9` of the optimum). `warm_start`, typically the previous
/// region-growth iterate, is used when it is (after slight shrinking) strictly inside
/// and otherwise ignored. See [`mvie_with`].
pub fn mvie<const D: usize>(
    poly: &HPolytope<D>,
    ws: &mut MvieWorkspace<D>,
    warm_start: Option<&Ellipsoid<D>>,
) -> Result<Mvie<D>, MvieError> {
    mvie_with(poly, ws, warm_start, &MvieOptions::default())
}

/// The maximum-volume inscribed ellipsoid of `poly` (module doc). Errors:
/// [`MvieError::Unbounded`] for no faces or an unbounded set, [`MvieError::Empty`] when
/// the Chebyshev radius is at most `opts.min_radius`, [`MvieError::NonFinite`] for NaN
/// or infinite input, [`MvieError::NotConverged`] at the iteration cap,
/// [`MvieError::Uncertified`] when the Chebyshev LP's answer fails its check.
pub fn mvie_with<const D: usize>(
    poly: &HPolytope<D>,
    ws: &mut MvieWorkspace<D>,
    warm_start: Option<&Ellipsoid<D>>,
    opts: &MvieOptions,
) -> Result<Mvie<D>, MvieError> {
    if !(1..=4).contains(&D) {
        return Err(MvieError::UnsupportedDimension(D));
    }
    ws.load(poly)?;
    if ws.a.is_empty() {
        return Err(MvieError::Unbounded);
    }
    let warm = match warm_start {
        Some(e) => ws.warm_start(e, opts.min_radius)?,
        None => None,
    };
    let (x0, r, c_start) = match warm {
        Some(start) => {
            if !ws.positively_spanning()? {
                return Err(MvieError::Unbounded);
            }
            start
        }
        None => {
            let (ball, certified) = ws.chebyshev()?;
            if ball.radius <= opts.min_radius {
                return Err(MvieError::Empty {
                    radius: ball.radius,
                });
            }
            if !certified && !ws.positively_spanning()? {
                return Err(MvieError::Unbounded);
            }
            // A ball of 0.8 times the radius is strictly inside with slack 0.2 r on
            // every face; starting closer to the faces shortens the path (measured).
            (
                ball.centre,
                ball.radius,
                SMatrix::<f64, D, D>::identity() * 0.8,
            )
        }
    };
    // Normalise: x = x0 + r x', so the faces become a_i . x' <= (b_i - a_i . x0) / r.
    for (a, b) in ws.a.iter().zip(ws.b.iter_mut()) {
        *b = (*b - a.dot(&x0)) / r;
    }
    let d_start = SVector::<f64, D>::zeros();
    let (a, b, faces) = (&ws.a[..], &ws.b[..], &mut ws.faces);
    let (tol, cap) = (opts.gap_tol, opts.max_iterations);
    // N = D (D + 1) / 2 + D unknowns; only the arm matching D ever runs.
    let out = match D {
        1 => ipm::solve::<D, 2>(a, b, c_start, d_start, tol, cap, faces),
        2 => ipm::solve::<D, 5>(a, b, c_start, d_start, tol, cap, faces),
        3 => ipm::solve::<D, 9>(a, b, c_start, d_start, tol, cap, faces),
        4 => ipm::solve::<D, 14>(a, b, c_start, d_start, tol, cap, faces),
        _ => Err(MvieError::UnsupportedDimension(D)),
    }?;
    let c = out.c * r;
    let d = x0 + out.d * r;
    Ok(Mvie {
        ellipsoid: Ellipsoid { c, d },
        log_det: out.log_det + D as f64 * r.ln(),
        gap: out.gap,
        iterations: out.iterations,
    })
}
