//! The onboard state machine (crate doc).
//!
//! **Planner instants.** Planner steps fall on multiples of the planner period of the
//! shared clock, so that every drone observes at the same instants and the epochs start
//! among them, in the simulation and in flight alike. The first step is the first instant
//! at or after the first input (less the pose wait: an instant whose poses are still on
//! their way counts).
//!
//! **A step waits for the poses of its instant.** A due step runs once the own pose and
//! every neighbour's pose still heard of (within `pose_timeout`) are of its instant, or
//! when `pose_wait` of the clock has passed (then on the latest poses): the agent's
//! iteration starts from the observation of its own instant, and the planner sees the
//! world as it is then. With `pose_wait = 0` (system clock, motion capture) a step runs
//! on the first pose or tick at or after its instant, on whatever poses there are (a
//! shell that hands all poses of an instant at once, as the embedded simulation does,
//! needs no wait).
//!
//! **Radio and wake-ups wait for a pending step.** While a due step waits, radio messages
//! are held (bounded, [`MAX_HELD_RADIO`]) and the agent's wake-ups at or after the step
//! are not ticked: a neighbour's message must not start the epoch on the previous
//! observation. Both are released right after the step.
//!
//! **Wake-ups.** Every time the agent asks to be ticked at is queued as
//! [`Output::WakeAt`], in the order the agent asked (an event-driven shell orders equal
//! times by it); a tick hands the agent one [`protocol::Input::Tick`] for its earliest
//! passed request (a real-time shell ticks until nothing is due). [`Onboard::poll_timeout`] is the earliest time the core
//! wants a tick for anything (wake-ups, the next instant, the end of a pose wait): what
//! a real-time shell sleeps until.
//!
//! **Compute time.** The work of the agent's `handle` calls is summed per iteration; when
//! an iteration begins, the finished one is reported as [`Output::Iteration`].

use std::collections::{BTreeMap, VecDeque};

use geom::{ConvexPolytope3, SensedObstacle, Vec3};
use planner::{Neighbour, Planner, PlannerError, PlannerObstacle, PlannerParams};
use protocol::{Agent, AgentId, Event, Reference, Target, TeamId, Time};
use thiserror::Error;
use tracing::{debug, trace, warn};

use crate::records::{Pose, Setpoint, Telemetry};
use crate::stopwatch::{Stopwatch, WallStopwatch};
use crate::tracking::TrackingMonitor;

/// Radio messages held back while a planner step waits, at most (beyond: dropped and
/// counted; a round's messages of a large team fit many times).
pub const MAX_HELD_RADIO: usize = 4096;

/// Clock times this close count as equal (float noise of `k * period`).
const TIME_TOL: f64 = 1e-9;

/// The first multiple of `period` at or after `t`.
pub fn next_multiple(t: f64, period: f64) -> f64 {
    let k = (t / period - TIME_TOL).ceil();
    k * period
}

/// How the core schedules the agent and the planner.
#[derive(Debug, Clone, PartialEq)]
pub struct OnboardConfig {
    pub planner: PlannerParams,
    /// Planner steps (observations, setpoints, telemetry) per second of the shared clock.
    pub planner_rate: f64,
    /// Distance within which the planner slows down towards the target (m).
    pub slow_radius: f64,
    /// Poses older than this (s of the shared clock) are not used.
    pub pose_timeout: f64,
    /// How long a due planner step waits for the poses of its instant (s of the shared
    /// clock); 0: it does not wait.
    pub pose_wait: f64,
    /// Drop radio messages whose sender's last pose is farther than this (m): the
    /// method's `r_C` where the radio itself hears farther (one Wi-Fi segment).
    pub range_filter: Option<f64>,
    /// Queue a [`Telemetry`] after every planner step.
    pub telemetry: bool,
    /// At most this many events are kept for the next telemetry.
    pub max_events_per_telemetry: usize,
}

