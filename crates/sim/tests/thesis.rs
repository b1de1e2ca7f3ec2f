//! The thesis's behaviour in its scenarios (chapter 5), end to end through the embedded
//! simulation: agents, radio model, planner and world.

use std::collections::BTreeMap;
use std::path::Path;

use protocol::{AgentId, Event, TeamId};
use regions::goal::AvoidanceAction;
use sim::{LoggedEvent, Method, RunResult, Scenario, run_scenario, run_variants};

fn scenario(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/scenarios")
        .join(name);
    let text = std::fs::read_to_string(&path).expect("scenario file");
    Scenario::from_toml_str(&text).expect("valid scenario")
}

/// The variants of `scenario` with method `method`.
fn variants_of(scenario: &Scenario, method: Method) -> Vec<usize> {
    scenario
        .variants()
        .iter()
        .enumerate()
        .filter(|(_, v)| v.method == method)
        .map(|(i, _)| i)
        .collect()
}

/// The first split: the two new teams' members (as their members report them right after
/// it) and every agent's avoidance action in the iteration that split.
struct FirstSplit {
    teams: Vec<Vec<AgentId>>,
    actions: BTreeMap<AgentId, AvoidanceAction>,
}

fn first_split(run: &RunResult) -> Option<FirstSplit> {
    let (at, into) = run.events.iter().find_map(|e| match &e.event {
        Event::Split { into, .. } => Some((e.time, *into)),
        _ => None,
    })?;
    let mut teams: BTreeMap<TeamId, Vec<AgentId>> = BTreeMap::new();
    for e in run.events.iter().filter(|e| e.time >= at) {
        if let Event::TeamChanged { team, members } = &e.event
            && into.contains(team)
        {
            teams.entry(*team).or_insert_with(|| members.clone());
        }
    }
    let mut actions = BTreeMap::new();
    for LoggedEvent { time, agent, event } in &run.events {
        if let Event::Avoidance { action, .. } = event
            && *time <= at + 1e-9
        {
            actions.insert(*agent, *action);
        }
    }
    Some(FirstSplit {
        teams: teams.into_values().collect(),
        actions,
    })
}

fn grouped_by_action(split: &FirstSplit) -> bool {
    split.teams.iter().all(|members| {
        let acts: Vec<_> = members
            .iter()
            .filter_map(|a| split.actions.get(a))
            .collect();
        acts.len() == members.len() && acts.windows(2).all(|w| w[0] == w[1])
    })
}

#[test]
fn thesis_static_every_start_reaches_the_reference_without_collision() {
    let s = scenario("thesis-static.toml");
    let runs = run_variants(&s, &variants_of(&s, Method::Gdofcr), s.seed, 2).expect("runs");
    assert_eq!(runs.len(), 13);
    for r in &runs {
        let m = &r.metrics;
        assert!(m.success, "{}: did not reach the reference", m.label);
        assert_eq!(
            m.collisions.robot_robot + m.collisions.robot_obstacle,
            0,
            "{}: collisions {:?}",
            m.label,
            m.collisions
        );
        assert!(r.violations.is_empty(), "{}: {:?}", m.label, r.violations);
    }
}

#[test]
fn frontal_start_splits_two_and_two_by_avoidance_action_and_merges_after_the_obstacle() {
    // The large central cuboid of thesis-static-hard, straight in front of the reference.
    let s = scenario("thesis-static-hard.toml");
    // The start centre [2, 8, 6] is the seventh offset (y = 14 down to 2).
    let frontal = variants_of(&s, Method::Gdofcr)[6];
    assert_eq!(s.variants()[frontal].start_offset, geom::Vec3::zeros());
    let run = run_scenario(&s, frontal, s.seed).expect("run");
    let split = first_split(&run).expect("the frontal start splits");
    let mut sizes: Vec<usize> = split.teams.iter().map(Vec::len).collect();
    sizes.sort_unstable();
    assert_eq!(sizes, vec![2, 2], "teams {:?}", split.teams);
    assert!(
        grouped_by_action(&split),
        "teams {:?} actions {:?}",
        split.teams,
        split.actions
    );
    let sides: Vec<_> = split.teams.iter().map(|t| split.actions[&t[0]]).collect();
    assert_ne!(sides[0], sides[1], "the two teams avoid on different sides");
    let split_at = run
        .events
        .iter()
        .find(|e| matches!(e.event, Event::Split { .. }))
        .map(|e| e.time)
        .unwrap();
    assert!(
        run.events
            .iter()
            .any(|e| e.time > split_at && matches!(e.event, Event::Merged { .. })),
        "the teams merge again after the obstacle"
    );
    assert!(run.metrics.success && run.metrics.merges >= 1);
}

