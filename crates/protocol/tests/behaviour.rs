//! The thesis's behaviours over the radio model of `net_emulator`: split by avoidance
//! action, merge of teams flying together, a team whose radio graph is cut, a crash, and
//! flooding within `d_G` rounds.

mod common;

use std::collections::BTreeSet;

use common::*;
use geom::{ConvexPolytope3, Vec3};
use net_emulator::{Fault, FaultEvent};
use protocol::*;
use regions::gdofcr::{AgentView, Obstacle, RegionComputer, RegionParams};
use regions::goal::AvoidanceAction;

fn fixed(x: f64, y: f64, z: f64) -> Reference {
    Reference::Fixed {
        position: Vec3::new(x, y, z),
    }
}

fn world(
    positions: &[(AgentId, [f64; 3], &[AgentId])],
    reference: &Reference,
    radio: RadioSetup,
    seed: u64,
    tweak: impl Fn(&mut AgentConfig),
) -> World {
    let agents = positions
        .iter()
        .map(|(id, p, team)| {
            let mut c = config(*id, team, 6.0);
            tweak(&mut c);
            (c, Vec3::from(*p))
        })
        .collect();
    World::new(agents, reference, radio, seed)
}

/// The frontal box of the thesis's 5-1-1 and a square of four agents facing it.
const SQUARE: [(AgentId, [f64; 3]); 4] = [
    (1, [1.25, 8.75, 6.0]),
    (2, [1.25, 7.25, 6.0]),
    (3, [2.75, 8.75, 6.0]),
    (4, [2.75, 7.25, 6.0]),
];

fn frontal_box() -> SensedObstacle {
    cuboid(1, [5.0, 6.5, 3.0], [7.0, 9.5, 9.0])
}

#[test]
fn frontal_obstacle_splits_square_team_two_and_two_by_avoidance_side() {
    // The premise, checked with the regions crate directly: 1 and 3 pass left, 2 and 4
    // right.
    let params = RegionParams::default();
    let b = frontal_box();
    let obstacles = [Obstacle {
        shape: ConvexPolytope3::from_vertices(&b.vertices).unwrap(),
        velocity: Vec3::zeros(),
    }];
    let r = Vec3::new(14.0, 8.0, 6.0);
    let mut left = BTreeSet::new();
    let mut right = BTreeSet::new();
    for (id, p) in SQUARE {
        let p = Vec3::from(p);
        let g = RegionComputer::new()
            .gdofcr(
                &AgentView {
                    position: p,
                    reference: r,
                    preferred_velocity: (r - p).normalize() * 2.0,
                    obstacles: &obstacles,
                    previous_action: None,
                },
                &params,
            )
            .unwrap();
        match g.goal.action {
            AvoidanceAction::Left => left.insert(id),
            AvoidanceAction::Right => right.insert(id),
            other => panic!("agent {id}: {other:?}"),
        };
    }
    assert_eq!(left, BTreeSet::from([1, 3]));
    assert_eq!(right, BTreeSet::from([2, 4]));

    let team = [1, 2, 3, 4];
    let pos: Vec<_> = SQUARE.iter().map(|(id, p)| (*id, *p, &team[..])).collect();
    let mut w = world(&pos, &fixed(14.0, 8.0, 6.0), ideal(3.0), 1, |_| {});
    w.obstacles.push(frontal_box());
    w.run_until(5.0, |w| w.check_no_agent_in_two_teams().unwrap());

    // Every agent reported the same split, once, at the first iteration boundary.
    let splits: Vec<_> = w.events(|e| matches!(e, Event::Split { .. })).collect();
    assert_eq!(splits.len(), 4, "{splits:?}");
    assert!(
        splits
            .iter()
            .all(|s| s.event == splits[0].event && s.t == 1.0)
    );
    // The teams are the avoidance sides, and they stay so.
    let teams = w.teams();
    let groups: BTreeSet<Vec<AgentId>> = teams
        .values()
        .map(|m| m.iter().map(|(a, _)| *a).collect())
        .collect();
    assert_eq!(groups, BTreeSet::from([vec![1, 3], vec![2, 4]]));
    w.check_views_agree().unwrap();
    assert!(
        w.events(|e| matches!(e, Event::Merged { .. }))
            .next()
            .is_none()
    );
    // Each half flies a formation of two past its own side of the box.
    for n in &w.nodes {
        let t = n.target.as_ref().expect("a target");
        assert!(t.in_region);
        let side = if left.contains(&n.id) {
            t.position.y > 9.5
        } else {
            t.position.y < 6.5
        };
        assert!(side, "agent {} target {:?}", n.id, t.position);
    }
}

