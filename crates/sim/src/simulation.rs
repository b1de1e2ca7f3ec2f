//! The discrete-event loop on simulated time.
//!
//! Time advances in fixed motion steps of `dt` (10 ms by default); step `k` covers
//! `[k dt, (k+1) dt)` and does, in order:
//!
//! 1. the radio's fault timeline up to `k dt`; crashed agents stop being driven (their
//!    drone brakes to a hover), restarted ones come back with a fresh agent;
//! 2. at the planner rate (5 Hz): each drone senses the obstacles within `r_B`, hands its
//!    agent an `Observation` (the observation rate is the planner rate), and its local
//!    planner turns the agent's latest target into a velocity command, against the other
//!    drones within the neighbour distance and the obstacles it senses;
//! 3. every radio delivery and agent wake-up due within the step, in time order (a
//!    delivery before a wake-up at the same instant), each handed to the agent at its own
//!    time; broadcasts go through the radio with the true positions at the step's start;
//! 4. the motion model integrates every drone over `dt` under its command;
//! 5. the measures at `(k+1) dt`: collisions, teams, formation broken, goal; at the trace
//!    rate a trace row per agent and the inter-agent distances.
//!
//! The planner avoids the sphere around the robot's cylinder (radius `sqrt(r^2 + h^2)`),
//! and its velocity is flown by the motion model under the acceleration limit, so the
//! planner's one-step guarantees hold only approximately: collisions are measured with
//! the exact cylinders, never assumed away.
//!
//! Agents and drones are visited in id order and every collection that reaches an output is
//! ordered, so a scenario, variant and seed give identical results; the one exception is
//! the measured compute time (wall clock around `Agent::handle`).

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeMap, BTreeSet, BinaryHeap};
use std::time::Instant;

use geom::{ConvexPolytope3, MinNormWorkspace, Vec3};
use net_emulator::{NodeId, Radio};
use planner::{Neighbour, Planner, PlannerObstacle, preferred_velocity_to};
use protocol::{
    Agent, AgentConfig, AgentId, Event, Input, Output, Reference, SensedObstacle, Target, TeamId,
    Time,
};
use serde::Serialize;
use tracing::{debug, info_span};

use crate::collision::{CollisionCounter, Contact};
use crate::error::SimError;
use crate::metrics::{DistanceAccumulator, Percentiles, RunMetrics};
use crate::motion::{DroneModel, PointMass};
use crate::scenario::{Scenario, Variant};
use crate::trace::TraceRow;
use crate::world::World;

/// An agent event with when and where it happened.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoggedEvent {
    pub time: f64,
    pub agent: AgentId,
    pub event: Event,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub variant: Variant,
    pub metrics: RunMetrics,
    /// Every agent event in the order they happened.
    pub events: Vec<LoggedEvent>,
    pub trace: Vec<TraceRow>,
}

/// Runs variant `variant` of `scenario` with `seed` (module doc).
pub fn run_scenario(scenario: &Scenario, variant: usize, seed: u64) -> Result<RunResult, SimError> {
    let variants = scenario.variants();
    let v = *variants.get(variant).ok_or(SimError::NoSuchVariant {
        variant,
        count: variants.len(),
    })?;
    let span = info_span!("run", scenario = %scenario.name, variant = %v.label());
    let _enter = span.enter();
    Simulation::new(scenario, v, seed)?.run()
}

/// Runs the given variants on `workers` threads (at least one); results in the order of
/// `variants`. Each run is independent and deterministic, so the split over threads does
/// not change any result.
pub fn run_variants(
    scenario: &Scenario,
    variants: &[usize],
    seed: u64,
    workers: usize,
) -> Result<Vec<RunResult>, SimError> {
    let workers = workers.clamp(1, variants.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let per_worker: Vec<Vec<(usize, Result<RunResult, SimError>)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                s.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(&v) = variants.get(i) else { break };
                        out.push((i, run_scenario(scenario, v, seed)));
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().map_err(|_| SimError::WorkerPanicked))
            .collect::<Result<_, _>>()
    })?;
    let mut all: Vec<(usize, Result<RunResult, SimError>)> =
        per_worker.into_iter().flatten().collect();
    all.sort_by_key(|(i, _)| *i);
    all.into_iter().map(|(_, r)| r).collect()
}

