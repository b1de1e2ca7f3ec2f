//! Sensing, collision and motion against brute force and hand cases.

use geom::{MinNormWorkspace, RobotShape, Vec3};
use proptest::prelude::*;
use world::World;
use world::collision::{CollisionWorkspace, robots_collide};
use world::motion::{DroneModel, PointMass};
use world::{ObstacleMotion, ObstacleSpec};

const SHAPE: RobotShape = RobotShape {
    radius: 0.25,
    half_height: 0.1,
};

fn boxed(lo: Vec3, hi: Vec3) -> ObstacleSpec {
    ObstacleSpec {
        name: String::new(),
        min: Some(lo),
        max: Some(hi),
        vertices: None,
        motion: ObstacleMotion::Static,
    }
}

/// Distance from `p` to the box `[lo, hi]` by clamping: exact for boxes.
fn box_distance(p: &Vec3, lo: &Vec3, hi: &Vec3) -> f64 {
    (p - p.zip_zip_map(lo, hi, |x, l, h| x.clamp(l, h))).norm()
}

fn boxes() -> impl Strategy<Value = Vec<(Vec3, Vec3)>> {
    prop::collection::vec(
        (
            prop::array::uniform3(-10.0..10.0f64),
            prop::array::uniform3(0.1..4.0f64),
        )
            .prop_map(|(c, s)| {
                let c = Vec3::from(c);
                let s = Vec3::from(s);
                (c - s / 2.0, c + s / 2.0)
            }),
        1..8,
    )
}

proptest! {
    #[test]
    fn sensing_returns_exactly_the_obstacles_within_r_b(
        bs in boxes(),
        p in prop::array::uniform3(-12.0..12.0f64),
        r_b in 0.5..8.0f64,
    ) {
        let p = Vec3::from(p);
        let world = World::from_specs(
            &bs.iter().map(|(lo, hi)| boxed(*lo, *hi)).collect::<Vec<_>>(),
        ).unwrap();
        let mut ws = MinNormWorkspace::default();
        let sensed: Vec<u32> = world.sense(0.0, &p, r_b, &mut ws).iter().map(|s| s.id).collect();
        let brute: Vec<u32> = bs
            .iter()
            .enumerate()
            .filter(|(_, (lo, hi))| box_distance(&p, lo, hi) <= r_b)
            .map(|(i, _)| i as u32)
            .collect();
        // Boundary cases within rounding of r_b are the only allowed difference.
        let near = |i: u32| {
            let (lo, hi) = &bs[i as usize];
            (box_distance(&p, lo, hi) - r_b).abs() < 1e-9
        };
        for id in sensed.iter().filter(|i| !brute.contains(i)) {
            prop_assert!(near(*id), "sensed {id} beyond r_b");
        }
        for id in brute.iter().filter(|i| !sensed.contains(i)) {
            prop_assert!(near(*id), "missed {id} within r_b");
        }
    }

    #[test]
    fn cylinder_box_test_matches_the_closed_form(
        lo in prop::array::uniform3(-2.0..2.0f64),
        size in prop::array::uniform3(0.05..2.0f64),
        c in prop::array::uniform3(-3.0..3.0f64),
    ) {
        let lo = Vec3::from(lo);
        let hi = lo + Vec3::from(size);
        let c = Vec3::from(c);
        let o = geom::ConvexPolytope3::from_box(lo, hi).unwrap();
        let mut ws = CollisionWorkspace::default();
        let got = ws.robot_hits_obstacle(&c, SHAPE, o.vertices(), &Vec3::zeros());
        // A cylinder meets a box iff the vertical extents overlap and the disc meets the
        // rectangle.
        let z_overlap_gap = (lo.z - (c.z + SHAPE.half_height)).max((c.z - SHAPE.half_height) - hi.z);
        let q = c.xy().zip_zip_map(&lo.xy(), &hi.xy(), |x, l, h| x.clamp(l, h));
        let xy_gap = (c.xy() - q).norm() - SHAPE.radius;
        let want = z_overlap_gap <= 0.0 && xy_gap < 0.0;
        if (z_overlap_gap.abs() > 1e-9) && (xy_gap.abs() > 1e-9) {
            prop_assert_eq!(got, want, "gap z {} xy {}", z_overlap_gap, xy_gap);
        }
    }

    #[test]
    fn motion_respects_speed_and_acceleration_limits(
        commands in prop::collection::vec(prop::array::uniform3(-6.0..6.0f64), 1..200),
        max_speed in 0.5..3.0f64,
        max_acc in 0.5..8.0f64,
    ) {
        let dt = 0.01;
        let mut m = PointMass::new(Vec3::zeros(), max_speed, max_acc);
        for c in commands {
            let before = m.state();
            m.step(&Vec3::from(c), dt);
            let after = m.state();
            prop_assert!(after.velocity.norm() <= max_speed * (1.0 + 1e-12));
            prop_assert!((after.velocity - before.velocity).norm() <= max_acc * dt * (1.0 + 1e-9));
            let moved = (after.position - before.position).norm();
            prop_assert!(moved <= max_speed * dt * (1.0 + 1e-9));
        }
    }
}