#[test]
fn side_by_side_teams_with_common_region_merge_into_one_team_of_four() {
    let a = [1, 2];
    let b = [3, 4];
    let pos = [
        (1, [2.0, 7.0, 6.0], &a[..]),
        (2, [2.0, 8.0, 6.0], &a[..]),
        (3, [2.0, 9.5, 6.0], &b[..]),
        (4, [2.0, 10.5, 6.0], &b[..]),
    ];
    let mut w = world(&pos, &fixed(14.0, 9.0, 6.0), ideal(3.0), 2, |_| {});
    w.run_until(6.0, |w| w.check_no_agent_in_two_teams().unwrap());
    let merged: Vec<_> = w.events(|e| matches!(e, Event::Merged { .. })).collect();
    assert_eq!(merged.len(), 4, "every agent reports the merge: {merged:?}");
    let sides: BTreeSet<_> = merged.iter().map(|l| l.team_before).collect();
    assert_eq!(sides.len(), 2, "both teams report it");
    w.check_merges_both_or_neither().unwrap();
    let teams = w.teams();
    assert_eq!(teams.len(), 1, "{teams:?}");
    let (_, members) = teams.iter().next().unwrap();
    for (_, view) in members {
        assert_eq!(view, &vec![1, 2, 3, 4]);
    }
    // The merged team computes one formation of four: distinct slots.
    let slots: Vec<Vec3> = w
        .nodes
        .iter()
        .map(|n| n.target.as_ref().unwrap().position)
        .collect();
    for i in 0..4 {
        for j in i + 1..4 {
            assert!((slots[i] - slots[j]).norm() > 0.45, "{slots:?}");
        }
    }
}

#[test]
fn team_whose_radio_graph_is_cut_continues_as_two_teams() {
    let team = [1, 2, 3, 4];
    // A line: 1 - 2 - 3 - 4, 2 m apart (range 3 m); the link 2-3 is cut at 1.5 s.
    let pos: Vec<_> = (1..=4)
        .map(|i| (i, [2.0, 2.0 * i as f64, 6.0], &team[..]))
        .collect();
    let radio = ideal(3.0).with_faults([FaultEvent {
        at: 1.5,
        fault: Fault::Partition {
            groups: vec![vec![1, 2]],
        },
    }]);
    let mut w = world(&pos, &fixed(14.0, 5.0, 6.0), radio, 3, |_| {});
    w.run_until(6.0, |w| w.check_no_agent_in_two_teams().unwrap());
    let teams = w.teams();
    let groups: BTreeSet<Vec<AgentId>> = teams
        .values()
        .map(|m| m.iter().map(|(a, _)| *a).collect())
        .collect();
    assert_eq!(
        groups,
        BTreeSet::from([vec![1, 2], vec![3, 4]]),
        "{teams:?}"
    );
    w.check_views_agree().unwrap();
    // Every agent reported its separations (the far member can drop out an iteration
    // before the near one), from the team it was in, and together they name the half
    // it lost.
    for n in &w.nodes {
        let mut lost_all = BTreeSet::new();
        for s in w.events(|e| matches!(e, Event::Separated { .. })) {
            let Event::Separated { from, lost, .. } = &s.event else {
                unreachable!()
            };
            if s.agent == n.id {
                assert_eq!(Some(*from), s.team_before, "{s:?}");
                lost_all.extend(lost.iter().copied());
            }
        }
        let other_half = if n.id <= 2 { [3, 4] } else { [1, 2] };
        assert_eq!(lost_all, BTreeSet::from(other_half), "agent {}", n.id);
    }
    // Both halves keep flying: fresh targets of the last iteration, for their own team.
    for n in &w.nodes {
        let t = n.target.as_ref().unwrap();
        assert_eq!(t.iteration, 5);
        assert_eq!(t.team, n.agent.team().0);
    }
}