/// A wake-up request, ordered by time then by request order.
#[derive(Debug, Clone, Copy)]
struct Wake {
    at: Time,
    seq: u64,
    agent: usize,
}

impl PartialEq for Wake {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Wake {}
impl PartialOrd for Wake {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Wake {
    fn cmp(&self, other: &Self) -> Ordering {
        self.at.total_cmp(&other.at).then(self.seq.cmp(&other.seq))
    }
}

/// One drone: its agent, body and planner.
struct Slot {
    id: AgentId,
    /// Index of the scenario team it starts in.
    initial_team: usize,
    agent: Agent,
    drone: Box<dyn DroneModel>,
    planner: Planner,
    command: Vec3,
    target: Option<Target>,
    crashed: bool,
    /// Compute time of the current iteration (us), and iterations seen so far.
    bucket_us: f64,
    last_iteration: u64,
    compute_us: Vec<f64>,
    /// Decision delay of every iteration (ms).
    decision_ms: Vec<f64>,
    /// Counters of agents replaced by a restart.
    retired_iterations: u64,
    retired_messages: u64,
    retired_bytes: u64,
}

struct Simulation<'a> {
    scenario: &'a Scenario,
    variant: Variant,
    seed: u64,
    world: World,
    radio: Radio,
    slots: Vec<Slot>,
    index_of: BTreeMap<AgentId, usize>,
    references: Vec<Reference>,
    team_members: Vec<Vec<usize>>,
    wakes: BinaryHeap<Reverse<Wake>>,
    /// Per agent, the wake-up times already queued (as bits of non-negative times, whose
    /// order is theirs), so that a repeated request does not tick twice.
    pending_wakes: Vec<BTreeSet<u64>>,
    wake_seq: u64,
    positions: Vec<(NodeId, Vec3)>,
    events: Vec<LoggedEvent>,
    trace: Vec<TraceRow>,
    min_norm: MinNormWorkspace<3>,
    // Measures.
    collisions: CollisionCounter,
    distances: DistanceAccumulator,
    time_split: f64,
    time_broken: f64,
    max_teams: usize,
    team_events: TeamEvents,
    time_to_goal: Option<f64>,
    centroid_history: Vec<(f64, Vec<Vec3>)>,
}

impl<'a> Simulation<'a> {
    fn new(scenario: &'a Scenario, variant: Variant, seed: u64) -> Result<Self, SimError> {
        scenario.validate()?;
        let world = World::from_specs(&scenario.obstacles)?;
        let radio = Radio::new(scenario.radio.clone(), scenario.faults.clone(), seed)
            .map_err(|e| SimError::Radio(e.to_string()))?;
        let templates = scenario.template_library()?;
        let robot = scenario.robot;
        let planner_params = scenario.planner_params();

        let mut agents: Vec<_> = scenario.agents.iter().collect();
        agents.sort_by_key(|a| a.id);
        let team_of: BTreeMap<AgentId, usize> = scenario
            .teams
            .iter()
            .enumerate()
            .flat_map(|(k, t)| t.members.iter().map(move |id| (*id, k)))
            .collect();
        let mut slots = Vec::with_capacity(agents.len());
        for spec in agents {
            // Invariant: validate() checked that every agent is in exactly one team.
            let k = team_of.get(&spec.id).copied().unwrap_or(0);
            let mut members = scenario.teams[k].members.clone();
            members.sort_unstable();
            let config = agent_config(scenario, variant, spec.id, members, templates.clone());
            let agent = Agent::new(config, scenario.teams[k].reference.clone()).map_err(|e| {
                SimError::Agent {
                    id: spec.id,
                    reason: e.to_string(),
                }
            })?;
            let planner =
                Planner::new(planner_params).map_err(|e| SimError::Planner(e.to_string()))?;
            let start = spec.position + variant.start_offset;
            slots.push(Slot {
                id: spec.id,
                initial_team: k,
                agent,
                drone: Box::new(PointMass::new(
                    start,
                    robot.max_speed,
                    robot.max_acceleration,
                )),
                planner,
                command: Vec3::zeros(),
                target: None,
                crashed: false,
                bucket_us: 0.0,
                last_iteration: 0,
                compute_us: Vec::new(),
                decision_ms: Vec::new(),
                retired_iterations: 0,
                retired_messages: 0,
                retired_bytes: 0,
            });
        }
        let agents_len = slots.len();
        let index_of = slots.iter().enumerate().map(|(i, s)| (s.id, i)).collect();
        let mut team_members = vec![Vec::new(); scenario.teams.len()];
        for (i, s) in slots.iter().enumerate() {
            team_members[s.initial_team].push(i);
        }
        let positions = slots
            .iter()
            .map(|s| (s.id, s.drone.state().position))
            .collect();
        Ok(Self {
            references: scenario.teams.iter().map(|t| t.reference.clone()).collect(),
            scenario,
            variant,
            seed,
            world,
            radio,
            slots,
            index_of,
            team_members,
            wakes: BinaryHeap::new(),
            pending_wakes: vec![BTreeSet::new(); agents_len],
            wake_seq: 0,
            positions,
            events: Vec::new(),
            trace: Vec::new(),
            min_norm: MinNormWorkspace::default(),
            collisions: CollisionCounter::default(),
            distances: DistanceAccumulator::default(),
            time_split: 0.0,
            time_broken: 0.0,
            max_teams: 0,
            team_events: TeamEvents::default(),
            time_to_goal: None,
            centroid_history: Vec::new(),
        })
    }

