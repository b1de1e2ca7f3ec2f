//! The simulated world as a Zenoh peer: the same scenario, world, motion model and
//! collision tests as the embedded simulation (`world`), run in (scaled) real time with the
//! drones flown by the setpoints their agents publish.
//!
//! Every motion step `dt` (the scenario's `simulation.motion_step`) of simulated time,
//! `dt / time_scale` of wall time:
//!
//! 1. each drone's command is its latest setpoint (`cmd/<id>/setpoint`) if one arrived
//!    within [`SETPOINT_HOLD`] of simulated time, else zero: it brakes to a hover under
//!    its acceleration limit; at a planner instant the world first waits (at most
//!    [`SETPOINT_WAIT`] of wall time) for the setpoints planned for that instant, so that
//!    every drone flies its agent's plan from the step it was made for, as in the
//!    embedded simulation, whatever the latency of the plan;
//! 2. the scenario's motion model (`simulation.motion`: the kinematic point mass or the
//!    quadrotor with its tracking controller, built by [`scenario::drone_model`] as the
//!    embedded simulation builds it) integrates every drone over `dt`;
//! 3. collisions are counted as the embedded simulation counts them (entries into
//!    collision, per pair, with the exact cylinders);
//! 4. it publishes `world/clock` every step, `world/pose/<id>` of every drone at the pose
//!    rate (every step by default, [`WorldConfig::pose_rate`]), and at the planner
//!    rate, before the pose, `world/sensed/<id>` (the obstacles within `r_B` of the
//!    true position, `world::World::sense`); the pose is the scenario's measurement of
//!    the state (late and noisy, [`scenario::pose_sensor`]) where it has one, as a
//!    motion-capture system's would be; samples of every drone's true state are kept
//!    at the trace rate.
//!
//! The step counter drives time, not the wall clock: a late step is caught up (several
//! steps in a row), so simulated time stays `k dt` and the motion is the same however the
//! host is loaded; only the arrival of setpoints depends on it. How late every step was
//! against its wall schedule is recorded ([`Lateness`]): the world keeps real time when
//! the 99th percentile stays below one motion step. Malformed setpoints (and setpoints
//! for unknown drones) are counted and dropped.

pub mod autopilot;
pub mod cpu;

use std::collections::BTreeMap;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use geom::{MinNormWorkspace, Vec3};
use protocol::AgentId;
use scenario::Scenario;
use serde::{Deserialize, Serialize};
use thiserror::Error;
use tracing::{debug, info, warn};
use transport::keys::Keys;
use transport::messages::{self, Clock, Pose, Sensed, Setpoint};
use world::{
    Clearance, CollisionCounter, Collisions, Contact, DroneModel, Percentiles, PoseSensor, World,
};
use zenoh::Session;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample as ZenohSample;

use crate::autopilot::{AutopilotCounters, SimulatedPx4};
use crate::cpu::CpuTimes;
use mavlink::dialects::ardupilotmega::MavMessage;
use swarm_gateway::autopilot::codec::Codec;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

/// A setpoint older than this (simulated seconds) no longer drives its drone.
pub const SETPOINT_HOLD: f64 = 0.5;

/// Wall time the world waits at a planner instant for the setpoints planned for it
/// ([`WorldPeer::awaits_setpoints`]); an agent that has not answered by then is flown
/// by its previous setpoint until its new one arrives.
pub const SETPOINT_WAIT: Duration = Duration::from_millis(50);

/// How the world runs.
#[derive(Debug, Clone)]
pub struct WorldConfig {
    pub variant: usize,
    pub seed: u64,
    /// Simulated seconds per wall second (1: real time).
    pub time_scale: f64,
    /// Simulated time to run (s); the scenario's duration by default.
    pub duration: Option<f64>,
    /// Swarm id of the keys instead of the scenario's.
    pub swarm_id: Option<u32>,
    /// Poses per second of simulated time; every motion step by default. An agent reads
    /// them at the planner rate only (it observes and plans then), so that rate suffices
    /// for the agents and takes most of a large swarm's traffic away (every pose of
    /// every drone goes to every agent); the emulator then extrapolates the positions
    /// between poses with their velocities, and its range decisions are no longer
    /// exactly those of the embedded simulator, which uses the true positions of every
    /// step.
    pub pose_rate: Option<f64>,
    /// The swarm's epoch (whole Unix seconds): the world's time 0 is that second of the
    /// system clock, so that its time is the swarm time of agents and gateways on
    /// `--clock system`. The world waits for an epoch to come; after it, it starts at
    /// the swarm time of its start. None: time starts at 0 when the world does.
    pub epoch_unix_s: Option<u64>,
    /// Flies every drone through a simulated PX4 ([`autopilot`]) that talks MAVLink 2 over
    /// UDP to `host:port + id` (PX4 SITL's convention), where that drone's gateway
    /// listens: the world then takes no setpoints and publishes no pose for the drone
    /// (its gateway does), and still publishes what it senses.
    pub mavlink_to: Option<SocketAddr>,
    /// Lockstep with the emulator and the agents (`transport::lockstep`): each motion
    /// step waits until the emulator has run it and, at a planner instant, until every
    /// agent's setpoint for it is in, however long that takes in wall time; the time
    /// scale is then not kept.
    pub lockstep: bool,
}

