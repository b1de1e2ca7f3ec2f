//! The agent state machine: one drone's part of the thesis's iteration (Alg. 1-8, 4-4,
//! 4-5-1), driven by time and radio messages (see the crate doc and `clock` for the
//! schedule of an epoch).

use std::collections::{BTreeMap, VecDeque};

use formation::{FormationError, FormationSettings, MAX_TEAM_SIZE, TemplateLibrary};
use geom::{HPolytope, Vec3, Vec4};
use nalgebra::DMatrix;
use regions::gdofcr::{AgentView, Obstacle, RegionComputer, RegionError, RegionParams};
use regions::goal::preferred_velocity;
use regions::intersection::{RelativeSizes, relative_intersection_size};
use regions::mvie::MvieWorkspace;
use serde::Serialize;
use thiserror::Error;

use crate::api::*;
use crate::clock::{Phases, RoundId, Schedule};
use crate::consensus::{agreed_obstacles, own_obstacles, reports};
use crate::flood::Store;
use crate::formation_step::{FormationStep, Found, Member};
use crate::graph::CommGraph;
use crate::merge::{self, MergeConditions, OwnTeam, Pending, Stage};
use crate::partition::IntersectionGraph;
use crate::team::{Change, Claims, Team};
use crate::wire::{
    self, Announce, Body, Candidate, DigestEntry, Envelope, Item, Key, MAX_MESSAGE_BYTES,
    MergeOffer, Row, TeamSummary, WireGoalRegion, WireReference, canonical_rows, polytope_of,
    rows_of, to3,
};

/// The phases of an epoch whose own are not known yet: one round each.
const SHORTEST_PHASES: Phases = Phases {
    rounds_per_phase: 1,
};

/// Protocol parameters beyond the thesis's, with defaults that suit `f_f = 1 Hz` and
/// 20 rounds per epoch.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tuning {
    /// Rounds added to `d_G` per flooding phase, to absorb loss and members that
    /// disagree on `d_G` for a moment (0: exactly `d_G`, as in the thesis).
    pub extra_rounds: u32,
    /// An intersection whose relative size `V_ij / sqrt(V_i V_j)` is no larger than
    /// this counts as empty for the split check (Alg. 5, line 9); the graph's weights
    /// are these relative sizes (see `regions::intersection::relative_intersection_size`
    /// for why not `V_ij = 0`).
    pub split_threshold: f64,
    /// `V_t,min` of the merge condition `V^kl >= V_t,min n_kl` (4-3-2), in the units of
    /// `det C` of a position-time ellipsoid (m^3 s); the thesis gives no value.
    pub merge_min_volume_per_robot: f64,
    /// `d_c,max` of (3-2), in metres; infinite disables the condition.
    pub merge_max_centroid_distance: f64,
    /// An agent heard from within this many rounds is a neighbour; `None` is one epoch.
    pub neighbour_timeout_rounds: Option<u32>,
    /// Items carried by one message at most; the rest go in the next rounds.
    pub max_items_per_message: usize,
}

impl Default for Tuning {
    fn default() -> Self {
        Self {
            extra_rounds: 1,
            split_threshold: 0.2,
            merge_min_volume_per_robot: 0.05,
            merge_max_centroid_distance: f64::INFINITY,
            neighbour_timeout_rounds: None,
            max_items_per_message: 512,
        }
    }
}

/// Everything an agent needs to know before it starts.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    pub id: AgentId,
    /// Messages of other swarms are dropped.
    pub swarm_id: u32,
    pub method: Method,
    /// Thesis 5-3: without it, every agent uses only the obstacles it sees itself.
    pub obstacle_consensus: bool,
    /// Iteration rate `f_f` (Hz) of the whole method.
    pub f_f: f64,
    /// Duration of one flooding round (s); a round's messages arrive before its end or
    /// count for the next round.
    pub round_duration: f64,
    pub region: RegionParams,
    /// `d_p` of (2-1).
    pub d_p: f64,
    pub formation: FormationSettings,
    pub templates: TemplateLibrary,
    /// The team the agent starts in (contains `id`). Its members are taken as having
    /// confirmed it for the first iteration, so the agents of an initial team must
    /// start within the same iteration; the team is named as formed at epoch 0.
    pub initial_team: Vec<AgentId>,
    /// Protocol parameters beyond the thesis's.
    pub tuning: Tuning,
}

impl AgentConfig {
    /// The thesis's defaults (5-1: `f_f = 1 Hz`, `tau = 3 s`, `r_B = 6 m`, `q_max = 2 m/s`,
    /// weights 0.5 / 1 / 2, scale 1.5, yaw only) with 20 rounds of 50 ms per epoch.
    pub fn with_defaults(id: AgentId, initial_team: Vec<AgentId>) -> Self {
        Self {
            id,
            swarm_id: 0,
            method: Method::Gdofcr,
            obstacle_consensus: true,
            f_f: 1.0,
            round_duration: 0.05,
            region: RegionParams::default(),
            d_p: 1.0,
            formation: FormationSettings::default(),
            templates: TemplateLibrary::thesis_defaults(),
            initial_team,
            tuning: Tuning::default(),
        }
    }
}

/// Why [`Agent::new`] refused a configuration; every variant names the key.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// `key` holds a value it does not accept; `reason` says which and why.
    #[error("{key}: {reason}")]
    Invalid { key: &'static str, reason: String },
    /// `region`: the region parameters.
    #[error("region")]
    Region(#[source] RegionError),
    /// `formation`: the formation settings.
    #[error("formation")]
    Formation(#[source] FormationError),
}

fn invalid(key: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        reason: reason.into(),
    }
}

/// Counters for metrics.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct AgentStats {
    pub iterations: u64,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    /// Dropped messages by [`DropReason`] (its `Debug` name).
    pub dropped: BTreeMap<String, u64>,
    pub messages_received: u64,
    pub bytes_received: u64,
    /// Items sent again because a neighbour's digest showed them missing.
    pub items_resent: u64,
    pub splits: u64,
    pub merges: u64,
    /// Merges proposed but not committed at their decision point.
    pub merge_aborts: u64,
    /// Renames to the confirmed members (crash, partition, inconsistent decision).
    pub reconciliations: u64,
    pub fallbacks: u64,
    pub infeasible: u64,
    /// Rounds run before their deadline because every team neighbour's message of the
    /// round before was in (module doc of `clock`).
    pub early_rounds: u64,
    /// Shared-clock seconds from the start of the last decided epoch to its decision:
    /// the latency of one iteration (three floods and the computations).
    pub last_decision_delay: Option<f64>,
}

/// What the agent knows of the current epoch's floods, for tests and telemetry.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Knowledge {
    pub epoch: u64,
    /// `d_G` of the team's communication graph at the epoch start.
    pub diameter: u32,
    /// Rounds per flooding phase this epoch.
    pub phase_rounds: u32,
    /// Obstacle ids with the version of the report held.
    pub obstacles: Vec<(u32, wire::Version)>,
    /// Members whose regions are held.
    pub regions: Vec<AgentId>,
    /// Members whose intersection rows are held.
    pub rows: Vec<AgentId>,
    /// The pending merge: `(from, to, effective epoch, stage)`.
    pub pending_merge: Option<(TeamId, TeamId, u64, Stage)>,
}