    fn run(mut self) -> Result<RunResult, SimError> {
        let dt = self.scenario.simulation.motion_step;
        let steps = (self.scenario.duration / dt).round() as u64;
        let planner_every = steps_per_period(self.scenario.planner.rate, dt);
        let trace_every = steps_per_period(self.scenario.simulation.trace_rate, dt);
        self.measure(0.0, 0.0, true);
        for k in 0..steps {
            let t = k as f64 * dt;
            let t_end = (k + 1) as f64 * dt;
            self.apply_faults(t)?;
            if k % planner_every == 0 {
                self.observe_and_plan(t);
            }
            self.process_events(t, t_end);
            for s in &mut self.slots {
                s.drone.step(&s.command, dt);
            }
            for (i, s) in self.slots.iter().enumerate() {
                self.positions[i].1 = s.drone.state().position;
            }
            self.measure(t_end, dt, (k + 1) % trace_every == 0);
        }
        Ok(self.finish(steps as f64 * dt))
    }

    /// Crashes and restarts of the radio's timeline take the agent down or back up.
    fn apply_faults(&mut self, now: f64) -> Result<(), SimError> {
        self.radio.advance_faults(now);
        for i in 0..self.slots.len() {
            let crashed = self.radio.is_crashed(self.slots[i].id);
            if crashed && !self.slots[i].crashed {
                debug!(agent = self.slots[i].id, "crashed");
                let s = &mut self.slots[i];
                s.crashed = true;
                s.command = Vec3::zeros();
                self.wakes.retain(|w| w.0.agent != i);
                self.pending_wakes[i].clear();
            } else if !crashed && self.slots[i].crashed {
                debug!(agent = self.slots[i].id, "restarted");
                self.restart_agent(i)?;
            }
        }
        Ok(())
    }

    /// A restarted drone has lost its memory: a fresh agent, alone in its team, with
    /// its initial team's reference; it rejoins by merging.
    fn restart_agent(&mut self, i: usize) -> Result<(), SimError> {
        let templates = self.scenario.template_library()?;
        let s = &self.slots[i];
        let config = agent_config(self.scenario, self.variant, s.id, vec![s.id], templates);
        let agent = Agent::new(config, self.references[s.initial_team].clone()).map_err(|e| {
            SimError::Agent {
                id: s.id,
                reason: e.to_string(),
            }
        })?;
        let s = &mut self.slots[i];
        let stats = s.agent.stats();
        s.retired_iterations += stats.iterations;
        s.retired_messages += stats.messages_sent;
        s.retired_bytes += stats.bytes_sent;
        if s.last_iteration > 0 {
            s.compute_us.push(s.bucket_us);
        }
        s.bucket_us = 0.0;
        s.last_iteration = 0;
        s.agent = agent;
        s.target = None;
        s.crashed = false;
        Ok(())
    }

