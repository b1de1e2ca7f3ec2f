//! Scenario files (TOML): the swarm, its teams and references, the world, every method
//! parameter with the thesis's defaults (5-1-1, 5-2-1), the radio and its faults, and an
//! optional sweep over start positions, methods and obstacle consensus.
//!
//! Every table denies unknown keys; [`Scenario::validate`] checks ranges and names the
//! key path of the first offending value (`scenario.agents[2].position: not finite`).

use std::collections::BTreeSet;

use formation::{FormationSettings, TemplateConfig, TemplateLibrary, TemplatesFile};
use geom::Vec3;
use net_emulator::{Fault, FaultEvent, RadioConfig};
use protocol::{AgentId, Method, Reference};
use serde::{Deserialize, Serialize};

use world::{EstimationParams, ObstacleMotion, ObstacleSpec, QuadrotorParams, WindParams};

use crate::ScenarioError;

/// A whole scenario as read from its TOML file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name; the default report directory is `reports/<name>/`.
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Simulated time of one run (s).
    pub duration: f64,
    /// Seed of every random choice (the radio's loss, latency jitter, duplication).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Agents drop messages of other swarms.
    #[serde(default = "default_swarm_id")]
    pub swarm_id: u32,
    #[serde(default)]
    pub simulation: SimulationSettings,
    #[serde(default)]
    pub robot: RobotSettings,
    #[serde(default)]
    pub method: MethodSettings,
    #[serde(default)]
    pub planner: PlannerSettings,
    /// Settings of the optimal formation state (4-18)-(4-20). Its `robot` is taken from
    /// `[robot]`; setting it here as well is an error unless the two agree.
    #[serde(default)]
    pub formation: FormationSettings,
    /// Template formations replacing the defaults of their team size (format of
    /// `configs/templates.toml`).
    #[serde(default)]
    pub template: Vec<TemplateConfig>,
    /// The radio; `range` is `r_C`.
    #[serde(default = "default_radio")]
    pub radio: RadioConfig,
    /// The fault timeline (`[[faults]]`: partitions, loss, crashes and restarts).
    #[serde(default)]
    pub faults: Vec<FaultEvent>,
    /// Axis-aligned bounds of the workspace (floor and ceiling); the regions are clipped
    /// to it.
    #[serde(default)]
    pub workspace: Option<Workspace>,
    #[serde(default)]
    pub goal: GoalCriteria,
    pub agents: Vec<AgentSpec>,
    pub teams: Vec<TeamSpec>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    #[serde(default)]
    pub sweep: Sweep,
    /// The document as read, for the variants with parameter overrides
    /// ([`Scenario::for_variant`]).
    #[serde(skip)]
    source: Option<toml::Table>,
    /// The vehicle of `simulation.motion = "quadrotor"` (Bebop-2-class defaults).
    #[serde(default)]
    pub quadrotor: QuadrotorParams,
    /// Pose measurements: absent, exact for the kinematic model and motion-capture-like
    /// for the quadrotor ([`Scenario::estimation`]).
    #[serde(default)]
    pub estimation: Option<EstimationParams>,
    /// Wind on the quadrotors; none when absent (the kinematic model feels no wind).
    #[serde(default)]
    pub wind: Option<WindParams>,
}

/// How the drones move under the planner's velocity commands.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// A point mass with the speed and acceleration limits of `[robot]`.
    #[default]
    Kinematic,
    /// A 6-DoF quadrotor (`[quadrotor]`) with its tracking controller.
    Quadrotor,
}

/// The largest inflation of the planner's radius for the measured tracking error with
/// the quadrotor model when `[planner] tracking_margin` is not set (m).
pub const QUADROTOR_TRACKING_MARGIN: f64 = 0.1;

fn default_seed() -> u64 {
    1
}

fn default_swarm_id() -> u32 {
    1
}

/// The thesis's communication range `r_C = 3 m` (5-1-1) over the radio's own defaults.
fn default_radio() -> RadioConfig {
    RadioConfig {
        range: 3.0,
        ..RadioConfig::default()
    }
}

/// The simulator's own steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationSettings {
    /// Step of the motion integration (s).
    pub motion_step: f64,
    /// Rows per second of the trace and samples per second of the inter-agent distances.
    pub trace_rate: f64,
    /// The motion model of every drone.
    pub motion: Motion,
}

impl Default for SimulationSettings {
    fn default() -> Self {
        Self {
            motion_step: 0.01,
            trace_rate: 10.0,
            motion: Motion::Kinematic,
        }
    }
}