#[test]
fn robot_obstacle_hand_cases() {
    let o = geom::ConvexPolytope3::from_box(Vec3::zeros(), Vec3::new(1.0, 1.0, 1.0)).unwrap();
    let v = o.vertices();
    let mut ws = CollisionWorkspace::default();
    let mut hit = |c: Vec3| ws.robot_hits_obstacle(&c, SHAPE, v, &Vec3::zeros());
    // Beside a face: overlapping by 1 cm, touching, 1 cm clear.
    assert!(hit(Vec3::new(1.24, 0.5, 0.5)));
    assert!(!hit(Vec3::new(1.25, 0.5, 0.5)));
    assert!(!hit(Vec3::new(1.26, 0.5, 0.5)));
    // Above and below: the half height decides.
    assert!(hit(Vec3::new(0.5, 0.5, 1.09)));
    assert!(!hit(Vec3::new(0.5, 0.5, 1.11)));
    assert!(!hit(Vec3::new(0.5, 0.5, -0.11)));
    // Inside.
    assert!(hit(Vec3::new(0.5, 0.5, 0.5)));
    // Off a vertical edge diagonally: 0.2 * sqrt 2 = 0.283 > r, and 0.17 * sqrt 2 = 0.24 < r.
    assert!(!hit(Vec3::new(1.2, 1.2, 0.5)));
    assert!(hit(Vec3::new(1.17, 1.17, 0.5)));
    // Off the top edge diagonally: the cylinder's rim corner reaches the edge, a sphere
    // of the same radius would not.
    assert!(hit(Vec3::new(1.2, 0.5, 1.05)));
    // A moved obstacle.
    assert!(ws.robot_hits_obstacle(
        &Vec3::new(3.5, 0.5, 0.5),
        SHAPE,
        v,
        &Vec3::new(3.0, 0.0, 0.0)
    ));
}

#[test]
fn robot_hits_a_slanted_tetrahedron_only_where_its_section_reaches() {
    // A tetrahedron with apex above the base corner (0, 0, 0): its section at height z is
    // the triangle with legs 2 (1 - z / 2).
    let o = geom::ConvexPolytope3::from_vertices(&[
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(2.0, 0.0, 0.0),
        Vec3::new(0.0, 2.0, 0.0),
        Vec3::new(0.0, 0.0, 2.0),
    ])
    .unwrap();
    let mut ws = CollisionWorkspace::default();
    // At z = 1 (slab 0.9..1.1) the widest section is at z = 0.9: legs 1.1. A drone at
    // x = 1.3 on the x axis is 0.2 from it.
    assert!(ws.robot_hits_obstacle(
        &Vec3::new(1.3, 0.0, 1.0),
        SHAPE,
        o.vertices(),
        &Vec3::zeros()
    ));
    assert!(!ws.robot_hits_obstacle(
        &Vec3::new(1.4, 0.0, 1.0),
        SHAPE,
        o.vertices(),
        &Vec3::zeros()
    ));
}

#[test]
fn robot_robot_hand_cases() {
    let o = Vec3::new(1.0, 1.0, 1.0);
    assert!(robots_collide(&o, &(o + Vec3::new(0.3, 0.3, 0.0)), SHAPE));
    assert!(!robots_collide(&o, &(o + Vec3::new(0.4, 0.4, 0.0)), SHAPE));
    assert!(!robots_collide(
        &o,
        &(o + Vec3::new(0.0, 0.0, 0.201)),
        SHAPE
    ));
    assert!(robots_collide(&o, &(o + Vec3::new(0.1, 0.0, 0.15)), SHAPE));
}
