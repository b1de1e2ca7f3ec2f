//! The async driver of one agent: Zenoh samples in, the sans-IO [`Agent`]'s outputs out.
//!
//! The driver decides nothing about the method. It
//!
//! - hands the agent its radio messages: in [`RadioMode::Emulated`] only what the
//!   emulator delivers on its own `radio/<id>/in`, in [`RadioMode::Direct`] (hardware)
//!   every other agent's `radio/*/out`, the real radio deciding who hears what;
//! - keeps the latest own pose and sensed obstacles (`world/pose/<id>`,
//!   `world/sensed/<id>`) and the neighbours' poses (`world/pose/*`), and at the planner
//!   rate hands the agent an `Observation` and publishes the local planner's velocity
//!   towards the agent's target on `cmd/<id>/setpoint`, then its telemetry on
//!   `telemetry/<id>` (team, members, target, the events since the last one, compute time,
//!   counters);
//! - forwards reference updates on `ref/all` and `ref/<its team>`;
//! - reads the time from a [`ClockSource`]: the simulator's `world/clock` (simulated
//!   seconds, possibly scaled against wall time, interpolated between samples) or system
//!   time, and ticks the agent when the clock passes a time it asked for (`WakeAt`);
//! - holds the liveliness token `alive/<id>` while it runs.
//!
//! A payload that does not decode, or decodes to non-finite numbers, is counted by
//! channel and reason ([`DriverStats::dropped`]) and dropped; radio bytes are the agent's
//! to decode, and it counts its own drops.

use std::collections::{BTreeMap, BTreeSet};
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use geom::{ConvexPolytope3, Vec3};
use planner::{Neighbour, Planner, PlannerObstacle, PlannerParams, preferred_velocity_to};
use protocol::{Agent, AgentId, Event, Input, Output, SensedObstacle, Target, Time};
use thiserror::Error;
use tracing::{Instrument, debug, info, info_span, trace, warn};
use zenoh::Session;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

use crate::keys::Keys;
use crate::messages::{
    self, Clock, MessageError, Pose, ReferenceUpdate, Sensed, Setpoint, Telemetry,
};
use crate::scenario::AgentSetup;

/// Where the agent's radio messages come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RadioMode {
    /// The radio emulator relays: receive only on the own `radio/<id>/in`.
    Emulated,
    /// Hardware: receive every other agent's `radio/<id>/out` directly.
    Direct,
}

/// Where the shared time comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockSource {
    /// The simulator's `world/clock`; nothing happens before its first sample.
    World,
    /// System time (seconds since the Unix epoch), synchronised by the platform.
    System,
}

/// How the driver runs.
#[derive(Debug, Clone)]
pub struct DriverConfig {
    pub keys: Keys,
    pub radio: RadioMode,
    pub clock: ClockSource,
    pub planner: PlannerParams,
    /// Observations, setpoints and telemetry per second (of the shared clock).
    pub planner_rate: f64,
    /// Distance within which the planner slows down towards the target (m).
    pub slow_radius: f64,
    /// Poses older than this (s of the shared clock) are not used.
    pub pose_timeout: f64,
    /// At most this many events are kept for the next telemetry.
    pub max_events_per_telemetry: usize,
}

impl DriverConfig {
    /// The driver of the agent set up by `setup`.
    pub fn from_setup(setup: &AgentSetup, radio: RadioMode, clock: ClockSource) -> Self {
        Self {
            keys: Keys::new(setup.config.swarm_id),
            radio,
            clock,
            planner: setup.planner,
            planner_rate: setup.planner_rate,
            slow_radius: setup.slow_radius,
            pose_timeout: 1.0,
            max_events_per_telemetry: 256,
        }
    }
}

#[derive(Debug, Error)]
pub enum DriverError {
    #[error("planner: {0}")]
    Planner(String),
    #[error("planner rate {0} Hz is not positive and finite")]
    PlannerRate(f64),
    #[error("declaring {what} on {key}: {reason}")]
    Declare {
        what: &'static str,
        key: String,
        reason: String,
    },
    #[error("the subscription to {0} closed")]
    SubscriptionClosed(String),
}

