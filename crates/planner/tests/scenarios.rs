//! Closed-loop scenarios: every agent runs its own planner at 5 Hz and flies the planned
//! velocity exactly for one step (a single integrator). Distances are checked in
//! continuous time over each step, not only at the samples.

use geom::ConvexPolytope3;
use planner::{
    Neighbour, PlanOutcome, Planner, PlannerObstacle, PlannerParams, Vec3, preferred_velocity_to,
};
use proptest::prelude::*;

/// Numeric tolerance on separation distances (metres).
const TOL: f64 = 1e-6;

struct Agent {
    position: Vec3,
    velocity: Vec3,
    goal: Vec3,
    planner: Planner,
}

/// A translating axis-aligned box: `[lo, hi] + velocity t`.
#[derive(Clone, Copy)]
struct MovingBox {
    lo: Vec3,
    hi: Vec3,
    velocity: Vec3,
}

impl MovingBox {
    fn at(&self, t: f64) -> ConvexPolytope3 {
        ConvexPolytope3::from_box(self.lo + self.velocity * t, self.hi + self.velocity * t)
            .expect("valid box")
    }

    fn distance(&self, p: &Vec3, t: f64) -> f64 {
        let lo = self.lo + self.velocity * t;
        let hi = self.hi + self.velocity * t;
        let clamped = Vec3::new(
            p.x.clamp(lo.x, hi.x),
            p.y.clamp(lo.y, hi.y),
            p.z.clamp(lo.z, hi.z),
        );
        (p - clamped).norm()
    }

    /// Least distance of the agent moving from `p` at `v` during `[t, t + dt]` (convex in
    /// time: ternary search).
    fn min_distance_over_step(&self, p: &Vec3, v: &Vec3, t: f64, dt: f64) -> f64 {
        let f = |s: f64| self.distance(&(p + v * s), t + s);
        let (mut a, mut b) = (0.0, dt);
        for _ in 0..100 {
            let m1 = a + (b - a) / 3.0;
            let m2 = b - (b - a) / 3.0;
            if f(m1) < f(m2) {
                b = m2;
            } else {
                a = m1;
            }
        }
        f(0.5 * (a + b)).min(f(0.0)).min(f(dt))
    }
}

/// Least distance of two agents over a step of linear motion.
fn min_pair_distance(dp: Vec3, dv: Vec3, dt: f64) -> f64 {
    let s = if dv.norm_squared() > 0.0 {
        (-dp.dot(&dv) / dv.norm_squared()).clamp(0.0, dt)
    } else {
        0.0
    };
    (dp + dv * s).norm()
}

struct Outcome {
    min_pair_distance: f64,
    min_obstacle_clearance: f64,
    all_arrived: bool,
    steps: usize,
    infeasible_steps: usize,
}

fn simulate(
    params: PlannerParams,
    starts_goals: &[(Vec3, Vec3)],
    boxes: &[MovingBox],
    max_time: f64,
) -> Outcome {
    let mut agents: Vec<Agent> = starts_goals
        .iter()
        .map(|&(position, goal)| Agent {
            position,
            velocity: Vec3::zeros(),
            goal,
            planner: Planner::new(params).expect("valid params"),
        })
        .collect();
    let dt = params.time_step;
    let mut out = Outcome {
        min_pair_distance: f64::INFINITY,
        min_obstacle_clearance: f64::INFINITY,
        all_arrived: false,
        steps: 0,
        infeasible_steps: 0,
    };
    let mut t = 0.0;
    let mut neighbours = Vec::new();
    while t < max_time {
        let shapes: Vec<ConvexPolytope3> = boxes.iter().map(|b| b.at(t)).collect();
        let obstacles: Vec<PlannerObstacle<'_>> = shapes
            .iter()
            .zip(boxes)
            .map(|(shape, b)| PlannerObstacle {
                shape,
                velocity: b.velocity,
            })
            .collect();
        let mut planned = Vec::with_capacity(agents.len());
        for i in 0..agents.len() {
            neighbours.clear();
            neighbours.extend(
                agents
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, a)| Neighbour {
                        position: a.position,
                        velocity: a.velocity,
                        radius: params.radius,
                    }),
            );
            let a = &mut agents[i];
            let preferred = preferred_velocity_to(a.position, a.goal, params.max_speed, 2.0);
            let v = a
                .planner
                .plan(a.position, a.velocity, preferred, &neighbours, &obstacles);
            assert!(v.norm() <= params.max_speed, "speed {}", v.norm());
            if !a.planner.last_plan_was_feasible() {
                out.infeasible_steps += 1;
            }
            planned.push(v);
        }
        for i in 0..agents.len() {
            for j in i + 1..agents.len() {
                let d = min_pair_distance(
                    agents[j].position - agents[i].position,
                    planned[j] - planned[i],
                    dt,
                );
                out.min_pair_distance = out.min_pair_distance.min(d);
            }
            for b in boxes {
                let d = b.min_distance_over_step(&agents[i].position, &planned[i], t, dt);
                out.min_obstacle_clearance = out.min_obstacle_clearance.min(d);
            }
        }
        for (a, v) in agents.iter_mut().zip(&planned) {
            a.position += v * dt;
            a.velocity = *v;
        }
        t += dt;
        out.steps += 1;
        if agents.iter().all(|a| (a.position - a.goal).norm() < 0.05) {
            out.all_arrived = true;
            break;
        }
    }
    out
}