/// Wall time a lockstep step waits for the emulator before the world gives up.
pub const LOCKSTEP_STALL: Duration = Duration::from_secs(60);

/// Wall time a lockstep planner instant waits for a setpoint before flying on without
/// it (counted in [`Record::setpoint_waits_expired`]).
pub const LOCKSTEP_SETPOINT_WAIT: Duration = Duration::from_secs(10);

#[derive(Debug, Error)]
pub enum WorldError {
    #[error("scenario: {0}")]
    Scenario(#[from] scenario::ScenarioError),
    #[error("world: {0}")]
    World(#[from] world::WorldError),
    #[error("variant {variant} does not exist (the scenario has {count})")]
    NoSuchVariant { variant: usize, count: usize },
    #[error("time scale {0} must be finite and positive")]
    TimeScale(f64),
    #[error("pose rate {0} Hz must be finite and positive")]
    PoseRate(f64),
    #[error("duration {0} must be finite and not negative")]
    Duration(f64),
    #[error("declaring {key}: {reason}")]
    Declare { key: String, reason: String },
    #[error("lockstep: the emulator did not finish the step at t = {time:.3} s within {within:?}")]
    LockstepStalled { time: f64, within: Duration },
    #[error("lockstep flies simulated drones only: their vehicles' autopilots keep their own time")]
    LockstepVehicles,
    #[error("vehicle link of drone {agent} to {addr}: {source}")]
    VehicleLink {
        agent: AgentId,
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
}

/// The error of declaring `key` (subscriber, publisher), for `map_err`.
fn declare_err(key: String) -> impl FnOnce(zenoh::Error) -> WorldError {
    move |e| WorldError::Declare {
        key,
        reason: e.to_string(),
    }
}

/// One drone at one sample time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub time: f64,
    pub agent: AgentId,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    /// Whether a recent setpoint drove it during the step before.
    pub commanded: bool,
}

/// What a run recorded (the `--record` file, which `swarm run --zenoh` reads back).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub scenario: String,
    pub variant: usize,
    pub label: String,
    pub seed: u64,
    pub swarm_id: u32,
    pub motion_step: f64,
    pub time_scale: f64,
    /// Simulated time reached (s).
    pub end_time: f64,
    pub collisions: Collisions,
    /// The smallest clearances between bodies over the run, measured as `sim` measures
    /// them (negative: a contact).
    #[serde(default)]
    pub min_clearance: Clearance,
    pub setpoints: u64,
    pub malformed_setpoints: u64,
    /// Sealed setpoints refused, by reason (a closed swarm only: forged, replayed,
    /// stale, from the wrong agent).
    #[serde(default)]
    pub refused_setpoints: BTreeMap<String, u64>,
    /// Planner instants at which some driven drone's setpoint had not come within
    /// [`SETPOINT_WAIT`].
    pub setpoint_waits_expired: u64,
    /// How late the steps of [`WorldPeer::run`] were against their wall schedule.
    pub lateness: Lateness,
    /// CPU time of this process when the clock started (none before [`WorldPeer::run`]).
    pub cpu_at_clock_start: Option<CpuTimes>,
    /// What each simulated autopilot counted (`--mavlink-to` only).
    #[serde(default)]
    pub autopilots: BTreeMap<AgentId, AutopilotCounters>,
    /// CPU time of this process when the record was made.
    pub cpu: Option<CpuTimes>,
    /// Peak resident memory of this process when the record was made (KiB).
    #[serde(default)]
    pub peak_rss_kib: Option<u64>,
    pub samples: Vec<Sample>,
}

/// How late the motion steps were against their wall schedule: step `k` is due `k`
/// periods (`dt / time_scale` of wall time) after the clock started, and its lateness is
/// the wall time from then to when it started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Lateness {
    /// One motion step in wall time (ms).
    pub step_ms: f64,
    /// Steps measured.
    pub steps: u64,
    pub median_ms: Option<f64>,
    pub p99_ms: Option<f64>,
    pub max_ms: Option<f64>,
    /// Steps more than one motion step late.
    pub late_steps: u64,
    /// Whether the world kept real time: the 99th percentile below one motion step.
    pub real_time: bool,
}

impl Lateness {
    /// The statistics of the lateness of each step (ms), one motion step being `step_ms`.
    pub fn of(lateness_ms: &[f64], step_ms: f64) -> Self {
        let p = Percentiles::of(lateness_ms);
        Self {
            step_ms,
            steps: lateness_ms.len() as u64,
            median_ms: p.median,
            p99_ms: p.p99,
            max_ms: lateness_ms.iter().copied().reduce(f64::max),
            late_steps: lateness_ms.iter().filter(|&&l| l > step_ms).count() as u64,
            real_time: p.p99.is_some_and(|p99| p99 < step_ms),
        }
    }
}

