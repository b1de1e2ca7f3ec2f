//! Behaviour of the intermediate goal, checked against hand-computed thesis formulas.

use std::f64::consts::FRAC_PI_2;

use geom::{ConvexPolytope3, LiftedObstacle, Vec3, Vec4, clip_segment_with_tol};
use proptest::prelude::*;

use super::*;

const TAU: f64 = 3.0;

fn cuboid(lo: [f64; 3], hi: [f64; 3]) -> ConvexPolytope3 {
    ConvexPolytope3::from_box(Vec3::from(lo), Vec3::from(hi)).unwrap()
}

fn fixed(lo: [f64; 3], hi: [f64; 3]) -> LiftedObstacle {
    LiftedObstacle::stationary(cuboid(lo, hi), TAU).unwrap()
}

fn moving(lo: [f64; 3], hi: [f64; 3], v: [f64; 3], tau: f64) -> LiftedObstacle {
    LiftedObstacle::new(cuboid(lo, hi), Vec3::from(v), tau).unwrap()
}

/// Robot at the origin flying toward (10, 0, 0) at 1 m/s.
fn input(obstacles: &[LiftedObstacle]) -> GoalInput<'_> {
    GoalInput {
        position: Vec3::zeros(),
        reference: Vec3::new(10.0, 0.0, 0.0),
        obstacles,
        q_pref: Vec3::x(),
        tau: TAU,
        params: GoalParams::default(),
        previous_action: None,
    }
}

fn goal(obstacles: &[LiftedObstacle]) -> IntermediateGoal {
    intermediate_goal(&input(obstacles)).unwrap()
}

fn assert_close(a: Vec3, b: Vec3) {
    assert!((a - b).norm() < 1e-12, "{a:?} != {b:?}");
}

// ---- 4-2-1 collision check ------------------------------------------------------------

#[test]
fn free_path_goes_direct_to_the_reference() {
    let obs = [fixed([4.0, 2.0, -1.0], [5.0, 3.0, 1.0])];
    let g = goal(&obs);
    assert_eq!(g.action, AvoidanceAction::Direct);
    assert_eq!(g.obstacle, None);
    assert_close(g.p_int, Vec3::new(10.0, 0.0, 0.0));
    assert_close(g.p_int_translated, Vec3::new(10.0, 0.0, 0.0));
    assert_eq!(g.seed_time, TAU);
    let [e1, e2] = g.seed_points(&Vec3::zeros());
    assert_eq!(e1, Vec4::zeros());
    assert_eq!(e2, Vec4::new(10.0, 0.0, 0.0, TAU));
}

#[test]
fn closest_obstacle_on_the_path_is_taken_and_ties_go_to_the_lower_index() {
    let far = fixed([7.0, -1.0, -1.0], [8.0, 1.0, 1.0]);
    let near = fixed([4.0, -1.2, -5.0], [5.0, 0.8, 5.0]);
    let hit = collision_check(
        &Vec3::zeros(),
        &Vec3::new(10.0, 0.0, 0.0),
        &[far.clone(), near.clone()],
    )
    .unwrap()
    .unwrap();
    assert_eq!(hit.obstacle, 1);
    assert!((hit.d_col - 4.0).abs() < 1e-6);
    let g = goal(&[far, near.clone()]);
    assert_eq!(g.obstacle, Some(1));
    assert!((g.d_col.unwrap() - 4.0).abs() < 1e-6);

    let hit = collision_check(
        &Vec3::zeros(),
        &Vec3::new(10.0, 0.0, 0.0),
        &[near.clone(), near],
    )
    .unwrap()
    .unwrap();
    assert_eq!(hit.obstacle, 0);
}

#[test]
fn dynamic_obstacle_is_checked_by_its_swept_hull() {
    // Beside the path at t = 0, across it by t = tau.
    let o = moving([4.0, -3.0, -0.5], [5.0, -2.0, 0.5], [0.0, 1.0, 0.0], TAU);
    assert!(
        o.base()
            .hpolytope()
            .max_violation(&Vec3::new(4.5, 0.0, 0.0))
            > 0.0
    );
    let d = collision_distance(&Vec3::zeros(), &Vec3::new(10.0, 0.0, 0.0), &o).unwrap();
    assert!((d.unwrap() - 4.0).abs() < 1e-6);
}

