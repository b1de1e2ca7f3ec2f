//! The I/O shell of one drone's onboard core, without the I/O: Zenoh samples (key and
//! payload) and the time in, publications out. The async [`crate::Driver`] feeds it from
//! its subscriptions and puts what it queues; tests feed it directly with a fake clock.
//!
//! It decides nothing: it decodes and checks what arrives (a payload that does not
//! decode, or decodes to non-finite numbers, is counted by `<channel>/<reason>` and
//! dropped; radio bytes are the agent's to decode, and it counts its own drops), hands
//! the [`onboard::Onboard`] core its inputs, and encodes the core's setpoints and
//! telemetry for their keys.
//!
//! With [`Seals`] it is also where the drone's trust begins and ends: every broadcast and
//! setpoint leaves sealed with the drone's key, and a radio message reaches the core only
//! if it opens (crate `seal`: signed by a member of the swarm, fresh, new, within its
//! sender's rate) and the envelope inside names the sender that signed it. Everything
//! refused is counted as `radio/<reason>`.

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeMap, BTreeSet, BinaryHeap};

use geom::{ConvexPolytope3, Vec3};
use onboard::{Input, Onboard, Output, Stopwatch, WallStopwatch};
use protocol::{AgentId, Event, Time, wire};
use seal::{Channel, Opener, Sealer};
use tracing::{info, trace};

use crate::keys::Keys;
use crate::messages::{self, MessageError, Pose, ReferenceUpdate, Sensed};

/// Where the agent's radio messages come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RadioMode {
    /// The radio emulator relays: receive only on the own `radio/<id>/in`.
    Emulated,
    /// Hardware: receive every other agent's `radio/<id>/out` directly.
    Direct,
}

/// The drone's seals: its own key for what it sends, the swarm's keys for the radio
/// messages it receives.
pub struct Seals {
    pub sealer: Sealer,
    pub radio: Opener,
    /// The swarm id the envelopes inside must name.
    pub swarm: u32,
}

/// What the shell wants published.
#[derive(Debug, Clone, PartialEq)]
pub enum Publication {
    /// On `radio/<id>/out`.
    Radio(Vec<u8>),
    /// On `cmd/<id>/setpoint`.
    Setpoint(Vec<u8>),
    /// On `telemetry/<id>`.
    Telemetry(Vec<u8>),
}

/// What the shell has done so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DriverStats {
    pub ticks: u64,
    pub messages_in: u64,
    pub messages_out: u64,
    pub setpoints: u64,
    pub telemetry: u64,
    pub references: u64,
    /// Inputs dropped by the shell or the core, by `<channel>/<reason>` (e.g.
    /// `pose/malformed`, `radio/out_of_range`).
    pub dropped: BTreeMap<String, u64>,
    /// Radio messages the agent dropped, by reason.
    pub agent_dropped: BTreeMap<String, u64>,
    /// Publications that failed.
    pub publish_errors: u64,
    pub iterations: u64,
    pub planner_steps: u64,
    pub team: u64,
    pub members: Vec<AgentId>,
    pub target: Option<Vec3>,
    /// The agents whose poses are known.
    pub neighbours_seen: BTreeSet<AgentId>,
}

/// One drone's shell (module doc).
pub struct Shell<S: Stopwatch = WallStopwatch> {
    core: Onboard<S>,
    keys: Keys,
    radio: RadioMode,
    /// The shell's own drops (the core's are added to every report).
    dropped: BTreeMap<String, u64>,
    stats: DriverStats,
    shapes: Vec<ConvexPolytope3>,
    /// Scratch: the poses handed over at once.
    poses: Vec<(AgentId, Pose)>,
    outbox: Vec<Publication>,
    seals: Option<Seals>,
    /// The core's requested wake-ups, for a shell that ticks them one by one in time
    /// order as the embedded simulation does ([`Shell::record_wakes`]).
    wakes: Option<WakeQueue>,
}

