//! The relay: the radio model between Zenoh keys (crate documentation).

use std::collections::btree_map::Entry;
use std::collections::{BTreeMap, BTreeSet};
use std::future::Future;
use std::time::{Duration, Instant};

use geom::Vec3;
use net_emulator::{Delivery, Fault, FaultEvent, NodeId, Radio, RadioConfig, RadioCounters};
use protocol::wire::{self, WireError};
use serde::Serialize;
use thiserror::Error;
use tracing::{debug, info, warn};
use transport::keys::Keys;
use transport::messages::{self, Clock, FaultCommand, Pose};
use zenoh::Session;
use zenoh::pubsub::Publisher;

/// What the relay is built from: the scenario's `[radio]`, `[[faults]]`, swarm id and seed.
#[derive(Debug, Clone)]
pub struct RelayConfig {
    pub swarm_id: u32,
    pub radio: RadioConfig,
    pub faults: Vec<FaultEvent>,
    pub seed: u64,
}

/// What the relay itself dropped or did, beside the radio's own counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RelayCounters {
    /// Samples received on `radio/*/out`.
    pub received: u64,
    /// Broadcasts handed to the radio model.
    pub relayed: u64,
    /// Deliveries published on `radio/<to>/in`.
    pub published: u64,
    /// Deliveries whose publication failed.
    pub publish_failed: u64,
    /// `radio/*/out` payloads larger than the protocol's limit.
    pub oversized: u64,
    /// `radio/*/out` payloads that are no envelope of this swarm.
    pub malformed: u64,
    /// Envelopes whose sender is not the agent of the key they came on.
    pub wrong_sender: u64,
    /// Broadcasts over their sender's rate ([`seal::RateLimit`]), dropped before anything
    /// else is read: a flooding agent does not reach its neighbours.
    pub rate_limited: u64,
    /// In a closed swarm: broadcasts that were not sealed by their agent, fresh and new.
    pub unsealed: u64,
    /// Samples on a key without an agent id.
    pub bad_key: u64,
    /// Undecodable or non-finite poses.
    pub bad_pose: u64,
    /// Undecodable or invalid clock samples.
    pub bad_clock: u64,
    /// Rejected fault commands.
    pub bad_fault: u64,
    /// Fault commands applied.
    pub faults_applied: u64,
}

/// The answer of `emulator/counters`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CountersReport {
    /// The relay's time (s, on the simulator's clock) when the report was made.
    pub time: f64,
    /// Every fate of every frame the radio model saw.
    pub radio: RadioCounters,
    pub relay: RelayCounters,
    /// Copies scheduled and not yet delivered or dropped.
    pub in_flight: usize,
}

#[derive(Debug, Error)]
pub enum RelayError {
    #[error("radio: {0}")]
    Radio(#[from] net_emulator::RadioError),
    #[error("declaring {key}: {reason}")]
    Declare { key: String, reason: String },
}

/// The error of declaring `key` (subscriber, publisher, queryable), for `map_err`.
pub(crate) fn declare_err(key: String) -> impl FnOnce(zenoh::Error) -> RelayError {
    move |e| RelayError::Declare {
        key,
        reason: e.to_string(),
    }
}

/// Why a live fault was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FaultRejected {
    #[error("undecodable fault command: {0}")]
    Undecodable(String),
    #[error("loss probability {0} is not in [0, 1]")]
    Probability(f64),
    #[error("agent {0} is listed more than once in the partition")]
    ListedTwice(u32),
}

/// The radio fault of a live command, checked as the scenario's timeline is.
pub fn fault_of(command: &FaultCommand) -> Result<Fault, FaultRejected> {
    Ok(match command {
        FaultCommand::Partition { groups } => {
            let mut seen = BTreeSet::new();
            for &node in groups.iter().flatten() {
                if !seen.insert(node) {
                    return Err(FaultRejected::ListedTwice(node));
                }
            }
            Fault::Partition {
                groups: groups.clone(),
            }
        }
        FaultCommand::Heal => Fault::Heal,
        FaultCommand::Loss { p } => {
            if !(0.0..=1.0).contains(p) {
                return Err(FaultRejected::Probability(*p));
            }
            Fault::Loss { p: *p }
        }
        FaultCommand::Crash { agent } => Fault::Crash { node: *agent },
        FaultCommand::Restart { agent } => Fault::Restart { node: *agent },
    })
}

/// The relay's time base (crate documentation, "Time").
#[derive(Debug, Clone, Copy, Default)]
struct TimeBase {
    /// The last clock sample: its time, its wall time of arrival, its scale; none before
    /// the first, and then the time stands at zero.
    anchor: Option<(f64, Instant, f64)>,
    /// The latest time handed out.
    last: f64,
}