#[derive(Debug, Clone)]
struct Observation {
    now: Time,
    position: Vec3,
    velocity: Vec3,
    sensed: Vec<SensedObstacle>,
}

/// The last message heard from a neighbour.
#[derive(Debug, Clone)]
struct Heard {
    /// Our global round when it arrived.
    heard_at: u64,
    /// The latest round the neighbour has broadcast in (its envelope's epoch and round).
    latest_round: RoundId,
    team: TeamId,
    known_summaries: Vec<(TeamId, u64)>,
}

/// The team decided for the next epoch.
#[derive(Debug, Clone)]
struct NextTeam {
    epoch: u64,
    team: Team,
    change: Change,
}

/// Per-epoch work.
#[derive(Debug, Default)]
struct EpochWork {
    epoch: u64,
    phases: Option<Phases>,
    diameter: u32,
    position: Option<Vec3>,
    observed_at: Time,
    sensed: Vec<SensedObstacle>,
    obstacles: Vec<Obstacle>,
    regions_done: bool,
    rows_done: bool,
    decided: bool,
}

/// One drone's brain (module doc).
#[derive(Debug)]
pub struct Agent {
    config: AgentConfig,
    schedule: Schedule,
    reference: Reference,
    team: Team,
    view: Vec<AgentId>,
    next: Option<NextTeam>,
    claims: Claims,
    store: Store,
    heard: BTreeMap<AgentId, Heard>,
    summaries: BTreeMap<TeamId, TeamSummary>,
    own_summary: Option<TeamSummary>,
    pending: Option<Pending>,
    observation: Option<Observation>,
    /// The next round to run: the first whose start has not been acted on.
    next_round: Option<RoundId>,
    /// The epoch the agent started in: its rounds keep to their deadlines, since who
    /// the neighbours are is learnt in it.
    first_epoch: u64,
    /// The latest time handed in (for the decision delay).
    last_now: Time,
    work: Option<EpochWork>,
    emitted: Option<(TeamId, Vec<AgentId>)>,
    my_neighbours: Vec<AgentId>,
    regions: RegionComputer,
    /// The avoidance action of the last GDOFCR, for the hysteresis of the static rule.
    last_action: Option<regions::goal::AvoidanceAction>,
    mvie: MvieWorkspace<4>,
    scratch: HPolytope<4>,
    tilde_i: HPolytope<4>,
    tilde_j: HPolytope<4>,
    formation: FormationStep,
    /// Buffers of the round's envelope, kept between rounds.
    digest_buf: Vec<DigestEntry>,
    items_buf: Vec<Item>,
    members_buf: Vec<AgentId>,
    known_buf: Vec<(TeamId, u64)>,
    outputs: VecDeque<Output>,
    stats: AgentStats,
}

impl Agent {
    pub fn new(config: AgentConfig, reference: Reference) -> Result<Self, ConfigError> {
        if !(config.f_f.is_finite() && config.f_f > 0.0) {
            return Err(invalid(
                "f_f",
                format!("must be positive, got {}", config.f_f),
            ));
        }
        let schedule = Schedule::new(config.f_f, config.round_duration).ok_or_else(|| {
            invalid(
                "round_duration",
                format!(
                    "{} s gives fewer than 4 rounds per epoch of {} s",
                    config.round_duration,
                    1.0 / config.f_f
                ),
            )
        })?;
        if !reference_is_finite(&reference) {
            return Err(invalid("reference", format!("not finite: {reference:?}")));
        }
        if !(config.d_p.is_finite() && config.d_p > 0.0) {
            return Err(invalid(
                "d_p",
                format!("must be positive, got {}", config.d_p),
            ));
        }
        config.region.validate().map_err(ConfigError::Region)?;
        let formation =
            FormationStep::new(config.formation.clone()).map_err(ConfigError::Formation)?;
        let t = &config.tuning;
        if !(t.split_threshold.is_finite() && t.split_threshold >= 0.0) {
            return Err(invalid(
                "tuning.split_threshold",
                format!("must be finite and >= 0, got {}", t.split_threshold),
            ));
        }
        if !(t.merge_min_volume_per_robot.is_finite() && t.merge_min_volume_per_robot >= 0.0) {
            return Err(invalid(
                "tuning.merge_min_volume_per_robot",
                format!(
                    "must be finite and >= 0, got {}",
                    t.merge_min_volume_per_robot
                ),
            ));
        }
        if t.merge_max_centroid_distance.is_nan() || t.merge_max_centroid_distance < 0.0 {
            return Err(invalid(
                "tuning.merge_max_centroid_distance",
                format!("must be >= 0, got {}", t.merge_max_centroid_distance),
            ));
        }
        if t.max_items_per_message == 0 || t.max_items_per_message > wire::limits::ITEMS {
            return Err(invalid(
                "tuning.max_items_per_message",
                format!("must be in 1..={}", wire::limits::ITEMS),
            ));
        }
        let mut members = config.initial_team.clone();
        members.sort_unstable();
        members.dedup();
        if !members.contains(&config.id) {
            return Err(invalid(
                "initial_team",
                format!("does not contain agent {}", config.id),
            ));
        }
        if members.len() > wire::limits::IDS {
            return Err(invalid(
                "initial_team",
                format!("more than {} members", wire::limits::IDS),
            ));
        }
        // The initial team is named as formed at epoch 0, so that agents starting at
        // slightly different times name it alike.
        let team = Team::new(0, &members);
        let view = vec![config.id];
        Ok(Self {
            schedule,
            reference,
            team,
            view,
            next: None,
            claims: Claims::default(),
            store: Store::default(),
            heard: BTreeMap::new(),
            summaries: BTreeMap::new(),
            own_summary: None,
            pending: None,
            observation: None,
            next_round: None,
            first_epoch: 0,
            last_now: 0.0,
            work: None,
            emitted: None,
            my_neighbours: Vec::new(),
            regions: RegionComputer::new(),
            last_action: None,
            mvie: MvieWorkspace::default(),
            scratch: HPolytope::new(),
            tilde_i: HPolytope::new(),
            tilde_j: HPolytope::new(),
            formation,
            digest_buf: Vec::new(),
            items_buf: Vec::new(),
            members_buf: Vec::new(),
            known_buf: Vec::new(),
            outputs: VecDeque::new(),
            stats: AgentStats::default(),
            config,
        })
    }

    pub fn id(&self) -> AgentId {
        self.config.id
    }

    /// The agent's current team and its view of the members (sorted): itself and the
    /// members that confirmed the team for the current epoch (see `team`).
    pub fn team(&self) -> (TeamId, &[AgentId]) {
        (self.team.id, &self.view)
    }

    /// The member set the current team id was derived from.
    pub fn team_members(&self) -> &[AgentId] {
        &self.team.members
    }

    /// The team committed to for the next epoch, once decided.
    pub fn next_team(&self) -> Option<TeamId> {
        self.next.as_ref().map(|n| n.team.id)
    }

    pub fn stats(&self) -> &AgentStats {
        &self.stats
    }