impl OnboardConfig {
    /// The defaults around the planner's settings: poses time out after 1 s, a step waits
    /// 50 ms for its poses, no range filter, telemetry on.
    pub fn new(planner: PlannerParams, planner_rate: f64, slow_radius: f64) -> Self {
        Self {
            planner,
            planner_rate,
            slow_radius,
            pose_timeout: 1.0,
            pose_wait: 0.05,
            range_filter: None,
            telemetry: true,
            max_events_per_telemetry: 256,
        }
    }
}

#[derive(Debug, Error)]
pub enum OnboardError {
    #[error("planner")]
    Planner(#[source] PlannerError),
    #[error("planner rate {0} Hz is not positive and finite")]
    PlannerRate(f64),
    #[error("{what} {value} is not a finite non-negative number")]
    Setting { what: &'static str, value: f64 },
}

/// What the core is handed; every input carries the shared clock's time.
#[derive(Debug, Clone, Copy)]
pub enum Input<'a> {
    /// Poses of drones, its own or neighbours': one as a sample arrives, or all of an
    /// instant at once.
    Poses {
        now: Time,
        poses: &'a [(AgentId, Pose)],
    },
    /// The obstacles within `r_B` now, with their shapes (the same order); kept for the
    /// next planner step.
    Sensed {
        now: Time,
        obstacles: &'a [SensedObstacle],
        shapes: &'a [ConvexPolytope3],
    },
    /// A radio message, and its sender where the radio says who it is (direct mode).
    Radio {
        now: Time,
        from: Option<AgentId>,
        bytes: &'a [u8],
    },
    /// A new reference for the drone's team.
    Reference { now: Time, reference: &'a Reference },
    /// The time has come (see [`Onboard::poll_timeout`] and [`Output::WakeAt`]).
    Tick { now: Time },
}

/// What the core wants done, in the order it wants it.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Broadcast these bytes on the radio.
    Broadcast(Vec<u8>),
    /// Fly this velocity (the local planner's, at the planner rate).
    Setpoint(Setpoint),
    /// Publish this report (after every planner step, if configured).
    Telemetry(Telemetry),
    /// Something the agent reports (also kept for the next telemetry).
    Event(Event),
    /// The agent wants a tick at this time.
    WakeAt(Time),
    /// An iteration began: the compute time of the one before it (µs; none before the
    /// agent's first), and the agent's latest decision delay (s of the shared clock).
    Iteration {
        finished_compute_us: Option<f64>,
        decision_delay: Option<f64>,
    },
}

/// The core's own counters.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OnboardStats {
    pub planner_steps: u64,
    /// Planner steps at which the own pose was older than `pose_timeout`: the drone
    /// was sent a hover instead of a plan.
    pub stale_own_pose: u64,
    pub ticks: u64,
    pub radio_in: u64,
    /// Inputs the core dropped, by `<channel>/<reason>`.
    pub dropped: BTreeMap<String, u64>,
}

/// One drone's onboard software (module doc).
pub struct Onboard<S: Stopwatch = WallStopwatch> {
    agent: Agent,
    planner: Planner,
    config: OnboardConfig,
    stopwatch: S,
    period: f64,
    started: bool,
    next_plan: Option<Time>,
    /// The due step at `next_plan` waits for its poses (as of the last input).
    step_waiting: bool,
    /// The step at this instant ran with radio held for it, to be handed over at the
    /// next tick.
    release_due: Option<Time>,
    /// Requested wake-ups: how often each time was asked for, by the bits of the
    /// non-negative finite times (ordered like them).
    wakes: BTreeMap<u64, u32>,
    own_pose: Option<Pose>,
    /// The last planner step found the own pose stale (warned once per such spell).
    own_pose_stale: bool,
    poses: BTreeMap<AgentId, Pose>,
    sensed: Vec<SensedObstacle>,
    shapes: Vec<ConvexPolytope3>,
    /// Radio messages that arrived while the planner step was waiting for its poses.
    held_radio: Vec<Vec<u8>>,
    target: Option<Target>,
    events: Vec<Event>,
    events_lost: u64,
    /// Compute time of the running iteration so far and of the last finished one (µs).
    bucket_us: f64,
    last_compute_us: f64,
    last_iteration: u64,
    outputs: VecDeque<Output>,
    stats: OnboardStats,
    neighbours: Vec<Neighbour>,
    tracking: TrackingMonitor,
}

