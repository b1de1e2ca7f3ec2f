//! A tiny deterministic radio world for the protocol tests: agents at given positions
//! (optionally flying to their targets), a unit-disk radio of range `r_c` with seeded
//! loss and latency jitter, partitions and crashes by schedule, and sensing of static
//! boxes within `r_b`. Time advances by a priority queue of deliveries, wake-ups and
//! observation ticks, so every run is replayable from its seed.

#![allow(dead_code)] // each test file uses a part

use std::collections::{BTreeMap, BTreeSet};
use std::rc::Rc;

use geom::Vec3;
use protocol::{
    Agent, AgentConfig, AgentId, Event, Input, Output, Reference, SensedObstacle, Target, TeamId,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A period during which the links between `side` and everyone else are cut (only
/// those from `side` to the others when `one_way`).
#[derive(Debug, Clone, Default)]
pub struct Partition {
    pub from: f64,
    pub until: f64,
    pub side: BTreeSet<AgentId>,
    pub one_way: bool,
}

#[derive(Debug, Clone)]
pub struct Radio {
    pub r_c: f64,
    /// Loss probability while `loss_until` has not passed.
    pub loss: f64,
    pub loss_until: f64,
    pub latency: f64,
    /// Extra latency, uniform in `[0, jitter)`, while `loss_until` has not passed.
    pub jitter: f64,
    pub partitions: Vec<Partition>,
    /// `(agent, time)`: the agent stops for good.
    pub crashes: Vec<(AgentId, f64)>,
}

impl Radio {
    pub fn ideal(r_c: f64) -> Self {
        Self {
            r_c,
            loss: 0.0,
            loss_until: 0.0,
            latency: 0.005,
            jitter: 0.0,
            partitions: Vec::new(),
            crashes: Vec::new(),
        }
    }

    /// Whether any fault is still active at `t`.
    pub fn faults_end(&self) -> f64 {
        let mut end = self.loss_until;
        for p in &self.partitions {
            end = end.max(p.until);
        }
        end
    }
}

pub struct Node {
    pub id: AgentId,
    pub agent: Agent,
    pub position: Vec3,
    pub alive: bool,
    pub target: Option<Target>,
    /// The team id last reported by `TeamChanged`.
    pub team: Option<TeamId>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Logged {
    pub t: f64,
    pub agent: AgentId,
    /// The agent's team (last `TeamChanged`) when the event was output.
    pub team_before: Option<TeamId>,
    pub event: Event,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Deliver,
    Wake,
    Observe,
}

pub struct World {
    pub nodes: Vec<Node>,
    pub radio: Radio,
    pub obstacles: Vec<SensedObstacle>,
    pub r_b: f64,
    pub t: f64,
    pub observe_period: f64,
    /// Fly each agent toward its target at this speed (m/s); 0 keeps them still.
    pub speed: f64,
    pub log: Vec<Logged>,
    pub sent: u64,
    pub delivered: u64,
    /// Keep a copy of every message sent.
    pub capture: bool,
    pub captured: Vec<Vec<u8>>,
    rng: ChaCha8Rng,
    queue: BTreeMap<(u64, Kind, u64), Pending>,
    seq: u64,
    wakes: BTreeSet<(usize, u64)>,
}

enum Pending {
    Deliver { to: usize, bytes: Rc<Vec<u8>> },
    Wake { node: usize },
    Observe,
}

fn micros(t: f64) -> u64 {
    (t * 1e6).round().max(0.0) as u64
}

pub fn cuboid(id: u32, lo: [f64; 3], hi: [f64; 3]) -> SensedObstacle {
    let mut vertices = Vec::new();
    for k in 0..8 {
        vertices.push(Vec3::new(
            if k & 1 == 0 { lo[0] } else { hi[0] },
            if k & 2 == 0 { lo[1] } else { hi[1] },
            if k & 4 == 0 { lo[2] } else { hi[2] },
        ));
    }
    SensedObstacle {
        id,
        vertices,
        velocity: Vec3::zeros(),
    }
}

impl World {
    pub fn new(
        agents: Vec<(AgentConfig, Vec3)>,
        reference: &Reference,
        radio: Radio,
        seed: u64,
    ) -> Self {
        let nodes = agents
            .into_iter()
            .map(|(config, position)| Node {
                id: config.id,
                agent: Agent::new(config, reference.clone()).expect("valid config"),
                position,
                alive: true,
                target: None,
                team: None,
            })
            .collect();
        let mut w = Self {
            nodes,
            radio,
            obstacles: Vec::new(),
            r_b: 6.0,
            t: 0.0,
            observe_period: 0.05,
            speed: 0.0,
            log: Vec::new(),
            sent: 0,
            delivered: 0,
            capture: false,
            captured: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            queue: BTreeMap::new(),
            seq: 0,
            wakes: BTreeSet::new(),
        };
        w.push(0.0, Kind::Observe, Pending::Observe);
        w
    }

    fn push(&mut self, t: f64, kind: Kind, p: Pending) {
        self.seq += 1;
        self.queue.insert((micros(t), kind, self.seq), p);
    }

    pub fn node(&self, id: AgentId) -> &Node {
        self.nodes.iter().find(|n| n.id == id).expect("known agent")
    }

    fn sensed_by(&self, p: &Vec3) -> Vec<SensedObstacle> {
        self.obstacles
            .iter()
            .filter(|o| o.vertices.iter().any(|v| (v - p).norm() <= self.r_b))
            .cloned()
            .collect()
    }

    fn linked(&self, a: usize, b: usize, t: f64) -> bool {
        let (na, nb) = (&self.nodes[a], &self.nodes[b]);
        if !(na.alive && nb.alive) || (na.position - nb.position).norm() > self.radio.r_c {
            return false;
        }
        !self.radio.partitions.iter().any(|p| {
            let (sa, sb) = (p.side.contains(&na.id), p.side.contains(&nb.id));
            t >= p.from && t < p.until && sa != sb && (!p.one_way || sa)
        })
    }

    fn drain(&mut self, i: usize, now: f64) {
        while let Some(out) = self.nodes[i].agent.poll_output() {
            match out {
                Output::Send { bytes } => {
                    self.sent += 1;
                    if self.capture {
                        self.captured.push(bytes.clone());
                    }
                    let bytes = Rc::new(bytes);
                    for j in 0..self.nodes.len() {
                        if j == i || !self.linked(i, j, now) {
                            continue;
                        }
                        let faulty = now < self.radio.loss_until;
                        if faulty && self.rng.random::<f64>() < self.radio.loss {
                            continue;
                        }
                        let mut lat = self.radio.latency;
                        if faulty && self.radio.jitter > 0.0 {
                            lat += self.rng.random::<f64>() * self.radio.jitter;
                        }
                        self.push(
                            now + lat,
                            Kind::Deliver,
                            Pending::Deliver {
                                to: j,
                                bytes: bytes.clone(),
                            },
                        );
                    }
                }
                Output::Target(t) => self.nodes[i].target = Some(t),
                Output::Event(e) => {
                    let team_before = self.nodes[i].team;
                    if let Event::TeamChanged { team, .. } = &e {
                        self.nodes[i].team = Some(*team);
                    }
                    self.log.push(Logged {
                        t: now,
                        agent: self.nodes[i].id,
                        team_before,
                        event: e,
                    });
                }
                Output::WakeAt(t) => {
                    let key = (i, micros(t));
                    if t > now && self.wakes.insert(key) {
                        self.push(t, Kind::Wake, Pending::Wake { node: i });
                    }
                }
            }
        }
    }

    /// Runs until `until`, calling `check` after every observation tick.
    pub fn run_until(&mut self, until: f64, mut check: impl FnMut(&World)) {
        while let Some((&key, _)) = self.queue.iter().next() {
            let t = key.0 as f64 * 1e-6;
            if t > until {
                break;
            }
            let p = self.queue.remove(&key).expect("just seen");
            self.t = t;
            for &(a, tc) in &self.radio.crashes {
                if t >= tc
                    && let Some(n) = self.nodes.iter_mut().find(|n| n.id == a)
                {
                    n.alive = false;
                }
            }
            match p {
                Pending::Deliver { to, bytes } => {
                    if self.nodes[to].alive {
                        self.delivered += 1;
                        self.nodes[to].agent.handle(Input::Message {
                            now: t,
                            bytes: &bytes,
                        });
                        self.drain(to, t);
                    }
                }
                Pending::Wake { node } => {
                    self.wakes.remove(&(node, key.0));
                    if self.nodes[node].alive {
                        self.nodes[node].agent.handle(Input::Tick { now: t });
                        self.drain(node, t);
                    }
                }
                Pending::Observe => {
                    for i in 0..self.nodes.len() {
                        if !self.nodes[i].alive {
                            continue;
                        }
                        if self.speed > 0.0
                            && let Some(target) = &self.nodes[i].target
                        {
                            let d = target.position - self.nodes[i].position;
                            let step = self.speed * self.observe_period;
                            let mv = if d.norm() > step {
                                d * (step / d.norm())
                            } else {
                                d
                            };
                            self.nodes[i].position += mv;
                        }
                        let p = self.nodes[i].position;
                        let sensed = self.sensed_by(&p);
                        self.nodes[i].agent.handle(Input::Observation {
                            now: t,
                            position: p,
                            velocity: Vec3::zeros(),
                            sensed: &sensed,
                        });
                        self.drain(i, t);
                    }
                    check(self);
                    self.push(t + self.observe_period, Kind::Observe, Pending::Observe);
                }
            }
        }
        self.t = until;
    }

    /// Alive agents by team id with their views.
    pub fn teams(&self) -> BTreeMap<TeamId, Vec<(AgentId, Vec<AgentId>)>> {
        let mut out: BTreeMap<TeamId, Vec<(AgentId, Vec<AgentId>)>> = BTreeMap::new();
        for n in self.nodes.iter().filter(|n| n.alive) {
            let (team, view) = n.agent.team();
            out.entry(team).or_default().push((n.id, view.to_vec()));
        }
        out
    }

    pub fn alive(&self) -> BTreeSet<AgentId> {
        self.nodes
            .iter()
            .filter(|n| n.alive)
            .map(|n| n.id)
            .collect()
    }

    /// "No agent in two teams": no alive agent is in the views of two different teams.
    pub fn check_no_agent_in_two_teams(&self) -> Result<(), String> {
        let alive = self.alive();
        let mut seen: BTreeMap<AgentId, (TeamId, AgentId)> = BTreeMap::new();
        for n in self.nodes.iter().filter(|n| n.alive) {
            let (team, view) = n.agent.team();
            for m in view.iter().filter(|m| alive.contains(m)) {
                if let Some(&(other, holder)) = seen.get(m) {
                    if other != team {
                        return Err(format!(
                            "t={:.3}: agent {m} is in the view of team {:x} (agent {holder}) and of {:x} (agent {})",
                            self.t, other.0, team.0, n.id
                        ));
                    }
                } else {
                    seen.insert(*m, (team, n.id));
                }
            }
        }
        Ok(())
    }

    /// Every team's alive members hold the same view, and it is exactly them.
    pub fn check_views_agree(&self) -> Result<(), String> {
        let alive = self.alive();
        for (team, members) in self.teams() {
            let ids: Vec<AgentId> = members.iter().map(|(a, _)| *a).collect();
            for (a, view) in &members {
                let v: Vec<AgentId> = view.iter().copied().filter(|m| alive.contains(m)).collect();
                if v != ids {
                    return Err(format!(
                        "t={:.3}: team {:x} has alive members {ids:?} but agent {a} sees {view:?}",
                        self.t, team.0
                    ));
                }
            }
        }
        Ok(())
    }

    /// The team agent `a` reported last before time `t`.
    fn team_at(&self, a: AgentId, t: f64) -> Option<TeamId> {
        self.log
            .iter()
            .rev()
            .filter(|l| l.agent == a && l.t < t)
            .filter_map(|l| match &l.event {
                Event::TeamChanged { team, .. } => Some(*team),
                _ => None,
            })
            .next()
    }

    fn crashed_by(&self, a: AgentId, t: f64) -> bool {
        self.radio.crashes.iter().any(|&(c, tc)| c == a && tc <= t)
    }

    /// Every merge reported into a team was reported from both of its teams (a team
    /// none of whose members was alive at the merge cannot report).
    pub fn check_merges_both_or_neither(&self) -> Result<(), String> {
        let mut by_into: BTreeMap<TeamId, ([TeamId; 2], f64, BTreeSet<TeamId>)> = BTreeMap::new();
        for l in &self.log {
            if let Event::Merged { from, into } = &l.event {
                let e = by_into
                    .entry(*into)
                    .or_insert((*from, l.t, BTreeSet::new()));
                if let Some(t) = l.team_before {
                    e.2.insert(t);
                }
            }
        }
        for (into, (from, t, sides)) in by_into {
            let silent = |f: TeamId| {
                self.nodes
                    .iter()
                    .all(|n| self.team_at(n.id, t) != Some(f) || self.crashed_by(n.id, t))
            };
            let reported = |f: TeamId| sides.contains(&f) || silent(f);
            if !(reported(from[0]) && reported(from[1])) {
                return Err(format!(
                    "merge into {:x} of {:x} and {:x} reported only from {:x?}",
                    into.0, from[0].0, from[1].0, sides
                ));
            }
        }
        Ok(())
    }

    pub fn events<'a>(
        &'a self,
        f: impl Fn(&Event) -> bool + 'a,
    ) -> impl Iterator<Item = &'a Logged> + 'a {
        self.log.iter().filter(move |l| f(&l.event))
    }
}

/// A configuration for tests: the thesis's defaults with `r_b` as given.
pub fn config(id: AgentId, team: &[AgentId], r_b: f64) -> AgentConfig {
    let mut c = AgentConfig::with_defaults(id, team.to_vec());
    c.region.r_b = r_b;
    c
}
