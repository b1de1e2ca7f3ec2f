//! The measures of a run over Zenoh, as the embedded simulation computes them (module
//! doc of `sim::metrics`), from the world's record and the agents' telemetry.

use std::collections::{BTreeMap, BTreeSet};

use geom::Vec3;
use protocol::AgentId;
use sim::metrics::{DistanceAccumulator, Percentiles, RunMetrics};
use sim::{Scenario, TeamEvents, Variant};
use swarm_sim::Record;
use transport::messages::Telemetry;

use crate::AgentCost;

/// Whether `next` comes from a new incarnation of `prev`'s agent: its counters went back.
fn restarted(prev: &Telemetry, next: &Telemetry) -> bool {
    next.iterations < prev.iterations
        || next.messages_sent < prev.messages_sent
        || next.messages_received < prev.messages_received
}

/// Per agent, the costs over its incarnations (a restarted agent's counters start at 0).
pub fn agent_costs(telemetry: &[Telemetry]) -> BTreeMap<AgentId, AgentCost> {
    let mut last: BTreeMap<AgentId, &Telemetry> = BTreeMap::new();
    let mut costs: BTreeMap<AgentId, AgentCost> = BTreeMap::new();
    let retire = |c: &mut AgentCost, t: &Telemetry| {
        c.iterations += t.iterations;
        c.messages_sent += t.messages_sent;
        c.bytes_sent += t.bytes_sent;
        c.messages_received += t.messages_received;
        c.incarnations += 1;
        for (k, n) in &t.dropped {
            *c.dropped.entry(k.clone()).or_default() += n;
        }
    };
    for t in telemetry {
        if let Some(prev) = last.get(&t.agent)
            && restarted(prev, t)
        {
            retire(costs.entry(t.agent).or_default(), prev);
        }
        last.insert(t.agent, t);
    }
    for (id, t) in last {
        let c = costs.entry(id).or_default();
        retire(c, t);
        if c.iterations > 0 {
            c.bytes_per_iteration = c.bytes_sent as f64 / c.iterations as f64;
            c.messages_per_iteration = c.messages_sent as f64 / c.iterations as f64;
        }
    }
    costs
}

/// An agent's telemetry older than this (simulated s) means it is down, as a crashed
/// agent of the embedded run.
fn stale_after(scenario: &Scenario) -> f64 {
    (3.0 / scenario.planner.rate).max(1.0)
}