    /// What the agent holds of the current epoch's floods.
    pub fn knowledge(&self) -> Knowledge {
        let Some(w) = &self.work else {
            return Knowledge::default();
        };
        let k = w.epoch;
        let mut out = Knowledge {
            epoch: k,
            diameter: w.diameter,
            phase_rounds: w.phases.map_or(0, |p| p.rounds_per_phase),
            pending_merge: self
                .pending
                .as_ref()
                .map(|p| (p.from, p.to, p.effective, p.stage)),
            ..Knowledge::default()
        };
        for (key, e) in self.store.items() {
            match *key {
                Key::Obstacle { epoch, id } if epoch == k => out.obstacles.push((id, e.version)),
                Key::Region { epoch, agent } if epoch == k => out.regions.push(agent),
                Key::Row { epoch, agent } if epoch == k => out.rows.push(agent),
                _ => {}
            }
        }
        out
    }

    pub fn handle(&mut self, input: Input<'_>) {
        self.handle_input(input);
        self.run_early_rounds();
    }

    fn handle_input(&mut self, input: Input<'_>) {
        match input {
            Input::Tick { now } => self.advance(now),
            Input::Observation {
                now,
                position,
                velocity,
                sensed,
            } => {
                if now.is_finite()
                    && position.iter().all(|v| v.is_finite())
                    && velocity.iter().all(|v| v.is_finite())
                {
                    // Reuses the buffer of the last observation.
                    let obs = self.observation.get_or_insert_with(|| Observation {
                        now,
                        position,
                        velocity,
                        sensed: Vec::new(),
                    });
                    obs.now = now;
                    obs.position = position;
                    obs.velocity = velocity;
                    obs.sensed.clear();
                    obs.sensed.extend_from_slice(sensed);
                } else {
                    tracing::warn!(agent = self.config.id, "non-finite observation ignored");
                }
                self.advance(now);
            }
            Input::Reference(r) => {
                if reference_is_finite(r) {
                    self.reference = r.clone();
                } else {
                    tracing::warn!(agent = self.config.id, "non-finite reference ignored");
                }
            }
            Input::Message { now, bytes } => {
                self.advance(now);
                self.on_message(bytes);
            }
        }
    }

    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    fn event(&mut self, e: Event) {
        self.outputs.push_back(Output::Event(e));
    }

    fn global_round_now(&self) -> u64 {
        self.next_round
            .map(|c| self.schedule.global_round(c).saturating_sub(1))
            .unwrap_or(0)
    }

    fn current_epoch(&self) -> Option<u64> {
        self.work.as_ref().map(|w| w.epoch)
    }

    fn neighbour_timeout(&self) -> u64 {
        u64::from(
            self.config
                .tuning
                .neighbour_timeout_rounds
                .unwrap_or(self.schedule.rounds_per_epoch),
        )
    }

    // ----- time ------------------------------------------------------------------

    /// Runs every round whose start has passed (a jump over several runs only the
    /// latest: the skipped rounds would only have sent stale messages; their
    /// computations run late through the phase flags).
    fn advance(&mut self, now: Time) {
        // Times the schedule cannot resolve (not finite, beyond its last epoch) are
        // not a clock: ignored.
        if !(now.is_finite() && now < self.schedule.epoch_start(crate::clock::MAX_EPOCH)) {
            tracing::warn!(agent = self.config.id, now, "time out of range ignored");
            return;
        }
        self.last_now = self.last_now.max(now);
        if self.next_round.is_none() {
            let s = self.schedule.round_at(now);
            for &m in &self.team.members {
                self.claims.insert(s.epoch, m, self.team.id);
            }
            self.next_round = Some(s);
            self.first_epoch = s.epoch;
        }
        while let Some(next) = self.next_round {
            if !self.schedule.reached(next, now) {
                break;
            }
            let latest = self.schedule.round_at(now).max(next);
            self.run_round(latest);
            self.next_round = Some(self.schedule.next(latest));
        }
    }

    /// Runs the flooding rounds of the current epoch whose predecessor every team
    /// neighbour has already broadcast, ahead of their deadlines (module doc of
    /// `clock`): a flood then takes `d` hops of the radio, not `d` round durations.
    /// Round 0 starts with the epoch on the clock, and the rounds after the decision
    /// (claims, merge handshake) keep to theirs.
    fn run_early_rounds(&mut self) {
        while let (Some(next), Some(work)) = (self.next_round, self.work.as_ref()) {
            let decision = work.phases.unwrap_or(SHORTEST_PHASES).decision();
            // A merge to commit or abort at this decision keeps the handshake's rounds
            // of Alg. 6 on the clock: the offers get the time before the decision
            // that the module doc of `merge` counts on.
            let commits = self
                .pending
                .as_ref()
                .is_some_and(|p| p.effective == next.epoch + 1);
            if next.epoch != work.epoch
                || next.epoch == self.first_epoch
                || next.round == 0
                || next.round > decision
                || commits
            {
                return;
            }
            let before = RoundId {
                epoch: next.epoch,
                round: next.round - 1,
            };
            let g = self.global_round_now();
            let timeout = self.neighbour_timeout();
            // Members, not the team id they announce: right after a split or merge the
            // neighbours' last messages still name the old team.
            let members = &self.team.members;
            let waiting = self.heard.iter().any(|(a, h)| {
                members.binary_search(a).is_ok()
                    && g.saturating_sub(h.heard_at) <= timeout
                    && h.latest_round < before
            });
            if waiting {
                return;
            }
            self.stats.early_rounds += 1;
            self.run_round(next);
            self.next_round = Some(self.schedule.next(next));
        }
    }

    fn run_round(&mut self, s: RoundId) {
        let _span = tracing::debug_span!("agent", agent = self.config.id, iter = s.epoch).entered();
        if self.current_epoch() != Some(s.epoch) {
            self.begin_epoch(s.epoch);
        }
        let phases = self
            .work
            .as_ref()
            .and_then(|w| w.phases)
            .unwrap_or(SHORTEST_PHASES);
        let (regions_done, rows_done, decided) =
            self.work.as_ref().map_or((true, true, true), |w| {
                (w.regions_done, w.rows_done, w.decided)
            });
        if s.round >= phases.regions() && !regions_done {
            self.step_regions();
        }
        if s.round >= phases.rows() && !rows_done {
            self.step_rows();
        }
        if s.round >= phases.decision() && !decided {
            self.step_decide();
        }
        self.send_round(s);
        let wake = self.schedule.start(self.schedule.next(s));
        self.outputs.push_back(Output::WakeAt(wake));
    }

    // ----- epoch start -------------------------------------------------------------

