//! The measures of a run over Zenoh, as the embedded simulation computes them (module
//! doc of `sim::metrics`), from the world's record and the agents' telemetry.

use std::collections::BTreeMap;

use geom::Vec3;
use protocol::AgentId;
use sim::metrics::{AgentTotals, AgentView, RunAccumulator, RunMetrics};
use sim::{Scenario, Variant};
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

/// The measures of a run over Zenoh, by the embedded simulation's own accumulator
/// ([`RunAccumulator`]), replayed from what the run recorded: positions (at the world's
/// sample rate), goal, deadlock and collisions from the world's `record`; teams, splits,
/// merges, formation broken, compute and message costs from the agents' `telemetry`
/// (sorted by time), an agent's view at `t` being its latest telemetry if it is recent
/// ([`stale_after`]); the radio's counters from the emulator.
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

    // Telemetry per agent in time order.
    let mut per_agent: Vec<Vec<&Telemetry>> = vec![Vec::new(); ids.len()];
    for t in telemetry {
        if let Some(&i) = index_of.get(&t.agent) {
            per_agent[i].push(t);
        }
    }
    let stale = stale_after(scenario);
    let views_at = |t: f64| -> Vec<Option<AgentView>> {
        per_agent
            .iter()
            .map(|list| {
                let k = list.partition_point(|x| x.time <= t + 1e-9);
                let latest = *list.get(k.checked_sub(1)?)?;
                (t - latest.time <= stale).then_some(AgentView {
                    team: latest.team,
                    broken: latest.target.is_some() && !latest.in_region,
                })
            })
            .collect()
    };

    let mut measures = RunAccumulator::new(scenario);
    let end = record.end_time;
    let dt = scenario.simulation.motion_step;
    let steps = (end / dt).round() as u64;
    let mut next_frame = 0;
    for k in 0..=steps {
        let t = k as f64 * dt;
        let step = if k == 0 { 0.0 } else { dt };
        // The world's sample of this motion step, if it took one.
        while frames.get(next_frame).is_some_and(|(ft, _)| *ft < t - 1e-9) {
            next_frame += 1;
        }
        let frame = frames
            .get(next_frame)
            .filter(|(ft, _)| (*ft - t).abs() <= 1e-9)
            .map(|(_, p)| p.as_slice());
        measures.step(t, step, frame, &views_at(t), frame.is_some());
    }
    for t in telemetry.iter().filter(|t| t.time <= end + 1e-9) {
        for e in &t.events {
            measures.event(e);
        }
    }
    // One compute sample per iteration (the driver reports the last complete one),
    // and one decision delay.
    for list in &per_agent {
        let mut seen = 0u64;
        let mut prev: Option<&Telemetry> = None;
        for t in list {
            if prev.is_some_and(|p| restarted(p, t)) {
                seen = 0;
            }
            prev = Some(t);
            if t.iterations > seen {
                let compute = (t.iterations > 1 && t.compute_us > 0.0).then_some(t.compute_us);
                measures.iteration(compute, t.decision_delay.map(|d| d * 1e3));
            }
            seen = seen.max(t.iterations);
        }
    }
    let costs = agent_costs(telemetry);
    let totals = AgentTotals {
        iterations: costs.values().map(|c| c.iterations).sum(),
        messages: costs.values().map(|c| c.messages_sent).sum(),
        bytes: costs.values().map(|c| c.bytes_sent).sum(),
    };
    let last = frames
        .last()
        .map_or_else(|| vec![Vec3::zeros(); ids.len()], |(_, p)| p.clone());
    measures.set_clearance(record.min_clearance);
    measures.finish(
        v,
        seed,
        end,
        &last,
        &views_at(end),
        record.collisions,
        totals,
        radio,
    )
}