impl TimeBase {
    /// The time at wall time `at`, never before the latest one handed out.
    fn now(&mut self, at: Instant) -> f64 {
        if let Some((t0, w0, scale)) = self.anchor {
            let t = t0 + at.saturating_duration_since(w0).as_secs_f64() * scale;
            if t > self.last {
                self.last = t;
            }
        }
        self.last
    }

    /// The wall time at which the time reaches `t` (now if it has); none while the clock
    /// has not started.
    fn wall_at(&self, t: f64) -> Option<Instant> {
        let (t0, w0, scale) = self.anchor?;
        let ahead = ((t - t0) / scale).clamp(0.0, 3600.0);
        Some(w0 + Duration::from_secs_f64(ahead))
    }
}

/// The radio model with the world it needs: true positions and the time base. Sans-IO:
/// [`Relay::run`] does the Zenoh side.
#[derive(Debug)]
pub struct Relay {
    keys: Keys,
    swarm_id: u32,
    radio: Radio,
    time: TimeBase,
    /// The latest pose of every drone: its time, position and velocity.
    poses: BTreeMap<NodeId, Pose>,
    counters: RelayCounters,
    /// Scratch: the positions of the current broadcast.
    scratch: Vec<(NodeId, Vec3)>,
    /// Every agent's broadcasts, held to a rate.
    limiter: seal::RateLimiter,
    /// In a closed swarm, opens every broadcast before it goes on the air.
    opener: Option<seal::Opener>,
    /// In lockstep, the time of the motion step whose poses place every broadcast (as
    /// the embedded simulation takes the positions at the step's start); otherwise the
    /// poses are extrapolated to the broadcast's time.
    positions_at: Option<f64>,
}

impl Relay {
    pub fn new(config: RelayConfig) -> Result<Self, RelayError> {
        let radio = Radio::new(config.radio, config.faults, config.seed)?;
        Ok(Self {
            keys: Keys::new(config.swarm_id),
            swarm_id: config.swarm_id,
            radio,
            time: TimeBase::default(),
            poses: BTreeMap::new(),
            counters: RelayCounters::default(),
            scratch: Vec::new(),
            limiter: seal::RateLimiter::new(seal::RateLimit::default()),
            opener: None,
            positions_at: None,
        })
    }

    /// Relays only broadcasts sealed by their own agent, fresh and new (crate `seal`);
    /// what it relays is the sealed frame, untouched, for the receivers to open again.
    pub fn with_opener(mut self, opener: seal::Opener) -> Self {
        self.opener = Some(opener);
        self
    }

    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// The relay's time at wall time `at`.
    pub fn now(&mut self, at: Instant) -> f64 {
        self.time.now(at)
    }

    /// A sample on `world/clock` received at wall time `at`.
    pub fn on_clock(&mut self, bytes: &[u8], at: Instant) {
        match messages::decode::<Clock>(bytes).and_then(|c| c.check().map(|()| c)) {
            Ok(clock) => {
                if self.time.anchor.is_none() {
                    info!(time = clock.time, scale = clock.scale, "first clock sample");
                }
                // Keep the time handed out so far, then follow the new anchor.
                self.time.now(at);
                self.time.anchor = Some((clock.time, at, clock.scale));
            }
            Err(e) => {
                self.counters.bad_clock += 1;
                debug!(error = %e, "clock sample dropped");
            }
        }
    }

    /// A sample on `world/pose/<agent>`.
    pub fn on_pose(&mut self, key: &str, bytes: &[u8]) {
        let Some(agent) = self.keys.agent_of(key) else {
            self.counters.bad_key += 1;
            return;
        };
        match messages::decode::<Pose>(bytes)
            .and_then(|p| p.check().map(|()| p).map_err(Into::into))
        {
            Ok(pose) => {
                self.poses.insert(agent, pose);
            }
            Err(e) => {
                self.counters.bad_pose += 1;
                debug!(agent, error = %e, "pose dropped");
            }
        }
    }