    fn begin_epoch(&mut self, k: u64) {
        let me = self.config.id;
        if let Some(next) = self.next.take() {
            if next.epoch <= k {
                let old = std::mem::replace(&mut self.team, next.team);
                match next.change {
                    Change::Split { from, into } => {
                        self.stats.splits += 1;
                        self.event(Event::Split { from, into });
                    }
                    Change::Merge { from } => {
                        self.stats.merges += 1;
                        let into = self.team.id;
                        self.event(Event::Merged { from, into });
                    }
                    Change::Reconcile => {
                        self.stats.reconciliations += 1;
                        let lost: Vec<AgentId> = old
                            .members
                            .iter()
                            .copied()
                            .filter(|a| !self.team.contains(*a))
                            .collect();
                        self.event(Event::Separated {
                            from: old.id,
                            into: self.team.id,
                            lost,
                        });
                    }
                }
                tracing::debug!(from = old.id.0, to = self.team.id.0, "team changed");
            } else {
                self.next = Some(next);
            }
        }
        if self.claims.get(k, me).is_none() {
            self.make_claim(k, self.team.id);
        }
        self.claims.prune_before(k);
        let team_id = self.team.id;
        let members = self.team.members.clone();
        self.store.retain(|key, _| match *key {
            Key::Claim { epoch, .. } => epoch >= k,
            Key::Neighbours { agent } => members.binary_search(&agent).is_ok(),
            Key::Stage {
                from, effective, ..
            } => from == team_id && effective > k,
            other => other.epoch().is_some_and(|e| e >= k),
        });
        self.summaries.retain(|_, s| s.epoch.saturating_add(1) >= k);
        if self
            .own_summary
            .as_ref()
            .is_some_and(|s| s.epoch.saturating_add(1) < k || s.team != team_id)
        {
            self.own_summary = None;
        }
        if self
            .pending
            .as_ref()
            .is_some_and(|p| p.effective <= k || p.from != team_id)
        {
            self.pending = None;
        }

        let mut work = EpochWork {
            epoch: k,
            ..EpochWork::default()
        };
        if let Some(obs) = &self.observation {
            work.position = Some(obs.position);
            work.observed_at = obs.now;
            work.sensed = obs.sensed.clone();
            self.store.offer(Item::State {
                agent: me,
                epoch: k,
                position: to3(&obs.position),
                velocity: to3(&obs.velocity),
            });
            if self.config.obstacle_consensus {
                for r in reports(k, me, obs.now, &obs.sensed) {
                    self.store.offer(r);
                }
            }
        }
        self.work = Some(work);
        self.update_view();

        // d_G of the team's graph as known now (Alg. 1: rounds = diameter).
        let mut lists = BTreeMap::new();
        for item in self.store.range(
            Key::Neighbours { agent: 0 }..=Key::Neighbours {
                agent: AgentId::MAX,
            },
        ) {
            if let Item::Neighbours { agent, list, .. } = item {
                lists.insert(*agent, list.clone());
            }
        }
        lists.insert(me, self.my_neighbours.clone());
        let graph = CommGraph::new(&self.view, &lists);
        let diameter = graph.diameter_of_component(me);
        // A view member outside the known component means the lists are incomplete
        // (the first epoch, a member just joined): flood for the longest phase.
        let known = graph.component_of(me).len() == self.view.len();
        let d = if known {
            diameter
                .saturating_add(self.config.tuning.extra_rounds)
                .clamp(1, self.schedule.max_phase_rounds())
        } else {
            self.schedule.max_phase_rounds()
        };
        if let Some(w) = &mut self.work {
            w.diameter = diameter;
            w.phases = Some(Phases {
                rounds_per_phase: d,
            });
        }
        self.emit_team_if_changed();
    }

    fn make_claim(&mut self, epoch: u64, team: TeamId) {
        let me = self.config.id;
        self.claims.insert(epoch, me, team);
        self.store.offer(Item::Claim {
            agent: me,
            epoch,
            team,
        });
    }

    fn update_view(&mut self) {
        let Some(k) = self.current_epoch() else {
            return;
        };
        let mut view = std::mem::take(&mut self.view);
        self.claims.view(k, &self.team, self.config.id, &mut view);
        self.view = view;
    }

    fn emit_team_if_changed(&mut self) {
        let same = self
            .emitted
            .as_ref()
            .is_some_and(|(id, view)| *id == self.team.id && *view == self.view);
        if !same {
            self.emitted = Some((self.team.id, self.view.clone()));
            self.event(Event::TeamChanged {
                team: self.team.id,
                members: self.view.clone(),
            });
        }
    }

    // ----- phase steps -------------------------------------------------------------

    /// The goal-directed region (4-2), its additional half-space (4-15) and the
    /// original region, from the obstacle consensus (Alg. 1) at the end of its flood.
    fn step_regions(&mut self) {
        let me = self.config.id;
        let Some(work) = self.work.as_mut() else {
            return;
        };
        work.regions_done = true;
        let k = work.epoch;
        let Some(position) = work.position else {
            return;
        };
        let t_k = self.schedule.epoch_start(k);
        if self.config.obstacle_consensus {
            agreed_obstacles(&self.store, k, t_k, &mut work.obstacles);
        } else {
            own_obstacles(&work.sensed, work.observed_at, t_k, &mut work.obstacles);
        }
        let centroid = centroid_of(&self.store, k, &self.view).unwrap_or(position);
        let params = &self.config.region;
        let p_r = self.reference.position_at(t_k + params.tau);
        let q_pref = preferred_velocity(&centroid, &p_r, params.q_max, self.config.d_p)
            .unwrap_or_else(|_| Vec3::zeros());
        let view = AgentView {
            position,
            reference: p_r,
            preferred_velocity: q_pref,
            obstacles: &work.obstacles,
            previous_action: self.last_action,
        };
        let mut action = None;
        let goal = match self.config.method {
            Method::Gdofcr => match self.regions.gdofcr(&view, params) {
                Ok(g) => {
                    action = Some(g.goal.action);
                    if let Some(a) = g.admissible_reference {
                        // `self.event`, but `self.work` is borrowed here.
                        self.outputs
                            .push_back(Output::Event(Event::ReferenceInadmissible {
                                iteration: k,
                                obstacle: a.obstacle,
                            }));
                    }
                    Some(WireGoalRegion {
                        rows: canonical_rows(&g.region.polytope),
                        additional: g.additional.and_then(|(a, b)| canonical_row(&a, b)),
                        action: g.goal.action,
                    })
                }
                Err(e) => {
                    tracing::debug!(error = %e, "no goal-directed region");
                    None
                }
            },
            Method::Original => None,
        };
        let original = match self.regions.original(&view, &centroid, params) {
            Ok(r) => Some(canonical_rows(&r.polytope)),
            Err(e) => {
                tracing::debug!(error = %e, "no original region");
                None
            }
        };
        self.store.offer(Item::Region {
            agent: me,
            epoch: k,
            goal,
            original,
        });
        self.last_action = action;
        if let Some(action) = action {
            self.event(Event::Avoidance {
                iteration: k,
                action,
            });
        }
    }

