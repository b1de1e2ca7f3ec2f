//! One test per table of the thesis's evaluation (`swarm tables`): the bounds this
//! implementation holds on the thesis's own measures, every run deterministic for the
//! scenario's seed. The measures are those of `sim::metrics`: inter-agent distances
//! between agents of the same team, collisions with the smallest body clearance over all
//! pairs.

use std::path::Path;

use sim::metrics::{RunMetrics, aggregate};
use sim::{Method, Scenario, run_variants};

fn scenario(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/scenarios")
        .join(name);
    let text = std::fs::read_to_string(&path).expect("scenario file");
    Scenario::from_toml_str(&text).expect("valid scenario")
}

fn run_all(s: &Scenario) -> Vec<RunMetrics> {
    let all: Vec<usize> = (0..s.variants().len()).collect();
    run_variants(s, &all, s.seed, 2)
        .expect("runs")
        .into_iter()
        .map(|r| {
            assert!(
                r.violations.is_empty(),
                "{}: {:?}",
                r.metrics.label,
                r.violations
            );
            r.metrics
        })
        .collect()
}

/// No contact in any run, and bodies kept apart.
fn assert_safe(runs: &[RunMetrics]) {
    for m in runs {
        assert_eq!(
            m.collisions.robot_robot + m.collisions.robot_obstacle,
            0,
            "{}: {:?}",
            m.label,
            m.collisions
        );
        let c = m.min_clearance_m;
        let robots = c.robot_robot.expect("two robots or more");
        assert!(robots > 0.05, "{}: robot clearance {robots} m", m.label);
        if let Some(obstacles) = c.robot_obstacle {
            assert!(
                obstacles > 0.0,
                "{}: obstacle clearance {obstacles} m",
                m.label
            );
        }
    }
}

#[test]
fn table_5_1_static_environment() {
    let s = scenario("thesis-static.toml");
    let runs = run_all(&s);
    assert_safe(&runs);
    let new: Vec<&RunMetrics> = runs.iter().filter(|r| r.method == Method::Gdofcr).collect();
    let original: Vec<&RunMetrics> = runs
        .iter()
        .filter(|r| r.method == Method::Original)
        .collect();
    assert_eq!((new.len(), original.len()), (13, 13));
    // The new method reaches the reference from every start (100 %).
    assert!(
        new.iter().all(|r| r.success),
        "{:?}",
        new.iter().map(|r| r.success).collect::<Vec<_>>()
    );
    // The original approach from at least 9 of 13 (thesis: 77 %).
    let reached = original.iter().filter(|r| r.success).count();
    assert!(reached >= 9, "original approach: {reached} of 13");
    // The formation keeps its size: the mean within-team distance is within 10 % of the
    // thesis's 1.94 m (it was 1.61 m when the formation shrank to its smallest scale).
    let a = aggregate(new.iter().copied());
    let mean = a.inter_agent_distance_m.mean.unwrap();
    assert!((mean - 1.94).abs() <= 0.1 * 1.94, "mean {mean}");
    // Every run of the new method ends as one team, and it splits only where the
    // members' avoidance actions differ (thesis: at the frontal start alone).
    assert!(new.iter().all(|r| r.final_teams == 1));
    let split = new.iter().filter(|r| r.splits > 0).count();
    assert!(split <= 3, "{split} of 13 starts split");
    // Where the team stays whole it keeps its formation's size: no two members closer
    // than 1.3 m (the square's side is 1.5 m; it shrank to 0.5 m once, and drones held
    // back beside the column closed it to 0.9 m).
    for r in new.iter().filter(|r| r.splits == 0) {
        let min = r.inter_agent_distance_m.min.unwrap();
        assert!(min >= 1.3, "{}: closest members {min} m", r.label);
    }
}

#[test]
fn table_5_2_dynamic_environment() {
    let s = scenario("thesis-dynamic.toml");
    let runs = run_all(&s);
    assert_safe(&runs);
    let new = runs.iter().find(|r| r.method == Method::Gdofcr).unwrap();
    // The team splits to let the obstacle through, merges again and ends as one team.
    assert!(new.splits >= 1 && new.merges >= 1, "{new:?}");
    assert_eq!(new.final_teams, 1);
    // At most one iteration (1 s) with a broken formation (thesis: none).
    assert!(new.time_broken_s <= 1.0 + 1e-9, "{}", new.time_broken_s);
    // It tracks the circle: the centroid stays within 0.7 m of the path (the teams'
    // centroids pass the obstacle on either side of it for the 8 s of the split).
    let tracking = new.reference_tracking_m.expect("a moving reference");
    assert!(tracking.max.unwrap() < 0.7, "{tracking:?}");
    assert!(tracking.mean.unwrap() < 0.2, "{tracking:?}");
    // The original approach never splits; the new one tracks closer.
    let original = runs.iter().find(|r| r.method == Method::Original).unwrap();
    assert_eq!(original.splits, 0);
    assert!(tracking.mean < original.reference_tracking_m.unwrap().mean);
}

#[test]
fn table_5_3_parameters_static() {
    let s = scenario("thesis-parameters.toml");
    let runs = run_all(&s);
    assert_eq!(runs.len(), 11, "default and ten changed parameters");
    assert_safe(&runs);
    // The frontal start splits with every parameter set, and every run reaches the
    // reference, also r_B = 2: its regions are bounded by the reachable space, not by
    // the 2 m view in which the whole team had crawled (README, "The region's bounds").
    for m in &runs {
        assert!(m.splits >= 1, "{}", m.label);
        assert!(m.success, "{} does not reach the reference", m.label);
    }
}

#[test]
fn table_5_4_parameters_dynamic() {
    let s = scenario("thesis-parameters-dynamic.toml");
    let runs = run_all(&s);
    assert_eq!(runs.len(), 11);
    assert_safe(&runs);
    // The thesis: "the formations merge back into one team in all simulations".
    for m in &runs {
        assert!(m.splits >= 1 && m.merges >= 1, "{}", m.label);
        assert!(!m.deadlock, "{}", m.label);
        assert_eq!(m.final_teams, 1, "{}", m.label);
    }
}

#[test]
fn sixteen_robots_pass_the_window_and_reach_the_final_reference() {
    let s = scenario("thesis-sixteen.toml");
    let runs = run_all(&s);
    assert_safe(&runs);
    let m = &runs[0];
    // Success counts only once the second reference [90, 10, 5] holds (from 40 s); the
    // window is at x = 60..61, so reaching it means the team passed the window.
    assert!(m.success, "{m:?}");
    assert!(m.time_to_goal_s.unwrap() > 40.0);
    assert!(m.splits >= 1 && m.merges >= 1);
    assert_eq!(m.final_teams, 1);
}

#[test]
fn randomised_worlds_stay_safe_and_do_not_deadlock() {
    let s = scenario("thesis-random.toml");
    let runs = run_all(&s);
    assert_eq!(runs.len(), 30);
    assert_safe(&runs);
    // Thesis 5-2-2: one deadlock in 30; scattering is temporary.
    assert!(runs.iter().filter(|r| r.deadlock).count() <= 1);
    let one_team = runs.iter().filter(|r| r.final_teams == 1).count();
    assert!(one_team >= 27, "{one_team} of 30 end as one team");
}