    /// Step 2 of the loop (module doc).
    fn observe_and_plan(&mut self, now: f64) {
        let r_b = self.scenario.method.r_b;
        let mut sensed_by: Vec<Vec<usize>> = Vec::with_capacity(self.slots.len());
        for i in 0..self.slots.len() {
            let state = self.slots[i].drone.state();
            let indices = self
                .world
                .sensed_indices(now, &state.position, r_b, &mut self.min_norm);
            if !self.slots[i].crashed {
                let sensed: Vec<SensedObstacle> = indices
                    .iter()
                    .map(|&j| {
                        let o = &self.world.obstacles[j];
                        let offset = o.offset_at(now);
                        SensedObstacle {
                            id: o.id,
                            vertices: o.shape.vertices().iter().map(|v| v + offset).collect(),
                            velocity: o.velocity_at(now),
                        }
                    })
                    .collect();
                self.handle(
                    i,
                    now,
                    Input::Observation {
                        now,
                        position: state.position,
                        velocity: state.velocity,
                        sensed: &sensed,
                    },
                );
            }
            sensed_by.push(indices);
        }

        // Shapes of the moving obstacles now (static ones are borrowed from the world).
        let moved: Vec<Option<ConvexPolytope3>> = self
            .world
            .obstacles
            .iter()
            .map(|o| (!o.is_static()).then(|| o.shape.translated(&o.offset_at(now))))
            .collect();
        let states: Vec<_> = self.slots.iter().map(|s| s.drone.state()).collect();
        let radius = self
            .scenario
            .robot
            .radius
            .hypot(self.scenario.robot.half_height);
        let neighbour_distance = self.scenario.planner.neighbour_distance;
        let max_speed = self.scenario.robot.max_speed;
        let slow_radius = self.scenario.planner.slow_radius;
        for (i, s) in self.slots.iter_mut().enumerate() {
            if s.crashed {
                s.command = Vec3::zeros();
                continue;
            }
            let me = states[i];
            let preferred = s.target.as_ref().map_or(Vec3::zeros(), |t| {
                preferred_velocity_to(me.position, t.position, max_speed, slow_radius)
            });
            let neighbours: Vec<Neighbour> = states
                .iter()
                .enumerate()
                .filter(|(j, o)| *j != i && (o.position - me.position).norm() <= neighbour_distance)
                .map(|(_, o)| Neighbour {
                    position: o.position,
                    velocity: o.velocity,
                    radius,
                })
                .collect();
            let obstacles: Vec<PlannerObstacle<'_>> = sensed_by[i]
                .iter()
                .map(|&j| {
                    let o = &self.world.obstacles[j];
                    PlannerObstacle {
                        shape: moved[j].as_ref().unwrap_or(&o.shape),
                        velocity: o.velocity_at(now),
                    }
                })
                .collect();
            s.command =
                s.planner
                    .plan(me.position, me.velocity, preferred, &neighbours, &obstacles);
        }
    }

    /// Step 3 of the loop: deliveries and wake-ups due in `[t, t_end)`.
    fn process_events(&mut self, t: f64, t_end: f64) {
        loop {
            let delivery = self.radio.next_delivery_time().filter(|&d| d < t_end);
            let wake = self.wakes.peek().map(|w| w.0.at).filter(|&w| w < t_end);
            match (delivery, wake) {
                (None, None) => break,
                (Some(d), w) if w.is_none_or(|w| d <= w) => {
                    let now = d.max(t);
                    if let Some(del) = self.radio.poll_delivery(now) {
                        let Some(&i) = self.index_of.get(&del.to) else {
                            continue;
                        };
                        if !self.slots[i].crashed {
                            let now = del.at.max(t);
                            self.handle(
                                i,
                                now,
                                Input::Message {
                                    now,
                                    bytes: &del.bytes,
                                },
                            );
                        }
                    }
                }
                _ => {
                    let Some(Reverse(w)) = self.wakes.pop() else {
                        break;
                    };
                    self.pending_wakes[w.agent].remove(&w.at.to_bits());
                    if !self.slots[w.agent].crashed {
                        let now = w.at.max(t);
                        self.handle(w.agent, now, Input::Tick { now });
                    }
                }
            }
        }
    }