    /// A sample on `radio/<agent>/out` at time `now`: checked (crate documentation) and
    /// broadcast from the sender's true position.
    pub fn on_radio_out(&mut self, now: f64, key: &str, bytes: &[u8]) {
        self.counters.received += 1;
        let Some(agent) = self.keys.agent_of(key) else {
            self.counters.bad_key += 1;
            return;
        };
        if !self.limiter.try_take(agent, now) {
            self.counters.rate_limited += 1;
            return;
        }
        if bytes.len() > wire::MAX_MESSAGE_BYTES + seal::OVERHEAD {
            self.counters.oversized += 1;
            debug!(agent, len = bytes.len(), "oversized radio payload dropped");
            return;
        }
        let envelope = match seal::open_if_sealed(self.opener.as_mut(), bytes, now, Some(agent)) {
            Ok(envelope) => envelope,
            Err(e) => {
                self.counters.unsealed += 1;
                debug!(agent, error = %e, "unsealed radio payload dropped");
                return;
            }
        };
        match wire::decode(envelope, self.swarm_id) {
            Ok(env) if env.sender == agent => {}
            Ok(env) => {
                self.counters.wrong_sender += 1;
                debug!(
                    agent,
                    sender = env.sender,
                    "radio payload with a foreign sender dropped"
                );
                return;
            }
            Err(WireError::Oversized { .. }) => {
                self.counters.oversized += 1;
                return;
            }
            Err(e) => {
                self.counters.malformed += 1;
                debug!(agent, error = %e, "malformed radio payload dropped");
                return;
            }
        }
        self.scratch.clear();
        self.scratch.extend(
            self.poses
                .iter()
                .map(|(&id, pose)| (id, pose.position_at(self.positions_at.unwrap_or(now)))),
        );
        self.radio.broadcast(now, agent, bytes, &self.scratch);
        self.counters.relayed += 1;
    }

    /// A live fault (payload of `emulator/fault`), applied at `now`.
    pub fn on_fault(&mut self, now: f64, bytes: &[u8]) -> Result<Fault, FaultRejected> {
        let result = messages::decode::<FaultCommand>(bytes)
            .map_err(|e| FaultRejected::Undecodable(e.to_string()))
            .and_then(|c| fault_of(&c));
        match &result {
            Ok(fault) => {
                // Bring the radio to `now` first, so the fault applies from now on.
                self.radio.advance_faults(now);
                self.radio.apply_fault(fault);
                self.counters.faults_applied += 1;
                info!(t = now, ?fault, "live fault applied");
            }
            Err(e) => {
                self.counters.bad_fault += 1;
                warn!(error = %e, "live fault rejected");
            }
        }
        result
    }

    /// The next delivery due at or before `now`.
    pub fn poll_delivery(&mut self, now: f64) -> Option<Delivery> {
        self.radio.poll_delivery(now)
    }

    /// When the next delivery is due (shared time).
    pub fn next_delivery_time(&self) -> Option<f64> {
        self.radio.next_delivery_time()
    }

    /// The smallest latency the radio can draw now (s): the lookahead of lockstep.
    pub fn min_latency(&self) -> f64 {
        match *self.radio.latency() {
            net_emulator::Latency::Fixed { s } => s,
            net_emulator::Latency::Uniform { lo, .. } => lo,
            net_emulator::Latency::Normal { .. } => 0.0,
        }
    }

    /// Lockstep: the shared time is `t`, set rather than read off a clock; broadcasts
    /// are placed by the poses of the motion step at `step` (none: extrapolated).
    pub(crate) fn set_lockstep_time(&mut self, t: f64, step: Option<f64>) {
        self.time.anchor = None;
        self.time.last = self.time.last.max(t);
        self.positions_at = step;
    }

    /// When the next delivery (or timeline fault) is due, in wall time.
    pub fn next_wake(&self) -> Option<Instant> {
        let next = match (
            self.radio.next_delivery_time(),
            self.radio.next_fault_time(),
        ) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        next.and_then(|t| self.time.wall_at(t))
    }

    pub fn counters(&self) -> RelayCounters {
        self.counters
    }

    pub fn report(&self) -> CountersReport {
        CountersReport {
            time: self.time.last,
            radio: self.radio.counters().clone(),
            relay: self.counters,
            in_flight: self.radio.in_flight(),
        }
    }