/// What the driver has done so far; readable while it runs through
/// [`Driver::stats_handle`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DriverStats {
    pub ticks: u64,
    pub observations: u64,
    pub messages_in: u64,
    pub messages_out: u64,
    pub setpoints: u64,
    pub telemetry: u64,
    pub references: u64,
    /// Inputs dropped by the driver, by `<channel>/<reason>` (e.g. `pose/malformed`).
    pub dropped: BTreeMap<String, u64>,
    /// Radio messages the agent dropped, by reason.
    pub agent_dropped: BTreeMap<String, u64>,
    /// Publications that failed.
    pub publish_errors: u64,
    pub iterations: u64,
    pub team: u64,
    pub members: Vec<AgentId>,
    pub target: Option<Vec3>,
    /// The agents whose poses are known.
    pub neighbours_seen: BTreeSet<AgentId>,
}

/// Runs one [`Agent`] on a Zenoh session (module doc).
pub struct Driver {
    agent: Agent,
    planner: Planner,
    config: DriverConfig,
    shared: Arc<Mutex<DriverStats>>,
}

impl Driver {
    pub fn new(agent: Agent, config: DriverConfig) -> Result<Self, DriverError> {
        if !(config.planner_rate.is_finite() && config.planner_rate > 0.0) {
            return Err(DriverError::PlannerRate(config.planner_rate));
        }
        let planner =
            Planner::new(config.planner).map_err(|e| DriverError::Planner(e.to_string()))?;
        Ok(Self {
            agent,
            planner,
            config,
            shared: Arc::new(Mutex::new(DriverStats::default())),
        })
    }

    /// The driver's counters, updated as it runs.
    pub fn stats_handle(&self) -> Arc<Mutex<DriverStats>> {
        Arc::clone(&self.shared)
    }

    /// Runs until `shutdown` completes (or a subscription closes, which means the session
    /// closed); returns the final counters. The liveliness token is withdrawn on return.
    pub async fn run(
        self,
        session: &Session,
        shutdown: impl Future<Output = ()>,
    ) -> Result<DriverStats, DriverError> {
        let span = info_span!("agent", agent = self.agent.id());
        self.run_inner(session, shutdown).instrument(span).await
    }

    async fn run_inner(
        self,
        session: &Session,
        shutdown: impl Future<Output = ()>,
    ) -> Result<DriverStats, DriverError> {
        let id = self.agent.id();
        let keys = self.config.keys.clone();
        let radio_key = match self.config.radio {
            RadioMode::Emulated => keys.radio_in(id),
            RadioMode::Direct => keys.radio_out_all(),
        };
        let radio_sub = subscribe(session, radio_key).await?;
        let pose_sub = subscribe(session, keys.pose_all()).await?;
        let sensed_sub = subscribe(session, keys.sensed(id)).await?;
        let ref_sub = subscribe(session, keys.reference_all()).await?;
        let clock_sub = match self.config.clock {
            ClockSource::World => Some(subscribe(session, keys.clock()).await?),
            ClockSource::System => None,
        };
        let io = Io {
            radio_out: publish(session, keys.radio_out(id), true).await?,
            setpoint: publish(session, keys.setpoint(id), true).await?,
            telemetry: publish(session, keys.telemetry(id), false).await?,
        };
        let alive_key = keys.alive(id);
        let token = session
            .liveliness()
            .declare_token(alive_key.clone())
            .await
            .map_err(|e| DriverError::Declare {
                what: "liveliness token",
                key: alive_key.clone(),
                reason: e.to_string(),
            })?;
        info!(radio = ?self.config.radio, clock = ?self.config.clock, "agent running");

        let mut state = State::new(self, io);
        tokio::pin!(shutdown);
        let result = loop {
            let sleep = state.time_to_next_deadline();
            tokio::select! {
                biased;
                () = &mut shutdown => break Ok(()),
                s = recv_opt(clock_sub.as_ref()) => match s {
                    Ok(s) => state.on_clock(&s),
                    Err(()) => break Err(DriverError::SubscriptionClosed(keys.clock())),
                },
                s = radio_sub.recv_async() => match s {
                    Ok(s) => state.on_radio(&s).await,
                    Err(_) => break Err(DriverError::SubscriptionClosed(radio_sub.key_expr().to_string())),
                },
                s = pose_sub.recv_async() => match s {
                    Ok(s) => state.on_pose(&s),
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.pose_all())),
                },
                s = sensed_sub.recv_async() => match s {
                    Ok(s) => state.on_sensed(&s),
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.sensed(id))),
                },
                s = ref_sub.recv_async() => match s {
                    Ok(s) => state.on_reference(&s).await,
                    Err(_) => break Err(DriverError::SubscriptionClosed(keys.reference_all())),
                },
                () = tokio::time::sleep(sleep) => {}
            }
            state.on_time().await;
            state.publish_stats();
        };
        if let Err(e) = token.undeclare().await {
            debug!(error = %e, "withdrawing the liveliness token");
        }
        state.publish_stats();
        info!(stats = ?state.stats, "agent stopped");
        result.map(|()| state.stats)
    }
}

