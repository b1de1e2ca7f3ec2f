//! The emulator's side of lockstep (`transport::lockstep`): it runs each motion step the
//! world grants as windows of shared time no longer than the radio's smallest latency,
//! and closes each window only when every agent has run it and its broadcasts are in.
//!
//! [`Windows`] decides, without I/O; [`Relay::run_lockstep`] does the Zenoh side.

use std::collections::BTreeMap;
use std::future::Future;
use std::time::{Duration, Instant};

use net_emulator::{Delivery, NodeId};
use protocol::{AgentId, Time};
use serde::Serialize;
use tracing::{info, warn};
use transport::messages::{self, MessageError, StepDone, StepGrant, WindowDone, WindowGrant};
use zenoh::Session;
use zenoh::pubsub::Publisher;

use crate::relay::{Relay, RelayError, declare_err};

/// Wall time a window waits for a silent agent before it closes without it (counted in
/// [`LockstepCounters::stalls`]): an agent that died must not wedge the swarm.
pub const STALL: Duration = Duration::from_secs(10);

/// The shortest window (s), should the radio's smallest latency be zero (a `Latency`
/// fault with a normal distribution): frames faster than it arrive late, at its end.
pub const MIN_WINDOW: f64 = 1e-4;

/// Times this close count as equal (float noise of `k dt`).
const TIME_TOL: f64 = 1e-9;

/// What lockstep did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LockstepCounters {
    pub steps: u64,
    pub windows: u64,
    /// Windows closed without every agent's answer (after [`STALL`]).
    pub stalls: u64,
    /// Broadcasts without a sending time (from a peer outside lockstep), placed at the
    /// window's start.
    pub untimed: u64,
    /// Malformed grants and answers.
    pub malformed: u64,
}

/// A broadcast held until its window closes.
#[derive(Debug)]
struct Held {
    time: Time,
    agent: AgentId,
    arrival: u64,
    key: String,
    bytes: Vec<u8>,
}

/// What the emulator must publish.
#[derive(Debug)]
pub enum Action {
    /// A new window: its deliveries (stamped with their times), then the grant.
    Window {
        deliveries: Vec<Delivery>,
        grant: WindowGrant,
    },
    /// The granted step has run.
    StepDone(StepDone),
}

/// The windows of lockstep (module doc).
#[derive(Debug)]
pub struct Windows {
    agents: Vec<AgentId>,
    step: Option<StepGrant>,
    /// The end of the open window and when it opened.
    open: Option<(Time, Instant)>,
    /// Shared time up to which every window has run.
    until: Time,
    poses: u64,
    received: BTreeMap<AgentId, u64>,
    delivered: BTreeMap<AgentId, u64>,
    answers: BTreeMap<AgentId, WindowDone>,
    held: Vec<Held>,
    arrivals: u64,
    counters: LockstepCounters,
}

impl Windows {
    /// The windows of a swarm of `agents`.
    pub fn new(mut agents: Vec<AgentId>) -> Self {
        agents.sort_unstable();
        agents.dedup();
        Self {
            agents,
            step: None,
            open: None,
            until: 0.0,
            poses: 0,
            received: BTreeMap::new(),
            delivered: BTreeMap::new(),
            answers: BTreeMap::new(),
            held: Vec::new(),
            arrivals: 0,
            counters: LockstepCounters::default(),
        }
    }

    pub fn counters(&self) -> LockstepCounters {
        self.counters
    }

    /// A sample on `sync/step`.
    pub fn on_step(&mut self, bytes: &[u8]) -> Result<(), MessageError> {
        let grant = messages::decode::<StepGrant>(bytes).inspect_err(|_| self.bad())?;
        grant.check().inspect_err(|_| self.bad())?;
        if self.step.is_none() && grant.until > self.until + TIME_TOL {
            self.until = self.until.max(grant.time);
            self.step = Some(grant);
            self.counters.steps += 1;
        }
        Ok(())
    }

    fn bad(&mut self) {
        self.counters.malformed += 1;
    }

    /// A sample on `world/pose/*` (counted: a step's windows open once its poses are in).
    pub fn on_pose(&mut self) {
        self.poses += 1;
    }

    /// A sample on `radio/<agent>/out` with the sending time of its attachment.
    pub fn on_radio_out(&mut self, agent: AgentId, time: Option<Time>, key: &str, bytes: Vec<u8>) {
        *self.received.entry(agent).or_default() += 1;
        let time = time.unwrap_or_else(|| {
            self.counters.untimed += 1;
            self.until
        });
        self.arrivals += 1;
        self.held.push(Held {
            time,
            agent,
            arrival: self.arrivals,
            key: key.to_string(),
            bytes,
        });
    }