    /// Runs the relay on `session` until `shutdown` resolves; returns the final counters.
    pub async fn run(
        mut self,
        session: &Session,
        shutdown: impl Future<Output = ()>,
    ) -> Result<CountersReport, RelayError> {
        let keys = self.keys.clone();
        let out_sub = session
            .declare_subscriber(keys.radio_out_all())
            .await
            .map_err(declare_err(keys.radio_out_all()))?;
        let pose_sub = session
            .declare_subscriber(keys.pose_all())
            .await
            .map_err(declare_err(keys.pose_all()))?;
        let clock_sub = session
            .declare_subscriber(keys.clock())
            .await
            .map_err(declare_err(keys.clock()))?;
        let fault_q = session
            .declare_queryable(keys.emulator_fault())
            .await
            .map_err(declare_err(keys.emulator_fault()))?;
        let counters_q = session
            .declare_queryable(keys.emulator_counters())
            .await
            .map_err(declare_err(keys.emulator_counters()))?;
        info!(prefix = keys.prefix(), "emulator relay running");

        let mut publishers: BTreeMap<NodeId, Publisher<'static>> = BTreeMap::new();
        tokio::pin!(shutdown);
        loop {
            let timer = transport::sleep_until_opt(self.next_wake());
            tokio::select! {
                () = &mut shutdown => break,
                Ok(sample) = clock_sub.recv_async() => {
                    self.on_clock(&sample.payload().to_bytes(), Instant::now());
                }
                Ok(sample) = pose_sub.recv_async() => {
                    self.on_pose(sample.key_expr().as_str(), &sample.payload().to_bytes());
                }
                Ok(sample) = out_sub.recv_async() => {
                    let now = self.now(Instant::now());
                    let payload = sample.payload();
                    if payload.len() > wire::MAX_MESSAGE_BYTES + seal::OVERHEAD {
                        // Counted without copying the payload.
                        self.counters.received += 1;
                        self.counters.oversized += 1;
                    } else {
                        self.on_radio_out(now, sample.key_expr().as_str(), &payload.to_bytes());
                    }
                }
                Ok(query) = fault_q.recv_async() => {
                    let now = self.now(Instant::now());
                    let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                    let sent = match self.on_fault(now, &bytes) {
                        Ok(fault) => query.reply(query.key_expr().clone(), format!("ok: {fault:?} at t = {now:.3} s")).await,
                        Err(e) => query.reply_err(format!("{e}")).await,
                    };
                    if let Err(e) = sent {
                        warn!(error = %e, "replying to a fault command");
                    }
                }
                Ok(query) = counters_q.recv_async() => {
                    self.now(Instant::now());
                    let json = serde_json::to_string(&self.report()).unwrap_or_default();
                    if let Err(e) = query.reply(query.key_expr().clone(), json).await {
                        warn!(error = %e, "replying to a counters query");
                    }
                }
                () = timer => {}
                else => break,
            }
            let now = self.now(Instant::now());
            while let Some(delivery) = self.poll_delivery(now) {
                self.publish(session, &mut publishers, delivery, false)
                    .await;
            }
        }
        info!("emulator relay stopping");
        Ok(self.report())
    }