async fn subscribe(
    session: &Session,
    key: String,
) -> Result<Subscriber<FifoChannelHandler<Sample>>, DriverError> {
    session
        .declare_subscriber(key.clone())
        .await
        .map_err(|e| DriverError::Declare {
            what: "subscriber",
            key,
            reason: e.to_string(),
        })
}

async fn publish(
    session: &Session,
    key: String,
    express: bool,
) -> Result<Publisher<'static>, DriverError> {
    session
        .declare_publisher(key.clone())
        .express(express)
        .await
        .map_err(|e| DriverError::Declare {
            what: "publisher",
            key,
            reason: e.to_string(),
        })
}

/// The next sample of an optional subscription; never completes without one.
async fn recv_opt(sub: Option<&Subscriber<FifoChannelHandler<Sample>>>) -> Result<Sample, ()> {
    match sub {
        Some(s) => s.recv_async().await.map_err(|_| ()),
        None => std::future::pending().await,
    }
}

struct Io {
    radio_out: Publisher<'static>,
    setpoint: Publisher<'static>,
    telemetry: Publisher<'static>,
}

/// The shared time as the driver sees it.
#[derive(Debug)]
struct ClockState {
    source: ClockSource,
    /// The last `world/clock` sample, when it arrived.
    anchor: Option<(Clock, Instant)>,
    /// Time never runs backwards for the agent.
    last: Time,
}

impl ClockState {
    fn now(&mut self) -> Option<Time> {
        let t = match self.source {
            ClockSource::System => SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            ClockSource::World => {
                let (clock, at) = self.anchor?;
                clock.time + clock.scale * at.elapsed().as_secs_f64()
            }
        };
        self.last = self.last.max(t);
        Some(self.last)
    }

    /// Shared-clock seconds per wall second.
    fn scale(&self) -> f64 {
        self.anchor.map_or(1.0, |(c, _)| c.scale)
    }
}

/// Shared-clock seconds a planner step waits for the own pose of its instant.
const POSE_WAIT: f64 = 0.05;
/// Radio messages held back while a planner step waits, at most (beyond: dropped and
/// counted; a round's messages of a large team fit many times).
const MAX_HELD_RADIO: usize = 4096;
/// Clock times this close count as equal (float noise of `k * period`).
const TIME_TOL: f64 = 1e-9;

/// The first multiple of `period` at or after `t`.
fn next_multiple(t: f64, period: f64) -> f64 {
    let k = (t / period - TIME_TOL).ceil();
    k * period
}

/// A neighbour's pose as last received.
#[derive(Debug, Clone, Copy)]
struct Known {
    pose: Pose,
}