#[test]
fn two_agents_head_on_swap_without_coming_closer_than_two_radii() {
    let params = PlannerParams::default();
    let a = Vec3::new(-5.0, 0.0, 1.0);
    let b = Vec3::new(5.0, 0.0, 1.0);
    let out = simulate(params, &[(a, b), (b, a)], &[], 60.0);
    assert!(out.all_arrived, "arrived within {} steps", out.steps);
    assert!(
        out.min_pair_distance >= 2.0 * params.radius - TOL,
        "min distance {}",
        out.min_pair_distance
    );
    assert_eq!(out.infeasible_steps, 0);
}

fn ring(n: usize, radius: f64, z: f64) -> Vec<(Vec3, Vec3)> {
    (0..n)
        .map(|k| {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            let p = Vec3::new(radius * phi.cos(), radius * phi.sin(), z);
            (p, Vec3::new(-p.x, -p.y, z))
        })
        .collect()
}

#[test]
fn ring_of_8_swaps_to_antipodes_without_collision() {
    let params = PlannerParams::default();
    let out = simulate(params, &ring(8, 4.0, 1.5), &[], 120.0);
    assert!(out.all_arrived, "arrived within {} steps", out.steps);
    assert!(
        out.min_pair_distance >= 2.0 * params.radius - TOL,
        "min distance {}",
        out.min_pair_distance
    );
}

/// Sixteen agents squeeze each other near the centre: some programs are infeasible (an
/// agent between two neighbours whose planes push it in opposite directions), and there
/// ORCA's guarantee does not hold. The fallback keeps the overlap to a few centimetres
/// (0.567 m at worst for 0.6 m when this was written) and everyone arrives.
#[test]
fn ring_of_16_swaps_to_antipodes_with_at_most_a_slight_overlap() {
    let params = PlannerParams::default();
    let out = simulate(params, &ring(16, 5.0, 1.5), &[], 120.0);
    assert!(out.all_arrived, "arrived within {} steps", out.steps);
    assert!(
        out.infeasible_steps > 0,
        "the squeeze is expected to be infeasible"
    );
    assert!(
        out.min_pair_distance >= 2.0 * params.radius - 0.05,
        "min distance {} (infeasible steps {})",
        out.min_pair_distance,
        out.infeasible_steps
    );
}

#[test]
fn static_box_between_agent_and_goal_is_never_entered_and_is_passed() {
    let params = PlannerParams::default();
    let cube = MovingBox {
        lo: Vec3::new(-1.0, -1.0, -1.0),
        hi: Vec3::new(1.0, 1.0, 1.0),
        velocity: Vec3::zeros(),
    };
    for start_y in [0.0, 0.4, -0.7] {
        let start = Vec3::new(-5.0, start_y, 0.0);
        let goal = Vec3::new(5.0, 0.0, 0.0);
        let out = simulate(params, &[(start, goal)], &[cube], 60.0);
        assert!(
            out.min_obstacle_clearance >= params.radius - TOL,
            "start y {start_y}: clearance {}",
            out.min_obstacle_clearance
        );
        assert!(out.all_arrived, "start y {start_y}: not around the box");
        assert_eq!(
            out.infeasible_steps, 0,
            "static obstacles are always feasible"
        );
    }
}

