//! Whole runs: determinism, the quick scenario, the metrics document.

mod common;

use common::load;
use serde_json::Value;
use sim::{MetricsReport, RunResult, Scenario, run_scenario, run_variants};

/// The metrics without the measured compute time (the only wall-clock quantity).
fn deterministic_metrics(r: &RunResult) -> Value {
    let mut v = serde_json::to_value(&r.metrics).unwrap();
    v.as_object_mut()
        .unwrap()
        .remove("compute_us_per_agent_iteration");
    v
}

fn csv(r: &RunResult) -> Vec<u8> {
    let mut out = Vec::new();
    sim::trace::write_csv(&r.trace, &mut out).unwrap();
    out
}

/// The quick scenario over a lossy, jittery radio with a crash and a restart, so that
/// every random draw and every fault path is exercised.
fn faulty_quick() -> Scenario {
    let text = std::fs::read_to_string(common::scenario_path("quick.toml")).unwrap();
    let text = text.replace(
        "[radio]\nrange = 3.0\n",
        "[radio]\nrange = 3.0\nduplication = 0.1\nlatency = { kind = \"uniform\", lo = 0.001, hi = 0.03 }\n\
         loss = { kind = \"bernoulli\", p = 0.2 }\n",
    ) + "\n[[faults]]\nat = 1.0\nkind = \"crash\"\nnode = 2\n\n[[faults]]\nat = 2.5\nkind = \"restart\"\nnode = 2\n";
    Scenario::from_toml_str(&text).unwrap()
}

#[test]
fn same_scenario_and_seed_give_identical_metrics_and_traces() {
    for scenario in [load("quick.toml"), faulty_quick()] {
        let a = run_scenario(&scenario, 0, 42).unwrap();
        let b = run_scenario(&scenario, 0, 42).unwrap();
        assert_eq!(deterministic_metrics(&a), deterministic_metrics(&b));
        assert_eq!(csv(&a), csv(&b));
        assert_eq!(a.events, b.events);
    }
}

#[test]
fn sweep_over_workers_equals_runs_one_by_one() {
    let s = load("thesis-consensus.toml");
    let both = run_variants(&s, &[0, 1], 3, 2).unwrap();
    for (i, r) in both.iter().enumerate() {
        assert_eq!(r.variant.index, i);
        let alone = run_scenario(&s, i, 3).unwrap();
        assert_eq!(deterministic_metrics(r), deterministic_metrics(&alone));
        assert_eq!(csv(r), csv(&alone));
    }
}

#[test]
fn quick_scenario_reaches_its_reference_without_collision() {
    let s = load("quick.toml");
    let r = run_scenario(&s, 0, s.seed).unwrap();
    let m = &r.metrics;
    assert!(m.success, "{m:#?}");
    assert!(m.time_to_goal_s.unwrap() < s.duration);
    assert_eq!(m.collisions.robot_robot, 0, "{m:#?}");
    assert_eq!(m.collisions.robot_obstacle, 0, "{m:#?}");
    assert!(!m.deadlock);
}

#[test]
fn a_crashed_drone_stops_and_a_restarted_one_flies_again() {
    let s = faulty_quick();
    let r = run_scenario(&s, 0, 1).unwrap();
    let rows: Vec<_> = r.trace.iter().filter(|row| row.agent == 2).collect();
    let at = |t: f64| rows.iter().find(|row| (row.time - t).abs() < 1e-9).unwrap();
    assert!(!at(0.9).crashed && at(1.5).crashed && !at(2.6).crashed);
    // Braking from at most 2 m/s at 4 m/s^2 takes 0.5 s: still by 1.6 s.
    assert!(at(1.6).velocity.norm() < 1e-9);
    assert!((at(2.4).position - at(1.6).position).norm() < 1e-9);
    assert!(at(3.5).velocity.norm() > 0.1);
}

#[test]
fn metrics_document_has_every_measure() {
    let s = load("quick.toml");
    let r = run_scenario(&s, 0, 5).unwrap();
    let report = MetricsReport::new(vec![r.metrics]);
    let doc = serde_json::to_value(&report).unwrap();
    let run = &doc["runs"][0];
    for key in [
        "scenario",
        "method",
        "seed",
        "success",
        "time_to_goal_s",
        "collisions",
        "inter_agent_distance_m",
        "time_split_s",
        "max_teams",
        "time_broken_s",
        "splits",
        "merges",
        "deadlock",
        "compute_us_per_agent_iteration",
        "messages_per_agent_iteration",
        "bytes_per_agent_iteration",
    ] {
        assert!(run.get(key).is_some(), "runs[0].{key} missing in {run}");
    }
    for key in ["robot_robot", "robot_obstacle"] {
        assert!(run["collisions"].get(key).is_some(), "collisions.{key}");
    }
    for key in ["mean", "max", "min", "std"] {
        assert!(
            run["inter_agent_distance_m"][key].is_number(),
            "distance {key}"
        );
    }
    for key in ["median", "p99"] {
        assert!(
            run["compute_us_per_agent_iteration"][key].is_number(),
            "compute {key}"
        );
    }
    let summary = &doc["summary"];
    for key in [
        "runs",
        "success_rate",
        "collisions",
        "deadlocks",
        "time_to_goal_s",
        "inter_agent_distance_m",
        "time_split_s",
        "max_teams",
        "time_broken_s",
        "splits",
        "merges",
        "compute_us_per_agent_iteration",
        "messages_per_agent_iteration",
        "bytes_per_agent_iteration",
        "groups",
    ] {
        assert!(
            summary.get(key).is_some(),
            "summary.{key} missing in {summary}"
        );
    }
    assert_eq!(summary["runs"], 1);
}

#[test]
fn unknown_variant_is_an_error() {
    let s = load("quick.toml");
    assert!(matches!(
        run_scenario(&s, 5, 1),
        Err(sim::SimError::NoSuchVariant {
            variant: 5,
            count: 1
        })
    ));
}

#[test]
fn membership_invariants_hold_over_seeds_of_a_lossy_radio_with_a_crash_and_a_restart() {
    // Every embedded run checks them; here over many draws of loss, jitter and
    // duplication, and over the fault scenario's partition-free crash and rejoin.
    let s = faulty_quick();
    for seed in 0..24 {
        let r = run_scenario(&s, 0, seed).unwrap();
        assert!(
            r.violations.is_empty(),
            "seed {seed} (replay: swarm run with --seed {seed}): {:?}",
            r.violations
        );
    }
    let faults = load("faults.toml");
    let r = run_scenario(&faults, 0, faults.seed).unwrap();
    assert!(r.violations.is_empty(), "{:?}", r.violations);
}
