//! The IRIS loop that grows a convex region in position-time, alternating separating
//! hyperplanes and the maximum-volume inscribed ellipsoid (thesis 4-2-3), with the
//! goal-direction stopping rule of the thesis's reference [2]: the region must keep
//! containing the seed points, otherwise the previous iterate is the answer.

use geom::{Ellipsoid, HPolytope, Vec4};
use nalgebra::Matrix4;
use serde::Serialize;
use thiserror::Error;

use crate::mvie::{MvieError, MvieOptions, MvieWorkspace, mvie_with};
use crate::separation::{
    ObstacleVertices, SeparationError, SeparationWorkspace, segment_clearance,
    separating_hyperplanes,
};

/// When to stop growing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct InflationSettings {
    /// Upper bound on IRIS iterations.
    pub max_iterations: usize,
    /// Stop when `det C` grows by less than this fraction (IRIS's default is 2 %).
    pub growth_tolerance: f64,
    /// How far (a distance) a seed point may lie outside a face and still count as inside.
    pub seed_tolerance: f64,
    /// Certified gap on `log det C` of each inflation step's MVIE. Growth is judged at
    /// `growth_tolerance` (2 %, i.e. 0.02 in log det), so 1e-6 is ample and saves
    /// interior-point iterations over the 1e-9 of a stand-alone MVIE.
    pub mvie_gap: f64,
    /// Largest half-width of the seed ellipsoid across the segment between its seed
    /// points; it is narrowed to half the segment's clearance from the obstacles.
    pub seed_width: f64,
}

impl Default for InflationSettings {
    fn default() -> Self {
        Self {
            max_iterations: 12,
            growth_tolerance: 0.02,
            seed_tolerance: 1e-9,
            mvie_gap: 1e-6,
            seed_width: 0.05,
        }
    }
}