#[test]
fn a_tall_column_beside_the_path_costs_no_time() {
    // The straight path at y = 1 clears the column (|y| <= 0.4, floor to ceiling) by
    // 0.6 m, twice the agent's radius, so going past it needs no detour. The agent flies
    // at mid-height, above the column's centroid: the side of the column it is on must
    // come from the closest point, not from the centroid (whose offset is tilted and
    // made the agent crawl past at a few cm/s).
    let params = PlannerParams::default();
    let column = MovingBox {
        lo: Vec3::new(-0.3, -0.4, 0.0),
        hi: Vec3::new(0.3, 0.4, 10.0),
        velocity: Vec3::zeros(),
    };
    let start = Vec3::new(-6.0, 1.0, 7.0);
    let goal = Vec3::new(6.0, 1.0, 7.0);
    let free = simulate(params, &[(start, goal)], &[], 60.0);
    let past = simulate(params, &[(start, goal)], &[column], 60.0);
    assert!(free.all_arrived && past.all_arrived);
    assert!(
        past.steps <= free.steps + 1,
        "{} steps past the column, {} without it",
        past.steps,
        free.steps
    );
    assert!(past.min_obstacle_clearance >= params.radius - TOL);
}

#[test]
fn wide_wall_straight_ahead_is_never_entered() {
    // A wall much wider than the agent's horizon: getting around is not guaranteed, not
    // entering is.
    let params = PlannerParams::default();
    let wall = MovingBox {
        lo: Vec3::new(-0.1, -20.0, -20.0),
        hi: Vec3::new(0.1, 20.0, 20.0),
        velocity: Vec3::zeros(),
    };
    let out = simulate(
        params,
        &[(Vec3::new(-4.0, 0.3, 0.0), Vec3::new(4.0, 0.0, 0.0))],
        &[wall],
        20.0,
    );
    assert!(
        out.min_obstacle_clearance >= params.radius - TOL,
        "clearance {}",
        out.min_obstacle_clearance
    );
}

#[test]
fn moving_box_crossing_the_path_is_avoided() {
    let params = PlannerParams::default();
    // A 1 m box crossing the agent's straight path at 1 m/s, timed to meet it there.
    let crossing = MovingBox {
        lo: Vec3::new(-0.5, -4.5, -0.5),
        hi: Vec3::new(0.5, -3.5, 0.5),
        velocity: Vec3::new(0.0, 1.0, 0.0),
    };
    for start_x in [-5.0, -4.0, -6.0] {
        let out = simulate(
            params,
            &[(Vec3::new(start_x, 0.0, 0.0), Vec3::new(6.0, 0.0, 0.0))],
            &[crossing],
            60.0,
        );
        assert!(
            out.min_obstacle_clearance >= params.radius - TOL,
            "start x {start_x}: clearance {}",
            out.min_obstacle_clearance
        );
        assert!(out.all_arrived, "start x {start_x}");
    }
}

#[test]
fn agents_and_obstacles_together() {
    // Four agents crossing through a gap beside a box.
    let params = PlannerParams::default();
    let cube = MovingBox {
        lo: Vec3::new(-0.8, -0.8, -0.8),
        hi: Vec3::new(0.8, 0.8, 0.8),
        velocity: Vec3::zeros(),
    };
    let pairs = [
        (Vec3::new(-5.0, 0.2, 0.0), Vec3::new(5.0, 0.2, 0.0)),
        (Vec3::new(5.0, -0.2, 0.0), Vec3::new(-5.0, -0.2, 0.0)),
        (Vec3::new(0.2, -5.0, 0.0), Vec3::new(0.2, 5.0, 0.0)),
        (Vec3::new(-0.2, 5.0, 0.0), Vec3::new(-0.2, -5.0, 0.0)),
    ];
    let out = simulate(params, &pairs, &[cube], 90.0);
    assert!(
        out.min_obstacle_clearance >= params.radius - TOL,
        "clearance {}",
        out.min_obstacle_clearance
    );
    assert!(
        out.min_pair_distance >= 2.0 * params.radius - 1e-3,
        "pair distance {} (infeasible steps {})",
        out.min_pair_distance,
        out.infeasible_steps
    );
    assert!(out.all_arrived);
}