/// Requested wake-ups, earliest first, equal times in request order.
#[derive(Debug, Default)]
struct WakeQueue {
    heap: BinaryHeap<Reverse<(WakeTime, u64)>>,
    seq: u64,
}

/// A wake-up time ordered totally (the core asks only for finite times).
#[derive(Debug, Clone, Copy, PartialEq)]
struct WakeTime(Time);

impl Eq for WakeTime {}
impl PartialOrd for WakeTime {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for WakeTime {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

impl<S: Stopwatch> Shell<S> {
    pub fn new(core: Onboard<S>, keys: Keys, radio: RadioMode) -> Self {
        Self {
            core,
            keys,
            radio,
            dropped: BTreeMap::new(),
            stats: DriverStats::default(),
            shapes: Vec::new(),
            poses: Vec::new(),
            outbox: Vec::new(),
            seals: None,
            wakes: None,
        }
    }

    /// Keeps the core's requested wake-ups from now on, for [`Shell::next_wake`] and
    /// [`Shell::tick_next_wake`] (an event-driven shell; a real-time one sleeps until
    /// [`Shell::poll_timeout`] instead).
    pub fn record_wakes(&mut self) {
        self.wakes.get_or_insert_with(WakeQueue::default);
    }

    /// The earliest recorded wake-up.
    pub fn next_wake(&self) -> Option<Time> {
        let w = self.wakes.as_ref()?;
        w.heap.peek().map(|Reverse((t, _))| t.0)
    }

    /// Ticks the core for the earliest recorded wake-up, at its time or `not_before`
    /// if that is later; returns the time ticked, none if there was none.
    pub fn tick_next_wake(&mut self, not_before: Time) -> Option<Time> {
        let Reverse((at, _)) = self.wakes.as_mut()?.heap.pop()?;
        let now = at.0.max(not_before);
        self.on_tick(now);
        Some(now)
    }

    /// Seals what the drone sends and opens what it receives (module doc).
    pub fn with_seals(mut self, seals: Seals) -> Self {
        self.set_seals(seals);
        self
    }

    pub fn set_seals(&mut self, seals: Seals) {
        self.seals = Some(seals);
    }

    pub fn is_sealed(&self) -> bool {
        self.seals.is_some()
    }

    pub fn id(&self) -> AgentId {
        self.core.id()
    }

    pub fn core(&self) -> &Onboard<S> {
        &self.core
    }

    /// When the core next wants a tick (see [`Onboard::poll_timeout`]).
    pub fn poll_timeout(&self) -> Option<Time> {
        self.core.poll_timeout()
    }

    /// What to publish, in order; the caller takes it all.
    pub fn outbox(&mut self) -> std::vec::Drain<'_, Publication> {
        self.outbox.drain(..)
    }

    /// Moves what to publish to the end of `out` (a buffer the caller reuses).
    pub fn take_outbox(&mut self, out: &mut Vec<Publication>) {
        out.append(&mut self.outbox);
    }

    /// Counts a dropped input of the shell's (`channel/reason`).
    pub fn drop_input(&mut self, channel: &str, reason: &str) {
        trace!(channel, reason, "dropped input");
        *self
            .dropped
            .entry(format!("{channel}/{reason}"))
            .or_default() += 1;
    }

    /// A publication that could not be put.
    pub fn publish_failed(&mut self) {
        self.stats.publish_errors += 1;
    }

    fn drop_message(&mut self, channel: &str, e: &MessageError) {
        self.drop_input(channel, e.reason());
    }