struct Drone {
    id: AgentId,
    body: Box<dyn DroneModel>,
    /// What the agents are told of the body's state (none: the truth).
    sensor: Option<PoseSensor>,
    /// The latest setpoint and the simulated time it arrived.
    setpoint: Option<(Vec3, f64)>,
    /// The time the latest setpoint was planned at (its own stamp).
    planned_at: f64,
    commanded: bool,
    /// The simulated autopilot that flies it, with `--mavlink-to`.
    vehicle: Option<Vehicle>,
}

/// A drone's simulated PX4 and its end of the MAVLink link.
struct Vehicle {
    autopilot: SimulatedPx4,
    /// Encodes what the autopilot sends (the receiving task decodes).
    encoder: Codec,
    socket: Arc<UdpSocket>,
    gateway: SocketAddr,
}

/// The world of one variant of a scenario, stepped by [`WorldPeer::run`].
pub struct WorldPeer {
    scenario: Scenario,
    config: WorldConfig,
    keys: Keys,
    swarm_id: u32,
    world: World,
    drones: Vec<Drone>,
    index_of: BTreeMap<AgentId, usize>,
    dt: f64,
    steps: u64,
    planner_every: u64,
    /// Poses go out every this many steps (see [`WorldConfig::pose_rate`]).
    pose_every: u64,
    trace_every: u64,
    min_norm: MinNormWorkspace<3>,
    collisions: CollisionCounter,
    setpoints: u64,
    malformed: u64,
    setpoint_waits_expired: u64,
    /// Opens sealed setpoints; without it setpoints are taken as they come.
    setpoint_opener: Option<seal::Opener>,
    samples: Vec<Sample>,
    /// Steps done so far: the time is `step * dt`.
    step: u64,
    /// Lateness of each step of [`WorldPeer::run`] (ms).
    lateness_ms: Vec<f64>,
    /// Pose samples published so far, and sensed samples to each drone (lockstep counts
    /// them).
    poses_published: u64,
    sensed_published: u64,
    cpu_at_clock_start: Option<CpuTimes>,
}

fn steps_per_period(rate: f64, dt: f64) -> u64 {
    ((1.0 / (rate * dt)).round() as u64).max(1)
}