    /// Publishes `delivery` on its receiver's `in`; in lockstep with its delivery time
    /// attached.
    pub(crate) async fn publish(
        &mut self,
        session: &Session,
        publishers: &mut BTreeMap<NodeId, Publisher<'static>>,
        delivery: Delivery,
        stamped: bool,
    ) {
        let publisher = match publishers.entry(delivery.to) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(v) => {
                let congestion = if stamped {
                    // Lockstep counts every delivery: wait for room rather than drop.
                    zenoh::qos::CongestionControl::Block
                } else {
                    zenoh::qos::CongestionControl::Drop
                };
                match session
                    .declare_publisher(self.keys.radio_in(delivery.to))
                    .congestion_control(congestion)
                    .await
                {
                    Ok(p) => v.insert(p),
                    Err(e) => {
                        self.counters.publish_failed += 1;
                        warn!(to = delivery.to, error = %e, "declaring a radio publisher");
                        return;
                    }
                }
            }
        };
        let stamp = stamped.then(|| messages::time_attachment(delivery.at).to_vec());
        match publisher
            .put(delivery.bytes.to_vec())
            .attachment(stamp)
            .await
        {
            Ok(()) => self.counters.published += 1,
            Err(e) => {
                self.counters.publish_failed += 1;
                warn!(to = delivery.to, error = %e, "publishing a delivery");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_faults_are_checked_like_the_timeline() {
        assert!(matches!(
            fault_of(&FaultCommand::Loss { p: 1.5 }),
            Err(FaultRejected::Probability(_))
        ));
        assert!(matches!(
            fault_of(&FaultCommand::Loss { p: f64::NAN }),
            Err(FaultRejected::Probability(_))
        ));
        assert!(matches!(
            fault_of(&FaultCommand::Partition {
                groups: vec![vec![0, 1], vec![1, 2]]
            }),
            Err(FaultRejected::ListedTwice(1))
        ));
        assert_eq!(
            fault_of(&FaultCommand::Crash { agent: 3 }),
            Ok(Fault::Crash { node: 3 })
        );
    }

    #[test]
    fn the_time_base_follows_the_clock_and_never_goes_back() {
        let start = Instant::now();
        let mut tb = TimeBase::default();
        // Before the first clock sample the time stands still and nothing is due.
        assert_eq!(tb.now(start + Duration::from_millis(500)), 0.0);
        assert_eq!(tb.wall_at(0.002), None);
        tb.anchor = Some((0.0, start + Duration::from_millis(500), 1.0));
        let t1 = tb.now(start + Duration::from_millis(1000));
        assert!((t1 - 0.5).abs() < 1e-9);
        // A clock behind holds the time; one ahead moves it forward at its scale.
        tb.anchor = Some((0.1, start + Duration::from_millis(1000), 1.0));
        assert!(tb.now(start + Duration::from_millis(1100)) >= 0.5);
        tb.anchor = Some((10.0, start + Duration::from_secs(1), 2.0));
        let t = tb.now(start + Duration::from_millis(1500));
        assert!((t - 11.0).abs() < 1e-9);
        assert_eq!(tb.wall_at(12.0), Some(start + Duration::from_secs(2)));
    }

    fn envelope(sender: u32) -> Vec<u8> {
        wire::encode(&wire::Envelope {
            version: wire::FORMAT_VERSION,
            swarm: 5,
            sender,
            team: protocol::TeamId(1),
            epoch: 1,
            round: 0,
            body: wire::Body::default(),
        })
        .unwrap()
    }

    fn key(agent: u32) -> ed25519_dalek::SigningKey {
        ed25519_dalek::SigningKey::from_bytes(&[agent as u8 + 1; 32])
    }

    /// Two agents side by side, agent 1 listening.
    fn relay(opener: Option<seal::Opener>) -> Relay {
        let mut relay = Relay::new(RelayConfig {
            swarm_id: 5,
            radio: RadioConfig::default(),
            faults: vec![],
            seed: 1,
        })
        .unwrap();
        if let Some(o) = opener {
            relay = relay.with_opener(o);
        }
        for (id, x) in [(0, 0.0), (1, 1.0)] {
            let pose = Pose {
                time: 0.0,
                position: Vec3::new(x, 0.0, 1.0),
                velocity: Vec3::zeros(),
            };
            relay.on_pose(&relay.keys().pose(id), &messages::encode(&pose));
        }
        relay
    }

    fn delivered(relay: &mut Relay) -> Vec<Vec<u8>> {
        std::iter::from_fn(|| relay.poll_delivery(1.0))
            .map(|d| d.bytes.to_vec())
            .collect()
    }

    #[test]
    fn a_closed_swarm_relays_only_frames_sealed_by_the_agent_of_their_key() {
        let opener = seal::Opener::new(
            5,
            seal::Channel::Radio,
            [(0, key(0).verifying_key()), (1, key(1).verifying_key())],
            seal::Freshness::default(),
            seal::RateLimit::default(),
        );
        let mut relay = relay(Some(opener));
        let out0 = relay.keys().radio_out(0);
        let mut own = seal::Sealer::new(5, 0, 1, key(0));
        let sealed = own.seal(seal::Channel::Radio, 0.5, &envelope(0)).unwrap();
        relay.on_radio_out(0.5, &out0, &sealed);
        // Unsealed, sealed with agent 1's key in agent 0's name, and agent 1's own
        // valid frame on agent 0's key: none goes on the air.
        relay.on_radio_out(0.5, &out0, &envelope(0));
        let mut forger = seal::Sealer::new(5, 0, 9, key(1));
        let forged = forger
            .seal(seal::Channel::Radio, 0.5, &envelope(0))
            .unwrap();
        relay.on_radio_out(0.5, &out0, &forged);
        let mut other = seal::Sealer::new(5, 1, 1, key(1));
        let foreign = other.seal(seal::Channel::Radio, 0.5, &envelope(1)).unwrap();
        relay.on_radio_out(0.5, &out0, &foreign);
        // The replay of the good one.
        relay.on_radio_out(0.6, &out0, &sealed);
        let got = delivered(&mut relay);
        assert_eq!(
            got,
            vec![sealed],
            "the sealed frame, untouched, and only it"
        );
        assert_eq!(relay.counters().unsealed, 4);
        assert_eq!(relay.counters().relayed, 1);
    }

    #[test]
    fn a_flooding_agent_is_held_to_its_rate_before_anything_is_read() {
        let mut relay = relay(None);
        let out0 = relay.keys().radio_out(0);
        let bytes = envelope(0);
        let limit = seal::RateLimit::default();
        // 10 000 broadcasts in one second.
        for i in 0..10_000 {
            relay.on_radio_out(f64::from(i) * 1e-4, &out0, &bytes);
        }
        let c = relay.counters();
        assert!(c.relayed as f64 <= limit.burst + limit.rate + 1.0, "{c:?}");
        assert_eq!(c.relayed + c.rate_limited, 10_000);
    }
}