struct State {
    agent: Agent,
    planner: Planner,
    config: DriverConfig,
    io: Io,
    shared: Arc<Mutex<DriverStats>>,
    stats: DriverStats,
    clock: ClockState,
    started: bool,
    /// Requested wake-ups, as the bits of non-negative finite times (ordered like them).
    wakes: BTreeSet<u64>,
    next_plan: Option<Time>,
    own_pose: Option<Pose>,
    /// Radio messages that arrived while the planner step was waiting for its poses.
    held_radio: Vec<Vec<u8>>,
    sensed: Option<(Sensed, Vec<ConvexPolytope3>)>,
    poses: BTreeMap<AgentId, Known>,
    target: Option<Target>,
    events: Vec<Event>,
    events_lost: u64,
    /// Compute time of the current iteration so far and of the last complete one (µs).
    bucket_us: f64,
    last_compute_us: f64,
    last_iteration: u64,
}

impl State {
    fn new(driver: Driver, io: Io) -> Self {
        let clock = ClockState {
            source: driver.config.clock,
            anchor: None,
            last: f64::NEG_INFINITY,
        };
        Self {
            agent: driver.agent,
            planner: driver.planner,
            config: driver.config,
            io,
            shared: driver.shared,
            stats: DriverStats::default(),
            clock,
            started: false,
            wakes: BTreeSet::new(),
            next_plan: None,
            own_pose: None,
            held_radio: Vec::new(),
            sensed: None,
            poses: BTreeMap::new(),
            target: None,
            events: Vec::new(),
            events_lost: 0,
            bucket_us: 0.0,
            last_compute_us: 0.0,
            last_iteration: 0,
        }
    }

    fn drop_input(&mut self, channel: &str, reason: &str) {
        debug!(channel, reason, "dropped input");
        *self
            .stats
            .dropped
            .entry(format!("{channel}/{reason}"))
            .or_default() += 1;
    }

    fn drop_message(&mut self, channel: &str, e: &MessageError) {
        let reason = match e {
            MessageError::Oversized(_) => "oversized",
            MessageError::Empty => "empty",
            MessageError::WrongVersion(_) => "wrong_version",
            MessageError::Malformed(_) => "malformed",
            MessageError::NonFinite(_) => "non_finite",
        };
        self.drop_input(channel, reason);
    }

    /// Wall time until the earliest of the next wake-up and the next planner step, at
    /// most 100 ms (then the loop looks again: clock samples may have changed the scale).
    fn time_to_next_deadline(&mut self) -> Duration {
        const IDLE: Duration = Duration::from_millis(100);
        let Some(now) = self.clock.now() else {
            return IDLE;
        };
        // A planner step past due is waiting for its pose (see `on_time`): until then
        // it holds the wake-ups at or after it.
        let waiting = self.next_plan.filter(|&at| at <= now);
        let plan = self.next_plan.map(|at| match waiting {
            Some(_) => at + POSE_WAIT,
            None => at,
        });
        let wake = self
            .wakes
            .first()
            .map(|&b| f64::from_bits(b))
            .filter(|&w| waiting.is_none_or(|at| w < at - TIME_TOL));
        let deadline = match (wake, plan) {
            (Some(a), Some(b)) => a.min(b),
            (a, b) => match a.or(b) {
                Some(d) => d,
                None => return IDLE,
            },
        };
        let wall = (deadline - now).max(0.0) / self.clock.scale();
        Duration::from_secs_f64(wall.min(IDLE.as_secs_f64()))
    }

    fn on_clock(&mut self, sample: &Sample) {
        let bytes = sample.payload().to_bytes();
        match messages::decode::<Clock>(&bytes).and_then(|c| c.check().map(|()| c)) {
            Ok(clock) => {
                if clock.time + 1.0 < self.clock.last {
                    warn!(
                        time = clock.time,
                        last = self.clock.last,
                        "world clock went back; holding time until it catches up"
                    );
                }
                self.clock.anchor = Some((clock, Instant::now()));
            }
            Err(e) => self.drop_message("clock", &e),
        }
    }