    /// A sample on the radio key at `now` (`None`: the clock is not known yet).
    pub fn on_radio(&mut self, key: &str, payload: &[u8], now: Option<Time>) {
        let from = match self.radio {
            RadioMode::Emulated => None,
            RadioMode::Direct => match self.keys.agent_of(key) {
                Some(from) if from == self.id() => return, // our own broadcast
                Some(from) => Some(from),
                None => return self.drop_input("radio", "bad_key"),
            },
        };
        let Some(now) = now else {
            return self.drop_input("radio", "no_clock");
        };
        self.stats.messages_in += 1;
        let (from, bytes) = match &mut self.seals {
            None => (from, payload),
            Some(seals) => {
                // In direct mode the key says who sent it (access control lets only
                // that agent publish it); through the emulator nobody vouches.
                let opened = match seals.radio.open(payload, now, from) {
                    Ok(opened) => opened,
                    Err(e) => return self.drop_input("radio", e.reason()),
                };
                let sender = opened.header.sender;
                // A member must not speak for another inside its own frame.
                if wire::peek_sender(opened.payload, seals.swarm).ok() != Some(sender) {
                    return self.drop_input("radio", "envelope_sender_mismatch");
                }
                (Some(sender), opened.payload)
            }
        };
        self.core.handle(Input::Radio { now, from, bytes });
        self.drain(now);
    }

    /// A sample on `world/pose/*`.
    pub fn on_pose(&mut self, key: &str, payload: &[u8], now: Option<Time>) {
        self.on_poses([(key, payload)], now);
    }

    /// Samples on `world/pose/*` handed to the core at once, as one instant's poses (a
    /// planner step due then sees all of them, as in the embedded simulation).
    pub fn on_poses<'k>(
        &mut self,
        samples: impl IntoIterator<Item = (&'k str, &'k [u8])>,
        now: Option<Time>,
    ) {
        let mut poses = std::mem::take(&mut self.poses);
        poses.clear();
        for (key, payload) in samples {
            let Some(agent) = self.keys.agent_of(key) else {
                self.drop_input("pose", "bad_key");
                continue;
            };
            match messages::decode::<Pose>(payload)
                .and_then(|p| p.check().map(|()| p).map_err(MessageError::from))
            {
                Ok(p) => poses.push((agent, p)),
                Err(e) => self.drop_message("pose", &e),
            }
        }
        if !poses.is_empty() {
            match now {
                None => self.drop_input("pose", "no_clock"),
                Some(now) => {
                    let me = self.id();
                    self.stats
                        .neighbours_seen
                        .extend(poses.iter().map(|(a, _)| *a).filter(|a| *a != me));
                    self.core.handle(Input::Poses { now, poses: &poses });
                    self.drain(now);
                }
            }
        }
        self.poses = poses;
    }

    /// A sample on `world/sensed/<id>`.
    pub fn on_sensed(&mut self, payload: &[u8], now: Option<Time>) {
        let sensed = match messages::decode::<Sensed>(payload).and_then(|s| s.check().map(|()| s)) {
            Ok(s) => s,
            Err(e) => return self.drop_message("sensed", &e),
        };
        self.shapes.clear();
        for o in &sensed.obstacles {
            match ConvexPolytope3::from_vertices(&o.vertices) {
                Ok(shape) => self.shapes.push(shape),
                Err(_) => return self.drop_input("sensed", "degenerate_obstacle"),
            }
        }
        let Some(now) = now else {
            return self.drop_input("sensed", "no_clock");
        };
        self.core.handle(Input::Sensed {
            now,
            obstacles: &sensed.obstacles,
            shapes: &self.shapes,
        });
        self.drain(now);
    }