    /// Hands `input` to agent `i` at `now`, timing the call, and carries out its outputs.
    fn handle(&mut self, i: usize, now: f64, input: Input<'_>) {
        let start = Instant::now();
        self.slots[i].agent.handle(input);
        let elapsed_us = start.elapsed().as_secs_f64() * 1e6;
        let s = &mut self.slots[i];
        let iterations = s.agent.stats().iterations;
        if iterations > s.last_iteration {
            if s.last_iteration > 0 {
                s.compute_us.push(s.bucket_us);
            }
            if let Some(d) = s.agent.stats().last_decision_delay {
                s.decision_ms.push(d * 1e3);
            }
            s.bucket_us = elapsed_us;
            s.last_iteration = iterations;
        } else {
            s.bucket_us += elapsed_us;
        }
        self.drain(i, now);
    }

    fn drain(&mut self, i: usize, now: f64) {
        let id = self.slots[i].id;
        while let Some(out) = self.slots[i].agent.poll_output() {
            match out {
                Output::Send { bytes } => {
                    self.radio.broadcast(now, id, &bytes, &self.positions);
                }
                Output::Target(t) => self.slots[i].target = Some(t),
                Output::WakeAt(at) => {
                    let at = if at.is_finite() {
                        at.max(now)
                    } else {
                        continue;
                    };
                    self.wake_seq += 1;
                    self.wakes.push(Reverse(Wake {
                        at,
                        seq: self.wake_seq,
                        agent: i,
                    }));
                }
                Output::Event(event) => {
                    if self.team_events.record(&event) {
                        debug!(agent = id, t = now, ?event, "team event");
                    }
                    self.events.push(LoggedEvent {
                        time: now,
                        agent: id,
                        event,
                    });
                }
            }
        }
    }

    /// Step 5 of the loop: the measures at time `t` after a step of `dt` (0 at the start).
    fn measure(&mut self, t: f64, dt: f64, sample: bool) {
        let shape = self.scenario.robot.shape();
        let states: Vec<_> = self.slots.iter().map(|s| s.drone.state()).collect();

        // Collisions: count entries into collision, per pair.
        let (slots, obstacles) = (&self.slots, &self.world.obstacles);
        self.collisions.update(
            t,
            states.len(),
            |i| states[i].position,
            shape,
            obstacles,
            |c| match c {
                Contact::Robots(a, b) => {
                    debug!(t, a = slots[a].id, b = slots[b].id, "robots collide");
                }
                Contact::Obstacle { robot, obstacle } => {
                    let obstacle = obstacles[obstacle].id;
                    debug!(t, agent = slots[robot].id, obstacle, "robot hits obstacle");
                }
            },
        );

        // Teams (by the live agents' own views) and the formation-broken measure.
        let teams: Vec<Option<TeamId>> = self
            .slots
            .iter()
            .map(|s| (!s.crashed).then(|| s.agent.team().0))
            .collect();
        let distinct: BTreeSet<TeamId> = teams.iter().flatten().copied().collect();
        self.max_teams = self.max_teams.max(distinct.len());
        if distinct.len() > 1 {
            self.time_split += dt;
        }
        let broken = self
            .slots
            .iter()
            .any(|s| !s.crashed && s.target.as_ref().is_some_and(|t| !t.in_region));
        if broken {
            self.time_broken += dt;
        }

        // Goal.
        if self.time_to_goal.is_none() && self.goal_reached(t, &states) {
            self.time_to_goal = Some(t);
            debug!(t, "goal reached");
        }

        if sample {
            for i in 0..states.len() {
                for j in i + 1..states.len() {
                    if let (Some(a), Some(b)) = (teams[i], teams[j])
                        && a == b
                    {
                        self.distances
                            .push((states[i].position - states[j].position).norm());
                    }
                }
            }
            let centroids = self
                .team_members
                .iter()
                .map(|m| centroid(m.iter().map(|&i| states[i].position)))
                .collect();
            self.centroid_history.push((t, centroids));
            for (s, st) in self.slots.iter().zip(&states) {
                self.trace.push(TraceRow {
                    time: t,
                    agent: s.id,
                    team: s.agent.team().0.0,
                    position: st.position,
                    velocity: st.velocity,
                    target: s.target.as_ref().map(|t| t.position),
                    in_region: s.target.as_ref().map(|t| t.in_region),
                    crashed: s.crashed,
                });
            }
        }
    }