/// The measures of a run over Zenoh, as the embedded simulation computes them (module
/// doc of `sim::metrics`): positions, goal, deadlock, collisions from the world's
/// `record`; teams, splits, merges, formation broken, compute and message costs from the
/// agents' `telemetry` (sorted by time), an agent's team at `t` being that of its latest
/// telemetry if it is recent ([`stale_after`]); the radio's counters from the emulator.
pub fn compute_metrics(
    scenario: &Scenario,
    v: Variant,
    seed: u64,
    record: &Record,
    telemetry: &[Telemetry],
    radio: net_emulator::Counters,
) -> RunMetrics {
    let mut ids: Vec<AgentId> = scenario.agents.iter().map(|a| a.id).collect();
    ids.sort_unstable();
    let index_of: BTreeMap<AgentId, usize> = ids.iter().enumerate().map(|(i, &a)| (a, i)).collect();
    let team_members: Vec<Vec<usize>> = scenario
        .teams
        .iter()
        .map(|t| {
            t.members
                .iter()
                .filter_map(|a| index_of.get(a).copied())
                .collect()
        })
        .collect();
    let references: Vec<&protocol::Reference> =
        scenario.teams.iter().map(|t| &t.reference).collect();

    // Samples grouped by time, positions in id order.
    let mut frames: Vec<(f64, Vec<Vec3>)> = Vec::new();
    for s in &record.samples {
        let Some(&i) = index_of.get(&s.agent) else {
            continue;
        };
        if frames
            .last()
            .is_none_or(|(t, _)| (*t - s.time).abs() > 1e-9)
        {
            let start = frames.last().map_or_else(
                || ids.iter().map(|_| Vec3::zeros()).collect(),
                |(_, p)| p.clone(),
            );
            frames.push((s.time, start));
        }
        if let Some((_, p)) = frames.last_mut() {
            p[i] = Vec3::from(s.position);
        }
    }
    let goal = &scenario.goal;
    let at_goal = |k: usize, t: f64, p: &[Vec3]| {
        sim::team_at_goal(
            goal,
            references[k].position_at(t),
            team_members[k].iter().map(|&i| p[i]),
        )
    };
    let time_to_goal = frames
        .iter()
        .find(|(t, p)| (0..team_members.len()).all(|k| at_goal(k, *t, p)))
        .map(|(t, _)| *t);
    let history: Vec<(f64, Vec<Vec3>)> = frames
        .iter()
        .map(|(t, p)| {
            (
                *t,
                team_members
                    .iter()
                    .map(|m| sim::centroid(m.iter().map(|&i| p[i])))
                    .collect(),
            )
        })
        .collect();
    let success = time_to_goal.is_some();
    let end = record.end_time;
    let deadlock = !success
        && frames.last().is_some_and(|(t, p)| {
            sim::deadlocked(goal, *t, &history, team_members.len(), |k| {
                at_goal(k, *t, p)
            })
        });

    // Telemetry per agent in time order.
    let mut per_agent: Vec<Vec<&Telemetry>> = vec![Vec::new(); ids.len()];
    for t in telemetry {
        if let Some(&i) = index_of.get(&t.agent) {
            per_agent[i].push(t);
        }
    }
    let stale = stale_after(scenario);
    let view = |i: usize, t: f64| -> Option<&Telemetry> {
        let list = &per_agent[i];
        let k = list.partition_point(|x| x.time <= t + 1e-9);
        let latest = *list.get(k.checked_sub(1)?)?;
        (t - latest.time <= stale).then_some(latest)
    };

    let dt = scenario.simulation.motion_step;
    let steps = (end / dt).round() as u64;
    let (mut time_split, mut time_broken, mut max_teams) = (0.0, 0.0, 0usize);
    for k in 0..=steps {
        let t = k as f64 * dt;
        let step = if k == 0 { 0.0 } else { dt };
        let views: Vec<&Telemetry> = (0..ids.len()).filter_map(|i| view(i, t)).collect();
        let distinct: BTreeSet<u64> = views.iter().map(|x| x.team).collect();
        max_teams = max_teams.max(distinct.len());
        if distinct.len() > 1 {
            time_split += step;
        }
        if views.iter().any(|x| x.target.is_some() && !x.in_region) {
            time_broken += step;
        }
    }
    let mut distances = DistanceAccumulator::default();
    for (t, p) in &frames {
        let teams: Vec<Option<u64>> = (0..ids.len())
            .map(|i| view(i, *t).map(|x| x.team))
            .collect();
        for i in 0..ids.len() {
            for j in i + 1..ids.len() {
                if let (Some(a), Some(b)) = (teams[i], teams[j])
                    && a == b
                {
                    distances.push((p[i] - p[j]).norm());
                }
            }
        }
    }
    let mut events = TeamEvents::default();
    for t in telemetry.iter().filter(|t| t.time <= end + 1e-9) {
        for e in &t.events {
            events.record(e);
        }
    }
    // One compute sample per iteration (the driver reports the last complete one),
    // and one decision delay.
    let mut compute = Vec::new();
    let mut decision = Vec::new();
    for list in &per_agent {
        let mut seen = 0u64;
        let mut prev: Option<&Telemetry> = None;
        for t in list {
            if prev.is_some_and(|p| restarted(p, t)) {
                seen = 0;
            }
            prev = Some(t);
            if t.iterations > seen && t.iterations > 1 && t.compute_us > 0.0 {
                compute.push(t.compute_us);
            }
            if t.iterations > seen
                && let Some(d) = t.decision_delay
            {
                decision.push(d * 1e3);
            }
            seen = seen.max(t.iterations);
        }
    }
    let costs = agent_costs(telemetry);
    let iterations: u64 = costs.values().map(|c| c.iterations).sum();
    let per_iteration = |x: u64| {
        if iterations == 0 {
            0.0
        } else {
            x as f64 / iterations as f64
        }
    };
    let final_teams = (0..ids.len())
        .filter_map(|i| view(i, end).map(|x| x.team))
        .collect::<BTreeSet<_>>()
        .len();
    RunMetrics {
        scenario: scenario.name.clone(),
        variant: v.index,
        label: v.label(),
        method: v.method,
        obstacle_consensus: v.obstacle_consensus,
        start_offset: [v.start_offset.x, v.start_offset.y, v.start_offset.z],
        seed,
        duration_s: end,
        success,
        time_to_goal_s: time_to_goal,
        collisions: record.collisions,
        inter_agent_distance_m: distances.stats(),
        time_split_s: time_split,
        max_teams,
        time_broken_s: time_broken,
        splits: events.splits(),
        merges: events.merges(),
        separations: events.separations(),
        deadlock,
        compute_us_per_agent_iteration: Percentiles::of(&compute),
        decision_delay_ms: Percentiles::of(&decision),
        messages_per_agent_iteration: per_iteration(costs.values().map(|c| c.messages_sent).sum()),
        bytes_per_agent_iteration: per_iteration(costs.values().map(|c| c.bytes_sent).sum()),
        agent_iterations: iterations,
        final_teams,
        radio,
        compute_samples_us: compute,
        decision_samples_ms: decision,
    }
}