/// The drone: its cylinder (thesis 2-1-1) and its motion limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSettings {
    /// Radius `r` of the cylinder (m); about a Parrot Bebop 2.
    pub radius: f64,
    /// Half-height `h` of the cylinder (m).
    pub half_height: f64,
    /// `q_max` (m/s), thesis 5-1: 2 m/s.
    pub max_speed: f64,
    /// Largest change of velocity per second (m/s^2).
    pub max_acceleration: f64,
}

impl Default for RobotSettings {
    fn default() -> Self {
        Self {
            radius: 0.25,
            half_height: 0.1,
            max_speed: 2.0,
            max_acceleration: 4.0,
        }
    }
}

impl RobotSettings {
    pub fn shape(&self) -> geom::RobotShape {
        geom::RobotShape {
            radius: self.radius,
            half_height: self.half_height,
        }
    }
}

/// Parameters of the method, thesis 5-1-1 and 5-2-1 defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MethodSettings {
    /// `f_f` (Hz): rate of the whole method (consensus, split/merge, formation).
    pub f_f: f64,
    /// Duration of one flooding round (s).
    pub round_duration: f64,
    /// Prediction horizon `tau` (s).
    pub tau: f64,
    /// Visibility radius `r_B` (m).
    pub r_b: f64,
    /// Translation of the intermediate goal `f_int` (4-10).
    pub f_int: f64,
    /// Rotation `alpha_R` of the intermediate goal away from the obstacle (degrees).
    pub alpha_r_deg: f64,
    /// Extra dilation `alpha_d >= 1` of the obstacles in the regions.
    pub alpha_d: f64,
    /// Values of `alpha_d` tried in turn when the nominal one fails (4-2-3).
    pub alpha_d_relaxations: Vec<f64>,
    /// `d_p` of (2-1) (m).
    pub d_p: f64,
}

impl Default for MethodSettings {
    fn default() -> Self {
        let region = regions::gdofcr::RegionParams::default();
        Self {
            f_f: 1.0,
            round_duration: 0.05,
            tau: 3.0,
            r_b: 6.0,
            f_int: 1.0,
            alpha_r_deg: region.alpha_r.to_degrees(),
            alpha_d: region.alpha_d,
            alpha_d_relaxations: region.alpha_d_relaxations,
            d_p: 1.0,
        }
    }
}

/// The local planner on each drone (reciprocal collision avoidance).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerSettings {
    /// Rate of the planner and of the drone's observations to its agent (Hz), thesis: 5.
    pub rate: f64,
    /// Horizon against other drones (s).
    pub time_horizon: f64,
    /// Horizon against obstacles (s).
    pub obstacle_time_horizon: f64,
    /// Other drones closer than this are the planner's neighbours (m).
    pub neighbour_distance: f64,
    /// Distance to the target below which the preferred speed drops linearly (m).
    pub slow_radius: f64,
    /// Clearance (m) the planner keeps around the robot's bounding sphere against other
    /// robots and obstacles: velocity obstacles assume the chosen velocity is flown at
    /// once, and a robot whose acceleration is limited lags behind it by up to
    /// `(v_max / a_max) * v / 2` over a step, so the bare sphere lets bodies graze.
    pub safety_margin: f64,
    /// The most the planner inflates the drone's radius by for its measured tracking
    /// error (m); absent: 0 with the kinematic model, [`QUADROTOR_TRACKING_MARGIN`]
    /// with the quadrotor.
    pub tracking_margin: Option<f64>,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        Self {
            rate: 5.0,
            time_horizon: 2.0,
            obstacle_time_horizon: 1.0,
            neighbour_distance: 5.0,
            slow_radius: 1.0,
            safety_margin: DEFAULT_SAFETY_MARGIN,
            tracking_margin: None,
        }
    }
}

/// Default of [`PlannerSettings::safety_margin`] (m).
pub const DEFAULT_SAFETY_MARGIN: f64 = 0.1;

/// Axis-aligned bounds of the workspace.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    pub min: Vec3,
    pub max: Vec3,
}

/// When a run counts as reaching its goal, and when as deadlocked.
///
/// Success: at some motion step before the end, for every initial team, the centroid of its
/// agents is within `centroid_tolerance` of the team's reference at that time and every
/// one of its agents within `agent_tolerance`. Deadlock: no success, and the centroid of
/// some initial team moved less than `deadlock_distance` over the last `deadlock_window`
/// seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalCriteria {
    pub centroid_tolerance: f64,
    pub agent_tolerance: f64,
    pub deadlock_window: f64,
    pub deadlock_distance: f64,
}

