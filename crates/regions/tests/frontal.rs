//! The frontal case of the thesis (5-1-1): one large box straight between the agent and
//! its reference. The region avoids it on the side the box leaves open, keeps off its
//! front by the avoidance half-space, and the original approach hovers.

use fixtures::scenes::frontal_box;
use geom::{Vec3, Vec4};
use regions::AvoidanceAction;
use regions::gdofcr::{Gdofcr, RegionComputer, RegionParams, avoidance_halfspace};

fn assert_seeds_inside(g: &Gdofcr) {
    for s in &g.seeds {
        assert!(g.region.polytope.contains(s, 1e-7), "seed {s:?} outside");
    }
}

#[test]
fn frontal_box_region_contains_the_translated_goal_at_tau() {
    let params = RegionParams::default();
    let scene = frontal_box(0.3);
    let g = RegionComputer::new()
        .gdofcr(&scene.view(), &params)
        .unwrap();
    // The box reaches further to the left (+y) than to the right: avoid on the right.
    assert_eq!(g.goal.action, AvoidanceAction::Right);
    assert_seeds_inside(&g);
    let p = g.goal.p_int_translated;
    assert!(p.y < 6.5, "the goal passes the box on the right: {p:?}");
    // The goal seed is p~_int at tau, pulled back only by the bounds' margin.
    let s = g.seeds[1];
    assert!(
        (Vec3::new(s.x, s.y, s.z) - p).norm() < 1e-2 && (s.w - params.tau).abs() < 1e-2,
        "{s:?}"
    );
    let a = g.additional.expect("a direction");
    assert!(a.0.dot(&g.seeds[0]) <= a.1 + 1e-9);
}

#[test]
fn avoidance_halfspace_keeps_the_region_off_the_obstacles_front() {
    let params = RegionParams::default();
    let scene = frontal_box(0.3);
    let v = scene.view();
    let g = RegionComputer::new().gdofcr(&v, &params).unwrap();
    assert_eq!(g.goal.action, AvoidanceAction::Right);
    assert_seeds_inside(&g);
    // In front of the box's face, beside the path: on the far side of the line
    // from the robot through the tangent vertex, so not in the region at any time.
    for t in [0.5, 1.5, params.tau] {
        assert!(
            !g.region
                .polytope
                .contains(&Vec4::new(4.5, 8.3, 6.0, t), 0.0)
        );
    }
    let (a, b) = avoidance_halfspace(&v.position, &v.reference, &g.goal).expect("static");
    assert!(a.dot(&Vec4::new(4.5, 8.3, 6.0, 0.0)) > b);
    assert!(
        a.dot(&Vec4::new(4.5, 6.0, 6.0, 0.0)) < b,
        "the avoidance side is admitted"
    );
    assert!((a.dot(&g.seeds[0]) - b).abs() < 1e-9, "through the robot");
}

#[test]
fn original_approach_region_contains_the_hovering_seeds() {
    let params = RegionParams::default();
    let scene = frontal_box(0.0);
    let r = RegionComputer::new()
        .original(&scene.view(), &params)
        .unwrap();
    for t in [0.0, params.tau] {
        assert!(r.polytope.contains(&Vec4::new(2.0, 8.0, 6.0, t), 1e-7));
    }
}