impl Onboard<WallStopwatch> {
    /// The core around `agent`, timed by the wall clock.
    pub fn new(agent: Agent, config: OnboardConfig) -> Result<Self, OnboardError> {
        Self::with_stopwatch(agent, config, WallStopwatch::default())
    }
}

impl<S: Stopwatch> Onboard<S> {
    pub fn with_stopwatch(
        agent: Agent,
        config: OnboardConfig,
        stopwatch: S,
    ) -> Result<Self, OnboardError> {
        if !(config.planner_rate.is_finite() && config.planner_rate > 0.0) {
            return Err(OnboardError::PlannerRate(config.planner_rate));
        }
        for (what, value) in [
            ("pose timeout", config.pose_timeout),
            ("pose wait", config.pose_wait),
            ("slow radius", config.slow_radius),
            ("range filter", config.range_filter.unwrap_or(0.0)),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(OnboardError::Setting { what, value });
            }
        }
        let planner = Planner::new(config.planner).map_err(OnboardError::Planner)?;
        let planner_rate = config.planner_rate;
        Ok(Self {
            agent,
            planner,
            period: 1.0 / config.planner_rate,
            config,
            stopwatch,
            started: false,
            next_plan: None,
            step_waiting: false,
            release_due: None,
            wakes: BTreeMap::new(),
            own_pose: None,
            own_pose_stale: false,
            poses: BTreeMap::new(),
            sensed: Vec::new(),
            shapes: Vec::new(),
            held_radio: Vec::new(),
            target: None,
            events: Vec::new(),
            events_lost: 0,
            bucket_us: 0.0,
            last_compute_us: 0.0,
            last_iteration: 0,
            outputs: VecDeque::new(),
            stats: OnboardStats::default(),
            neighbours: Vec::new(),
            tracking: TrackingMonitor::new(1.0 / planner_rate),
        })
    }

    pub fn id(&self) -> AgentId {
        self.agent.id()
    }

    /// The agent inside, for its views and counters.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    pub fn team(&self) -> (TeamId, &[AgentId]) {
        self.agent.team()
    }

    /// The agent's latest target.
    pub fn target(&self) -> Option<&Target> {
        self.target.as_ref()
    }

    pub fn config(&self) -> &OnboardConfig {
        &self.config
    }

    pub fn stats(&self) -> &OnboardStats {
        &self.stats
    }

    /// The margin the planner keeps for the drone's measured tracking error (m;
    /// [`crate::tracking`]).
    pub fn tracking_margin(&self) -> f64 {
        self.planner.margin()
    }

    /// The compute time of the running iteration so far (µs), if one has begun: the
    /// cost a shell counts when it stops the core (end of a run, a crash).
    pub fn running_iteration_us(&self) -> Option<f64> {
        (self.last_iteration > 0).then_some(self.bucket_us)
    }

    /// The next output, in order.
    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// The earliest time the core wants a [`Input::Tick`] (a real-time shell sleeps
    /// until then, or until its next input): the agent's next wake-up not held by a
    /// waiting step, the next planner instant, the end of the current pose wait, or the
    /// instant whose held radio is still to be handed over.
    pub fn poll_timeout(&self) -> Option<Time> {
        let waiting = self.waiting_step();
        let plan = self.next_plan.map(|at| match waiting {
            Some(_) => at + self.config.pose_wait,
            None => at,
        });
        let wake = self
            .wakes
            .first_key_value()
            .map(|(&b, _)| f64::from_bits(b))
            .filter(|&w| waiting.is_none_or(|at| w < at - TIME_TOL));
        [wake, plan, self.release_due]
            .into_iter()
            .flatten()
            .reduce(f64::min)
    }

    /// The planner instant that is due and waiting for its poses, if any (as of the
    /// last pose or tick: the step runs as soon as it may).
    fn waiting_step(&self) -> Option<Time> {
        self.next_plan.filter(|_| self.step_waiting)
    }

    /// Hands the core one input. Only poses and ticks move the schedule: a planner step
    /// runs on the poses that complete its instant (or on a tick after its pose wait),
    /// and the agent's wake-ups are ticked on ticks alone, one requested time per tick
    /// (a time asked for twice is ticked twice), so that an event-driven shell orders
    /// them among its other events exactly.
    pub fn handle(&mut self, input: Input<'_>) {
        match input {
            Input::Poses { now, poses } => {
                for (agent, pose) in poses {
                    if *agent == self.agent.id() {
                        self.own_pose = Some(*pose);
                    } else {
                        self.poses.insert(*agent, *pose);
                    }
                }
                self.schedule(now, true);
            }
            Input::Sensed {
                now: _,
                obstacles,
                shapes,
            } => {
                if obstacles.len() == shapes.len() {
                    self.sensed.clone_from_slice_or_extend(obstacles);
                    self.shapes.clone_from_slice_or_extend(shapes);
                } else {
                    self.drop_input("sensed/shapes_mismatch");
                }
            }
            Input::Radio { now, from, bytes } => {
                self.release_radio(now);
                self.on_radio(now, from, bytes);
            }
            Input::Reference { now, reference } => {
                self.run_agent(now, protocol::Input::Reference(reference));
            }
            Input::Tick { now } => {
                self.schedule(now, false);
                self.release_radio(now);
                self.tick_wake(now);
            }
        }
    }

    fn drop_input(&mut self, what: &str) {
        debug!(what, "dropped input");
        *self.stats.dropped.entry(what.to_string()).or_default() += 1;
    }

    fn on_radio(&mut self, now: Time, from: Option<AgentId>, bytes: &[u8]) {
        if let (Some(range), Some(from), Some(me)) = (self.config.range_filter, from, self.own_pose)
            && let Some(them) = self.poses.get(&from)
            && now - them.time <= self.config.pose_timeout
            && (them.position_at(now) - me.position_at(now)).norm() > range
        {
            return self.drop_input("radio/out_of_range");
        }
        self.stats.radio_in += 1;
        // A due step waits for its poses: a neighbour's message must not start the
        // agent's epoch on the observation before it (nor overtake one held for it).
        if self.next_plan.is_some_and(|at| at <= now) || !self.held_radio.is_empty() {
            if self.held_radio.len() < MAX_HELD_RADIO {
                self.held_radio.push(bytes.to_vec());
            } else {
                self.drop_input("radio/held_overflow");
            }
            return;
        }
        self.run_agent(now, protocol::Input::Message { now, bytes });
    }

    /// Starts the schedule on the first pose or tick, and runs the planner step when it
    /// is due and may run (module doc). Poses of an instant complete it within float
    /// noise of its time (a shell counts its instants its own way, `k dt`); a tick is at
    /// or past the instant or it is not.
    fn schedule(&mut self, now: Time, by_poses: bool) {
        if !self.started {
            self.started = true;
            self.next_plan = Some(next_multiple(now - self.config.pose_wait, self.period));
            debug!(now, "clock known: starting");
        }
        self.step_waiting = false;
        let slack = if by_poses { TIME_TOL } else { 0.0 };
        if let Some(at) = self.next_plan
            && at <= now + slack
        {
            let timeout = self.config.pose_timeout;
            let poses_in = self.own_pose.is_some_and(|p| p.time >= at - TIME_TOL)
                && self
                    .poses
                    .values()
                    .filter(|p| at - p.time <= timeout)
                    .all(|p| p.time >= at - TIME_TOL);
            let waited = now >= at + self.config.pose_wait;
            if poses_in || waited {
                // Instants are whole multiples of the period, never sums of it.
                let next = ((at / self.period).round() + 1.0) * self.period;
                self.next_plan = Some(if next <= now + TIME_TOL {
                    next_multiple(now + 2.0 * TIME_TOL, self.period)
                } else {
                    next
                });
                // The radio held for the step is handed over at the next tick, after
                // the shell has sent the setpoint (it may start the agent's next round).
                self.plan_step(now);
                if !self.held_radio.is_empty() {
                    self.release_due = Some(at);
                }
            } else {
                self.step_waiting = true;
            }
        }
    }

    /// Ticks the agent for its earliest passed wake-up, unless a waiting step holds it.
    fn tick_wake(&mut self, now: Time) {
        let hold = self.waiting_step().unwrap_or(f64::INFINITY);
        let Some(mut first) = self.wakes.first_entry() else {
            return;
        };
        let at = f64::from_bits(*first.key());
        if at > now || at >= hold - TIME_TOL {
            return;
        }
        *first.get_mut() -= 1;
        if *first.get() == 0 {
            first.remove();
        }
        self.stats.ticks += 1;
        self.run_agent(now, protocol::Input::Tick { now });
    }

    /// The radio messages held back by a planner step, in arrival order, once no step
    /// is due.
    fn release_radio(&mut self, now: Time) {
        if self.held_radio.is_empty() || self.next_plan.is_some_and(|at| at <= now) {
            return;
        }
        self.release_due = None;
        let held = std::mem::take(&mut self.held_radio);
        for bytes in &held {
            self.run_agent(now, protocol::Input::Message { now, bytes });
        }
        self.held_radio = held;
        self.held_radio.clear();
    }

    /// Observation, local planner, setpoint and telemetry (the planner rate is the
    /// observation rate).
    fn plan_step(&mut self, now: Time) {
        let Some(me) = self.own_pose else {
            trace!("no pose yet");
            return;
        };
        self.stats.planner_steps += 1;
        let params = *self.planner.params();
        if now - me.time > self.config.pose_timeout {
            // Where the drone is is no longer known: nothing to plan from. It brakes to
            // a hover (as its vehicle would once the setpoints stop) rather than fly
            // on, towards neighbours it can no longer place against itself.
            if !self.own_pose_stale {
                warn!(
                    agent = self.agent.id(),
                    age = now - me.time,
                    "own pose stale: hover"
                );
            }
            self.own_pose_stale = true;
            self.stats.stale_own_pose += 1;
            self.tracking.planned(now, me.position, Vec3::zeros());
            self.outputs.push_back(Output::Setpoint(Setpoint {
                time: now,
                velocity: Vec3::zeros(),
                target: self.target.as_ref().map(|t| t.position),
            }));
            return;
        }
        // Late poses (a congested link, poses sent at a lower rate than the planner's)
        // are carried to now by their velocity, and what that can miss is kept as
        // distance: a neighbour counts as large as the two poses' uncertainties allow.
        self.own_pose_stale = false;
        let here = me.position_at(now);
        let own_uncertainty = me.uncertainty_at(now, params.max_speed, params.max_acceleration);
        let sensed = std::mem::take(&mut self.sensed);
        self.run_agent(
            now,
            protocol::Input::Observation {
                now,
                position: here,
                velocity: me.velocity,
                sensed: &sensed,
            },
        );

        // Room for the drone's measured deviation from its setpoints (crate::tracking).
        self.tracking.observe(now, here);
        self.planner.set_margin(self.tracking.margin());
        let radius = self.planner.radius();
        let preferred = self.target.as_ref().map_or(Vec3::zeros(), |t| {
            planner::preferred_velocity_to(
                here,
                t.position,
                params.max_speed,
                self.config.slow_radius,
            )
        });
        self.neighbours.clear();
        for pose in self.poses.values() {
            if now - pose.time > self.config.pose_timeout {
                continue;
            }
            // A neighbour's pose of this instant may still be on its way: where it is
            // now, by its last velocity.
            let position = pose.position_at(now);
            if (position - here).norm() <= params.neighbour_distance {
                let uncertainty =
                    pose.uncertainty_at(now, params.max_speed, params.max_acceleration);
                self.neighbours.push(Neighbour {
                    position,
                    velocity: pose.velocity,
                    // Its margin is not known: like this drone's own (the same vehicle).
                    radius: radius + uncertainty + own_uncertainty,
                });
            }
        }
        let obstacles: Vec<PlannerObstacle<'_>> = sensed
            .iter()
            .zip(&self.shapes)
            .map(|(o, shape)| PlannerObstacle {
                shape,
                velocity: o.velocity,
            })
            .collect();
        let velocity =
            self.planner
                .plan(here, me.velocity, preferred, &self.neighbours, &obstacles);
        drop(obstacles);
        self.tracking.planned(now, here, velocity);
        self.sensed = sensed;
        self.outputs.push_back(Output::Setpoint(Setpoint {
            time: now,
            velocity,
            target: self.target.as_ref().map(|t| t.position),
        }));
        if self.config.telemetry {
            let telemetry = self.telemetry(now);
            self.outputs.push_back(Output::Telemetry(telemetry));
        }
    }

    fn telemetry(&mut self, now: Time) -> Telemetry {
        let (team, members) = self.agent.team();
        let agent_stats = self.agent.stats();
        let mut dropped = self.stats.dropped.clone();
        for (reason, n) in &agent_stats.dropped {
            *dropped.entry(format!("radio/{reason}")).or_default() += n;
        }
        if self.events_lost > 0 {
            dropped.insert("telemetry/events_lost".into(), self.events_lost);
        }
        Telemetry {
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
        }
    }

    /// Hands `input` to the agent, timing it, and queues its outputs.
    fn run_agent(&mut self, now: Time, input: protocol::Input<'_>) {
        let start = self.stopwatch.now_us();
        self.agent.handle(input);
        let elapsed_us = self.stopwatch.now_us() - start;
        let iterations = self.agent.stats().iterations;
        if iterations > self.last_iteration {
            let finished = (self.last_iteration > 0).then_some(self.bucket_us);
            if let Some(us) = finished {
                self.last_compute_us = us;
            }
            self.outputs.push_back(Output::Iteration {
                finished_compute_us: finished,
                decision_delay: self.agent.stats().last_decision_delay,
            });
            self.bucket_us = elapsed_us;
            self.last_iteration = iterations;
        } else {
            self.bucket_us += elapsed_us;
        }
        while let Some(out) = self.agent.poll_output() {
            match out {
                protocol::Output::Send { bytes } => {
                    self.outputs.push_back(Output::Broadcast(bytes))
                }
                protocol::Output::Target(t) => {
                    trace!(target = ?t.position, team = t.team.0, "target");
                    self.target = Some(t);
                }
                protocol::Output::WakeAt(at) => {
                    if at.is_finite() {
                        let at = at.max(now).max(0.0);
                        *self.wakes.entry(at.to_bits()).or_default() += 1;
                        self.outputs.push_back(Output::WakeAt(at));
                    }
                }
                protocol::Output::Event(event) => {
                    if self.config.telemetry {
                        if self.events.len() < self.config.max_events_per_telemetry {
                            self.events.push(event.clone());
                        } else {
                            self.events_lost += 1;
                        }
                    }
                    self.outputs.push_back(Output::Event(event));
                }
            }
        }
    }
}

