//! The short version of the scale scenarios (issue: a hundred and twenty-eight drones in
//! the embedded simulation). The whole runs are `swarm run configs/scenarios/swarm-128.toml`
//! and `swarm-64.toml` (BENCHMARKS.md, "How the cost grows"); here the first 16 s, in
//! which the teams reach the ring of columns, split around it and merge with their
//! partners: every agent computes its own regions and formation in every epoch, nobody
//! touches, and teams change hands as the method says.

mod common;

use protocol::Event;
use sim::run_scenario;

#[test]
fn a_hundred_and_twenty_eight_drones_split_and_merge_without_contact() {
    let mut s = common::load("swarm-128.toml");
    assert_eq!(s.agents.len(), 128);
    assert_eq!(s.teams.len(), 16);
    s.duration = 16.0;
    let run = run_scenario(&s, 0, s.seed).expect("run");
    let m = &run.metrics;
    // One iteration per agent and epoch (f_f = 1 Hz): nobody skipped its own.
    assert_eq!(m.agent_iterations, 128 * 16, "{m:?}");
    assert_eq!(
        m.collisions.robot_robot + m.collisions.robot_obstacle,
        0,
        "{m:?}"
    );
    let c = m.min_clearance_m;
    assert!(c.robot_robot.unwrap() > 0.1, "{c:?}");
    assert!(c.robot_obstacle.unwrap() > 0.05, "{c:?}");
    assert!(run.violations.is_empty(), "{:?}", run.violations);
    // The columns split teams, and partners sharing a reference merge across teams.
    let splits = run
        .events
        .iter()
        .filter(|e| matches!(e.event, Event::Split { .. }))
        .count();
    let merges = run
        .events
        .iter()
        .filter(|e| matches!(e.event, Event::Merged { .. }))
        .count();
    assert!(m.splits >= 2 && splits > 0, "{m:?}");
    assert!(m.merges >= 2 && merges > 0, "{m:?}");
    // A merge across teams: some agent ends in a team with members of two scenario teams.
    let crossed = run.events.iter().any(|e| match &e.event {
        Event::TeamChanged { members, .. } => {
            let firsts: std::collections::BTreeSet<_> = members.iter().map(|a| a / 8).collect();
            firsts.len() >= 2
        }
        _ => false,
    });
    assert!(crossed, "no team of members from two scenario teams");
}