    async fn on_radio(&mut self, sample: &Sample) {
        let id = self.agent.id();
        if self.config.radio == RadioMode::Direct {
            match self.config.keys.agent_of(sample.key_expr().as_str()) {
                Some(from) if from == id => return, // our own broadcast
                Some(_) => {}
                None => {
                    self.drop_input("radio", "bad_key");
                    return;
                }
            }
        }
        let Some(now) = self.clock.now() else {
            self.drop_input("radio", "no_clock");
            return;
        };
        let bytes = sample.payload().to_bytes();
        self.stats.messages_in += 1;
        // A planner step past due waits for its poses (see `on_time`): a neighbour's
        // message must not start the agent's epoch on the observation before it.
        if self.next_plan.is_some_and(|at| at <= now) {
            if self.held_radio.len() < MAX_HELD_RADIO {
                self.held_radio.push(bytes.into_owned());
            } else {
                self.drop_input("radio", "held_overflow");
            }
            return;
        }
        self.handle(now, Input::Message { now, bytes: &bytes })
            .await;
    }

    /// The radio messages held back by a waiting planner step, in arrival order.
    async fn release_radio(&mut self, now: Time) {
        let held = std::mem::take(&mut self.held_radio);
        for bytes in &held {
            self.handle(now, Input::Message { now, bytes }).await;
        }
        self.held_radio = held;
        self.held_radio.clear();
    }

    fn on_pose(&mut self, sample: &Sample) {
        let Some(from) = self.config.keys.agent_of(sample.key_expr().as_str()) else {
            self.drop_input("pose", "bad_key");
            return;
        };
        let bytes = sample.payload().to_bytes();
        let pose = match messages::decode::<Pose>(&bytes).and_then(|p| p.check().map(|()| p)) {
            Ok(p) => p,
            Err(e) => return self.drop_message("pose", &e),
        };
        if from == self.agent.id() {
            self.own_pose = Some(pose);
        } else {
            self.stats.neighbours_seen.insert(from);
            self.poses.insert(from, Known { pose });
        }
    }

    fn on_sensed(&mut self, sample: &Sample) {
        let bytes = sample.payload().to_bytes();
        let sensed = match messages::decode::<Sensed>(&bytes).and_then(|s| s.check().map(|()| s)) {
            Ok(s) => s,
            Err(e) => return self.drop_message("sensed", &e),
        };
        let mut shapes = Vec::with_capacity(sensed.obstacles.len());
        for o in &sensed.obstacles {
            match ConvexPolytope3::from_vertices(&o.vertices) {
                Ok(shape) => shapes.push(shape),
                Err(_) => return self.drop_input("sensed", "degenerate_obstacle"),
            }
        }
        self.sensed = Some((sensed, shapes));
    }

    async fn on_reference(&mut self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let team = self.agent.team().0.0;
        let Some(which) = key.rsplit('/').next() else {
            return;
        };
        if which != "all" && which.parse::<u64>().ok() != Some(team) {
            return; // another team's reference
        }
        let bytes = sample.payload().to_bytes();
        let update = match messages::decode::<ReferenceUpdate>(&bytes) {
            Ok(u) => u,
            Err(e) => return self.drop_message("ref", &e),
        };
        let Some(now) = self.clock.now() else {
            self.drop_input("ref", "no_clock");
            return;
        };
        if !update
            .reference
            .position_at(now)
            .iter()
            .all(|x| x.is_finite())
        {
            return self.drop_input("ref", "non_finite");
        }
        info!(?update.reference, "new reference");
        self.stats.references += 1;
        self.handle(now, Input::Reference(&update.reference)).await;
    }