#[test]
fn crashed_member_leaves_the_views_and_the_rest_continues() {
    let team = [1, 2, 3];
    let pos: Vec<_> = (1..=3)
        .map(|i| (i, [2.0, 7.0 + i as f64, 6.0], &team[..]))
        .collect();
    let radio = ideal(3.0).with_faults([crash(2, 1.3)]);
    let mut w = world(&pos, &fixed(14.0, 9.0, 6.0), radio, 4, |_| {});
    w.run_until(5.0, |w| w.check_no_agent_in_two_teams().unwrap());
    let teams = w.teams();
    assert_eq!(teams.len(), 1, "{teams:?}");
    w.check_views_agree().unwrap();
    for n in w.nodes.iter().filter(|n| n.alive) {
        assert_eq!(n.agent.team().1, &[1, 3]);
        assert_eq!(n.target.as_ref().unwrap().iteration, 4);
    }
}

#[test]
fn without_loss_flooding_gives_every_member_the_same_sets_within_d_g_rounds() {
    // A chain of four (d_G = 3), an obstacle only the first one senses (within 3 m),
    // and no slack rounds: the phases are exactly d_G rounds long.
    let team = [1, 2, 3, 4];
    let pos: Vec<_> = (1..=4)
        .map(|i| (i, [2.0, 2.5 * i as f64, 6.0], &team[..]))
        .collect();
    let mut w = world(&pos, &fixed(14.0, 6.0, 6.0), ideal(3.0), 5, |c| {
        c.tuning.extra_rounds = 0;
    });
    w.r_b = 3.0;
    w.obstacles
        .push(cuboid(7, [3.0, 1.0, 5.0], [3.5, 1.5, 7.0]));
    // Epoch 2: the neighbour lists are known, d = d_G = 3 (50 ms rounds, 5 ms latency).
    let before = |rounds: f64| 2.0 + rounds * 0.05 - 0.01;
    w.run_until(before(3.0), |_| {});
    let k: Vec<Knowledge> = w.nodes.iter().map(|n| n.agent.knowledge()).collect();
    for kn in &k {
        assert_eq!(
            (kn.epoch, kn.diameter, kn.phase_rounds),
            (2, 3, 3),
            "{kn:?}"
        );
        assert_eq!(
            kn.obstacles, k[0].obstacles,
            "same obstacle reports after d_G rounds"
        );
    }
    assert_eq!(k[0].obstacles.len(), 1);
    w.run_until(before(6.0), |_| {});
    for n in &w.nodes {
        assert_eq!(
            n.agent.knowledge().regions,
            vec![1, 2, 3, 4],
            "agent {}",
            n.id
        );
    }
    w.run_until(before(9.0), |_| {});
    for n in &w.nodes {
        assert_eq!(n.agent.knowledge().rows, vec![1, 2, 3, 4], "agent {}", n.id);
    }
    // And nothing needed resending.
    assert!(w.nodes.iter().all(|n| n.agent.stats().items_resent == 0));
}