// ---- 4-2-2 static obstacle, (4-1)-(4-4) -----------------------------------------------

#[test]
fn box_ahead_offset_to_the_right_is_passed_on_the_left() {
    let g = goal(&[fixed([4.0, -1.2, -3.0], [5.0, 0.8, 3.0])]);
    assert_eq!(g.action, AvoidanceAction::Left);
    assert_eq!(g.kind, Some(ObstacleKind::Static));
    // Left tangent (4, 0.8): atan2(0.8, 4) < |atan2(-1.2, 4)| and < atan2(3, 4).
    assert_close(g.p_int, Vec3::new(4.0, 0.8, 0.0));
    assert!((g.deviation.unwrap() - 0.8f64.atan2(4.0)).abs() < 1e-15);
    assert_eq!(g.seed_time, TAU);
}

#[test]
fn box_ahead_offset_to_the_left_is_passed_on_the_right() {
    let g = goal(&[fixed([4.0, -0.8, -3.0], [5.0, 1.2, 3.0])]);
    assert_eq!(g.action, AvoidanceAction::Right);
    assert_close(g.p_int, Vec3::new(4.0, -0.8, 0.0));
}

#[test]
fn centred_box_taller_below_than_above_is_passed_above() {
    // Plane 1: +-atan(2/4) = 0.464. Plane 2: above atan(1/4) = 0.245, below atan(3/4).
    let g = goal(&[fixed([4.0, -2.0, -3.0], [5.0, 2.0, 1.0])]);
    assert_eq!(g.action, AvoidanceAction::Above);
    assert_close(g.p_int, Vec3::new(4.0, 0.0, 1.0));
}

#[test]
fn centred_box_wider_than_tall_and_higher_above_is_passed_below() {
    // Plane 1: +-atan(3/4). Plane 2: above atan(1.5/4) = 0.359, below atan(1/4) = 0.245.
    let g = goal(&[fixed([4.0, -3.0, -1.0], [5.0, 3.0, 1.5])]);
    assert_eq!(g.action, AvoidanceAction::Below);
    assert_close(g.p_int, Vec3::new(4.0, 0.0, -1.0));
}

#[test]
fn obstacle_whose_top_is_close_to_the_path_is_passed_above() {
    let g = goal(&[fixed([4.0, -3.0, -3.0], [5.0, 3.0, 0.3])]);
    assert_eq!(g.action, AvoidanceAction::Above);
    assert_close(g.p_int, Vec3::new(4.0, 0.0, 0.3));
}

/// A tall prism over the trapezoid (4, y1), (9, y1), (9, y2), (8, y2).
fn trapezoid_prism(y1: f64, y2: f64) -> LiftedObstacle {
    let pts: Vec<Vec3> = [(4.0, y1), (9.0, y1), (9.0, y2), (8.0, y2)]
        .iter()
        .flat_map(|&(x, y)| [Vec3::new(x, y, -5.0), Vec3::new(x, y, 5.0)])
        .collect();
    LiftedObstacle::stationary(ConvexPolytope3::from_vertices(&pts).unwrap(), TAU).unwrap()
}

#[test]
fn equal_costs_pick_the_vertex_with_larger_vx() {
    // Tangents (4, 1) and (8, -2): |cost| = atan(1/4) = atan(2/8) on both sides.
    let g = goal(&[trapezoid_prism(1.0, -2.0)]);
    assert_eq!(g.action, AvoidanceAction::Right);
    assert_close(g.p_int, Vec3::new(8.0, -2.0, 0.0));
    // The mirror image goes left, to the far vertex again: the rule is v_x, not a side.
    let g = goal(&[trapezoid_prism(-1.0, 2.0)]);
    assert_eq!(g.action, AvoidanceAction::Left);
    assert_close(g.p_int, Vec3::new(8.0, 2.0, 0.0));
}