    /// Runs the planner step when it is due, then ticks the agent for passed wake-ups.
    ///
    /// Planner steps fall on multiples of the planner period of the shared clock, so
    /// that every agent observes at the same instants, the epoch starts among them, as
    /// in the embedded simulator. On the world's clock a step waits for the poses of its
    /// instant, its own and its neighbours' (at most [`POSE_WAIT`] of the clock), so
    /// that the planner sees the world the embedded simulator's would, and wake-ups at or after it
    /// wait for the step: an iteration starts from the observation of its own instant,
    /// not from one a planner period old.
    async fn on_time(&mut self) {
        let Some(now) = self.clock.now() else {
            return;
        };
        let period = 1.0 / self.config.planner_rate;
        if !self.started {
            // The first planner step is the instant just passed (if its poses are still
            // to come) or the next one; the agent starts with its observation, as in the
            // embedded simulator, not with an epoch begun blind.
            self.started = true;
            self.next_plan = Some(next_multiple(now - POSE_WAIT, period));
            debug!(now, "clock known: starting");
        }
        let mut hold = f64::INFINITY;
        if let Some(at) = self.next_plan
            && at <= now
        {
            // The world of this instant: the own pose and every neighbour's still heard
            // of (the world sends them all at once; a pose a timeout old is gone).
            let timeout = self.config.pose_timeout;
            let pose_in = self.own_pose.is_some_and(|p| p.time >= at - TIME_TOL)
                && self
                    .poses
                    .values()
                    .filter(|k| at - k.pose.time <= timeout)
                    .all(|k| k.pose.time >= at - TIME_TOL);
            let waited = self.config.clock == ClockSource::System || now >= at + POSE_WAIT;
            if pose_in || waited {
                let next = at + period;
                self.next_plan = Some(if next <= now {
                    next_multiple(now, period)
                } else {
                    next
                });
                self.plan_step(now).await;
                self.release_radio(now).await;
            } else {
                hold = at;
            }
        }
        let mut due = false;
        while let Some(&b) = self.wakes.first() {
            let at = f64::from_bits(b);
            if at > now || at >= hold - TIME_TOL {
                break;
            }
            self.wakes.pop_first();
            due = true;
        }
        if due {
            self.stats.ticks += 1;
            self.handle(now, Input::Tick { now }).await;
        }
    }

    /// Observation, local planner, setpoint and telemetry (design: the planner rate is
    /// the observation rate, as in the embedded simulator).
    async fn plan_step(&mut self, now: Time) {
        let Some(me) = self.own_pose else {
            trace!("no pose yet");
            return;
        };
        let sensed: Vec<SensedObstacle> = self
            .sensed
            .as_ref()
            .map(|(s, _)| s.obstacles.clone())
            .unwrap_or_default();
        self.stats.observations += 1;
        self.handle(
            now,
            Input::Observation {
                now,
                position: me.position,
                velocity: me.velocity,
                sensed: &sensed,
            },
        )
        .await;

        let params = *self.planner.params();
        let preferred = self.target.as_ref().map_or(Vec3::zeros(), |t| {
            preferred_velocity_to(
                me.position,
                t.position,
                params.max_speed,
                self.config.slow_radius,
            )
        });
        let neighbours: Vec<Neighbour> = self
            .poses
            .values()
            .filter(|k| now - k.pose.time <= self.config.pose_timeout)
            .map(|k| Neighbour {
                // Poses come at the planner rate, and a neighbour's pose of this instant
                // may still be on its way: where it is now, by its last velocity.
                position: k.pose.position_at(now),
                velocity: k.pose.velocity,
                radius: params.radius,
            })
            .filter(|n| (n.position - me.position).norm() <= params.neighbour_distance)
            .collect();
        let obstacles: Vec<PlannerObstacle<'_>> = self
            .sensed
            .as_ref()
            .map(|(s, shapes)| {
                s.obstacles
                    .iter()
                    .zip(shapes)
                    .map(|(o, shape)| PlannerObstacle {
                        shape,
                        velocity: o.velocity,
                    })
                    .collect()
            })
            .unwrap_or_default();
        let velocity =
            self.planner
                .plan(me.position, me.velocity, preferred, &neighbours, &obstacles);
        let setpoint = Setpoint {
            time: now,
            velocity,
            target: self.target.as_ref().map(|t| t.position),
        };
        match self.io.setpoint.put(messages::encode(&setpoint)).await {
            Ok(()) => self.stats.setpoints += 1,
            Err(e) => {
                self.stats.publish_errors += 1;
                warn!(error = %e, "publishing the setpoint");
            }
        }
        self.publish_telemetry(now).await;
    }