impl Default for GoalCriteria {
    fn default() -> Self {
        Self {
            centroid_tolerance: 1.0,
            agent_tolerance: 2.0,
            deadlock_window: 5.0,
            deadlock_distance: 0.5,
        }
    }
}

/// One drone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSpec {
    pub id: AgentId,
    /// Start position before the sweep's offset (m).
    pub position: Vec3,
}

/// A team at the start, with its reference `p_r,k(t)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeamSpec {
    pub members: Vec<AgentId>,
    pub reference: Reference,
}

/// Variants of the scenario: every combination of method, obstacle consensus and start
/// offset, in that nesting order (offsets innermost).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sweep {
    /// Offsets added to every agent's start position (the thesis's 13 start centres).
    pub start_offsets: Vec<Vec3>,
    pub methods: Vec<Method>,
    /// Thesis 5-3: with and without the consensus on obstacles.
    pub obstacle_consensus: Vec<bool>,
    /// Parameter changes, one variant each (thesis 5-2-1 changes one parameter at a
    /// time); with any, the scenario as written is not a variant of its own unless an
    /// override with an empty `set` is listed.
    pub overrides: Vec<Override>,
    /// Randomised worlds (thesis 5-2-2), one variant each.
    pub random_worlds: Option<crate::randomize::RandomWorlds>,
}

impl Default for Sweep {
    fn default() -> Self {
        Self {
            start_offsets: vec![Vec3::zeros()],
            methods: vec![Method::Gdofcr],
            obstacle_consensus: vec![true],
            overrides: Vec::new(),
            random_worlds: None,
        }
    }
}

/// A change to the scenario for some variants: the tables and keys of `set` replace
/// those of the document (tables merge key by key, anything else is replaced), e.g.
/// `{ label = "r_C = 6", set = { radio = { range = 6.0 } } }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Override {
    pub label: String,
    #[serde(default)]
    pub set: toml::Table,
}

/// `patch` merged into `base`: tables key by key, any other value replaced.
fn merge_toml(base: &mut toml::Table, patch: &toml::Table) {
    for (k, v) in patch {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(p)) => merge_toml(b, p),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// One run of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Variant {
    pub index: usize,
    pub method: Method,
    pub obstacle_consensus: bool,
    pub start_offset: Vec3,
    /// Index into `sweep.overrides`, if the variant changes parameters.
    pub parameters: Option<usize>,
    /// Index of the randomised world (`sweep.random_worlds`), if any.
    pub world: Option<usize>,
}

impl Variant {
    /// A file-name-safe label, e.g. `03-gdofcr` or `00-original-nocons`.
    pub fn label(&self) -> String {
        let method = match self.method {
            Method::Gdofcr => "gdofcr",
            Method::Original => "original",
        };
        let cons = if self.obstacle_consensus {
            ""
        } else {
            "-nocons"
        };
        let parameters = self.parameters.map_or(String::new(), |k| format!("-p{k}"));
        let world = self.world.map_or(String::new(), |k| format!("-w{k}"));
        format!("{:02}-{method}{cons}{parameters}{world}", self.index)
    }
}

impl Scenario {
    /// Parses and validates a scenario.
    pub fn from_toml_str(text: &str) -> Result<Self, ScenarioError> {
        let mut scenario: Self = parse_toml(text)?;
        scenario.source = Some(parse_toml(text)?);
        scenario.validate()?;
        for (k, o) in scenario.sweep.overrides.iter().enumerate() {
            scenario.with_override(k).map_err(|e| {
                ScenarioError::invalid(format!("sweep.overrides[{k}] ({})", o.label), e.to_string())
            })?;
        }
        Ok(scenario)
    }

    /// Every variant, in index order: methods, then consensus settings, then parameter
    /// overrides, then start offsets.
    pub fn variants(&self) -> Vec<Variant> {
        let parameters: Vec<Option<usize>> = if self.sweep.overrides.is_empty() {
            vec![None]
        } else {
            (0..self.sweep.overrides.len()).map(Some).collect()
        };
        let worlds: Vec<Option<usize>> = match &self.sweep.random_worlds {
            None => vec![None],
            Some(r) => (0..r.count).map(Some).collect(),
        };
        let mut out = Vec::new();
        for &method in &self.sweep.methods {
            for &obstacle_consensus in &self.sweep.obstacle_consensus {
                for &parameters in &parameters {
                    for &world in &worlds {
                        for &start_offset in &self.sweep.start_offsets {
                            out.push(Variant {
                                index: out.len(),
                                method,
                                obstacle_consensus,
                                start_offset,
                                parameters,
                                world,
                            });
                        }
                    }
                }
            }
        }
        out
    }