#[test]
fn exactly_symmetric_obstacle_is_passed_left_every_time() {
    // All four tangents have the same cost and v_x: plane 1 (4-4) and left (4-3) by rule.
    let obs = [fixed([4.0, -1.0, -1.0], [5.0, 1.0, 1.0])];
    let first = goal(&obs);
    assert_eq!(first.action, AvoidanceAction::Left);
    assert_close(first.p_int, Vec3::new(4.0, 1.0, 0.0));
    for _ in 0..5 {
        assert_eq!(goal(&obs), first);
    }
    // Symmetric only in y, taller than wide: left by the side rule, in plane 1.
    let g = goal(&[fixed([4.0, -1.0, -5.0], [5.0, 1.0, 5.0])]);
    assert_eq!(g.action, AvoidanceAction::Left);
}

#[test]
fn large_obstacle_reaching_behind_the_robot_stays_well_defined() {
    // A wall from behind the robot to far ahead, right of the path, that bends across it.
    let pts = [
        Vec3::new(-3.0, -1.0, -4.0),
        Vec3::new(-3.0, -2.0, -4.0),
        Vec3::new(6.0, 1.0, -4.0),
        Vec3::new(6.0, -2.0, -4.0),
        Vec3::new(-3.0, -1.0, 4.0),
        Vec3::new(-3.0, -2.0, 4.0),
        Vec3::new(6.0, 1.0, 4.0),
        Vec3::new(6.0, -2.0, 4.0),
    ];
    let o = LiftedObstacle::stationary(ConvexPolytope3::from_vertices(&pts).unwrap(), TAU).unwrap();
    let g = goal(&[o]);
    // Seen from above the robot is outside, below the edge (-3, -1) - (6, 1); seen from
    // the side it is inside the projection, so only plane 1 is usable. Right tangent is
    // the vertex (-3, -1) behind the robot (v_x < 0): cost atan2(-1, -3), near -pi where
    // the ratio (4-1) would be +1/3. Left tangent (6, 1): atan2(1, 6), so left.
    assert_eq!(g.action, AvoidanceAction::Left);
    assert_close(g.p_int, Vec3::new(6.0, 1.0, 0.0));
}

#[test]
fn obstacle_over_and_beside_the_robot_has_no_avoidance_plane() {
    // A slab 1 <= x + y + z <= 2: its projections onto both planes contain the robot.
    let pts: Vec<Vec3> = [1.0, 2.0]
        .iter()
        .flat_map(|&s| {
            [
                Vec3::new(s + 2.0, -1.0, -1.0),
                Vec3::new(-1.0, s + 2.0, -1.0),
                Vec3::new(-1.0, -1.0, s + 2.0),
            ]
        })
        .collect();
    let o = LiftedObstacle::stationary(ConvexPolytope3::from_vertices(&pts).unwrap(), TAU).unwrap();
    assert_eq!(
        intermediate_goal(&input(&[o])),
        Err(GoalError::NoAvoidancePlane { obstacle: 0 })
    );
}

#[test]
fn climbing_path_uses_the_tilted_body_frame() {
    // Reference up and ahead; the frame's left axis stays horizontal (world +y).
    let obs = [fixed([4.0, -1.2, 3.0], [5.0, 0.8, 5.0])];
    let mut inp = input(&obs);
    inp.reference = Vec3::new(10.0, 0.0, 10.0);
    let g = intermediate_goal(&inp).unwrap();
    let frame = BodyFrame::new(Vec3::zeros(), inp.reference).unwrap();
    let b = frame.to_body(&g.p_int);
    // p_int lies in the chosen avoidance plane through p.
    match g.action {
        AvoidanceAction::Left | AvoidanceAction::Right => assert!(b.z.abs() < 1e-12),
        AvoidanceAction::Above | AvoidanceAction::Below => assert!(b.y.abs() < 1e-12),
        AvoidanceAction::Direct => panic!("the path is blocked"),
    }
}

// ---- 4-2-2 dynamic obstacle, (4-5)-(4-9) ----------------------------------------------