    /// A sample on `ref/*`: taken if it is for all or for the drone's team.
    pub fn on_reference(&mut self, key: &str, payload: &[u8], now: Option<Time>) {
        let team = self.core.team().0.0;
        let Some(which) = key.rsplit('/').next() else {
            return;
        };
        if which != "all" && which.parse::<u64>().ok() != Some(team) {
            return; // another team's reference
        }
        let update = match messages::decode::<ReferenceUpdate>(payload) {
            Ok(u) => u,
            Err(e) => return self.drop_message("ref", &e),
        };
        let Some(now) = now else {
            return self.drop_input("ref", "no_clock");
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
        self.core.handle(Input::Reference {
            now,
            reference: &update.reference,
        });
        self.drain(now);
    }

    /// The time has passed [`Self::poll_timeout`] (or any time: a tick before it does
    /// nothing).
    pub fn on_tick(&mut self, now: Time) {
        self.stats.ticks += 1;
        self.core.handle(Input::Tick { now });
        self.drain(now);
    }

    /// Ticks the core once if anything is due at `now` (one requested wake-up, or the
    /// planner step); false if nothing was. A real-time shell calls it until it says
    /// false, publishing between calls, so that a setpoint never waits behind the
    /// agent's work on the wake-ups after it.
    pub fn tick_if_due(&mut self, now: Time) -> bool {
        if !self.poll_timeout().is_some_and(|at| at <= now) {
            return false;
        }
        self.on_tick(now);
        true
    }

    /// Queues what the core produced at `now`.
    fn drain(&mut self, now: Time) {
        while let Some(out) = self.core.poll_output() {
            match out {
                Output::Broadcast(bytes) => {
                    self.stats.messages_out += 1;
                    let Some(bytes) = self.sealed(Channel::Radio, now, bytes) else {
                        continue;
                    };
                    self.outbox.push(Publication::Radio(bytes));
                }
                Output::Setpoint(setpoint) => {
                    self.stats.setpoints += 1;
                    let Some(bytes) =
                        self.sealed(Channel::Setpoint, now, messages::encode(&setpoint))
                    else {
                        continue;
                    };
                    self.outbox.push(Publication::Setpoint(bytes));
                }
                Output::Telemetry(mut telemetry) => {
                    for (what, n) in &self.dropped {
                        *telemetry.dropped.entry(what.clone()).or_default() += n;
                    }
                    self.stats.telemetry += 1;
                    self.outbox
                        .push(Publication::Telemetry(messages::encode(&telemetry)));
                }
                Output::Event(event) => match &event {
                    Event::Dropped { .. } | Event::Avoidance { .. } => trace!(?event, "event"),
                    _ => info!(?event, "event"),
                },
                Output::WakeAt(at) => {
                    // A real-time shell sleeps until `poll_timeout` instead.
                    if let Some(w) = &mut self.wakes {
                        w.seq += 1;
                        w.heap.push(Reverse((WakeTime(at), w.seq)));
                    }
                }
                // Telemetry carries the compute time.
                Output::Iteration { .. } => {}
            }
        }
    }

    /// `bytes` sealed on `channel`, or as they are without seals; `None` (counted) if
    /// they cannot be sealed.
    fn sealed(&mut self, channel: Channel, now: Time, bytes: Vec<u8>) -> Option<Vec<u8>> {
        let Some(seals) = &mut self.seals else {
            return Some(bytes);
        };
        let mut out = Vec::with_capacity(bytes.len() + seal::OVERHEAD);
        match seals.sealer.seal_into(channel, now, &bytes, &mut out) {
            Ok(()) => Some(out),
            Err(e) => {
                self.drop_input(channel.name(), e.reason());
                None
            }
        }
    }

    /// The counters, brought up to date.
    pub fn stats(&mut self) -> &DriverStats {
        let (team, members) = self.core.team();
        let agent_stats = self.core.agent().stats();
        self.stats.iterations = agent_stats.iterations;
        self.stats.agent_dropped.clone_from(&agent_stats.dropped);
        self.stats.team = team.0;
        self.stats.members = members.to_vec();
        self.stats.target = self.core.target().map(|t| t.position);
        self.stats.planner_steps = self.core.stats().planner_steps;
        self.stats.dropped.clone_from(&self.dropped);
        for (what, n) in &self.core.stats().dropped {
            *self.stats.dropped.entry(what.clone()).or_default() += n;
        }
        &self.stats
    }
}