#[test]
fn original_method_never_splits_and_consensus_off_uses_own_obstacles() {
    let team = [1, 2, 3, 4];
    let pos: Vec<_> = SQUARE.iter().map(|(id, p)| (*id, *p, &team[..])).collect();
    let mut w = world(&pos, &fixed(14.0, 8.0, 6.0), ideal(3.0), 6, |c| {
        c.method = Method::Original;
        c.obstacle_consensus = false;
    });
    w.obstacles.push(frontal_box());
    w.run_until(4.0, |w| w.check_no_agent_in_two_teams().unwrap());
    assert!(
        w.events(|e| matches!(e, Event::Split { .. } | Event::Avoidance { .. }))
            .next()
            .is_none()
    );
    assert_eq!(w.teams().len(), 1);
    for n in &w.nodes {
        assert!(
            n.agent.knowledge().obstacles.is_empty(),
            "no obstacle flooding"
        );
        assert!(n.target.is_some());
    }
}

#[test]
fn same_inputs_give_bit_identical_outputs() {
    let run = || {
        let team = [1, 2, 3, 4];
        let pos: Vec<_> = SQUARE.iter().map(|(id, p)| (*id, *p, &team[..])).collect();
        let radio = lossy(3.0, 0.2, 0.04).with_faults(calm_from(3.0));
        let mut w = world(&pos, &fixed(14.0, 8.0, 6.0), radio, 7, |_| {});
        w.speed = 1.0;
        w.obstacles.push(frontal_box());
        w.run_until(5.0, |_| {});
        let targets: Vec<_> = w.nodes.iter().map(|n| n.target.clone()).collect();
        (w.log, targets, w.sent, w.delivered)
    };
    assert_eq!(run(), run());
}

#[test]
fn square_team_splits_around_the_box_and_merges_again_behind_it() {
    for loss in [0.0, 0.2] {
        let team = [1, 2, 3, 4];
        let pos: Vec<_> = SQUARE.iter().map(|(id, p)| (*id, *p, &team[..])).collect();
        let radio = lossy(3.0, loss, 0.0);
        let mut w = world(&pos, &fixed(14.0, 8.0, 6.0), radio, 8, |_| {});
        w.obstacles.push(frontal_box());
        w.speed = 1.5;
        // Closest approach of any agent to the box (positive: outside, in metres).
        let mut clearance = f64::INFINITY;
        let mut sides_ok = true;
        w.run_until(20.0, |w| {
            w.check_no_agent_in_two_teams().unwrap();
            for n in &w.nodes {
                let p = n.position;
                let d = ((p.x - 6.0).abs() - 1.0).max((p.y - 8.0).abs() - 1.5);
                clearance = clearance.min(d);
                // While beside the box, 1 and 3 are left of it, 2 and 4 right.
                if (5.0..=7.0).contains(&p.x) {
                    sides_ok &= if n.id % 2 == 1 { p.y > 9.5 } else { p.y < 6.5 };
                }
            }
        });
        let split = w
            .events(|e| matches!(e, Event::Split { .. }))
            .next()
            .map(|l| l.t);
        let merged = w
            .events(|e| matches!(e, Event::Merged { .. }))
            .map(|l| l.t)
            .last();
        let (split, merged) = (split.expect("a split"), merged.expect("a merge"));
        assert!(
            split < merged,
            "loss {loss}: split {split}, merged {merged}"
        );
        assert!(sides_ok, "loss {loss}: an agent passed on the wrong side");
        assert!(clearance > 0.25, "loss {loss}: clearance {clearance}");
        w.check_merges_both_or_neither().unwrap();
        let teams = w.teams();
        assert_eq!(teams.len(), 1, "loss {loss}: {teams:?}");
        for n in &w.nodes {
            assert!(
                (n.position - Vec3::new(14.0, 8.0, 6.0)).norm() < 1.5,
                "{:?}",
                n.position
            );
        }
    }
}

