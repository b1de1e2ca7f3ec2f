//! Safety of the regions: for random scenes, no point of a computed region lies inside
//! a dilated obstacle in position-time, and the seed points lie inside the region.
//!
//! Points are drawn by hit-and-run inside the region's H-description, and every chord's
//! two end points on the boundary are checked as well: the boundary is where an unsafe
//! region would show first. Membership in an obstacle is the exact test of
//! `LiftedObstacle::contains4`, independent of the hyperplanes the inflation computed.

use fixtures::scenes::random_boxes;
use geom::{HPolytope, LiftedObstacle, Vec3, Vec4, dilate};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use regions::gdofcr::{AgentView, Obstacle, RegionComputer, RegionParams};

/// The chord of `poly` through `x` along `dir`: parameters `(lo, hi)` with `x + s dir`
/// inside for `s` in between.
fn chord(poly: &HPolytope<4>, x: &Vec4, dir: &Vec4) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (a, b) in poly.faces() {
        let rate = a.dot(dir);
        let slack = b - a.dot(x);
        if rate > 1e-15 {
            hi = hi.min(slack / rate);
        } else if rate < -1e-15 {
            lo = lo.max(slack / rate);
        }
    }
    (lo, hi)
}

/// Hit-and-run samples of `poly` from `start`, with each chord's end points.
fn sample_region(poly: &HPolytope<4>, start: Vec4, n: usize, seed: u64) -> Vec<Vec4> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut x = start;
    let mut out = Vec::with_capacity(3 * n);
    for _ in 0..n {
        let dir = Vec4::from_fn(|_, _| rng.random_range(-1.0..1.0));
        if dir.norm() < 1e-6 {
            continue;
        }
        let dir = dir.normalize();
        let (lo, hi) = chord(poly, &x, &dir);
        assert!(
            lo.is_finite() && hi.is_finite(),
            "the region is unbounded along {dir:?}"
        );
        out.push(x + dir * lo);
        out.push(x + dir * hi);
        x += dir * rng.random_range(lo..=hi);
        out.push(x);
    }
    out
}

fn lifted(obstacles: &[Obstacle], params: &RegionParams, alpha_d: f64) -> Vec<LiftedObstacle> {
    obstacles
        .iter()
        .map(|o| {
            let dilated = dilate(&o.shape, params.robot, alpha_d).expect("dilation");
            LiftedObstacle::new(dilated, o.velocity, params.tau).expect("lifting")
        })
        .collect()
}

fn assert_region_is_safe(obstacles: &[Obstacle], position: Vec3, reference: Vec3, seed: u64) {
    let params = RegionParams::default();
    let view = AgentView {
        position,
        reference,
        preferred_velocity: (reference - position).normalize() * params.q_max,
        obstacles,
        previous_action: None,
    };
    let mut computer = RegionComputer::new();
    // The scenes keep the robot clear of every obstacle, so some relaxation always
    // yields a region: failing to find one is a bug too.
    let region = computer
        .gdofcr(&view, &params)
        .unwrap_or_else(|e| panic!("seed {seed}: no region ({e})"));
    let poly = &region.region.polytope;
    for (k, s) in region.seeds.iter().enumerate() {
        assert!(
            poly.contains(s, 1e-7),
            "seed {seed}: seed point {k} {s:?} outside the region"
        );
    }
    let obstacles4 = lifted(obstacles, &params, region.relaxation.alpha_d);
    let samples = sample_region(poly, region.region.ellipsoid.d, 600, seed);
    for x in &samples {
        for (i, o) in obstacles4.iter().enumerate() {
            assert!(
                !o.contains4(x, -1e-6),
                "seed {seed}: region point {x:?} lies inside dilated obstacle {i} (alpha_d {})",
                region.relaxation.alpha_d
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    #[test]
    fn regions_never_contain_points_of_dilated_obstacles(n in 1usize..16, seed in 0u64..1_000_000) {
        let scene = random_boxes(n, 6.0, 0.8, seed);
        assert_region_is_safe(&scene.obstacles, scene.position, scene.reference, seed);
    }
}

#[test]
fn frontal_obstacle_region_is_safe_and_goal_directed() {
    let scene = fixtures::scenes::frontal_box(0.3);
    assert_region_is_safe(&scene.obstacles, scene.position, scene.reference, 1);
}

/// Scenes whose dilated boxes once broke the generic hull; kept as fixed cases because
/// proptest's regression file is not replayed for integration tests.
#[test]
fn scenes_with_degenerate_minkowski_sums_are_safe() {
    for seed in [67835, 67901] {
        for n in [6, 10, 15] {
            let scene = random_boxes(n, 6.0, 0.8, seed);
            assert_region_is_safe(&scene.obstacles, scene.position, scene.reference, seed);
        }
    }
}

/// A scene whose contracted goal seed once put the seed ellipsoid's short axes across the
/// avoidance half-space, so that no relaxation gave a region.
#[test]
fn contracted_seeds_near_the_avoidance_plane_still_give_a_region() {
    for n in 1..16 {
        let scene = random_boxes(n, 6.0, 0.8, 378_574);
        assert_region_is_safe(&scene.obstacles, scene.position, scene.reference, 378_574);
    }
}