    /// Alg. 5: this agent's upper-triangle entries; `P^k` and the team summary; Alg. 7.
    fn step_rows(&mut self) {
        let me = self.config.id;
        let Some(work) = self.work.as_mut() else {
            return;
        };
        work.rows_done = true;
        let k = work.epoch;
        if self.config.method != Method::Gdofcr {
            return;
        }
        let members = self.goal_members(k);
        if let Some(mine) = goal_region(&self.store, k, me) {
            tilde(mine, &mut self.tilde_i);
            let mut entries = Vec::new();
            let mut split = 0u32;
            let mut sizes = RelativeSizes::new(&self.tilde_i);
            for &j in members.iter().filter(|&&j| j > me) {
                let Some(theirs) = goal_region(&self.store, k, j) else {
                    continue;
                };
                tilde(theirs, &mut self.tilde_j);
                // A numerical failure leaves the entry out: the team then has no complete
                // graph and does not split on it (never a split from a solver failure).
                let v = match sizes.with(&self.tilde_j, &mut self.scratch, &mut self.mvie) {
                    Ok(v) => v,
                    Err(e) => {
                        tracing::debug!(error = %e, "intersection size failed");
                        continue;
                    }
                };
                if v <= self.config.tuning.split_threshold {
                    split += 1;
                }
                entries.push((j, v));
            }
            self.store.offer(Item::Row {
                agent: me,
                epoch: k,
                entries,
                split,
            });
        }

        // The team's common region for Alg. 7 and the summary for other teams: the
        // intersection of the members' P~_i = P_i ∩ A_i,add, the regions of the split
        // check (see `merge`: a merged team then passes its own split check).
        let mut pk = HPolytope::new();
        for &j in &members {
            if let Some(g) = goal_region(&self.store, k, j) {
                tilde(g, &mut self.scratch);
                pk.extend_from(&self.scratch);
            }
        }
        if members.is_empty() {
            return;
        }
        let Some(centroid) = centroid_of(&self.store, k, &self.view) else {
            return;
        };
        let summary = TeamSummary {
            team: self.team.id,
            epoch: k,
            members: self.team.members.clone(),
            size: u32::try_from(self.view.len()).unwrap_or(u32::MAX),
            centroid: to3(&centroid),
            reference: WireReference::from(&self.reference),
            rows: rows_of(&pk),
        };
        // Computed even while a merge is pending: if it aborts at this epoch's decision
        // point the team proposes anew at once, so that two teams that keep choosing
        // each other propose in the same epochs.
        let candidate = if self.next.is_none() {
            let own = OwnTeam {
                id: self.team.id,
                members: &self.team.members,
                size: self.view.len(),
                centroid,
                reference: &self.reference,
                region: &pk,
                epoch: k,
            };
            let conditions = MergeConditions {
                min_volume_per_robot: self.config.tuning.merge_min_volume_per_robot,
                max_centroid_distance: self.config.tuning.merge_max_centroid_distance,
                max_team_size: MAX_TEAM_SIZE.min(wire::limits::IDS),
            };
            // Only teams a neighbour still announces (a summary may predate a rename).
            let timeout = self.neighbour_timeout();
            let g = self.global_round_now();
            let heard = &self.heard;
            let live = |t: TeamId| {
                heard
                    .values()
                    .any(|h| h.team == t && g.saturating_sub(h.heard_at) <= timeout)
            };
            merge::best_candidate(
                &own,
                self.summaries.values().filter(|s| live(s.team)),
                &conditions,
                1.0 / self.config.f_f,
                &mut self.scratch,
                &mut self.mvie,
            )
            .filter(|c| {
                self.config
                    .templates
                    .for_size(self.view.len() + c.members.len())
                    .is_ok()
            })
        } else {
            None
        };
        self.own_summary = Some(summary);
        self.store.offer(Item::Choice {
            agent: me,
            epoch: k,
            candidate,
        });
    }

    /// View members whose goal-directed region of epoch `k` is held, sorted.
    fn goal_members(&self, k: u64) -> Vec<AgentId> {
        self.view
            .iter()
            .copied()
            .filter(|&j| goal_region(&self.store, k, j).is_some())
            .collect()
    }

    /// Alg. 2 (split, else merge), the merge commit of Alg. 6, reconciliation, then the
    /// formation (4-4) and assignment (4-5-1), and the claim for the next epoch.
    fn step_decide(&mut self) {
        let Some(work) = self.work.as_mut() else {
            return;
        };
        work.decided = true;
        let k = work.epoch;

        // Alg. 6, line 8: commit a merge proposed last epoch only with the peer's
        // confirmation (stage 3), else abort.
        if let Some(p) = self.pending.take() {
            if p.effective == k + 1 {
                if p.stage == Stage::PeerSeen {
                    let mut all = self.team.members.clone();
                    all.extend_from_slice(&p.peer_members);
                    self.next = Some(NextTeam {
                        epoch: k + 1,
                        team: Team::new(k + 1, &all),
                        change: Change::Merge {
                            from: [self.team.id, p.to],
                        },
                    });
                } else {
                    tracing::debug!(stage = p.stage.number(), "merge aborted");
                    self.stats.merge_aborts += 1;
                }
            } else {
                self.pending = Some(p);
            }
        }
        // Reconciliation: continue as the members that confirmed the team.
        if self.next.is_none() && self.view != self.team.members {
            self.next = Some(NextTeam {
                epoch: k + 1,
                team: Team::new(k + 1, &self.view),
                change: Change::Reconcile,
            });
        }
        if self.next.is_none() && self.config.method == Method::Gdofcr && self.pending.is_none() {
            self.split_or_propose(k);
        }

        self.formation_and_target(k);

        let claim = self.next.as_ref().map_or(self.team.id, |n| n.team.id);
        self.make_claim(k + 1, claim);
        self.stats.iterations += 1;
        self.stats.last_decision_delay = Some(self.last_now - self.schedule.epoch_start(k));
    }

    /// Alg. 3 with (4-16), (4-17) and the graph partition; else Alg. 8 and the proposal.
    fn split_or_propose(&mut self, k: u64) {
        let members = self.goal_members(k);
        if members.len() == self.view.len()
            && members.len() >= 2
            && let Some(graph) = self.intersection_graph(k, &members)
        {
            let threshold = self.config.tuning.split_threshold;
            if graph.split_flag(threshold)
                || (graph.any_empty(threshold)
                    && !self.common_region_usable(k, &members, threshold))
            {
                let groups = graph.bipartition(threshold);
                if !groups[0].is_empty() && !groups[1].is_empty() {
                    let teams = [Team::new(k + 1, &groups[0]), Team::new(k + 1, &groups[1])];
                    let into = [teams[0].id, teams[1].id];
                    let mine = usize::from(!teams[0].contains(self.config.id));
                    let [t0, t1] = teams;
                    let team = if mine == 0 { t0 } else { t1 };
                    self.next = Some(NextTeam {
                        epoch: k + 1,
                        team,
                        change: Change::Split {
                            from: self.team.id,
                            into,
                        },
                    });
                    return;
                }
            }
        }
        // Alg. 8 over the members' candidates.
        let mut candidates: Vec<Candidate> = Vec::new();
        for &j in &self.view {
            if let Some(Item::Choice {
                candidate: Some(c), ..
            }) = self.store.get(&Key::Choice { epoch: k, agent: j })
            {
                candidates.push(c.clone());
            }
        }
        if let Some(c) = merge::agree(candidates.iter()) {
            let p = Pending {
                from: self.team.id,
                to: c.team,
                effective: k + 2,
                peer_members: c.members.clone(),
                stage: Stage::Proposed,
            };
            self.store.offer(Item::Stage {
                from: p.from,
                to: p.to,
                effective: p.effective,
                stage: p.stage,
            });
            self.pending = Some(p);
        }
    }