/// (4-6) evaluated from the cone construction, independently of the library code.
fn expected_dynamic_action(p_rel: Vec3, radius: f64, q_pref: Vec3, q_o: Vec3) -> AvoidanceAction {
    let ea = p_rel.normalize();
    let el = Vec3::z().cross(&ea).normalize();
    let eu = ea.cross(&el);
    let th = (radius / p_rel.norm()).asin();
    let n = [
        ea * th.sin() - el * th.cos(),
        ea * th.sin() + el * th.cos(),
        ea * th.sin() - eu * th.cos(),
        ea * th.sin() + eu * th.cos(),
    ];
    let v = q_pref - q_o;
    let values: Vec<f64> = n.iter().map(|n| n.dot(&v)).collect();
    let (i, _) =
        values.iter().enumerate().fold(
            (0, f64::INFINITY),
            |b, (i, &x)| if x < b.1 { (i, x) } else { b },
        );
    [
        AvoidanceAction::Left,
        AvoidanceAction::Right,
        AvoidanceAction::Above,
        AvoidanceAction::Below,
    ][i]
}

#[test]
fn obstacle_crossing_from_the_right_is_passed_behind_on_the_right() {
    // Centred at (5, -2, 0), moving left (+y_b) across the path at 1 m/s.
    let tau = 4.0;
    let o = moving([4.5, -2.5, -0.5], [5.5, -1.5, 0.5], [0.0, 1.0, 0.0], tau);
    let expected = expected_dynamic_action(
        Vec3::new(5.0, -2.0, 0.0),
        0.75f64.sqrt(),
        Vec3::x(),
        Vec3::y(),
    );
    let obs = [o];
    let mut inp = input(&obs);
    inp.tau = tau;
    let g = intermediate_goal(&inp).unwrap();
    assert_eq!(g.action, expected);
    // Physically: behind a leftward-moving obstacle is to its right.
    assert_eq!(g.action, AvoidanceAction::Right);
    assert_eq!(g.kind, Some(ObstacleKind::Dynamic));
    // (4-8): p_rel = (5, -2, 0), q_rel = (-1, 1, 0): t = 7 / 2.
    assert!((g.t_min.unwrap() - 3.5).abs() < 1e-12);
    assert_eq!(g.seed_time, g.t_min.unwrap());
    // At t_min the box spans x in [4.5, 5.5], y in [1, 2]: right tangent (5.5, 1).
    assert_close(g.p_int, Vec3::new(5.5, 1.0, 0.0));
    let [_, e2] = g.seed_points(&Vec3::zeros());
    assert_eq!(e2.w, 3.5);
}

#[test]
fn obstacle_crossing_from_the_left_is_passed_behind_on_the_left() {
    let tau = 4.0;
    let o = moving([4.5, 1.5, -0.5], [5.5, 2.5, 0.5], [0.0, -1.0, 0.0], tau);
    let expected = expected_dynamic_action(
        Vec3::new(5.0, 2.0, 0.0),
        0.75f64.sqrt(),
        Vec3::x(),
        -Vec3::y(),
    );
    let obs = [o];
    let mut inp = input(&obs);
    inp.tau = tau;
    let g = intermediate_goal(&inp).unwrap();
    assert_eq!(g.action, expected);
    assert_eq!(g.action, AvoidanceAction::Left);
    assert_close(g.p_int, Vec3::new(5.5, -1.0, 0.0));
}

#[test]
fn closest_approach_time_is_clipped_to_the_horizon_and_to_now() {
    // Same crossing with tau = 3: (4-8) gives 3.5, clipped to 3.
    let o = moving([4.5, -2.5, -0.5], [5.5, -1.5, 0.5], [0.0, 1.0, 0.0], TAU);
    let g = goal(&[o]);
    assert_eq!(g.t_min, Some(TAU));
    assert_eq!(g.seed_time, TAU);
    // Obstacle ahead receding faster than the robot: (4-8) gives -4.5, clipped to 0.
    let o = moving([4.0, -1.0, -1.0], [5.0, 1.0, 1.0], [2.0, 0.0, 0.0], TAU);
    let g = goal(&[o]);
    assert_eq!(g.t_min, Some(0.0));
    assert_eq!(g.seed_time, 0.0);
    // q_pref - q_o is along -axis: all four constraints tie, the fixed order says left.
    assert_eq!(g.action, AvoidanceAction::Left);
}

// ---- 4-2-3 translated goal (4-10) and seed points (4-11), (4-12) -------------------------