/// A grown region: the polytope, its maximum-volume inscribed ellipsoid and how many
/// IRIS iterations it took.
#[derive(Debug, Clone)]
pub struct Inflated {
    pub polytope: HPolytope<4>,
    pub ellipsoid: Ellipsoid<4>,
    pub iterations: usize,
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum InflationError {
    /// Already the first polytope misses a seed point: the seeds cannot share an
    /// obstacle-free convex region with this seed ellipsoid (thesis 4-2-3: relax).
    #[error("the first region does not contain seed point {seed}")]
    SeedsExcluded { seed: usize },
    #[error(transparent)]
    Separation(#[from] SeparationError),
    #[error(transparent)]
    Mvie(#[from] MvieError),
    #[error("no seed point given")]
    NoSeeds,
}

/// Buffers reused across inflations.
#[derive(Debug, Default)]
pub struct InflationWorkspace {
    pub separation: SeparationWorkspace,
    pub mvie: MvieWorkspace<4>,
    current: HPolytope<4>,
    previous: HPolytope<4>,
}

impl InflationWorkspace {
    pub fn new() -> Self {
        Self::default()
    }
}

/// The seed ellipsoid through two points (thesis 4-2-3, "the smallest ellipsoid that
/// contains the defining points"): centred between them, its long semi-axis reaching
/// both, of half-width `width` across. Coincident points give a ball of radius `width`.
pub fn seed_ellipsoid(p1: &Vec4, p2: &Vec4, width: f64) -> Ellipsoid<4> {
    let centre = (p1 + p2) / 2.0;
    let half_len = (p2 - p1).norm() / 2.0;
    if half_len <= width {
        return Ellipsoid::ball(centre, width.max(half_len));
    }
    let u = (p2 - p1) / (2.0 * half_len);
    let uu = u * u.transpose();
    // A hair longer than the segment so that both seeds are strictly inside.
    let c = uu * (half_len * (1.0 + 1e-6)) + (Matrix4::identity() - uu) * width;
    Ellipsoid { c, d: centre }
}

/// The seed ellipsoid through `p1` and `p2` kept clear of the obstacles: its half-width
/// is `max_width`, or half the segment's clearance where that is smaller (down to
/// `1e-4`: a segment that touches an obstacle cannot seed a region, and the first
/// iteration will say so).
pub fn clear_seed_ellipsoid(
    p1: &Vec4,
    p2: &Vec4,
    max_width: f64,
    obstacles: &ObstacleVertices,
    ws: &mut InflationWorkspace,
) -> Result<(Ellipsoid<4>, f64), InflationError> {
    let clearance = segment_clearance(p1, p2, obstacles, &mut ws.separation)?;
    let width = max_width.min(0.5 * clearance).max(1e-4);
    Ok((seed_ellipsoid(p1, p2, width), width))
}

/// The points that define the seed ellipsoid of [`seed_ellipsoid`] (thesis 4-2-3): the
/// two seed points and, around the centre, the ends of its three short semi-axes. The
/// region must keep all of them, so that it keeps the whole seed ellipsoid's band
/// around the goal direction and does not rotate away from it as it grows.
pub fn seed_ellipsoid_points(p1: &Vec4, p2: &Vec4, width: f64) -> [Vec4; 8] {
    let centre = (p1 + p2) / 2.0;
    let axis = p2 - p1;
    let mut out = [*p1, *p2, centre, centre, centre, centre, centre, centre];
    let Some(u) = axis.try_normalize(1e-12) else {
        return out;
    };
    // An orthonormal basis of the axis's complement by Gram-Schmidt on the coordinate
    // axes, skipping the one most parallel to the axis.
    let skip = (0..4)
        .max_by(|&i, &j| u[i].abs().total_cmp(&u[j].abs()))
        .unwrap_or(0);
    let mut basis: [Vec4; 3] = [Vec4::zeros(); 3];
    for (k, i) in (0..4).filter(|&i| i != skip).enumerate() {
        let mut v = Vec4::zeros();
        v[i] = 1.0;
        v -= u * u.dot(&v);
        for b in &basis[..k] {
            v -= b * b.dot(&v);
        }
        basis[k] = v.normalize();
    }
    for (k, b) in basis.iter().enumerate() {
        out[2 + 2 * k] = centre + b * width;
        out[3 + 2 * k] = centre - b * width;
    }
    out
}

/// Grows a region from `initial` among `obstacles` inside `bounds`, keeping every point
/// of `seeds` inside: IRIS with the stopping rule of [2] (thesis 4-2-3).
///
/// Each iteration takes the separating hyperplanes of the current ellipsoid, adds the
/// bounds, checks the seeds and computes the MVIE of the result. If the seeds leave the
/// region, the previous region is returned; if they leave it in the first iteration the
/// error tells the caller to relax.
pub fn inflate(
    initial: &Ellipsoid<4>,
    seeds: &[Vec4],
    obstacles: &ObstacleVertices,
    bounds: &HPolytope<4>,
    settings: &InflationSettings,
    ws: &mut InflationWorkspace,
) -> Result<Inflated, InflationError> {
    if seeds.is_empty() {
        return Err(InflationError::NoSeeds);
    }
    let mut ellipsoid = *initial;
    let mut log_det = initial.log_det().unwrap_or(f64::NEG_INFINITY);
    let mut best: Option<Ellipsoid<4>> = None;
    let mut iterations = 0;

    for iteration in 1..=settings.max_iterations.max(1) {
        ws.current.clear();
        separating_hyperplanes(&ellipsoid, obstacles, &mut ws.current, &mut ws.separation)?;
        ws.current.extend_from(bounds);

        if let Some(seed) = seeds
            .iter()
            .position(|s| !ws.current.contains(s, settings.seed_tolerance))
        {
            return match best {
                Some(e) => Ok(Inflated {
                    polytope: ws.previous.clone(),
                    ellipsoid: e,
                    iterations: iteration - 1,
                }),
                None => Err(InflationError::SeedsExcluded { seed }),
            };
        }

        let options = MvieOptions {
            gap_tol: settings.mvie_gap,
            ..MvieOptions::default()
        };
        let next = mvie_with(&ws.current, &mut ws.mvie, Some(&ellipsoid), &options)?;
        std::mem::swap(&mut ws.current, &mut ws.previous);
        let grown = next.log_det - log_det;
        ellipsoid = next.ellipsoid;
        log_det = next.log_det;
        best = Some(ellipsoid);
        iterations = iteration;
        if grown < settings.growth_tolerance.ln_1p() {
            break;
        }
    }
    // `best` is set: the loop runs at least once and either returned or recorded it.
    let ellipsoid = best.unwrap_or(ellipsoid);
    Ok(Inflated {
        polytope: ws.previous.clone(),
        ellipsoid,
        iterations,
    })
}