    /// Whether the members' goal-directed regions of epoch `k` leave the formation a
    /// common region `P^k` (4-4) that counts as non-empty by the split check's own
    /// measure: its size relative to the members' own (`V / (prod V_i)^(1/n)`, the pair
    /// test's `V_ij / sqrt(V_i V_j)` for two) above `threshold`.
    fn common_region_usable(&mut self, k: u64, members: &[AgentId], threshold: f64) -> bool {
        self.tilde_i.clear();
        let mut log_own = 0.0;
        for &j in members {
            let Some(g) = goal_region(&self.store, k, j) else {
                return false;
            };
            polytope_of(&g.rows, &mut self.tilde_j);
            match regions::intersection::region_size(&self.tilde_j, &mut self.mvie) {
                Ok(v) if v > 0.0 => log_own += v.ln(),
                _ => return false,
            }
            self.tilde_i.extend_from(&self.tilde_j);
        }
        match regions::intersection::region_size(&self.tilde_i, &mut self.mvie) {
            Ok(v) if v > 0.0 => v.ln() - log_own / members.len() as f64 > threshold.ln(),
            _ => false,
        }
    }

    /// `A_a` (4-17) from the members' rows, entries missing from lost rows computed
    /// locally from the regions (identical numbers); `None` if a region is missing or
    /// an entry cannot be computed.
    fn intersection_graph(&mut self, k: u64, members: &[AgentId]) -> Option<IntersectionGraph> {
        let n = members.len();
        let mut sizes = DMatrix::zeros(n, n);
        for i in 0..n {
            let row = match self.store.get(&Key::Row {
                epoch: k,
                agent: members[i],
            }) {
                Some(Item::Row { entries, .. }) => Some(entries.clone()),
                _ => None,
            };
            for j in i + 1..n {
                let known = row.as_ref().and_then(|r| {
                    r.binary_search_by_key(&members[j], |e| e.0)
                        .ok()
                        .map(|p| r[p].1)
                });
                let v = match known {
                    Some(v) => v,
                    None => {
                        let a = goal_region(&self.store, k, members[i])?;
                        tilde(a, &mut self.tilde_i);
                        let b = goal_region(&self.store, k, members[j])?;
                        tilde(b, &mut self.tilde_j);
                        relative_intersection_size(
                            &self.tilde_i,
                            &self.tilde_j,
                            &mut self.scratch,
                            &mut self.mvie,
                        )
                        .ok()?
                    }
                };
                sizes[(i, j)] = v;
                sizes[(j, i)] = v;
            }
        }
        let actions = members
            .iter()
            .map(|&j| goal_region(&self.store, k, j).map(|g| g.action))
            .collect();
        Some(IntersectionGraph {
            members: members.to_vec(),
            sizes,
            actions,
        })
    }

    /// 4-4 and 4-5-1 for the team this iteration decided on (the agent's split group,
    /// or its current view), and the target output.
    fn formation_and_target(&mut self, k: u64) {
        let me = self.config.id;
        let Some(position) = self.work.as_ref().and_then(|w| w.position) else {
            return;
        };
        let (group, team_id): (Vec<AgentId>, TeamId) = match &self.next {
            Some(NextTeam {
                team,
                change: Change::Split { .. } | Change::Reconcile,
                ..
            }) => (team.members.clone(), team.id),
            _ => (self.view.clone(), self.team.id),
        };
        let mut states = Vec::with_capacity(group.len());
        for &j in &group {
            let (Some(Item::State { position, .. }), Some(Item::Region { goal, original, .. })) = (
                self.store.get(&Key::State { epoch: k, agent: j }),
                self.store.get(&Key::Region { epoch: k, agent: j }),
            ) else {
                continue;
            };
            // A member without any region (its own position is not obstacle-free) has
            // no place in a formation; it holds, and the others form without it
            // instead of holding with it.
            if goal.is_none() && original.is_none() {
                continue;
            }
            states.push(Member {
                id: j,
                position: Vec3::from(*position),
                goal: goal.as_ref().map(|g| g.rows.as_slice()),
                original: original.as_deref(),
            });
        }
        let params = &self.config.region;
        let reference = self
            .reference
            .position_at(self.schedule.epoch_start(k) + params.tau);
        let step = match self.config.templates.for_size(states.len()) {
            Ok(templates) => self.formation.run(
                me,
                position,
                &states,
                self.config.method == Method::Gdofcr,
                params.tau,
                params.q_max,
                &reference,
                templates,
            ),
            Err(_) => crate::formation_step::Step {
                target: position,
                in_region: false,
                found: Found::Infeasible,
            },
        };
        match step.found {
            Found::Primary => {}
            Found::FellBack => {
                self.stats.fallbacks += 1;
                self.event(Event::FellBack { iteration: k });
            }
            Found::Infeasible => {
                self.stats.infeasible += 1;
                self.event(Event::RegionInfeasible { iteration: k });
            }
        }
        self.outputs.push_back(Output::Target(Target {
            position: step.target,
            team: team_id,
            iteration: k,
            in_region: step.in_region,
        }));
    }

    // ----- radio -------------------------------------------------------------------

    fn drop_message(&mut self, reason: DropReason) {
        *self.stats.dropped.entry(format!("{reason:?}")).or_insert(0) += 1;
        self.event(Event::Dropped { reason });
    }

    fn on_message(&mut self, bytes: &[u8]) {
        self.stats.messages_received += 1;
        self.stats.bytes_received += bytes.len() as u64;
        let env = match wire::decode(bytes, self.config.swarm_id) {
            Ok(env) => env,
            Err(e) => {
                tracing::trace!(error = %e, "message dropped");
                self.drop_message(e.drop_reason());
                return;
            }
        };
        if env.sender == self.config.id {
            self.drop_message(DropReason::FromSelf);
            return;
        }
        let Some(k) = self.current_epoch() else {
            self.drop_message(DropReason::Stale);
            return;
        };
        if env.epoch.saturating_add(1) < k || env.epoch > k.saturating_add(1) {
            self.drop_message(DropReason::Stale);
            return;
        }
        let _span =
            tracing::trace_span!("agent", agent = self.config.id, iter = k, from = env.sender)
                .entered();
        let g = self.global_round_now();
        let Envelope {
            sender,
            team,
            epoch,
            round,
            body,
            ..
        } = env;
        let Body {
            announce,
            digest,
            items,
            summary,
            offers,
        } = body;
        let sent_in = RoundId {
            epoch,
            round: u32::from(round),
        };
        let latest = self
            .heard
            .get(&sender)
            .map_or(sent_in, |h| h.latest_round.max(sent_in));
        self.heard.insert(
            sender,
            Heard {
                heard_at: g,
                latest_round: latest,
                team,
                known_summaries: announce.known_summaries,
            },
        );
        // The envelope is the sender's own claim for its epoch.
        if epoch >= k {
            self.claims.insert(epoch, sender, team);
        }
        for item in items {
            self.accept(item, k);
        }
        // Anti-entropy: resend what the neighbour's digest shows it lacks.
        let same_team = team == self.team.id;
        let their_next = announce.next_team;
        let members = &self.team.members;
        let digest_round = self.schedule.global_round(RoundId {
            epoch,
            round: u32::from(round),
        });
        let resent =
            self.store
                .mark_missing(&digest, digest_round, |key, item| match (key, item) {
                    (_, Item::Claim { team: ct, .. }) => *ct == team || Some(*ct) == their_next,
                    (Key::Neighbours { agent }, _) => {
                        same_team && members.binary_search(agent).is_ok()
                    }
                    _ => same_team,
                });
        self.stats.items_resent += resent as u64;
        // A summary of this or the previous epoch (or the next, from a clock ahead).
        if let Some(s) = summary
            && s.team != self.team.id
            && s.epoch.saturating_add(1) >= k
            && s.epoch <= k.saturating_add(1)
        {
            let newer = self
                .summaries
                .get(&s.team)
                .is_none_or(|old| old.epoch < s.epoch);
            if newer {
                self.summaries.insert(s.team, s);
            }
        }
        for offer in offers {
            self.on_offer(&offer, team);
        }
        self.update_view();
        self.emit_team_if_changed();
    }

