//! Seeded random scenes for benchmarks and property tests: one agent flying toward a
//! reference through boxes, some of them moving. Deterministic for a seed, so that a
//! benchmark measures the same work on every run and a failing test can be replayed.

use geom::{ConvexPolytope3, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::gdofcr::Obstacle;

/// A scene: the agent, its reference, and the obstacles it sees.
#[derive(Debug, Clone)]
pub struct Scene {
    pub position: Vec3,
    pub reference: Vec3,
    pub obstacles: Vec<Obstacle>,
}

/// `n` boxes with edges of 0.4 to 1.6 m inside the agent's view box of half-width
/// `r_b`, at least `clearance` from the agent at `t = 0` (measured from the box's
/// surface) and not covering the reference; every third one moves at 0.5 m/s.
pub fn random_boxes(n: usize, r_b: f64, clearance: f64, seed: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let position = Vec3::new(2.0, 8.0, 6.0);
    let reference = Vec3::new(14.0, 8.0, 6.0);
    let mut obstacles = Vec::with_capacity(n);
    while obstacles.len() < n {
        let centre = position + Vec3::from_fn(|_, _| rng.random_range(-r_b..r_b));
        let half = Vec3::from_fn(|_, _| rng.random_range(0.2..0.8));
        let lo = centre - half;
        let hi = centre + half;
        let outside =
            |p: &Vec3, margin: f64| (0..3).any(|k| p[k] < lo[k] - margin || p[k] > hi[k] + margin);
        if !outside(&position, clearance) || !outside(&reference, 0.1) {
            continue;
        }
        let velocity = if obstacles.len() % 3 == 2 {
            let dir = Vec3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            if dir.norm() < 1e-3 {
                Vec3::new(0.5, 0.0, 0.0)
            } else {
                dir.normalize() * 0.5
            }
        } else {
            Vec3::zeros()
        };
        // A box from its corners is never flat, so the hull cannot fail.
        let Ok(shape) = ConvexPolytope3::from_box(lo, hi) else {
            continue;
        };
        obstacles.push(Obstacle { shape, velocity });
    }
    Scene {
        position,
        reference,
        obstacles,
    }
}

/// The frontal case of the thesis (5-1-1): one large box straight between the agent and
/// its reference, slightly off-centre by `offset_y`.
pub fn frontal_box(offset_y: f64) -> Scene {
    let position = Vec3::new(2.0, 8.0, 6.0);
    let reference = Vec3::new(14.0, 8.0, 6.0);
    let lo = Vec3::new(5.0, 6.5 + offset_y, 3.0);
    let hi = Vec3::new(7.0, 9.5 + offset_y, 9.0);
    let shape =
        ConvexPolytope3::from_box(lo, hi).unwrap_or_else(|_| unreachable!("a box is never flat"));
    Scene {
        position,
        reference,
        obstacles: vec![Obstacle {
            shape,
            velocity: Vec3::zeros(),
        }],
    }
}