/// After the frontal split and the merge the team holds its reference for a minute and a
/// half and stays one team. It once split at 65 s while hovering, from a Chebyshev LP
/// that called a member's region empty, and members around the reference kept
/// opposite additional half-spaces (4-15), which split larger teams on arrival.
#[test]
fn a_team_holding_its_reference_stays_one_team() {
    let mut s = scenario("thesis-static-hard.toml");
    s.duration = 110.0;
    let frontal = variants_of(&s, Method::Gdofcr)[6];
    let run = run_scenario(&s, frontal, s.seed).expect("run");
    let m = &run.metrics;
    assert!(m.success, "{m:?}");
    assert_eq!((m.splits, m.merges, m.final_teams), (1, 1, 1), "{m:?}");
    let merged_at = run
        .events
        .iter()
        .find(|e| matches!(e.event, Event::Merged { .. }))
        .map(|e| e.time)
        .expect("a merge");
    assert!(merged_at < 20.0, "{merged_at}");
    assert!(run.violations.is_empty(), "{:?}", run.violations);
}

#[test]
fn without_obstacle_consensus_the_first_partition_is_not_by_avoidance_action() {
    let s = scenario("thesis-consensus.toml");
    let variants = s.variants();
    let with = variants
        .iter()
        .position(|v| v.obstacle_consensus)
        .expect("consensus variant");
    let without = variants
        .iter()
        .position(|v| !v.obstacle_consensus)
        .expect("no-consensus variant");
    let with =
        first_split(&run_scenario(&s, with, s.seed).expect("run")).expect("splits with consensus");
    assert!(
        grouped_by_action(&with),
        "with consensus: {:?} {:?}",
        with.teams,
        with.actions
    );
    // 5-3: the rear agents do not see the obstacle yet, compute large regions that
    // intersect everyone's, and the first cut does not follow the avoidance actions.
    let without = first_split(&run_scenario(&s, without, s.seed).expect("run"))
        .expect("splits without consensus");
    assert!(
        !grouped_by_action(&without),
        "without consensus: {:?} {:?}",
        without.teams,
        without.actions
    );
}

#[test]
fn original_method_reaches_the_reference_from_most_starts_and_deadlocks_frontally() {
    // Table 5-1: the original approach [2] reaches the reference from 77 % of the 13
    // starts and deadlocks where it approaches the central obstacle frontally (y = 7..9).
    // Its regions grow along the team's direction of movement; it has no avoidance
    // action, so it makes no progress where that direction is blocked.
    let s = scenario("thesis-static.toml");
    let runs = run_variants(&s, &variants_of(&s, Method::Original), s.seed, 2).expect("runs");
    assert_eq!(runs.len(), 13);
    let ok = runs.iter().filter(|r| r.metrics.success).count();
    assert!(
        ok >= 9,
        "original approach: {ok}/13 starts reach the reference"
    );
    for r in &runs {
        let m = &r.metrics;
        assert_eq!(
            m.collisions.robot_robot + m.collisions.robot_obstacle,
            0,
            "{}",
            m.label
        );
        // The starts y = 14..10 and 6..2 (offsets +6..+2, -2..-6) are not frontal.
        let offset = s.variants()[m.variant].start_offset.y;
        if offset.abs() >= 2.5 {
            assert!(m.success, "{}: a non-frontal start deadlocked", m.label);
        }
    }
}

#[test]
fn sixteen_split_eight_and_eight_around_the_obstacle_and_merge_into_one_team_again() {
    // 5-1-2: the 4x4x1 team splits into two teams of eight that pass the obstacle on
    // either side, merges back into one team of sixteen and reaches the reference.
    let s = scenario("sixteen-static.toml");
    let run = run_scenario(&s, 0, s.seed).expect("run");
    let m = &run.metrics;
    assert!(m.success, "{m:?}");
    assert_eq!(m.collisions.robot_robot + m.collisions.robot_obstacle, 0);
    assert!(run.violations.is_empty(), "{:?}", run.violations);
    let split = first_split(&run).expect("the team of sixteen splits");
    let mut sizes: Vec<usize> = split.teams.iter().map(|g| g.len()).collect();
    sizes.sort_unstable();
    assert_eq!(sizes, vec![8, 8], "{:?}", split.teams);
    // The halves are the two sides across the direction of flight (y), whole columns
    // of the square: ids 0..16 run along y fastest.
    for g in &split.teams {
        let low = g.iter().all(|a| a % 4 < 2);
        let high = g.iter().all(|a| a % 4 >= 2);
        assert!(low || high, "{g:?}");
    }
    // "The computed avoidance actions of the robots within one team coincide."
    assert!(grouped_by_action(&split), "{:?}", split.actions);
    assert!(m.merges >= 1 && m.final_teams == 1, "{m:?}");
}