    /// Stores an item if it is in scope (module doc of `flood`).
    fn accept(&mut self, item: Item, k: u64) {
        let team = &self.team;
        let next = &self.next;
        let in_team = |a: &AgentId| team.contains(*a);
        let in_next = |a: &AgentId| next.as_ref().is_some_and(|n| n.team.contains(*a));
        let keep = match &item {
            Item::Claim { agent, epoch, team } => {
                // Our own claims are ours to make: a relayed one is at best an echo, and
                // a forged one would stand (the first claim wins) against our decision.
                if *agent == self.config.id || *epoch < k || *epoch > k + 1 {
                    false
                } else {
                    self.claims.insert(*epoch, *agent, *team);
                    true
                }
            }
            Item::Neighbours { agent, .. } => {
                *agent != self.config.id && (in_team(agent) || in_next(agent))
            }
            Item::State { agent, epoch, .. }
            | Item::Region { agent, epoch, .. }
            | Item::Row { agent, epoch, .. }
            | Item::Choice { agent, epoch, .. } => {
                *epoch == k && *agent != self.config.id && in_team(agent)
            }
            Item::Obstacle { epoch, origin, .. } => {
                self.config.obstacle_consensus && *epoch == k && in_team(origin)
            }
            Item::Stage {
                from,
                to,
                effective,
                stage,
            } => match &mut self.pending {
                Some(p) if p.from == *from && p.to == *to && p.effective == *effective => {
                    p.stage = p.stage.max(*stage);
                    true
                }
                _ => false,
            },
        };
        if keep {
            self.store.offer(item);
        }
    }

    /// Alg. 6: a peer's offer raises the stage of the matching pending merge.
    fn on_offer(&mut self, offer: &MergeOffer, sender_team: TeamId) {
        let Some(p) = &mut self.pending else {
            return;
        };
        if offer.to != p.from || offer.from != p.to || sender_team != p.to {
            return;
        }
        if offer.effective != p.effective {
            return;
        }
        let stage = if offer.peer_seen {
            Stage::PeerSeen
        } else {
            Stage::PeerOffered
        };
        if stage > p.stage {
            p.stage = stage;
            let item = Item::Stage {
                from: p.from,
                to: p.to,
                effective: p.effective,
                stage,
            };
            self.store.offer(item);
        }
    }

    /// The round's broadcast.
    fn send_round(&mut self, s: RoundId) {
        let me = self.config.id;
        let g = self.schedule.global_round(s);
        let timeout = self.neighbour_timeout();
        let fresh = |h: &Heard| g.saturating_sub(h.heard_at) <= timeout;
        // Only fresh entries are ever read: forget the rest, so that the map holds the
        // agents heard within the timeout, not every sender id ever seen.
        self.heard.retain(|_, h| fresh(h));
        // At most as many as a receiver accepts (the lowest ids).
        let heard_ids = self.heard.keys().copied().take(wire::limits::IDS);
        if !heard_ids.clone().eq(self.my_neighbours.iter().copied()) {
            let list: Vec<AgentId> = heard_ids.collect();
            self.my_neighbours.clone_from(&list);
            self.store.offer(Item::Neighbours {
                agent: me,
                version: g,
                list,
            });
        }
        let members = &self.team.members;
        let next_members = self.next.as_ref().map(|n| &n.team.members);
        let relay = |a: &AgentId| {
            members.binary_search(a).is_ok()
                || next_members.is_some_and(|m| m.binary_search(a).is_ok())
        };
        let mut items = std::mem::take(&mut self.items_buf);
        items.clear();
        self.store.take_outgoing(
            g,
            self.config.tuning.max_items_per_message,
            |key, _| match key {
                Key::Claim { agent, .. } | Key::Neighbours { agent } => relay(agent),
                _ => true,
            },
            &mut items,
        );
        let mut digest = std::mem::take(&mut self.digest_buf);
        self.store.digest(&mut digest);
        // A receiver drops a message with a longer digest; the items past the cut only
        // look missing to the neighbours, which resend them.
        digest.truncate(wire::limits::DIGEST);
        // `P^k` has the faces of all members' regions: a large team's can exceed what a
        // receiver accepts, and the whole message would be dropped; then none is sent.
        let summary = self.own_summary.as_ref().and_then(|sum| {
            let fits = sum.rows.len() <= wire::limits::FACES;
            let wanted = fits
                && self.heard.values().any(|h| {
                    fresh(h)
                        && h.team != self.team.id
                        && !h.known_summaries.contains(&(sum.team, sum.epoch))
                });
            wanted.then(|| sum.clone())
        });
        let offers: Vec<MergeOffer> = self
            .pending
            .as_ref()
            .filter(|p| self.heard.values().any(|h| fresh(h) && h.team == p.to))
            .map(|p| MergeOffer {
                from: p.from,
                to: p.to,
                effective: p.effective,
                peer_seen: p.stage >= Stage::PeerOffered,
            })
            .into_iter()
            .collect();
        let mut known_summaries = std::mem::take(&mut self.known_buf);
        known_summaries.clear();
        known_summaries.extend(
            self.summaries
                .values()
                .map(|s| (s.team, s.epoch))
                .take(wire::limits::KNOWN_SUMMARIES),
        );
        let mut members = std::mem::take(&mut self.members_buf);
        members.clone_from(&self.view);
        let mut env = Envelope {
            version: wire::FORMAT_VERSION,
            swarm: self.config.swarm_id,
            sender: me,
            team: self.team.id,
            epoch: s.epoch,
            round: u16::try_from(s.round).unwrap_or(u16::MAX),
            body: Body {
                announce: Announce {
                    members,
                    next_team: self.next.as_ref().map(|n| n.team.id),
                    known_summaries,
                },
                digest,
                items,
                summary,
                offers,
            },
        };
        let bytes = loop {
            match wire::encode(&env) {
                Ok(b) if b.len() <= MAX_MESSAGE_BYTES => break Some(b),
                Ok(_) if !env.body.items.is_empty() => {
                    // Too large: keep the first half of the items, the rest go later.
                    let keep = env.body.items.len() / 2;
                    let rest = env.body.items.split_off(keep);
                    self.store.unsend(rest.iter().map(Item::key));
                }
                Ok(_) if env.body.summary.is_some() => env.body.summary = None,
                Ok(_) if !env.body.digest.is_empty() => env.body.digest.clear(),
                Ok(_) => break None,
                Err(e) => {
                    tracing::warn!(error = %e, "message not encodable");
                    break None;
                }
            }
        };
        self.digest_buf = std::mem::take(&mut env.body.digest);
        self.items_buf = std::mem::take(&mut env.body.items);
        self.members_buf = std::mem::take(&mut env.body.announce.members);
        self.known_buf = std::mem::take(&mut env.body.announce.known_summaries);
        if let Some(bytes) = bytes {
            self.stats.messages_sent += 1;
            self.stats.bytes_sent += bytes.len() as u64;
            self.outputs.push_back(Output::Send { bytes });
        }
    }
}