#[test]
fn translated_goal_is_rotated_away_and_pushed_out_by_f_int() {
    let obs = [fixed([4.0, -1.2, -3.0], [5.0, 0.8, 3.0])];
    let mut inp = input(&obs);
    inp.params = GoalParams {
        f_int: 1.5,
        alpha_r: 0.2,
        ..GoalParams::default()
    };
    let g = intermediate_goal(&inp).unwrap();
    assert_eq!(g.action, AvoidanceAction::Left);
    let t = g.p_int_translated;
    assert!((t.norm() - (g.p_int.norm() + 1.5)).abs() < 1e-12);
    assert!((t.y.atan2(t.x) - (0.8f64.atan2(4.0) + 0.2)).abs() < 1e-12);
    assert!(t.z.abs() < 1e-12);
    let [e1, e2] = seed_points(&inp.position, &g);
    assert_eq!(e1, Vec4::zeros());
    assert_eq!(e2, Vec4::new(t.x, t.y, t.z, TAU));

    // Above: rotated up in the vertical plane.
    let obs = [fixed([4.0, -3.0, -3.0], [5.0, 3.0, 0.3])];
    let mut inp = input(&obs);
    inp.params = GoalParams {
        f_int: 1.0,
        alpha_r: 0.2,
        ..GoalParams::default()
    };
    let g = intermediate_goal(&inp).unwrap();
    let t = g.p_int_translated;
    assert!((t.norm() - (g.p_int.norm() + 1.0)).abs() < 1e-12);
    assert!((t.z.atan2(t.x) - (0.3f64.atan2(4.0) + 0.2)).abs() < 1e-12);
    assert!(t.y.abs() < 1e-12);
}

#[test]
fn robot_at_the_reference_stays_put() {
    let obs = [fixed([4.0, -1.0, -1.0], [5.0, 1.0, 1.0])];
    let mut inp = input(&obs);
    inp.reference = inp.position;
    let g = intermediate_goal(&inp).unwrap();
    assert_eq!(g.action, AvoidanceAction::Direct);
    assert_close(g.p_int, inp.position);
    assert_close(g.p_int_translated, inp.position);
}

// ---- inputs ------------------------------------------------------------------------------

#[test]
fn invalid_inputs_give_typed_errors() {
    let obs = [
        fixed([4.0, -1.0, -1.0], [5.0, 1.0, 1.0]),
        fixed([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]),
    ];
    let free = [obs[0].clone()];

    let mut inp = input(&free);
    inp.position.y = f64::NAN;
    assert_eq!(
        intermediate_goal(&inp),
        Err(GoalError::NonFinite { what: "position" })
    );
    let mut inp = input(&free);
    inp.q_pref.z = f64::INFINITY;
    assert_eq!(
        intermediate_goal(&inp),
        Err(GoalError::NonFinite { what: "q_pref" })
    );
    let mut inp = input(&free);
    inp.params.alpha_r = FRAC_PI_2;
    assert!(matches!(
        intermediate_goal(&inp),
        Err(GoalError::OutOfRange {
            what: "alpha_r",
            ..
        })
    ));
    let mut inp = input(&free);
    inp.tau = 2.0;
    assert!(matches!(
        intermediate_goal(&inp),
        Err(GoalError::HorizonMismatch { obstacle: 0, .. })
    ));

    assert_eq!(
        intermediate_goal(&input(&obs)),
        Err(GoalError::RobotInsideObstacle {
            obstacle: 1,
            position: Vec3::zeros()
        })
    );

    let mut inp = input(&free);
    inp.reference = Vec3::new(4.5, 0.0, 0.0);
    assert_eq!(
        intermediate_goal(&inp),
        Err(GoalError::ReferenceInsideObstacle {
            obstacle: 0,
            reference: inp.reference
        })
    );
    // A moving obstacle over the reference is not an error: it may leave.
    let mov = [moving(
        [4.0, -1.0, -1.0],
        [5.0, 1.0, 1.0],
        [0.0, 1.0, 0.0],
        TAU,
    )];
    let mut inp = input(&mov);
    inp.reference = Vec3::new(4.5, 0.0, 0.0);
    assert!(intermediate_goal(&inp).is_ok());
}