    /// Whether every initial team is at its reference at `t` (see `GoalCriteria`).
    fn goal_reached(&self, t: f64, states: &[crate::motion::DroneState]) -> bool {
        (0..self.team_members.len()).all(|k| self.team_at_goal(k, t, states))
    }

    fn team_at_goal(&self, k: usize, t: f64, states: &[crate::motion::DroneState]) -> bool {
        let r = self.references[k].position_at(t);
        team_at_goal(
            &self.scenario.goal,
            r,
            self.team_members[k].iter().map(|&i| states[i].position),
        )
    }

    fn deadlocked(&self, end: f64, states: &[crate::motion::DroneState]) -> bool {
        deadlocked(
            &self.scenario.goal,
            end,
            &self.centroid_history,
            self.team_members.len(),
            |k| self.team_at_goal(k, end, states),
        )
    }

    fn finish(mut self, end: f64) -> RunResult {
        let states: Vec<_> = self.slots.iter().map(|s| s.drone.state()).collect();
        if self
            .centroid_history
            .last()
            .is_none_or(|(t, _)| (*t - end).abs() > 1e-9)
        {
            let centroids = self
                .team_members
                .iter()
                .map(|m| centroid(m.iter().map(|&i| states[i].position)))
                .collect();
            self.centroid_history.push((end, centroids));
        }
        let success = self.time_to_goal.is_some();
        let deadlock = !success && self.deadlocked(end, &states);
        let mut compute = Vec::new();
        let mut decision = Vec::new();
        let (mut iterations, mut messages, mut bytes) = (0u64, 0u64, 0u64);
        for s in &mut self.slots {
            decision.extend_from_slice(&s.decision_ms);
            if s.last_iteration > 0 {
                s.compute_us.push(s.bucket_us);
                s.bucket_us = 0.0;
            }
            compute.extend_from_slice(&s.compute_us);
            let st = s.agent.stats();
            iterations += s.retired_iterations + st.iterations;
            messages += s.retired_messages + st.messages_sent;
            bytes += s.retired_bytes + st.bytes_sent;
        }
        let per_iteration = |x: u64| {
            if iterations == 0 {
                0.0
            } else {
                x as f64 / iterations as f64
            }
        };
        let final_teams = self
            .slots
            .iter()
            .filter(|s| !s.crashed)
            .map(|s| s.agent.team().0)
            .collect::<BTreeSet<_>>()
            .len();
        let v = self.variant;
        let metrics = RunMetrics {
            scenario: self.scenario.name.clone(),
            variant: v.index,
            label: v.label(),
            method: v.method,
            obstacle_consensus: v.obstacle_consensus,
            start_offset: [v.start_offset.x, v.start_offset.y, v.start_offset.z],
            seed: self.seed,
            duration_s: end,
            success,
            time_to_goal_s: self.time_to_goal,
            collisions: self.collisions.counts(),
            inter_agent_distance_m: self.distances.stats(),
            time_split_s: self.time_split,
            max_teams: self.max_teams,
            time_broken_s: self.time_broken,
            splits: self.team_events.splits(),
            merges: self.team_events.merges(),
            separations: self.team_events.separations(),
            deadlock,
            compute_us_per_agent_iteration: Percentiles::of(&compute),
            decision_delay_ms: Percentiles::of(&decision),
            messages_per_agent_iteration: per_iteration(messages),
            bytes_per_agent_iteration: per_iteration(bytes),
            agent_iterations: iterations,
            final_teams,
            radio: self.radio.counters().total,
            compute_samples_us: compute,
            decision_samples_ms: decision,
        };
        RunResult {
            variant: v,
            metrics,
            events: self.events,
            trace: self.trace,
        }
    }
}

/// The configuration of agent `id` in `variant` of `scenario`: the one place that turns
/// a scenario into an [`AgentConfig`], shared by the embedded simulation and the agent
/// peer, so that both run the same agent.
pub fn agent_config(
    scenario: &Scenario,
    variant: Variant,
    id: AgentId,
    initial_team: Vec<AgentId>,
    templates: formation::TemplateLibrary,
) -> AgentConfig {
    AgentConfig {
        id,
        swarm_id: scenario.swarm_id,
        method: variant.method,
        obstacle_consensus: variant.obstacle_consensus,
        f_f: scenario.method.f_f,
        round_duration: scenario.method.round_duration,
        region: scenario.region_params(),
        d_p: scenario.method.d_p,
        formation: scenario.formation_settings(),
        templates,
        initial_team,
        tuning: protocol::Tuning::default(),
    }
}

/// Motion steps per period of `rate` (validated to be whole).
fn steps_per_period(rate: f64, dt: f64) -> u64 {
    ((1.0 / (rate * dt)).round() as u64).max(1)
}

/// Distinct splits and merges of a run from the events every agent reports: a split
/// reported by several members counts once, and so does a merge, which each side reports
/// with its own team first.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TeamEvents {
    splits: BTreeSet<(TeamId, [TeamId; 2])>,
    merges: BTreeSet<([TeamId; 2], TeamId)>,
    /// The teams that separated (each side reports it, from the same team).
    separated: BTreeSet<TeamId>,
}