impl WorldPeer {
    /// The world of `config.variant` of `scenario`: the drones at their start positions
    /// plus the variant's offset, the obstacles with their motion.
    pub fn new(scenario: Scenario, config: WorldConfig) -> Result<Self, WorldError> {
        scenario.validate()?;
        if !(config.time_scale.is_finite() && config.time_scale > 0.0) {
            return Err(WorldError::TimeScale(config.time_scale));
        }
        if let Some(r) = config.pose_rate
            && !(r.is_finite() && r > 0.0)
        {
            return Err(WorldError::PoseRate(r));
        }
        let variants = scenario.variants();
        let variant = *variants
            .get(config.variant)
            .ok_or(WorldError::NoSuchVariant {
                variant: config.variant,
                count: variants.len(),
            })?;
        // The variant's parameters and world, as the embedded simulation runs it.
        let scenario = scenario.for_variant(&variant, config.seed)?.into_owned();
        let duration = config.duration.unwrap_or(scenario.duration);
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(WorldError::Duration(duration));
        }
        let world = World::from_specs(&scenario.obstacles)?;
        let mut agents: Vec<_> = scenario.agents.iter().collect();
        agents.sort_by_key(|a| a.id);
        let mut drones: Vec<Drone> = Vec::with_capacity(agents.len());
        for a in agents {
            let body = scenario::drone_model(
                &scenario,
                a.id,
                a.position + variant.start_offset,
                config.seed,
            )?;
            let mut sensor = scenario::pose_sensor(&scenario, a.id, config.seed);
            if let Some(s) = sensor.as_mut() {
                s.record(0.0, body.state());
            }
            drones.push(Drone {
                id: a.id,
                body,
                sensor,
                setpoint: None,
                planned_at: f64::NEG_INFINITY,
                commanded: false,
                vehicle: None,
            });
        }
        let index_of = drones.iter().enumerate().map(|(i, d)| (d.id, i)).collect();
        let dt = scenario.simulation.motion_step;
        let swarm_id = config.swarm_id.unwrap_or(scenario.swarm_id);
        Ok(Self {
            keys: Keys::new(swarm_id),
            swarm_id,
            world,
            drones,
            index_of,
            dt,
            steps: (duration / dt).round() as u64,
            planner_every: steps_per_period(scenario.planner.rate, dt),
            pose_every: config.pose_rate.map_or(1, |r| steps_per_period(r, dt)),
            trace_every: steps_per_period(scenario.simulation.trace_rate, dt),
            min_norm: MinNormWorkspace::default(),
            collisions: CollisionCounter::default(),
            setpoints: 0,
            malformed: 0,
            setpoint_waits_expired: 0,
            poses_published: 0,
            sensed_published: 0,
            setpoint_opener: None,
            samples: Vec::new(),
            step: 0,
            lateness_ms: Vec::new(),
            cpu_at_clock_start: None,
            scenario,
            config,
        })
    }

    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// The simulated time now.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }

    /// Flies a drone only by setpoints sealed by its own agent, fresh and new (crate
    /// `seal`); others are counted by [`seal::SealError::reason`] and dropped.
    pub fn with_setpoint_opener(mut self, opener: seal::Opener) -> Self {
        self.setpoint_opener = Some(opener);
        self
    }

    /// Sealed setpoints refused so far, by reason (empty without an opener).
    pub fn refused_setpoints(&self) -> BTreeMap<&'static str, u64> {
        self.setpoint_opener
            .as_ref()
            .map(|o| o.stats().refused.clone())
            .unwrap_or_default()
    }

    /// A sample on `cmd/<agent>/setpoint`, received now.
    pub fn on_setpoint(&mut self, key: &str, bytes: &[u8]) {
        let now = self.time();
        let agent = self.keys.agent_of(key);
        let bytes = match seal::open_if_sealed(self.setpoint_opener.as_mut(), bytes, now, agent) {
            Ok(bytes) => bytes,
            Err(e) => {
                debug!(key, error = %e, "sealed setpoint refused");
                return;
            }
        };
        let index = agent.and_then(|a| self.index_of.get(&a));
        if index.is_some_and(|&i| self.drones[i].vehicle.is_some()) {
            // Its gateway flies it, through the simulated autopilot.
            return;
        }
        let decoded = messages::decode::<Setpoint>(bytes)
            .and_then(|s| s.check().map(|()| s).map_err(Into::into));
        match (index, decoded) {
            (Some(&i), Ok(setpoint)) => {
                self.setpoints += 1;
                self.drones[i].setpoint = Some((setpoint.velocity, now));
                self.drones[i].planned_at = setpoint.time;
            }
            (index, decoded) => {
                self.malformed += 1;
                debug!(key, known = index.is_some(), error = ?decoded.err(), "setpoint dropped");
            }
        }
    }

    /// Whether a driven drone (one whose agent sent a setpoint within [`SETPOINT_HOLD`])
    /// has no setpoint planned at the current time yet.
    pub fn awaits_setpoints(&self) -> bool {
        let t = self.time();
        self.drones.iter().any(|d| {
            d.setpoint.is_some_and(|(_, at)| t - at <= SETPOINT_HOLD) && d.planned_at < t - 1e-9
        })
    }

    /// [`Self::awaits_setpoints`] in lockstep, where the first instant waits for every
    /// drone's first setpoint too (the embedded simulation flies the first plan from
    /// the first step).
    fn awaits_lockstep_setpoints(&self) -> bool {
        let t = self.time();
        self.drones.iter().any(|d| {
            d.vehicle.is_none()
                && d.planned_at < t - 1e-9
                && (self.step == 0 || d.setpoint.is_some_and(|(_, at)| t - at <= SETPOINT_HOLD))
        })
    }

    /// One motion step (module doc, 1-3); records a sample at the trace rate.
    pub fn step(&mut self) {
        let t = self.time();
        for d in &mut self.drones {
            if let Some(vehicle) = d.vehicle.as_mut() {
                let command = vehicle.autopilot.command(t, &d.body.state());
                d.commanded = vehicle.autopilot.armed();
                d.body.step(&command, self.dt);
                vehicle.flush();
                continue;
            }
            let command = match d.setpoint {
                Some((v, at)) if t - at <= SETPOINT_HOLD => Some(v),
                _ => None,
            };
            d.commanded = command.is_some();
            d.body.step(&command.unwrap_or_else(Vec3::zeros), self.dt);
        }
        self.step += 1;
        let t = self.time();
        for d in &mut self.drones {
            if let Some(sensor) = d.sensor.as_mut() {
                sensor.record(t, d.body.state());
            }
        }
        self.measure();
        if self.step.is_multiple_of(self.trace_every) {
            self.sample();
        }
    }

    fn sample(&mut self) {
        let t = self.time();
        for d in &self.drones {
            let s = d.body.state();
            self.samples.push(Sample {
                time: t,
                agent: d.id,
                position: s.position.into(),
                velocity: s.velocity.into(),
                commanded: d.commanded,
            });
        }
    }

    /// Entries into collision, as `sim` counts them.
    fn measure(&mut self) {
        let t = self.time();
        let shape = self.scenario.robot.shape();
        let (drones, obstacles) = (&self.drones, &self.world.obstacles);
        self.collisions.update(
            t,
            drones.len(),
            |i| drones[i].body.state().position,
            shape,
            obstacles,
            |c| match c {
                Contact::Robots(a, b) => {
                    warn!(t, a = drones[a].id, b = drones[b].id, "robots collide");
                }
                Contact::Obstacle { robot, obstacle } => {
                    let obstacle = obstacles[obstacle].id;
                    warn!(t, agent = drones[robot].id, obstacle, "robot hits obstacle");
                }
            },
        );
    }

    /// One motion step in wall time.
    fn period(&self) -> Duration {
        Duration::from_secs_f64(self.dt / self.config.time_scale)
    }

    /// Whether the run has reached its duration.
    pub fn done(&self) -> bool {
        self.step >= self.steps
    }

    /// The record so far.
    pub fn record(&self) -> Record {
        let label = self
            .scenario
            .variants()
            .get(self.config.variant)
            .map(|v| v.label())
            .unwrap_or_default();
        Record {
            scenario: self.scenario.name.clone(),
            variant: self.config.variant,
            label,
            seed: self.config.seed,
            swarm_id: self.swarm_id,
            motion_step: self.dt,
            time_scale: self.config.time_scale,
            end_time: self.time(),
            collisions: self.collisions.counts(),
            min_clearance: self.collisions.min_clearance(),
            setpoints: self.setpoints,
            malformed_setpoints: self.malformed,
            refused_setpoints: self
                .refused_setpoints()
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            setpoint_waits_expired: self.setpoint_waits_expired,
            lateness: Lateness::of(&self.lateness_ms, self.period().as_secs_f64() * 1e3),
            cpu_at_clock_start: self.cpu_at_clock_start,
            autopilots: self
                .drones
                .iter()
                .filter_map(|d| d.vehicle.as_ref().map(|v| (d.id, v.autopilot.counters)))
                .collect(),
            cpu: cpu::own(),
            peak_rss_kib: cpu::own_peak_rss_kib(),
            samples: self.samples.clone(),
        }
    }

    /// Runs the world on `session` until its duration or until `shutdown` resolves.
    pub async fn run(
        mut self,
        session: &Session,
        shutdown: impl Future<Output = ()>,
    ) -> Result<Record, WorldError> {
        let keys = self.keys.clone();
        let setpoints = session
            .declare_subscriber(keys.setpoint_all())
            .await
            .map_err(declare_err(keys.setpoint_all()))?;
        // Lockstep counts every pose and sensed sample: wait for room rather than drop.
        let congestion = if self.config.lockstep {
            zenoh::qos::CongestionControl::Block
        } else {
            zenoh::qos::CongestionControl::Drop
        };
        let clock = session
            .declare_publisher(keys.clock())
            .congestion_control(congestion)
            .await
            .map_err(declare_err(keys.clock()))?;
        let mut poses = Vec::with_capacity(self.drones.len());
        let mut sensed = Vec::with_capacity(self.drones.len());
        for d in &self.drones {
            poses.push(
                session
                    .declare_publisher(keys.pose(d.id))
                    .congestion_control(congestion)
                    .await
                    .map_err(declare_err(keys.pose(d.id)))?,
            );
            sensed.push(
                session
                    .declare_publisher(keys.sensed(d.id))
                    .congestion_control(congestion)
                    .await
                    .map_err(declare_err(keys.sensed(d.id)))?,
            );
        }
        let (vehicle_tx, mut vehicle_rx) = mpsc::channel::<(usize, MavMessage)>(1024);
        if let Some(to) = self.config.mavlink_to {
            self.open_vehicles(to, &vehicle_tx).await?;
        }
        drop(vehicle_tx);
        let start = self.wait_for_epoch().await;
        info!(
            scenario = %self.scenario.name,
            variant = self.config.variant,
            drones = self.drones.len(),
            time_scale = self.config.time_scale,
            mavlink = self.config.mavlink_to.is_some(),
            "world running"
        );
        if self.config.lockstep {
            return self
                .run_lockstep(session, &setpoints, clock, poses, sensed, shutdown)
                .await;
        }
        let mut ticks = tokio::time::interval_at(start, self.period());
        ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
        self.lateness_ms.reserve(self.steps as usize + 1);
        self.cpu_at_clock_start = cpu::own();
        self.sample();
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                () = &mut shutdown => {
                    info!(t = self.time(), "world stopped");
                    break;
                }
                Ok(sample) = setpoints.recv_async() => {
                    self.on_setpoint(sample.key_expr().as_str(), &sample.payload().to_bytes());
                }
                Some((i, message)) = vehicle_rx.recv() => {
                    let t = self.time();
                    let d = &mut self.drones[i];
                    if let Some(vehicle) = d.vehicle.as_mut() {
                        vehicle.autopilot.handle(t, &message, &d.body.state());
                        vehicle.flush();
                    }
                }
                due = ticks.tick() => {
                    let late = tokio::time::Instant::now().saturating_duration_since(due);
                    self.lateness_ms.push(late.as_secs_f64() * 1e3);
                    self.publish(&clock, &poses, &sensed).await;
                    if self.done() {
                        info!(t = self.time(), "world reached its duration");
                        break;
                    }
                    if self.step.is_multiple_of(self.planner_every) {
                        self.await_setpoints(&setpoints, SETPOINT_WAIT).await;
                    }
                    self.step();
                }
            }
        }
        Ok(self.record())
    }

    /// [`Self::run`] in lockstep ([`WorldConfig::lockstep`]): publish the step's samples,
    /// grant the emulator the step, wait until it has run it (and, at a planner instant,
    /// for the setpoints), then move.
    async fn run_lockstep(
        mut self,
        session: &Session,
        setpoints: &Subscriber<FifoChannelHandler<ZenohSample>>,
        clock: Publisher<'_>,
        poses: Vec<Publisher<'_>>,
        sensed: Vec<Publisher<'_>>,
        shutdown: impl Future<Output = ()>,
    ) -> Result<Record, WorldError> {
        if self.drones.iter().any(|d| d.vehicle.is_some()) {
            return Err(WorldError::LockstepVehicles);
        }
        let keys = self.keys.clone();
        let grant = session
            .declare_publisher(keys.sync_step())
            .express(true)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(declare_err(keys.sync_step()))?;
        let stepped = session
            .declare_subscriber(keys.sync_step_done())
            .await
            .map_err(declare_err(keys.sync_step_done()))?;
        self.cpu_at_clock_start = cpu::own();
        self.sample();
        tokio::pin!(shutdown);
        loop {
            self.publish(&clock, &poses, &sensed).await;
            if self.done() {
                info!(t = self.time(), "world reached its duration");
                break;
            }
            let t = self.time();
            let until = (self.step + 1) as f64 * self.dt;
            let step = messages::StepGrant {
                time: t,
                until,
                poses: self.poses_published,
                sensed: self.sensed_published,
            };
            if let Err(e) = grant.put(messages::encode(&step)).await {
                warn!(error = %e, "publishing a lockstep step");
            }
            let stall = tokio::time::sleep(LOCKSTEP_STALL);
            tokio::pin!(stall);
            loop {
                tokio::select! {
                    () = &mut shutdown => {
                        info!(t, "world stopped");
                        return Ok(self.record());
                    }
                    Ok(sample) = setpoints.recv_async() => {
                        self.on_setpoint(sample.key_expr().as_str(), &sample.payload().to_bytes());
                    }
                    Ok(sample) = stepped.recv_async() => {
                        match messages::decode::<messages::StepDone>(&sample.payload().to_bytes()) {
                            Ok(done) if done.until >= until - 1e-9 => break,
                            Ok(_) => {}
                            Err(e) => debug!(error = %e, "lockstep step answer dropped"),
                        }
                    }
                    () = &mut stall => {
                        return Err(WorldError::LockstepStalled { time: t, within: LOCKSTEP_STALL });
                    }
                }
            }
            if self.step.is_multiple_of(self.planner_every) {
                self.await_setpoints(setpoints, LOCKSTEP_SETPOINT_WAIT)
                    .await;
            }
            self.step();
        }
        Ok(self.record())
    }

    /// Opens every drone's vehicle link (module doc of [`autopilot`]) and starts the task
    /// that decodes what its gateway sends.
    async fn open_vehicles(
        &mut self,
        to: SocketAddr,
        decoded: &mpsc::Sender<(usize, MavMessage)>,
    ) -> Result<(), WorldError> {
        for (i, d) in self.drones.iter_mut().enumerate() {
            let gateway = SocketAddr::new(to.ip(), to.port().wrapping_add(d.id as u16));
            let link_err = |source| WorldError::VehicleLink {
                agent: d.id,
                addr: gateway,
                source,
            };
            let bind: SocketAddr = if to.is_ipv4() {
                (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
            } else {
                (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
            };
            let socket = Arc::new(UdpSocket::bind(bind).await.map_err(link_err)?);
            // PX4 SITL's system ids start at 1.
            let system_id = u8::try_from(d.id + 1).unwrap_or(u8::MAX);
            let autopilot = SimulatedPx4::new(system_id, d.body.state().position.z);
            let header = autopilot.header(0);
            d.vehicle = Some(Vehicle {
                autopilot,
                encoder: Codec::new(header.system_id as u8, header.component_id, None),
                socket: socket.clone(),
                gateway,
            });
            let decoded = decoded.clone();
            let agent = d.id;
            tokio::spawn(async move {
                let mut codec = Codec::new(0, 0, None);
                let mut buf = vec![0u8; 2048];
                loop {
                    let n = match socket.recv_from(&mut buf).await {
                        Ok((n, _)) => n,
                        Err(e) => {
                            // ICMP "port unreachable" while the gateway is not up yet.
                            debug!(agent, error = %e, "vehicle link");
                            tokio::time::sleep(Duration::from_millis(50)).await;
                            continue;
                        }
                    };
                    codec.push(&buf[..n]);
                    while let Some(frame) = codec.next_frame() {
                        if let Ok((_, message)) = frame
                            && decoded.send((i, message)).await.is_err()
                        {
                            return;
                        }
                    }
                    codec.discard_partial();
                }
            });
            info!(agent = d.id, %gateway, system_id, "simulated PX4 up");
        }
        Ok(())
    }

    /// The instant the first step is due: now, or on the swarm's epoch (see
    /// [`WorldConfig::epoch_unix_s`]): the world waits for an epoch to come, and after
    /// it starts at the next motion step of the swarm time, so its time is the swarm's.
    async fn wait_for_epoch(&mut self) -> tokio::time::Instant {
        let now = tokio::time::Instant::now();
        let Some(epoch) = self.config.epoch_unix_s else {
            return now;
        };
        let since_epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0)
            - epoch as f64;
        if since_epoch <= 0.0 {
            let start = now + Duration::from_secs_f64(-since_epoch);
            tokio::time::sleep_until(start).await;
            return start;
        }
        let first = (since_epoch / self.dt).ceil() as u64;
        self.step = first;
        self.steps += first;
        let start = now + Duration::from_secs_f64((first as f64 * self.dt - since_epoch).max(0.0));
        tokio::time::sleep_until(start).await;
        start
    }

    /// At a planner instant: receives setpoints until every driven drone has the one its
    /// agent planned for this instant (in lockstep also every drone's first), for at most
    /// `wait` of wall time, so that each is flown from the step it was planned for, as in
    /// the embedded simulation, however late it arrives; the steps held back are caught
    /// up afterwards.
    async fn await_setpoints(
        &mut self,
        setpoints: &Subscriber<FifoChannelHandler<ZenohSample>>,
        wait: Duration,
    ) {
        let until = tokio::time::Instant::now() + wait;
        loop {
            let waiting = if self.config.lockstep {
                self.awaits_lockstep_setpoints()
            } else {
                self.awaits_setpoints()
            };
            if !waiting {
                break;
            }
            match tokio::time::timeout_at(until, setpoints.recv_async()).await {
                Ok(Ok(sample)) => {
                    self.on_setpoint(sample.key_expr().as_str(), &sample.payload().to_bytes());
                }
                Ok(Err(_)) | Err(_) => {
                    self.setpoint_waits_expired += 1;
                    if self.config.lockstep {
                        warn!(
                            t = self.time(),
                            "lockstep: a setpoint of this instant did not come"
                        );
                    }
                    break;
                }
            }
        }
    }

    /// Publishes the clock and every pose now, and at the planner rate what every drone
    /// senses.
    async fn publish(
        &mut self,
        clock: &Publisher<'_>,
        poses: &[Publisher<'_>],
        sensed: &[Publisher<'_>],
    ) {
        let t = self.time();
        let c = Clock {
            time: t,
            scale: self.config.time_scale,
        };
        if let Err(e) = clock.put(messages::encode(&c)).await {
            warn!(error = %e, "publishing the clock");
        }
        let with_sensed = self.step.is_multiple_of(self.planner_every);
        if !with_sensed && !self.step.is_multiple_of(self.pose_every) {
            return;
        }
        let r_b = self.scenario.method.r_b;
        for (i, d) in self.drones.iter_mut().enumerate() {
            let s = d.body.state();
            // What the drone senses goes first: an agent observes when the pose of its
            // planner instant arrives, and must have that instant's obstacles by then.
            if with_sensed {
                let obstacles = self.world.sense(t, &s.position, r_b, &mut self.min_norm);
                let msg = Sensed { time: t, obstacles };
                if let Err(e) = sensed[i].put(messages::encode(&msg)).await {
                    warn!(agent = d.id, error = %e, "publishing sensed obstacles");
                }
                if i == 0 {
                    self.sensed_published += 1;
                }
            }
            if d.vehicle.is_some() {
                // Its gateway publishes its pose, from the autopilot.
                continue;
            }
            let measured = d.sensor.as_mut().and_then(|m| m.measure(t)).unwrap_or(s);
            let pose = Pose {
                time: t,
                position: measured.position,
                velocity: measured.velocity,
            };
            if let Err(e) = poses[i].put(messages::encode(&pose)).await {
                warn!(agent = d.id, error = %e, "publishing a pose");
            }
            self.poses_published += 1;
        }
    }
}

impl Vehicle {
    /// Sends what the autopilot has queued (without waiting: a full socket buffer drops
    /// the datagram, as a radio would).
    fn flush(&mut self) {
        while let Some(message) = self.autopilot.poll_transmit() {
            let bytes = self.encoder.encode(&message);
            if let Err(e) = self.socket.try_send_to(bytes, self.gateway)
                && e.kind() != std::io::ErrorKind::ConnectionRefused
            {
                debug!(gateway = %self.gateway, error = %e, "vehicle link send");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lateness_counts_steps_later_than_one_motion_step() {
        // 100 steps: 97 on time-ish, three late by more than a 10 ms step.
        let mut l: Vec<f64> = (0..97).map(|k| 0.01 * f64::from(k % 10)).collect();
        l.extend([12.0, 35.0, 10.0]);
        let s = Lateness::of(&l, 10.0);
        assert_eq!(s.steps, 100);
        assert_eq!(s.step_ms, 10.0);
        assert_eq!(s.median_ms, Some(0.04));
        assert_eq!(s.p99_ms, Some(12.0));
        assert_eq!(s.max_ms, Some(35.0));
        // Exactly one step late is not more than one step late.
        assert_eq!(s.late_steps, 2);
        assert!(!s.real_time);
        let s = Lateness::of(&l[..97], 10.0);
        assert_eq!((s.late_steps, s.max_ms), (0, Some(0.09)));
        assert!(s.real_time);
    }

    #[test]
    fn no_steps_no_lateness_and_no_claim_of_real_time() {
        let s = Lateness::of(&[], 10.0);
        assert_eq!(
            (s.steps, s.median_ms, s.p99_ms, s.max_ms),
            (0, None, None, None)
        );
        assert!(!s.real_time);
    }

    #[test]
    fn the_record_reads_back_as_written() {
        let record = Record {
            scenario: "s".into(),
            variant: 6,
            label: "06-gdofcr".into(),
            seed: 7,
            swarm_id: 3,
            motion_step: 0.01,
            time_scale: 1.0,
            end_time: 0.02,
            collisions: Collisions {
                robot_robot: 1,
                robot_obstacle: 2,
            },
            min_clearance: Clearance {
                robot_robot: Some(0.15),
                robot_obstacle: None,
            },
            setpoints: 10,
            malformed_setpoints: 1,
            refused_setpoints: BTreeMap::from([("replayed".to_string(), 3)]),
            setpoint_waits_expired: 0,
            lateness: Lateness::of(&[0.5, 12.0], 10.0),
            cpu_at_clock_start: None,
            autopilots: BTreeMap::new(),
            cpu: Some(CpuTimes {
                user_s: 0.5,
                system_s: 0.25,
            }),
            peak_rss_kib: Some(20_000),
            samples: vec![Sample {
                time: 0.02,
                agent: 1,
                position: [1.0, 2.0, 3.0],
                velocity: [0.0, -1.0, 0.5],
                commanded: true,
            }],
        };
        let json = serde_json::to_string(&record).unwrap();
        assert_eq!(serde_json::from_str::<Record>(&json).unwrap(), record);
    }

    #[test]
    fn a_closed_world_flies_a_drone_only_by_its_own_agents_fresh_sealed_setpoints() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let text =
            std::fs::read_to_string(root.join("configs/scenarios/thesis-static.toml")).unwrap();
        let scenario = Scenario::from_toml_str(&text).unwrap();
        let swarm = scenario.swarm_id;
        let key = |a: u32| ed25519_dalek::SigningKey::from_bytes(&[a as u8 + 1; 32]);
        let opener = seal::Opener::new(
            swarm,
            seal::Channel::Setpoint,
            scenario
                .agents
                .iter()
                .map(|a| (a.id, key(a.id).verifying_key())),
            seal::Freshness::default(),
            seal::RateLimit::default(),
        );
        let config = WorldConfig {
            variant: 0,
            seed: 1,
            time_scale: 1.0,
            duration: None,
            swarm_id: None,
            pose_rate: None,
            epoch_unix_s: None,
            mavlink_to: None,
            lockstep: false,
        };
        let mut world = WorldPeer::new(scenario, config)
            .unwrap()
            .with_setpoint_opener(opener);
        let key0 = world.keys().setpoint(0);
        let setpoint = |time: f64, vx: f64| {
            messages::encode(&Setpoint {
                time,
                velocity: Vec3::new(vx, 0.0, 0.0),
                target: None,
            })
        };
        let mut agent0 = seal::Sealer::new(swarm, 0, 1, key(0));
        let recorded = agent0
            .seal(seal::Channel::Setpoint, 0.0, &setpoint(0.0, 1.0))
            .unwrap();
        world.on_setpoint(&key0, &recorded);
        assert_eq!(world.drones[0].setpoint.map(|(v, _)| v.x), Some(1.0));
        // Agent 0 hovers; then the recorded setpoint comes again, 5 s later.
        for _ in 0..500 {
            world.step();
        }
        let now = world.time();
        let hover = agent0
            .seal(seal::Channel::Setpoint, now, &setpoint(now, 0.0))
            .unwrap();
        world.on_setpoint(&key0, &hover);
        world.on_setpoint(&key0, &recorded);
        // Agent 1's valid setpoint on agent 0's key, an unsealed one, and one sealed in
        // agent 0's name with agent 1's key.
        let mut agent1 = seal::Sealer::new(swarm, 1, 1, key(1));
        world.on_setpoint(
            &key0,
            &agent1
                .seal(seal::Channel::Setpoint, now, &setpoint(now, 3.0))
                .unwrap(),
        );
        world.on_setpoint(&key0, &setpoint(now, 3.0));
        let mut forger = seal::Sealer::new(swarm, 0, 2, key(1));
        world.on_setpoint(
            &key0,
            &forger
                .seal(seal::Channel::Setpoint, now, &setpoint(now, 3.0))
                .unwrap(),
        );
        assert_eq!(world.drones[0].setpoint.map(|(v, _)| v.x), Some(0.0));
        let refused = world.refused_setpoints();
        assert_eq!(
            refused,
            BTreeMap::from([
                ("bad_signature", 1),
                ("sender_mismatch", 1),
                ("stale", 1),
                ("unsealed", 1)
            ])
        );
        assert_eq!(world.setpoints, 2);
    }
}