    /// The scenario that `variant` runs with `seed`: this one, or this one with its
    /// parameter override applied (validated) and its world randomised.
    pub fn for_variant(
        &self,
        variant: &Variant,
        seed: u64,
    ) -> Result<std::borrow::Cow<'_, Self>, ScenarioError> {
        use std::borrow::Cow;
        let mut out = match variant.parameters {
            None => Cow::Borrowed(self),
            Some(k) => Cow::Owned(self.with_override(k)?),
        };
        if let (Some(index), Some(random)) = (variant.world, out.sweep.random_worlds) {
            let starts: Vec<Vec3> = out
                .agents
                .iter()
                .map(|a| a.position + variant.start_offset)
                .collect();
            // Clear of the starts by the robot and the dilation the regions use.
            let clearance = out.robot.radius * out.method.alpha_d + out.robot.radius;
            let obstacles = random.draw(&out.obstacles, &starts, clearance, seed, index)?;
            out.to_mut().obstacles = obstacles;
        }
        Ok(out)
    }

    /// The label of a variant's parameter override, if it has one.
    pub fn parameters_label(&self, variant: &Variant) -> Option<&str> {
        variant
            .parameters
            .and_then(|k| self.sweep.overrides.get(k))
            .map(|o| o.label.as_str())
    }

    fn with_override(&self, k: usize) -> Result<Self, ScenarioError> {
        let Some(o) = self.sweep.overrides.get(k) else {
            return Err(ScenarioError::invalid(
                "sweep.overrides",
                format!("no override {k}"),
            ));
        };
        self.patched(&o.set)
    }

    /// This scenario with every drone flying `motion` (`[simulation] motion`), through
    /// the document, so that variants with parameter overrides, parsed again from it,
    /// fly the same model.
    pub fn with_motion(&self, motion: Motion) -> Result<Self, ScenarioError> {
        let name = match motion {
            Motion::Kinematic => "kinematic",
            Motion::Quadrotor => "quadrotor",
        };
        let mut simulation = toml::Table::new();
        simulation.insert("motion".into(), toml::Value::String(name.into()));
        let mut patch = toml::Table::new();
        patch.insert("simulation".into(), toml::Value::Table(simulation));
        self.patched(&patch)
    }

    /// This scenario with `patch` merged into its document (tables key by key, any other
    /// value replaced) and validated again, e.g. `{ simulation = { motion = "quadrotor" } }`.
    /// A scenario built in code rather than read from TOML has no document to patch.
    pub fn patched(&self, patch: &toml::Table) -> Result<Self, ScenarioError> {
        let Some(source) = &self.source else {
            return Err(ScenarioError::invalid(
                "scenario",
                "built in code: no document to patch",
            ));
        };
        let mut doc = source.clone();
        merge_toml(&mut doc, patch);
        let mut derived: Self = doc
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| ScenarioError::Parse(e.message().trim().to_string()))?;
        derived.source = Some(doc);
        derived.validate()?;
        Ok(derived)
    }

    /// What configures every drone's onboard software, borrowed from the scenario.
    pub fn drone(&self) -> DroneSettings<'_> {
        DroneSettings {
            swarm_id: self.swarm_id,
            robot: &self.robot,
            method: &self.method,
            planner: &self.planner,
            formation: &self.formation,
            template: &self.template,
            workspace: self.workspace,
            radio_range: self.radio.range,
            tracking_margin: self
                .planner
                .tracking_margin
                .unwrap_or(match self.simulation.motion {
                    Motion::Kinematic => 0.0,
                    Motion::Quadrotor => QUADROTOR_TRACKING_MARGIN,
                }),
        }
    }

    /// The pose measurements the agents get: the `[estimation]` table, or without it
    /// exact poses (`None`) for the kinematic model and motion-capture-like ones for the
    /// quadrotor.
    pub fn estimation(&self) -> Option<EstimationParams> {
        match (self.estimation, self.simulation.motion) {
            (Some(e), _) => Some(e),
            (None, Motion::Kinematic) => None,
            (None, Motion::Quadrotor) => Some(EstimationParams::default()),
        }
    }

    /// The template library: the thesis's defaults with the sizes of `[[template]]`
    /// replaced.
    pub fn template_library(&self) -> Result<TemplateLibrary, ScenarioError> {
        self.drone().template_library("scenario")
    }

    /// The local planner's parameters for every drone of the scenario.
    pub fn planner_params(&self) -> planner::PlannerParams {
        self.drone().planner_params()
    }

    /// The regions' parameters of every agent.
    pub fn region_params(&self) -> regions::gdofcr::RegionParams {
        self.drone().region_params()
    }

    /// The formation settings with the scenario's robot.
    pub fn formation_settings(&self) -> FormationSettings {
        self.drone().formation_settings()
    }

    /// Checks every range and cross-reference; the error names the key path.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if let Some(r) = &self.sweep.random_worlds {
            r.validate()?;
        }
        if self.name.trim().is_empty() {
            return Err(bad("scenario.name", "must not be empty"));
        }
        if !self
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(bad(
                "scenario.name",
                format!("{:?}: only ASCII letters, digits, '-' and '_'", self.name),
            ));
        }
        positive("scenario.duration", self.duration)?;

        let s = &self.simulation;
        positive("scenario.simulation.motion_step", s.motion_step)?;
        if s.motion_step > 0.1 {
            return Err(bad(
                "scenario.simulation.motion_step",
                format!("at most 0.1 s, got {}", s.motion_step),
            ));
        }
        positive("scenario.simulation.trace_rate", s.trace_rate)?;
        multiple_of_step(
            "scenario.simulation.trace_rate",
            s.trace_rate,
            s.motion_step,
        )?;

        self.drone().validate("scenario")?;
        let r = &self.robot;
        let table = |name: &'static str| {
            move |e: world::quadrotor::ParamError| {
                bad(
                    format!("scenario.{name}.{}", e.field),
                    format!("{} (got {})", e.reason, e.value),
                )
            }
        };
        self.quadrotor.validate().map_err(table("quadrotor"))?;
        if let Some(e) = &self.estimation {
            e.validate().map_err(table("estimation"))?;
        }
        if let Some(w) = &self.wind {
            w.validate().map_err(table("wind"))?;
        }
        multiple_of_step("scenario.planner.rate", self.planner.rate, s.motion_step)?;

        // The radio checks its table and the timeline itself; its keys are relative.
        net_emulator::Radio::new(self.radio.clone(), self.faults.clone(), self.seed).map_err(
            |e| {
                let text = e.to_string();
                let reason = text
                    .strip_prefix(&format!("{}: ", e.key()))
                    .unwrap_or(&text)
                    .to_string();
                bad(format!("scenario.{}", e.key()), reason)
            },
        )?;

        let g = &self.goal;
        positive("scenario.goal.centroid_tolerance", g.centroid_tolerance)?;
        positive("scenario.goal.agent_tolerance", g.agent_tolerance)?;
        positive("scenario.goal.deadlock_window", g.deadlock_window)?;
        positive("scenario.goal.deadlock_distance", g.deadlock_distance)?;

        if self.agents.is_empty() {
            return Err(bad("scenario.agents", "at least one agent"));
        }
        let mut ids = BTreeSet::new();
        for (i, a) in self.agents.iter().enumerate() {
            if !ids.insert(a.id) {
                return Err(bad(
                    format!("scenario.agents[{i}].id"),
                    format!("{} is used twice", a.id),
                ));
            }
            vec3(&format!("scenario.agents[{i}].position"), &a.position)?;
        }
        let mut seen = BTreeSet::new();
        for (k, t) in self.teams.iter().enumerate() {
            if t.members.is_empty() {
                return Err(bad(format!("scenario.teams[{k}].members"), "empty team"));
            }
            for (j, id) in t.members.iter().enumerate() {
                let key = format!("scenario.teams[{k}].members[{j}]");
                if !ids.contains(id) {
                    return Err(bad(key, format!("no agent has id {id}")));
                }
                if !seen.insert(*id) {
                    return Err(bad(key, format!("agent {id} is in two teams")));
                }
            }
            reference(&format!("scenario.teams[{k}].reference"), &t.reference)?;
        }
        if let Some(id) = ids.difference(&seen).next() {
            return Err(bad("scenario.teams", format!("agent {id} is in no team")));
        }

        for (i, o) in self.obstacles.iter().enumerate() {
            let key = format!("scenario.obstacles[{i}]");
            match (&o.min, &o.max, &o.vertices) {
                (Some(lo), Some(hi), None) => {
                    vec3(&format!("{key}.min"), lo)?;
                    vec3(&format!("{key}.max"), hi)?;
                    for k in 0..3 {
                        if hi[k] <= lo[k] {
                            return Err(bad(
                                format!("{key}.max"),
                                format!("must exceed min in every coordinate (axis {k})"),
                            ));
                        }
                    }
                }
                (None, None, Some(v)) => {
                    if v.len() < 4 {
                        return Err(bad(
                            format!("{key}.vertices"),
                            format!("at least 4 points, got {}", v.len()),
                        ));
                    }
                    for (j, p) in v.iter().enumerate() {
                        vec3(&format!("{key}.vertices[{j}]"), p)?;
                    }
                    geom::ConvexPolytope3::from_vertices(v)
                        .map_err(|e| bad(format!("{key}.vertices"), e.to_string()))?;
                }
                _ => {
                    return Err(bad(
                        key,
                        "give either `min` and `max` (a box) or `vertices`",
                    ));
                }
            }
            match &o.motion {
                ObstacleMotion::Static => {}
                ObstacleMotion::ConstantVelocity { velocity } => {
                    vec3(&format!("{key}.motion.velocity"), velocity)?;
                }
                ObstacleMotion::Waypoints { points } => {
                    timed_points(&format!("{key}.motion.points"), points)?;
                }
            }
        }

        for (i, f) in self.faults.iter().enumerate() {
            let nodes: Vec<AgentId> = match &f.fault {
                Fault::Crash { node } | Fault::Restart { node } => vec![*node],
                Fault::Partition { groups } | Fault::OneWayPartition { groups } => {
                    groups.iter().flatten().copied().collect()
                }
                Fault::Heal | Fault::Loss { .. } | Fault::Latency { .. } => Vec::new(),
            };
            if let Some(n) = nodes.iter().find(|n| !ids.contains(n)) {
                return Err(bad(
                    format!("scenario.faults[{i}]"),
                    format!("no agent has id {n}"),
                ));
            }
        }

        let sw = &self.sweep;
        if sw.start_offsets.is_empty() {
            return Err(bad("scenario.sweep.start_offsets", "at least one offset"));
        }
        for (i, o) in sw.start_offsets.iter().enumerate() {
            vec3(&format!("scenario.sweep.start_offsets[{i}]"), o)?;
        }
        // The workspace bounds the robots' bodies like an obstacle (2-4): a start outside
        // it leaves that robot without a region at the first iteration.
        if let Some(w) = &self.workspace {
            let half = Vec3::new(r.radius, r.radius, r.half_height);
            for (j, o) in sw.start_offsets.iter().enumerate() {
                for (i, a) in self.agents.iter().enumerate() {
                    let p = a.position + o;
                    let inside =
                        (0..3).all(|k| p[k] - half[k] >= w.min[k] && p[k] + half[k] <= w.max[k]);
                    if !inside {
                        return Err(bad(
                            format!("scenario.agents[{i}].position"),
                            format!(
                                "with start offset {j} the body of agent {} at [{}, {}, {}] \
                                 is not inside the workspace",
                                a.id, p.x, p.y, p.z
                            ),
                        ));
                    }
                }
            }
        }
        if sw.methods.is_empty() {
            return Err(bad("scenario.sweep.methods", "at least one method"));
        }
        if sw.obstacle_consensus.is_empty() {
            return Err(bad(
                "scenario.sweep.obstacle_consensus",
                "at least one value",
            ));
        }
        // The variants are listed (`variants`): their number is a product of counts that
        // a short file can make as large as it likes.
        let variants = [
            sw.methods.len(),
            sw.obstacle_consensus.len(),
            sw.overrides.len().max(1),
            sw.random_worlds.map_or(1, |r| r.count),
            sw.start_offsets.len(),
        ]
        .into_iter()
        .try_fold(1usize, usize::checked_mul);
        if variants.is_none_or(|n| n > MAX_VARIANTS) {
            return Err(bad(
                "scenario.sweep",
                format!(
                    "more than {MAX_VARIANTS} variants (methods x obstacle_consensus x \
                     overrides x random_worlds.count x start_offsets)"
                ),
            ));
        }
        Ok(())
    }
}