    /// A sample on `sync/<agent>/done`.
    pub fn on_done(&mut self, agent: AgentId, bytes: &[u8]) -> Result<(), MessageError> {
        let done = messages::decode::<WindowDone>(bytes).inspect_err(|_| self.bad())?;
        done.check().inspect_err(|_| self.bad())?;
        self.answers.insert(agent, done);
        Ok(())
    }

    /// Whether `agent` has answered the window up to `until` and all the broadcasts it
    /// counts are in.
    fn answered(&self, agent: AgentId, until: Time) -> bool {
        self.answers.get(&agent).is_some_and(|d| {
            d.until >= until - TIME_TOL
                && self.received.get(&agent).copied().unwrap_or(0) >= d.broadcasts
        })
    }

    /// The agents the open window still waits for.
    pub fn missing(&self) -> Vec<AgentId> {
        let Some((until, _)) = self.open else {
            return Vec::new();
        };
        self.agents
            .iter()
            .copied()
            .filter(|&a| !self.answered(a, until))
            .collect()
    }

    /// When the open window stalls, if one is open.
    pub fn stall_at(&self) -> Option<Instant> {
        self.open.map(|(_, at)| at + STALL)
    }

    /// The next thing to publish, if any, at wall time `wall`: closes a complete (or
    /// stalled) window, putting its broadcasts on the air in time order, then opens the
    /// next window of the step or reports the step done.
    pub fn poll(&mut self, relay: &mut Relay, wall: Instant) -> Option<Action> {
        let step = self.step?;
        if let Some((until, opened)) = self.open {
            if !self.agents.iter().all(|&a| self.answered(a, until)) {
                if wall < opened + STALL {
                    return None;
                }
                self.counters.stalls += 1;
                warn!(until, missing = ?self.missing(), "lockstep window closed without every agent");
            }
            self.held.sort_by(|a, b| {
                a.time
                    .total_cmp(&b.time)
                    .then(a.agent.cmp(&b.agent))
                    .then(a.arrival.cmp(&b.arrival))
            });
            for h in self.held.drain(..) {
                relay.set_lockstep_time(h.time, Some(step.time));
                relay.on_radio_out(h.time, &h.key, &h.bytes);
            }
            self.until = until;
            self.open = None;
        }
        if self.until >= step.until - TIME_TOL {
            self.step = None;
            return Some(Action::StepDone(StepDone { until: step.until }));
        }
        if self.poses < step.poses {
            return None;
        }
        // The step's first window opens at its start (its samples are the agents'
        // instant); later ones at the next delivery or wake-up.
        let first = self.until <= step.time + TIME_TOL;
        let next_event = relay
            .next_delivery_time()
            .into_iter()
            .chain(self.answers.values().filter_map(|d| d.next_wake))
            .fold(f64::INFINITY, f64::min);
        let from = if first {
            step.time.max(self.until)
        } else {
            next_event.max(self.until)
        };
        if from >= step.until - TIME_TOL {
            self.until = step.until;
            self.step = None;
            return Some(Action::StepDone(StepDone { until: step.until }));
        }
        let until = (from + relay.min_latency().max(MIN_WINDOW)).min(step.until);
        relay.set_lockstep_time(from, Some(step.time));
        let mut deliveries = Vec::new();
        while let Some(d) = relay.next_delivery_time().filter(|&d| d < until) {
            if let Some(delivery) = relay.poll_delivery(d.max(from)) {
                *self.delivered.entry(delivery.to).or_default() += 1;
                deliveries.push(delivery);
            }
        }
        self.open = Some((until, wall));
        self.counters.windows += 1;
        Some(Action::Window {
            deliveries,
            grant: WindowGrant {
                from,
                until,
                poses: step.poses,
                sensed: step.sensed,
                deliveries: self.delivered.iter().map(|(&a, &n)| (a, n)).collect(),
            },
        })
    }
}