#[test]
fn robot_touching_an_obstacle_is_not_inside_it() {
    let obs = [fixed([0.0, -1.0, -1.0], [1.0, 1.0, 1.0])];
    let mut inp = input(&obs);
    inp.reference = Vec3::new(-10.0, 0.0, 0.0);
    assert_eq!(
        intermediate_goal(&inp).unwrap().action,
        AvoidanceAction::Direct
    );
}

#[test]
fn preferred_velocity_is_proportional_near_the_reference_and_saturated_far_away() {
    let far = preferred_velocity(&Vec3::zeros(), &Vec3::new(0.0, 8.0, 6.0), 2.0, 5.0).unwrap();
    assert_close(far, Vec3::new(0.0, 1.6, 1.2));
    let near = preferred_velocity(&Vec3::zeros(), &Vec3::new(0.0, 0.0, 1.0), 2.0, 4.0).unwrap();
    assert_close(near, Vec3::new(0.0, 0.0, 0.5));
    let at = preferred_velocity(&Vec3::x(), &Vec3::x(), 2.0, 4.0).unwrap();
    assert_eq!(at, Vec3::zeros());
    assert!(matches!(
        preferred_velocity(&Vec3::zeros(), &Vec3::x(), 0.0, 4.0),
        Err(GoalError::OutOfRange { what: "q_max", .. })
    ));
    assert!(matches!(
        preferred_velocity(&Vec3::zeros(), &Vec3::x(), 1.0, f64::NAN),
        Err(GoalError::NonFinite { what: "d_p" })
    ));
}