/// The goal-directed region of `agent` in epoch `k`, if held.
fn goal_region(store: &Store, k: u64, agent: AgentId) -> Option<&WireGoalRegion> {
    match store.get(&Key::Region { epoch: k, agent }) {
        Some(Item::Region { goal: Some(g), .. }) => Some(g),
        _ => None,
    }
}

/// `P~_i = P_i ∩ A_i,add` (Alg. 3, (4-16)).
fn tilde(g: &WireGoalRegion, out: &mut HPolytope<4>) {
    polytope_of(&g.rows, out);
    if let Some(a) = &g.additional {
        out.push_unit(Vec4::new(a[0], a[1], a[2], a[3]), a[4]);
    }
}

/// One row as it will arrive (see [`canonical_rows`]).
fn canonical_row(a: &Vec4, b: f64) -> Option<Row> {
    let mut p = HPolytope::new();
    p.try_push(*a, b).ok()?;
    canonical_rows(&p).into_iter().next()
}

/// The centroid of the positions of `members` held for epoch `k`.
fn centroid_of(store: &Store, k: u64, members: &[AgentId]) -> Option<Vec3> {
    let mut sum = Vec3::zeros();
    let mut n = 0usize;
    for &m in members {
        if let Some(Item::State { position, .. }) = store.get(&Key::State { epoch: k, agent: m }) {
            sum += Vec3::from(*position);
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

/// Whether every number of a reference is finite (it travels in team summaries, whose
/// receivers drop non-finite numbers).
fn reference_is_finite(r: &Reference) -> bool {
    let fin = |v: &Vec3| v.iter().all(|x| x.is_finite());
    match r {
        Reference::Fixed { position } => fin(position),
        Reference::Setpoints { points } => {
            points.len() <= wire::limits::SETPOINTS
                && points.iter().all(|(t, p)| t.is_finite() && fin(p))
        }
        Reference::Circle {
            centre,
            radius,
            speed,
            phase,
        } => fin(centre) && radius.is_finite() && speed.is_finite() && phase.is_finite(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agent() -> Agent {
        let mut a = Agent::new(
            AgentConfig::with_defaults(2, vec![1, 2, 3]),
            Reference::Fixed {
                position: Vec3::new(14.0, 8.0, 6.0),
            },
        )
        .unwrap();
        a.handle(Input::Tick { now: 0.0 });
        while a.poll_output().is_some() {}
        a
    }

    fn hello(sender: AgentId, team: TeamId) -> Vec<u8> {
        wire::encode(&Envelope {
            version: wire::FORMAT_VERSION,
            swarm: 0,
            sender,
            team,
            epoch: 0,
            round: 0,
            body: Body::default(),
        })
        .unwrap()
    }

    fn sent(a: &mut Agent) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while let Some(o) = a.poll_output() {
            if let Output::Send { bytes } = o {
                out.push(bytes);
            }
        }
        out
    }

    #[test]
    fn a_claim_for_us_made_by_another_agent_does_not_replace_our_own() {
        let mut a = agent();
        let forged = Item::Claim {
            agent: 2,
            epoch: 1,
            team: TeamId(999),
        };
        let bytes = wire::encode(&Envelope {
            version: wire::FORMAT_VERSION,
            swarm: 0,
            sender: 1,
            team: a.team.id,
            epoch: 0,
            round: 0,
            body: Body {
                items: vec![forged],
                ..Body::default()
            },
        })
        .unwrap();
        a.handle(Input::Message {
            now: 0.01,
            bytes: &bytes,
        });
        // Past the decision point of epoch 0, where the agent claims epoch 1.
        for r in 1..20 {
            a.handle(Input::Tick {
                now: 0.05 * f64::from(r),
            });
        }
        while a.poll_output().is_some() {}
        let mine = a.next_team().unwrap_or(a.team.id);
        assert_eq!(a.claims.get(1, 2), Some(mine));
        assert!(matches!(
            a.store.get(&Key::Claim { epoch: 1, agent: 2 }),
            Some(Item::Claim { team, .. }) if *team == mine
        ));
    }

    #[test]
    fn invalid_region_and_formation_settings_keep_their_error_as_the_source() {
        use std::error::Error as _;
        let reference = Reference::Fixed {
            position: Vec3::zeros(),
        };
        let mut c = AgentConfig::with_defaults(1, vec![1]);
        c.region.tau = -1.0;
        let e = Agent::new(c, reference.clone()).unwrap_err();
        assert!(matches!(e, ConfigError::Region(_)), "{e:?}");
        // The message names the key; the cause is the source, so a chain prints it once.
        let source = e.source().expect("a source").to_string();
        assert_eq!(e.to_string(), "region");
        assert!(!source.is_empty());
        let mut c = AgentConfig::with_defaults(1, vec![1]);
        c.formation.weights.scale = f64::NAN;
        let e = Agent::new(c, reference).unwrap_err();
        assert!(matches!(e, ConfigError::Formation(_)), "{e:?}");
        assert!(e.source().is_some());
    }

    #[test]
    fn senders_not_heard_within_the_timeout_are_forgotten() {
        let mut a = agent();
        for s in 0..200 {
            a.handle(Input::Message {
                now: 0.01,
                bytes: &hello(1000 + s, TeamId(7)),
            });
        }
        assert_eq!(a.heard.len(), 200);
        a.handle(Input::Tick { now: 2.0 });
        while a.poll_output().is_some() {}
        assert!(a.heard.is_empty(), "{} senders kept", a.heard.len());
    }

    #[test]
    fn a_summary_with_more_faces_than_receivers_accept_is_not_sent() {
        let mut a = agent();
        a.handle(Input::Message {
            now: 0.01,
            bytes: &hello(9, TeamId(7)),
        });
        a.own_summary = Some(TeamSummary {
            team: a.team.id,
            epoch: 0,
            members: a.team.members.clone(),
            size: 3,
            centroid: [0.0; 3],
            reference: WireReference::Fixed([0.0; 3]),
            rows: vec![[1.0, 0.0, 0.0, 0.0, 1.0]; wire::limits::FACES + 1],
        });
        while a.poll_output().is_some() {}
        a.handle(Input::Tick { now: 0.05 });
        let out = sent(&mut a);
        assert!(!out.is_empty());
        for bytes in out {
            if let Err(e) = wire::decode(&bytes, 0) {
                panic!("a receiver drops the agent's message: {e}");
            }
        }
    }
}