impl Relay {
    /// Runs the relay in lockstep with the world and the `agents` (module doc) until
    /// `shutdown` resolves; returns the final counters and lockstep's own.
    pub async fn run_lockstep(
        mut self,
        session: &Session,
        agents: Vec<AgentId>,
        shutdown: impl Future<Output = ()>,
    ) -> Result<(crate::CountersReport, LockstepCounters), RelayError> {
        let keys = self.keys().clone();
        let out_sub = session
            .declare_subscriber(keys.radio_out_all())
            .await
            .map_err(declare_err(keys.radio_out_all()))?;
        let pose_sub = session
            .declare_subscriber(keys.pose_all())
            .await
            .map_err(declare_err(keys.pose_all()))?;
        let step_sub = session
            .declare_subscriber(keys.sync_step())
            .await
            .map_err(declare_err(keys.sync_step()))?;
        let done_sub = session
            .declare_subscriber(keys.sync_done_all())
            .await
            .map_err(declare_err(keys.sync_done_all()))?;
        let counters_q = session
            .declare_queryable(keys.emulator_counters())
            .await
            .map_err(declare_err(keys.emulator_counters()))?;
        let grant_pub = session
            .declare_publisher(keys.sync_window())
            .express(true)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(declare_err(keys.sync_window()))?;
        let stepped_pub = session
            .declare_publisher(keys.sync_step_done())
            .express(true)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(declare_err(keys.sync_step_done()))?;
        info!(
            prefix = keys.prefix(),
            agents = agents.len(),
            "emulator relay running in lockstep"
        );

        let mut windows = Windows::new(agents);
        let mut publishers: BTreeMap<NodeId, Publisher<'static>> = BTreeMap::new();
        tokio::pin!(shutdown);
        loop {
            let timer = transport::sleep_until_opt(windows.stall_at());
            tokio::select! {
                () = &mut shutdown => break,
                Ok(sample) = step_sub.recv_async() => {
                    if let Err(e) = windows.on_step(&sample.payload().to_bytes()) {
                        warn!(error = %e, "lockstep step grant dropped");
                    }
                }
                Ok(sample) = pose_sub.recv_async() => {
                    windows.on_pose();
                    self.on_pose(sample.key_expr().as_str(), &sample.payload().to_bytes());
                }
                Ok(sample) = out_sub.recv_async() => {
                    let key = sample.key_expr().as_str();
                    match keys.agent_of(key) {
                        Some(agent) => {
                            let time = sample
                                .attachment()
                                .and_then(|a| messages::time_of_attachment(&a.to_bytes()));
                            windows.on_radio_out(agent, time, key, sample.payload().to_bytes().into_owned());
                        }
                        // Counted as the real-time relay counts it.
                        None => self.on_radio_out(0.0, key, &[]),
                    }
                }
                Ok(sample) = done_sub.recv_async() => {
                    if let Some(agent) = keys.agent_of(sample.key_expr().as_str())
                        && let Err(e) = windows.on_done(agent, &sample.payload().to_bytes())
                    {
                        warn!(agent, error = %e, "lockstep answer dropped");
                    }
                }
                Ok(query) = counters_q.recv_async() => {
                    let json = serde_json::to_string(&self.report()).unwrap_or_default();
                    if let Err(e) = query.reply(query.key_expr().clone(), json).await {
                        warn!(error = %e, "replying to a counters query");
                    }
                }
                () = timer => {}
                else => break,
            }
            while let Some(action) = windows.poll(&mut self, Instant::now()) {
                match action {
                    Action::Window { deliveries, grant } => {
                        for delivery in deliveries {
                            self.publish(session, &mut publishers, delivery, true).await;
                        }
                        if let Err(e) = grant_pub.put(messages::encode(&grant)).await {
                            warn!(error = %e, "publishing a lockstep window");
                        }
                    }
                    Action::StepDone(done) => {
                        if let Err(e) = stepped_pub.put(messages::encode(&done)).await {
                            warn!(error = %e, "publishing the end of a lockstep step");
                        }
                    }
                }
            }
        }
        let lockstep = windows.counters();
        info!(?lockstep, "emulator relay stopping");
        Ok((self.report(), lockstep))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::relay::RelayConfig;
    use geom::Vec3;
    use net_emulator::RadioConfig;
    use protocol::wire;
    use transport::messages::Pose;

    fn envelope(sender: u32, round: u16) -> Vec<u8> {
        wire::encode(&wire::Envelope {
            version: wire::FORMAT_VERSION,
            swarm: 5,
            sender,
            team: protocol::TeamId(1),
            epoch: 1,
            round,
            body: wire::Body::default(),
        })
        .unwrap()
    }

    /// Two agents 1 m apart; the radio's default latency is a fixed 2 ms.
    fn relay() -> Relay {
        let mut relay = Relay::new(RelayConfig {
            swarm_id: 5,
            radio: RadioConfig::default(),
            faults: vec![],
            seed: 1,
        })
        .unwrap();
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

    fn step(time: Time, until: Time) -> Vec<u8> {
        messages::encode(&StepGrant {
            time,
            until,
            poses: 2,
            sensed: 1,
        })
    }

    fn done(until: Time, broadcasts: u64, next_wake: Option<Time>) -> Vec<u8> {
        messages::encode(&WindowDone {
            until,
            broadcasts,
            next_wake,
        })
    }

    fn near(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    fn window(action: Option<Action>) -> (Vec<Delivery>, WindowGrant) {
        match action {
            Some(Action::Window { deliveries, grant }) => (deliveries, grant),
            other => panic!("expected a window, got {other:?}"),
        }
    }

    #[test]
    fn windows_last_one_latency_wait_for_every_answer_and_deliver_at_their_time() {
        let mut relay = relay();
        let keys = relay.keys().clone();
        let mut w = Windows::new(vec![1, 0]);
        let wall = Instant::now();
        assert!(w.poll(&mut relay, wall).is_none(), "no step granted");
        w.on_step(&step(0.0, 0.01)).unwrap();
        assert!(
            w.poll(&mut relay, wall).is_none(),
            "the step's poses are not in"
        );
        w.on_pose();
        w.on_pose();
        // The step's first window opens at its start and lasts the radio's latency.
        let (deliveries, grant) = window(w.poll(&mut relay, wall));
        assert!(deliveries.is_empty());
        assert_eq!((grant.from, grant.until), (0.0, 0.002));
        assert_eq!((grant.poses, grant.sensed), (2, 1));
        assert!(w.poll(&mut relay, wall).is_none(), "no answer yet");
        // Agent 0 broadcast at 1 ms, but its frame is not in when it answers.
        w.on_done(0, &done(0.002, 1, None)).unwrap();
        w.on_done(1, &done(0.002, 0, Some(0.0065))).unwrap();
        assert!(
            w.poll(&mut relay, wall).is_none(),
            "agent 0's broadcast is missing"
        );
        assert_eq!(w.missing(), vec![0]);
        w.on_radio_out(0, Some(0.001), &keys.radio_out(0), envelope(0, 1));
        // The next window opens at the next delivery, 1 ms + 2 ms, and carries it.
        let (deliveries, grant) = window(w.poll(&mut relay, wall));
        assert_eq!(deliveries.len(), 1);
        assert_eq!(deliveries[0].to, 1);
        assert!(near(deliveries[0].at, 0.003), "{:?}", deliveries[0].at);
        assert!(
            near(grant.from, 0.003) && near(grant.until, 0.005),
            "{grant:?}"
        );
        assert_eq!(grant.deliveries_to(1), 1);
        assert_eq!(grant.deliveries_to(0), 0);
        w.on_done(0, &done(grant.until, 1, None)).unwrap();
        w.on_done(1, &done(grant.until, 0, Some(0.0065))).unwrap();
        // Then at agent 1's wake-up, to the step's end at most.
        let (deliveries, grant) = window(w.poll(&mut relay, wall));
        assert!(deliveries.is_empty());
        assert!(
            near(grant.from, 0.0065) && near(grant.until, 0.0085),
            "{grant:?}"
        );
        w.on_done(0, &done(grant.until, 1, None)).unwrap();
        w.on_done(1, &done(grant.until, 0, None)).unwrap();
        // Nothing is due before the step's end: it is done.
        match w.poll(&mut relay, wall) {
            Some(Action::StepDone(d)) => assert_eq!(d.until, 0.01),
            other => panic!("expected the step's end, got {other:?}"),
        }
        assert!(w.poll(&mut relay, wall).is_none());
        let c = w.counters();
        assert_eq!((c.steps, c.windows, c.stalls), (1, 3, 0));
    }

    #[test]
    fn broadcasts_go_on_the_air_in_time_order_and_a_silent_agent_stalls_the_window() {
        let mut relay = relay();
        let keys = relay.keys().clone();
        let mut w = Windows::new(vec![0, 1]);
        let wall = Instant::now();
        w.on_step(&step(0.0, 0.01)).unwrap();
        w.on_pose();
        w.on_pose();
        window(w.poll(&mut relay, wall));
        // Arrival order is not sending order.
        w.on_radio_out(1, Some(0.0015), &keys.radio_out(1), envelope(1, 2));
        w.on_radio_out(0, Some(0.0005), &keys.radio_out(0), envelope(0, 1));
        w.on_done(0, &done(0.002, 1, None)).unwrap();
        assert!(
            w.poll(&mut relay, wall).is_none(),
            "agent 1 has not answered"
        );
        // After the stall the window closes without it.
        let (deliveries, _) = window(w.poll(&mut relay, wall + STALL));
        assert_eq!(w.counters().stalls, 1);
        // The next window carries both, the earlier broadcast's first.
        let times: Vec<(u32, f64)> = deliveries.iter().map(|d| (d.to, d.at)).collect();
        assert_eq!(times.len(), 2, "{times:?}");
        assert!(times[0].0 == 1 && near(times[0].1, 0.0025), "{times:?}");
        assert!(times[1].0 == 0 && near(times[1].1, 0.0035), "{times:?}");
        // Malformed grants and answers are counted, not taken.
        assert!(w.on_step(&[1, 2, 3]).is_err());
        assert!(w.on_done(0, &done(f64::NAN, 0, None)).is_err());
        assert_eq!(w.counters().malformed, 2);
    }
}