#[test]
fn non_finite_inputs_hover_and_report_infeasible() {
    let mut planner = Planner::new(PlannerParams::default()).expect("valid");
    let nan = Vec3::new(f64::NAN, 0.0, 0.0);
    let cube = ConvexPolytope3::from_box(Vec3::repeat(2.0), Vec3::repeat(3.0)).expect("box");
    let v = planner.plan(nan, Vec3::zeros(), Vec3::x(), &[], &[]);
    assert_eq!(v, Vec3::zeros());
    assert!(!planner.last_plan_was_feasible());
    assert_eq!(planner.last_outcome(), PlanOutcome::InvalidInput);

    let bad_neighbour = Neighbour {
        position: Vec3::x(),
        velocity: Vec3::new(0.0, f64::INFINITY, 0.0),
        radius: 0.3,
    };
    let v = planner.plan(
        Vec3::zeros(),
        Vec3::zeros(),
        Vec3::x(),
        &[bad_neighbour],
        &[],
    );
    assert_eq!(v, Vec3::zeros());
    assert!(!planner.last_plan_was_feasible());

    let bad_obstacle = PlannerObstacle {
        shape: &cube,
        velocity: nan,
    };
    let v = planner.plan(
        Vec3::zeros(),
        Vec3::zeros(),
        Vec3::x(),
        &[],
        &[bad_obstacle],
    );
    assert_eq!(v, Vec3::zeros());
    assert!(!planner.last_plan_was_feasible());

    // And it recovers on the next valid call.
    let v = planner.plan(Vec3::zeros(), Vec3::zeros(), Vec3::x(), &[], &[]);
    assert!((v - Vec3::x()).norm() < 1e-12);
    assert!(planner.last_plan_was_feasible());
}

#[test]
fn overlapping_agents_separate() {
    let params = PlannerParams::default();
    let mut a = Planner::new(params).expect("valid");
    let other = Neighbour {
        position: Vec3::new(0.3, 0.0, 0.0),
        velocity: Vec3::zeros(),
        radius: 0.3,
    };
    let v = a.plan(Vec3::zeros(), Vec3::zeros(), Vec3::zeros(), &[other], &[]);
    assert!(v.x < -0.5, "moves away from the overlap: {v:?}");
}

fn vec3(range: f64) -> impl Strategy<Value = Vec3> {
    (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Random scenes: the speed limit always holds, and with static obstacles only the
    /// step taken never brings the agent's centre into an obstacle dilated by its radius.
    #[test]
    fn speed_limit_and_static_obstacle_safety(
        velocity in vec3(2.0),
        preferred in vec3(5.0),
        neighbours in prop::collection::vec((vec3(4.0), vec3(2.0)), 0..12),
        boxes in prop::collection::vec((vec3(3.0), vec3(1.0)), 0..4),
    ) {
        let params = PlannerParams::default();
        let r = params.radius;
        let boxes: Vec<MovingBox> = boxes
            .into_iter()
            .map(|(c, h)| MovingBox {
                lo: c - h.abs() - Vec3::repeat(0.05),
                hi: c + h.abs() + Vec3::repeat(0.05),
                velocity: Vec3::zeros(),
            })
            .filter(|b| b.distance(&Vec3::zeros(), 0.0) > r + 1e-3)
            .collect();
        let shapes: Vec<ConvexPolytope3> = boxes.iter().map(|b| b.at(0.0)).collect();
        let obstacles: Vec<PlannerObstacle<'_>> = shapes
            .iter()
            .map(|shape| PlannerObstacle { shape, velocity: Vec3::zeros() })
            .collect();
        let neighbours: Vec<Neighbour> = neighbours
            .into_iter()
            .map(|(position, velocity)| Neighbour { position, velocity, radius: r })
            .collect();
        let mut planner = Planner::new(params).expect("valid");
        let v = planner.plan(Vec3::zeros(), velocity, preferred, &neighbours, &obstacles);
        prop_assert!(v.norm() <= params.max_speed, "speed {}", v.norm());
        prop_assert_ne!(planner.last_outcome(), PlanOutcome::ObstaclesRelaxed);
        prop_assert_ne!(planner.last_outcome(), PlanOutcome::InvalidInput);
        for b in &boxes {
            // Over the obstacle horizon, not just one step.
            let d = b.min_distance_over_step(&Vec3::zeros(), &v, 0.0, params.obstacle_time_horizon);
            prop_assert!(d >= r - TOL, "clearance {} < r", d);
        }
        let (planes, num_obstacle) = planner.last_constraints();
        for plane in &planes[..num_obstacle] {
            prop_assert!(plane.violation(&v) <= 1e-7);
        }
    }
}