    async fn publish_telemetry(&mut self, now: Time) {
        let (team, members) = self.agent.team();
        let agent_stats = self.agent.stats();
        let mut dropped = self.stats.dropped.clone();
        for (reason, n) in &agent_stats.dropped {
            *dropped.entry(format!("radio/{reason}")).or_default() += n;
        }
        if self.events_lost > 0 {
            dropped.insert("telemetry/events_lost".into(), self.events_lost);
        }
        let telemetry = Telemetry {
            time: now,
            agent: self.agent.id(),
            team: team.0,
            members: members.to_vec(),
            target: self.target.as_ref().map(|t| t.position),
            in_region: self.target.as_ref().is_some_and(|t| t.in_region),
            events: std::mem::take(&mut self.events),
            compute_us: self.last_compute_us,
            decision_delay: agent_stats.last_decision_delay,
            messages_sent: agent_stats.messages_sent,
            bytes_sent: agent_stats.bytes_sent,
            iterations: agent_stats.iterations,
            messages_received: agent_stats.messages_received,
            dropped,
        };
        match self.io.telemetry.put(messages::encode(&telemetry)).await {
            Ok(()) => self.stats.telemetry += 1,
            Err(e) => {
                self.stats.publish_errors += 1;
                warn!(error = %e, "publishing telemetry");
            }
        }
    }

    /// Hands `input` to the agent, timing it, and carries out its outputs.
    async fn handle(&mut self, now: Time, input: Input<'_>) {
        let start = Instant::now();
        self.agent.handle(input);
        let elapsed_us = start.elapsed().as_secs_f64() * 1e6;
        let iterations = self.agent.stats().iterations;
        if iterations > self.last_iteration {
            if self.last_iteration > 0 {
                self.last_compute_us = self.bucket_us;
            }
            self.bucket_us = elapsed_us;
            self.last_iteration = iterations;
        } else {
            self.bucket_us += elapsed_us;
        }
        while let Some(out) = self.agent.poll_output() {
            match out {
                Output::Send { bytes } => match self.io.radio_out.put(bytes).await {
                    Ok(()) => self.stats.messages_out += 1,
                    Err(e) => {
                        self.stats.publish_errors += 1;
                        warn!(error = %e, "publishing a radio message");
                    }
                },
                Output::Target(t) => {
                    trace!(target = ?t.position, team = t.team.0, "target");
                    self.target = Some(t);
                }
                Output::WakeAt(at) => {
                    if at.is_finite() {
                        self.wakes.insert(at.max(now).max(0.0).to_bits());
                    }
                }
                Output::Event(event) => {
                    match &event {
                        Event::Dropped { .. } | Event::Avoidance { .. } => {
                            trace!(?event, "event")
                        }
                        _ => info!(?event, "event"),
                    }
                    if self.events.len() < self.config.max_events_per_telemetry {
                        self.events.push(event);
                    } else {
                        self.events_lost += 1;
                    }
                }
            }
        }
    }

    fn publish_stats(&mut self) {
        let (team, members) = self.agent.team();
        let agent_stats = self.agent.stats();
        self.stats.iterations = agent_stats.iterations;
        self.stats.agent_dropped = agent_stats.dropped.clone();
        self.stats.team = team.0;
        self.stats.members = members.to_vec();
        self.stats.target = self.target.as_ref().map(|t| t.position);
        // A poisoned lock only means a reader panicked; the counters are still valid.
        let mut shared = self.shared.lock().unwrap_or_else(|e| e.into_inner());
        shared.clone_from(&self.stats);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planner_steps_fall_on_multiples_of_the_period() {
        assert_eq!(next_multiple(0.0, 0.2), 0.0);
        assert!((next_multiple(0.01, 0.2) - 0.2).abs() < 1e-12);
        assert!((next_multiple(3.19, 0.2) - 3.2).abs() < 1e-12);
        // k * period with float noise just above the multiple is that multiple.
        let t = 7.0 * 0.2 + 1e-12;
        assert!((next_multiple(t, 0.2) - 1.4).abs() < 1e-9);
    }
}