#[test]
fn floods_run_at_the_speed_of_the_radio_and_fall_back_on_deadlines() {
    // A chain of four (d_G = 3) without slack rounds, 5 ms per hop: from the second
    // epoch on, the three floods of an iteration take 3 d_G hops, not 3 d_G rounds of
    // 50 ms. Agent 4 crashes at 3.5 s: in the next epoch agent 3 still counts it as a
    // neighbour and waits for its rounds until their deadlines; once it is forgotten
    // (one epoch later), the floods of the team of three are fast again.
    let team = [1, 2, 3, 4];
    let pos: Vec<_> = (1..=4)
        .map(|i| (i, [2.0, 2.5 * i as f64, 6.0], &team[..]))
        .collect();
    let radio = ideal(3.0).with_faults([crash(4, 3.5)]);
    let mut w = world(&pos, &fixed(14.0, 6.0, 6.0), radio, 7, |c| {
        c.tuning.extra_rounds = 0;
    });
    let delays = |w: &World| -> Vec<f64> {
        w.nodes
            .iter()
            .filter(|n| n.alive)
            .map(|n| n.agent.stats().last_decision_delay.expect("decided"))
            .collect()
    };
    // Epoch 0 keeps to the deadlines: its phases are the longest (5 rounds each), since
    // the neighbour lists are not known yet.
    w.run_until(0.99, |_| {});
    for d in delays(&w) {
        assert!((d - 0.75).abs() < 1e-6, "first epoch on the clock: {d}");
    }
    w.run_until(2.99, |_| {});
    let hop = 0.005;
    for n in &w.nodes {
        assert_eq!(n.agent.knowledge().phase_rounds, 3);
        let d = n.agent.stats().last_decision_delay.unwrap();
        // Nine rounds, each one hop once the slowest neighbour's message is in.
        assert!(
            d >= 9.0 * hop - 1e-9 && d <= 9.0 * hop + 1e-6,
            "agent {}: decision {d} s after the epoch start",
            n.id
        );
        assert!(n.agent.stats().early_rounds >= 2 * 9);
    }
    // Nothing was lost or late, so nothing needed resending.
    assert!(w.nodes.iter().all(|n| n.agent.stats().items_resent == 0));
    // The epoch after the crash: agent 3 waits for the dead neighbour's rounds.
    w.run_until(4.99, |_| {});
    let d3 = w.node(3).agent.stats().last_decision_delay.unwrap();
    assert!(d3 >= 0.1, "agent 3 decided {d3} s into the epoch");
    // Later the team of three floods at radio speed again (its d_G is 2).
    w.run_until(6.99, |_| {});
    w.check_views_agree().unwrap();
    for n in w.nodes.iter().filter(|n| n.alive) {
        assert_eq!(n.agent.team().1, &[1, 2, 3]);
        let d = n.agent.stats().last_decision_delay.unwrap();
        assert!(d <= 6.0 * hop + 1e-6, "agent {}: {d} s", n.id);
    }
}

#[test]
fn a_member_without_a_region_holds_and_the_others_fly_on() {
    // Agent 3 starts inside a box (it has no obstacle-free region at all); agents 1 and
    // 2 form a team of two without it and leave.
    let team = [1, 2, 3];
    let pos: Vec<_> = (1..=3)
        .map(|i| (i, [2.0, 6.0 + i as f64, 6.0], &team[..]))
        .collect();
    let mut w = world(&pos, &fixed(12.0, 8.0, 6.0), ideal(3.0), 8, |_| {});
    w.speed = 1.0;
    w.obstacles
        .push(cuboid(1, [1.5, 8.5, 5.5], [2.5, 9.5, 6.5]));
    w.run_until(4.0, |w| w.check_no_agent_in_two_teams().unwrap());
    let start = |id: AgentId| Vec3::new(2.0, 6.0 + id as f64, 6.0);
    for id in [1, 2] {
        let moved = (w.node(id).position - start(id)).norm();
        assert!(moved > 2.0, "agent {id} moved only {moved} m");
    }
    assert!(
        (w.node(3).position - start(3)).norm() < 1e-9,
        "agent 3 holds inside the box"
    );
    assert!(
        w.events(|e| matches!(e, Event::RegionInfeasible { .. }))
            .all(|l| l.agent == 3)
    );
}