impl TeamEvents {
    /// Records `event`; true if it is a split or merge not seen before.
    pub fn record(&mut self, event: &Event) -> bool {
        match event {
            Event::Split { from, into } => self.splits.insert((*from, *into)),
            Event::Merged { from, into } => {
                let mut f = *from;
                f.sort_unstable();
                self.merges.insert((f, *into))
            }
            Event::Separated { from, .. } => self.separated.insert(*from),
            _ => false,
        }
    }

    pub fn splits(&self) -> u64 {
        self.splits.len() as u64
    }

    pub fn merges(&self) -> u64 {
        self.merges.len() as u64
    }

    pub fn separations(&self) -> u64 {
        self.separated.len() as u64
    }
}

/// Whether a team whose members are at `positions` is at its reference position `r`
/// (see [`crate::scenario::GoalCriteria`]): its centroid within `centroid_tolerance`,
/// every member within `agent_tolerance`.
pub fn team_at_goal(
    goal: &crate::scenario::GoalCriteria,
    r: Vec3,
    positions: impl Iterator<Item = Vec3> + Clone,
) -> bool {
    let c = centroid(positions.clone());
    (c - r).norm() <= goal.centroid_tolerance
        && positions
            .into_iter()
            .all(|p| (p - r).norm() <= goal.agent_tolerance)
}

/// Deadlock at `end` (see [`crate::scenario::GoalCriteria`]): some of the `teams`
/// initial teams is not at its goal (`at_goal(k)`) and its centroid moved less than
/// `deadlock_distance` over the samples of `history` (time, centroid per team) within the
/// last `deadlock_window`.
pub fn deadlocked(
    goal: &crate::scenario::GoalCriteria,
    end: f64,
    history: &[(f64, Vec<Vec3>)],
    teams: usize,
    at_goal: impl Fn(usize) -> bool,
) -> bool {
    let from = end - goal.deadlock_window;
    let window: Vec<&(f64, Vec<Vec3>)> =
        history.iter().filter(|(t, _)| *t >= from - 1e-9).collect();
    let Some(first) = window.first() else {
        return false;
    };
    (0..teams).any(|k| {
        !at_goal(k)
            && window
                .iter()
                .all(|(_, c)| (c[k] - first.1[k]).norm() < goal.deadlock_distance)
    })
}

/// The mean of `points` (the origin without points).
pub fn centroid(points: impl Iterator<Item = Vec3>) -> Vec3 {
    let (n, sum) = points.fold((0usize, Vec3::zeros()), |(n, s), p| (n + 1, s + p));
    if n == 0 { sum } else { sum / n as f64 }
}