#[test]
fn actions_serialise_lowercase() {
    let json = serde_json::to_string(&AvoidanceAction::DYNAMIC_ORDER).unwrap();
    assert_eq!(json, r#"["left","right","above","below"]"#);
    assert_eq!(
        serde_json::to_string(&AvoidanceAction::Direct).unwrap(),
        r#""direct""#
    );
    let a: AvoidanceAction = serde_json::from_str(r#""above""#).unwrap();
    assert_eq!(a, AvoidanceAction::Above);
}

// ---- properties --------------------------------------------------------------------------

fn vec3(r: f64) -> impl Strategy<Value = Vec3> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

/// A random convex obstacle: a point cloud around a point of the direct path
/// `(d, 0, 0)`, `d in [2, 8]`, so that the path usually hits it.
fn obstacle_on_path() -> impl Strategy<Value = ConvexPolytope3> {
    (
        2.0..8.0f64,
        vec3(0.8),
        prop::collection::vec(vec3(1.5), 4..16),
    )
        .prop_filter_map("flat hull", |(d, shift, pts)| {
            let c = Vec3::new(d, 0.0, 0.0) + shift;
            let pts: Vec<Vec3> = pts.iter().map(|p| c + p).collect();
            ConvexPolytope3::from_vertices(&pts).ok()
        })
}

proptest! {
    /// For a static obstacle, `p_int` is a tangent point of the projected obstacle: all
    /// projected vertices lie on one side of the line from `p` through `p_int`, so it is
    /// never strictly inside the projection. With `alpha_R > 0` the straight segment
    /// `p -> p~_int` then misses that obstacle's interior (it lies in the avoidance
    /// plane, where the obstacle is inside its projection). Nothing is claimed about
    /// other obstacles, which the region computation handles.
    #[test]
    fn static_goal_is_tangent_and_its_translation_clears_the_obstacle(
        poly in obstacle_on_path(),
        heading in vec3(1.0),
        alpha_r in 0.01..1.2f64,
        f_int in 0.0..3.0f64,
    ) {
        // Rotate the scene: reference along a random direction, obstacle with it.
        let dir = Vec3::x() + heading * 0.8;
        let frame = BodyFrame::new(Vec3::zeros(), dir).unwrap();
        let pts: Vec<Vec3> = poly.vertices().iter().map(|v| frame.rotation() * v).collect();
        let poly = ConvexPolytope3::from_vertices(&pts).unwrap();
        let obs = [LiftedObstacle::stationary(poly.clone(), TAU).unwrap()];
        let inp = GoalInput {
            position: Vec3::zeros(),
            reference: frame.x() * 12.0,
            obstacles: &obs,
            q_pref: frame.x(),
            tau: TAU,
            params: GoalParams { f_int, alpha_r, ..GoalParams::default() },
            previous_action: None,
        };
        let g = match intermediate_goal(&inp) {
            Ok(g) => g,
            Err(GoalError::RobotInsideObstacle { .. } | GoalError::ReferenceInsideObstacle { .. }
                | GoalError::NoAvoidancePlane { .. }) => return Ok(()),
            Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
        };
        if g.action == AvoidanceAction::Direct {
            prop_assert!(collision_check(&inp.position, &inp.reference, &obs).unwrap().is_none());
            return Ok(());
        }
        let (plane, side) = g.action.plane_side().unwrap();
        let lat = match plane {
            AvoidancePlane::Horizontal => frame.y(),
            AvoidancePlane::Vertical => frame.z(),
        };
        let normal = frame.x().cross(&lat);
        prop_assert!(g.p_int.dot(&normal).abs() < 1e-9, "p_int off its plane");
        let sign = match side {
            Side::Positive => 1.0,
            Side::Negative => -1.0,
        };
        let (gx, gl) = (g.p_int.dot(&frame.x()), g.p_int.dot(&lat));
        for v in poly.vertices() {
            let (vx, vl) = (v.dot(&frame.x()), v.dot(&lat));
            // cross(p_int, v) <= 0 on the positive side, >= 0 on the negative side.
            prop_assert!(sign * (gx * vl - gl * vx) <= 1e-9 * (1.0 + v.norm() * g.p_int.norm()));
        }
        let t = g.p_int_translated;
        prop_assert!((t.norm() - (g.p_int.norm() + f_int)).abs() < 1e-9);
        prop_assert!(clip_segment_with_tol(poly.hpolytope(), &inp.position, &t, -1e-7).is_none());
    }

    /// `t_min` of a dynamic goal is in `[0, tau]` and no sampled time in the horizon
    /// brings robot (at `q_pref`) and obstacle centroid closer.
    #[test]
    fn dynamic_t_min_is_the_closest_approach_in_the_horizon(
        poly in obstacle_on_path(),
        q_o in vec3(2.0),
        q_pref in vec3(1.5),
    ) {
        prop_assume!(q_o.norm() > 1e-3);
        let obs = [LiftedObstacle::new(poly.clone(), q_o, TAU).unwrap()];
        let mut inp = input(&obs);
        inp.q_pref = q_pref;
        let Ok(g) = intermediate_goal(&inp) else { return Ok(()) };
        let Some(t_min) = g.t_min else { return Ok(()) };
        prop_assert!((0.0..=TAU).contains(&t_min));
        let c = poly.centroid();
        let dist = |t: f64| (q_pref * t - (c + q_o * t)).norm();
        for k in 0..=60 {
            let t = TAU * k as f64 / 60.0;
            prop_assert!(dist(t_min) <= dist(t) + 1e-9);
        }
        prop_assert_eq!(g.seed_time, t_min);
        prop_assert!(g.action != AvoidanceAction::Direct);
    }
}

#[test]
fn the_previous_side_is_kept_within_the_hysteresis_and_dropped_beyond_it() {
    // A box slightly wider to the left: Right is best by a small margin.
    let obs = [fixed([3.0, -1.0, -1.0], [4.0, 1.2, 1.0])];
    let fresh = intermediate_goal(&input(&obs)).unwrap();
    assert_eq!(fresh.action, AvoidanceAction::Right);
    let mut keep = input(&obs);
    keep.previous_action = Some(AvoidanceAction::Left);
    let kept = intermediate_goal(&keep).unwrap();
    assert_eq!(
        kept.action,
        AvoidanceAction::Left,
        "within 0.1 rad of the best"
    );
    assert!(kept.p_int.y > 1.0, "the left tangent: {:?}", kept.p_int);
    keep.params.hysteresis = 0.0;
    assert_eq!(
        intermediate_goal(&keep).unwrap().action,
        AvoidanceAction::Right
    );
    // Far worse sides are not kept: a box reaching far to the left.
    let wide = [fixed([3.0, -1.0, -1.0], [4.0, 6.0, 1.0])];
    let mut far = input(&wide);
    far.previous_action = Some(AvoidanceAction::Left);
    assert_eq!(
        intermediate_goal(&far).unwrap().action,
        AvoidanceAction::Right
    );
}