/// The most variants a sweep may have: far beyond any evaluation (the thesis's largest
/// sweep has 26), few enough that listing them costs nothing.
pub const MAX_VARIANTS: usize = 100_000;

/// What configures one drone's onboard software (agent and local planner), borrowed from
/// a scenario or an agent file: the one place both turn into parameters.
#[derive(Debug, Clone, Copy)]
pub struct DroneSettings<'a> {
    pub swarm_id: u32,
    pub robot: &'a RobotSettings,
    pub method: &'a MethodSettings,
    pub planner: &'a PlannerSettings,
    pub formation: &'a FormationSettings,
    pub template: &'a [TemplateConfig],
    pub workspace: Option<Workspace>,
    /// `r_C` (m).
    pub radio_range: f64,
    /// The most the planner inflates the radius by for the measured tracking error (m).
    pub tracking_margin: f64,
}

impl DroneSettings<'_> {
    /// The template library: the thesis's defaults with the sizes of `[[template]]`
    /// replaced; errors name `<prefix>.template`.
    pub fn template_library(&self, prefix: &str) -> Result<TemplateLibrary, ScenarioError> {
        let mut lib = TemplateLibrary::thesis_defaults();
        if !self.template.is_empty() {
            let file = TemplatesFile {
                template: self.template.to_vec(),
            };
            lib.apply(&file)
                .map_err(|e| ScenarioError::invalid(format!("{prefix}.template"), e.to_string()))?;
        }
        Ok(lib)
    }

    /// The local planner's parameters.
    pub fn planner_params(&self) -> planner::PlannerParams {
        let robot = self.robot;
        planner::PlannerParams {
            time_horizon: self.planner.time_horizon,
            obstacle_time_horizon: self.planner.obstacle_time_horizon,
            max_speed: robot.max_speed,
            // The planner avoids spheres: the one around the robot's cylinder, with the
            // margin for the robot's lag behind the commanded velocity.
            radius: robot.radius.hypot(robot.half_height) + self.planner.safety_margin,
            neighbour_distance: self.planner.neighbour_distance,
            time_step: 1.0 / self.planner.rate,
            max_margin: self.tracking_margin,
            max_acceleration: robot.max_acceleration,
        }
    }

    /// The regions' parameters.
    pub fn region_params(&self) -> regions::gdofcr::RegionParams {
        let m = self.method;
        regions::gdofcr::RegionParams {
            tau: m.tau,
            r_b: m.r_b,
            q_max: self.robot.max_speed,
            robot: self.robot.shape(),
            alpha_d: m.alpha_d,
            f_int: m.f_int,
            alpha_r: m.alpha_r_deg.to_radians(),
            d_p: m.d_p,
            world_bounds: self.workspace.map(|w| (w.min, w.max)),
            alpha_d_relaxations: m.alpha_d_relaxations.clone(),
            ..regions::gdofcr::RegionParams::default()
        }
    }

    /// The formation settings with the drone's robot.
    pub fn formation_settings(&self) -> FormationSettings {
        let mut f = self.formation.clone();
        f.robot = formation::RobotShape {
            radius: self.robot.radius,
            half_height: self.robot.half_height,
        };
        f
    }

    /// Checks every range of the drone's settings; errors name `<prefix>.<table>.<key>`.
    pub fn validate(&self, prefix: &str) -> Result<(), ScenarioError> {
        let r = self.robot;
        positive(&format!("{prefix}.robot.radius"), r.radius)?;
        positive(&format!("{prefix}.robot.half_height"), r.half_height)?;
        positive(&format!("{prefix}.robot.max_speed"), r.max_speed)?;
        positive(
            &format!("{prefix}.robot.max_acceleration"),
            r.max_acceleration,
        )?;

        let m = self.method;
        positive(&format!("{prefix}.method.f_f"), m.f_f)?;
        positive(&format!("{prefix}.method.round_duration"), m.round_duration)?;
        if m.round_duration > 1.0 / m.f_f {
            return Err(bad(
                format!("{prefix}.method.round_duration"),
                format!(
                    "{} s is longer than an iteration (1/f_f = {} s)",
                    m.round_duration,
                    1.0 / m.f_f
                ),
            ));
        }
        positive(&format!("{prefix}.method.tau"), m.tau)?;
        positive(&format!("{prefix}.method.r_b"), m.r_b)?;
        positive(&format!("{prefix}.method.f_int"), m.f_int)?;
        finite(&format!("{prefix}.method.alpha_r_deg"), m.alpha_r_deg)?;
        if !(0.0..90.0).contains(&m.alpha_r_deg) {
            return Err(bad(
                format!("{prefix}.method.alpha_r_deg"),
                format!("must be in [0, 90), got {}", m.alpha_r_deg),
            ));
        }
        at_least(&format!("{prefix}.method.alpha_d"), m.alpha_d, 1.0)?;
        for (i, a) in m.alpha_d_relaxations.iter().enumerate() {
            at_least(
                &format!("{prefix}.method.alpha_d_relaxations[{i}]"),
                *a,
                1.0,
            )?;
        }
        positive(&format!("{prefix}.method.d_p"), m.d_p)?;

        let p = self.planner;
        positive(&format!("{prefix}.planner.rate"), p.rate)?;
        positive(&format!("{prefix}.planner.time_horizon"), p.time_horizon)?;
        positive(
            &format!("{prefix}.planner.obstacle_time_horizon"),
            p.obstacle_time_horizon,
        )?;
        positive(
            &format!("{prefix}.planner.neighbour_distance"),
            p.neighbour_distance,
        )?;
        positive(&format!("{prefix}.planner.slow_radius"), p.slow_radius)?;
        if !(p.safety_margin.is_finite() && p.safety_margin >= 0.0) {
            return Err(bad(
                format!("{prefix}.planner.safety_margin"),
                format!("must be finite and >= 0, got {}", p.safety_margin),
            ));
        }
        if let Some(m) = p.tracking_margin {
            finite(&format!("{prefix}.planner.tracking_margin"), m)?;
            at_least(&format!("{prefix}.planner.tracking_margin"), m, 0.0)?;
        }

        let default_robot = formation::RobotShape::default();
        let f_robot = self.formation.robot;
        if f_robot != default_robot
            && (f_robot.radius != r.radius || f_robot.half_height != r.half_height)
        {
            return Err(bad(
                format!("{prefix}.formation.robot"),
                "set the robot's size in [robot]",
            ));
        }
        finite(
            &format!("{prefix}.formation.preferred_scale"),
            self.formation.preferred_scale,
        )?;
        positive(
            &format!("{prefix}.formation.preferred_scale"),
            self.formation.preferred_scale,
        )?;
        self.template_library(prefix)?;

        if let Some(w) = &self.workspace {
            vec3(&format!("{prefix}.workspace.min"), &w.min)?;
            vec3(&format!("{prefix}.workspace.max"), &w.max)?;
            for k in 0..3 {
                if w.max[k] <= w.min[k] {
                    return Err(bad(
                        format!("{prefix}.workspace.max"),
                        format!("must exceed min in every coordinate (axis {k})"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Parses TOML into `T`; the error is one line: where, then what (toml's own display
/// spans several lines).
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, ScenarioError> {
    toml::from_str(text).map_err(|e| {
        let message = e.message().trim().to_string();
        ScenarioError::Parse(match e.span() {
            Some(span) => {
                let before = &text[..span.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                format!("line {line}, column {column}: {message}")
            }
            None => message,
        })
    })
}

fn bad(key: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::invalid(key, reason)
}

fn finite(key: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ScenarioError::invalid(key, format!("not finite ({v})")))
    }
}

fn positive(key: &str, v: f64) -> Result<(), ScenarioError> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ScenarioError::invalid(
            key,
            format!("must be positive, got {v}"),
        ))
    }
}

fn at_least(key: &str, v: f64, min: f64) -> Result<(), ScenarioError> {
    finite(key, v)?;
    if v >= min {
        Ok(())
    } else {
        Err(ScenarioError::invalid(
            key,
            format!("must be at least {min}, got {v}"),
        ))
    }
}

fn vec3(key: &str, v: &Vec3) -> Result<(), ScenarioError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ScenarioError::invalid(
            key,
            format!("not finite ([{}, {}, {}])", v.x, v.y, v.z),
        ))
    }
}

/// A rate whose period is a whole number of motion steps.
fn multiple_of_step(key: &str, rate: f64, step: f64) -> Result<(), ScenarioError> {
    let steps = 1.0 / (rate * step);
    if steps < 1.0 - 1e-9 || (steps - steps.round()).abs() > 1e-6 {
        return Err(ScenarioError::invalid(
            key,
            format!("its period 1/{rate} s must be a whole number of motion steps ({step} s)"),
        ));
    }
    Ok(())
}

fn timed_points(key: &str, points: &[(f64, Vec3)]) -> Result<(), ScenarioError> {
    if points.is_empty() {
        return Err(ScenarioError::invalid(key, "at least one point"));
    }
    let mut last = f64::NEG_INFINITY;
    for (j, (t, p)) in points.iter().enumerate() {
        finite(&format!("{key}[{j}].time"), *t)?;
        vec3(&format!("{key}[{j}].position"), p)?;
        if *t < last {
            return Err(ScenarioError::invalid(
                format!("{key}[{j}].time"),
                "times must not decrease",
            ));
        }
        last = *t;
    }
    Ok(())
}

pub(crate) fn reference(key: &str, r: &Reference) -> Result<(), ScenarioError> {
    match r {
        Reference::Fixed { position } => vec3(&format!("{key}.position"), position),
        Reference::Setpoints { points } => timed_points(&format!("{key}.points"), points),
        Reference::Circle {
            centre,
            radius,
            speed,
            phase,
        } => {
            vec3(&format!("{key}.centre"), centre)?;
            positive(&format!("{key}.radius"), *radius)?;
            finite(&format!("{key}.speed"), *speed)?;
            finite(&format!("{key}.phase"), *phase)
        }
    }
}