/// `clone_from` for vectors of cloneable values, reusing their allocations.
trait CloneFromSlice<T: Clone> {
    fn clone_from_slice_or_extend(&mut self, src: &[T]);
}

impl<T: Clone> CloneFromSlice<T> for Vec<T> {
    fn clone_from_slice_or_extend(&mut self, src: &[T]) {
        self.truncate(src.len());
        let (head, tail) = src.split_at(self.len());
        self.clone_from_slice(head);
        self.extend_from_slice(tail);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn core(range_filter: Option<f64>) -> Onboard {
        let config = protocol::AgentConfig::with_defaults(0, vec![0, 1, 2]);
        let reference = Reference::Fixed {
            position: Vec3::new(10.0, 0.0, 1.0),
        };
        let agent = Agent::new(config, reference).unwrap();
        let mut config = OnboardConfig::new(PlannerParams::default(), 5.0, 1.0);
        config.range_filter = range_filter;
        Onboard::new(agent, config).unwrap()
    }

    fn pose(x: f64) -> Pose {
        Pose {
            time: 0.0,
            position: Vec3::new(x, 0.0, 1.0),
            velocity: Vec3::zeros(),
        }
    }

    #[test]
    fn the_range_filter_drops_radio_from_senders_beyond_it() {
        for (filter, dropped) in [(Some(3.0), 1), (None, 0)] {
            let mut c = core(filter);
            let poses = [(0, pose(0.0)), (1, pose(10.0)), (2, pose(2.0))];
            c.handle(Input::Poses {
                now: 0.0,
                poses: &poses,
            });
            // Bytes the agent cannot decode: it counts them, the filter counts its own.
            for from in [1, 2] {
                c.handle(Input::Radio {
                    now: 0.01,
                    from: Some(from),
                    bytes: b"not an envelope",
                });
            }
            let out_of_range = c.stats().dropped.get("radio/out_of_range").copied();
            assert_eq!(out_of_range.unwrap_or(0), dropped, "filter {filter:?}");
            assert_eq!(c.stats().radio_in, 2 - dropped);
            // A sender whose pose is unknown is not judged.
            c.handle(Input::Radio {
                now: 0.02,
                from: Some(7),
                bytes: b"x",
            });
            assert_eq!(c.stats().radio_in, 3 - dropped);
        }
    }

    #[test]
    fn a_step_waits_for_the_poses_of_its_instant_and_holds_radio_meanwhile() {
        let mut c = core(None);
        let at = |t: f64, x: f64| Pose { time: t, ..pose(x) };
        // Instant 0: both poses in, the step runs.
        c.handle(Input::Poses {
            now: 0.0,
            poses: &[(0, at(0.0, 0.0)), (1, at(0.0, 2.0))],
        });
        assert_eq!(c.stats().planner_steps, 1);
        // Instant 0.2: only the own pose so far: the step waits, radio is held.
        c.handle(Input::Poses {
            now: 0.2,
            poses: &[(0, at(0.2, 0.0))],
        });
        assert_eq!(c.stats().planner_steps, 1);
        assert!(c.step_waiting);
        // It wants a tick when its wait runs out at the latest.
        assert!(c.poll_timeout().is_some_and(|t| t <= 0.25 + 1e-9));
        c.handle(Input::Radio {
            now: 0.21,
            from: None,
            bytes: b"held",
        });
        assert_eq!(c.held_radio.len(), 1);
        // The neighbour's pose completes the instant: the step runs, radio released.
        c.handle(Input::Poses {
            now: 0.22,
            poses: &[(1, at(0.2, 2.0))],
        });
        assert_eq!(c.stats().planner_steps, 2);
        // ... and the held radio goes to the agent at the next tick, after the shell has
        // sent the setpoint; until then later messages queue behind it.
        assert_eq!(c.held_radio.len(), 1);
        assert!(c.poll_timeout().is_some_and(|t| t <= 0.22));
        c.handle(Input::Tick { now: 0.22 });
        assert!(c.held_radio.is_empty());
        assert_eq!(c.poll_timeout().map(|t| t <= 0.22), Some(false));
        // Instant 0.4 without the neighbour: the pose wait runs it on a tick.
        c.handle(Input::Poses {
            now: 0.4,
            poses: &[(0, at(0.4, 0.0))],
        });
        c.handle(Input::Tick { now: 0.44 });
        assert_eq!(c.stats().planner_steps, 2);
        c.handle(Input::Tick { now: 0.45 });
        assert_eq!(c.stats().planner_steps, 3);
    }
    fn setpoints(c: &mut Onboard) -> Vec<Setpoint> {
        std::iter::from_fn(|| c.poll_output())
            .filter_map(|o| match o {
                Output::Setpoint(s) => Some(s),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_drone_whose_own_pose_went_stale_is_sent_a_hover() {
        let mut c = core(None);
        // Steps on time, as on the system clock: none waits for poses.
        c.config.pose_wait = 0.0;
        let moving = Pose {
            velocity: Vec3::new(1.0, 0.0, 0.0),
            ..pose(0.0)
        };
        c.handle(Input::Poses {
            now: 0.0,
            poses: &[(0, moving), (1, pose(3.0)), (2, pose(-3.0))],
        });
        let first = setpoints(&mut c);
        assert_eq!(first.len(), 1);
        assert!(
            first[0].velocity.norm() > 0.0,
            "it plans while its pose is fresh"
        );
        // No pose since: once the own pose is older than the timeout (1 s), every step
        // is a hover, counted.
        for k in 1..=7 {
            c.handle(Input::Tick {
                now: 0.2 * f64::from(k),
            });
        }
        let later = setpoints(&mut c);
        let hovers: Vec<_> = later.iter().filter(|s| s.time > 1.0 + 1e-9).collect();
        assert_eq!(hovers.len(), 2, "{later:?}");
        assert!(
            hovers.iter().all(|s| s.velocity == Vec3::zeros()),
            "{hovers:?}"
        );
        assert_eq!(c.stats().stale_own_pose, 2);
        // A fresh pose: planning again.
        c.handle(Input::Poses {
            now: 1.6,
            poses: &[
                (
                    0,
                    Pose {
                        time: 1.6,
                        ..moving
                    },
                ),
                (
                    1,
                    Pose {
                        time: 1.6,
                        ..pose(3.0)
                    },
                ),
                (
                    2,
                    Pose {
                        time: 1.6,
                        ..pose(-3.0)
                    },
                ),
            ],
        });
        let again = setpoints(&mut c);
        assert!(again.iter().any(|s| s.velocity.norm() > 0.0), "{again:?}");
        assert_eq!(c.stats().stale_own_pose, 2);
    }

    #[test]
    fn a_late_neighbour_is_kept_at_the_distance_its_pose_can_miss() {
        let mut c = core(None);
        c.config.pose_wait = 0.0;
        let radius = c.planner.radius();
        // The own pose of this instant, neighbour 1's from 0.3 s ago and neighbour 2's
        // of this instant: 1 counts larger by a t^2 / 2 = 4 * 0.09 / 2 = 0.18 m, 2 not.
        c.handle(Input::Poses {
            now: 0.0,
            poses: &[
                (0, pose(0.0)),
                (
                    1,
                    Pose {
                        time: -0.3,
                        ..pose(2.0)
                    },
                ),
                (2, pose(-2.0)),
            ],
        });
        assert_eq!(c.stats().planner_steps, 1);
        let by_x = |x: f64| {
            c.neighbours
                .iter()
                .find(|n| (n.position.x - x).abs() < 1e-9)
                .map(|n| n.radius)
        };
        assert!((by_x(2.0).unwrap() - (radius + 0.18)).abs() < 1e-12);
        assert_eq!(by_x(-2.0), Some(radius));
    }
}
