//! The radio: from a broadcast to timed deliveries.

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeMap, BTreeSet, BinaryHeap, VecDeque};
use std::sync::Arc;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::NodeId;
use crate::config::{Latency, Loss, RadioConfig, RadioError};
use crate::counters::{Fate, RadioCounters};
use crate::fault::{Fault, FaultEvent, OneWayPartition, Partition, validate_faults};

/// A frame handed to its receiver.
#[derive(Debug, Clone, PartialEq)]
pub struct Delivery {
    /// Arrival time (s).
    pub at: f64,
    /// Sender.
    pub from: NodeId,
    /// Receiver.
    pub to: NodeId,
    /// The broadcast bytes, shared by all copies of one broadcast.
    pub bytes: Arc<[u8]>,
}

/// A scheduled copy; ordered by (arrival time, sequence number).
#[derive(Debug, Clone)]
struct InFlight {
    at: f64,
    seq: u64,
    from: NodeId,
    to: NodeId,
    bytes: Arc<[u8]>,
}

impl PartialEq for InFlight {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for InFlight {}

impl PartialOrd for InFlight {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for InFlight {
    fn cmp(&self, other: &Self) -> Ordering {
        self.at.total_cmp(&other.at).then(self.seq.cmp(&other.seq))
    }
}

/// State of one directed link.
#[derive(Debug, Clone, Default)]
struct Link {
    /// Gilbert-Elliott state: `true` is bad.
    bad: bool,
    /// End of transmission of every frame on the link not yet fully sent, oldest first.
    tx_ends: VecDeque<f64>,
}

/// The radio model; see the crate documentation for the pipeline a frame goes through.
#[derive(Debug, Clone)]
pub struct Radio {
    config: RadioConfig,
    /// Current random-loss model (the configured one until a `Loss` fault replaces it).
    loss: Loss,
    /// Current latency model (the configured one until a `Latency` fault replaces it).
    latency: Latency,
    /// Timeline sorted by time (stable: equal times keep their given order).
    timeline: Vec<FaultEvent>,
    /// Index of the first timeline event not yet applied.
    next_fault: usize,
    rng: ChaCha8Rng,
    crashed: BTreeSet<NodeId>,
    /// Crash intervals `[start, end)` per node (`end` infinite while crashed), to decide at a
    /// copy's arrival time whether its receiver was down then, however late it is polled.
    crash_history: BTreeMap<NodeId, Vec<(f64, f64)>>,
    /// Latest time passed in; live faults take effect at this time.
    clock: f64,
    partition: Option<Partition>,
    one_way: Option<OneWayPartition>,
    links: BTreeMap<(NodeId, NodeId), Link>,
    pending: BinaryHeap<Reverse<InFlight>>,
    next_seq: u64,
    counters: RadioCounters,
    /// Scratch buffer: the positions of the current broadcast, sorted by node.
    receivers: Vec<(NodeId, Vector3<f64>)>,
}

impl Radio {
    /// A radio with `config`, a fault timeline and the seed of its ChaCha8 generator.
    pub fn new(
        config: RadioConfig,
        faults: Vec<FaultEvent>,
        seed: u64,
    ) -> Result<Self, RadioError> {
        config.validate()?;
        validate_faults(&faults)?;
        let mut timeline = faults;
        timeline.sort_by(|a, b| a.at.total_cmp(&b.at));
        Ok(Radio {
            loss: config.loss,
            latency: config.latency,
            config,
            timeline,
            next_fault: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            crashed: BTreeSet::new(),
            crash_history: BTreeMap::new(),
            clock: f64::NEG_INFINITY,
            partition: None,
            one_way: None,
            links: BTreeMap::new(),
            pending: BinaryHeap::new(),
            next_seq: 0,
            counters: RadioCounters::default(),
            receivers: Vec::new(),
        })
    }

    /// The configuration the radio was built with.
    pub fn config(&self) -> &RadioConfig {
        &self.config
    }

    /// The random-loss model now in force.
    pub fn loss(&self) -> &Loss {
        &self.loss
    }

    /// The latency model now in force.
    pub fn latency(&self) -> &Latency {
        &self.latency
    }

    /// Broadcast by `from` at `now`; `positions` gives every node's true position now (nodes
    /// absent from it receive nothing and are not counted; for a node listed twice the first
    /// entry counts). Range is decided here, from these positions: a receiver that moves out of
    /// range during the latency still receives. A non-finite `now` is ignored (counted
    /// `rejected`).
    pub fn broadcast(
        &mut self,
        now: f64,
        from: NodeId,
        bytes: &[u8],
        positions: &[(NodeId, Vector3<f64>)],
    ) {
        if !now.is_finite() {
            self.counters.record(from, Fate::Rejected);
            return;
        }
        self.advance_faults(now);
        self.counters.record(from, Fate::Sent);

        let mut receivers = std::mem::take(&mut self.receivers);
        receivers.clear();
        receivers.extend_from_slice(positions);
        // Stable sort, so `dedup` keeps the first entry of a node listed twice; the receiver
        // order (and with it the order of random draws) does not depend on the slice order.
        receivers.sort_by_key(|(id, _)| *id);
        receivers.dedup_by_key(|(id, _)| *id);
        let origin = receivers
            .binary_search_by_key(&from, |(id, _)| *id)
            .ok()
            .map(|i| receivers[i].1);
        let tx_time = self
            .config
            .bandwidth_bps
            .map(|bps| bytes.len() as f64 * 8.0 / bps);
        let sender_crashed = self.crashed.contains(&from);
        let mut shared: Option<Arc<[u8]>> = None;

        for &(to, position) in &receivers {
            if to == from {
                continue;
            }
            let frame = Frame {
                now,
                from,
                to,
                origin,
                position,
                tx_time,
                sender_crashed,
            };
            self.attempt(&frame, bytes, &mut shared);
        }
        self.receivers = receivers;
    }

    /// One (broadcast, receiver) pair through the pipeline: crash, partition, range, loss band,
    /// random loss, duplication, link queue, latency.
    fn attempt(&mut self, f: &Frame, bytes: &[u8], shared: &mut Option<Arc<[u8]>>) {
        let to = f.to;
        self.counters.record(to, Fate::Attempt);
        if f.sender_crashed || self.crashed.contains(&to) {
            return self.counters.record(to, Fate::LostCrashed);
        }
        if let Some(partition) = &self.partition
            && !partition.same_group(f.from, to)
        {
            return self.counters.record(to, Fate::LostPartition);
        }
        if let Some(one_way) = &self.one_way
            && !one_way.passes(f.from, to)
        {
            return self.counters.record(to, Fate::LostPartition);
        }
        let Some(origin) = f.origin else {
            return self.counters.record(to, Fate::LostRange);
        };
        let distance = (f.position - origin).norm();
        // NaN distances (non-finite positions) count as out of range.
        let in_range = distance <= self.config.range;
        if !in_range {
            return self.counters.record(to, Fate::LostRange);
        }
        if let Some(band) = self.config.loss_band
            && distance > band.inner
        {
            let p = (distance - band.inner) / (self.config.range - band.inner);
            if self.rng.random::<f64>() < p {
                return self.counters.record(to, Fate::LostRange);
            }
        }
        if let Some(fate) = self.channel_loss(f.from, to) {
            return self.counters.record(to, fate);
        }
        let mut copies = 1;
        if self.config.duplication > 0.0 && self.rng.random::<f64>() < self.config.duplication {
            copies = 2;
            self.counters.record(to, Fate::Duplicated);
        }
        for _ in 0..copies {
            let departs = match f.tx_time {
                Some(tx_time) => match self.enqueue(f.from, to, f.now, tx_time) {
                    Some(end) => end,
                    None => {
                        self.counters.record(to, Fate::DroppedQueue);
                        continue;
                    }
                },
                None => f.now,
            };
            let at = departs + sample_latency(&self.latency, &mut self.rng);
            let bytes = shared.get_or_insert_with(|| Arc::from(bytes)).clone();
            self.pending.push(Reverse(InFlight {
                at,
                seq: self.next_seq,
                from: f.from,
                to,
                bytes,
            }));
            self.next_seq += 1;
            self.counters.record(to, Fate::Scheduled);
        }
    }

    /// Random loss on the directed link `from -> to`; `Some(fate)` if the frame is lost.
    fn channel_loss(&mut self, from: NodeId, to: NodeId) -> Option<Fate> {
        match self.loss {
            Loss::None => None,
            Loss::Bernoulli { p } => (self.rng.random::<f64>() < p).then_some(Fate::LostRandom),
            Loss::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good,
                loss_bad,
            } => {
                let link = self.links.entry((from, to)).or_default();
                let bad = link.bad;
                // Two draws per frame, always in this order: loss in the current state, then
                // the state transition for the next frame.
                let lost = self.rng.random::<f64>() < if bad { loss_bad } else { loss_good };
                let flip =
                    self.rng.random::<f64>() < if bad { p_bad_to_good } else { p_good_to_bad };
                if flip {
                    link.bad = !bad;
                }
                match (lost, bad) {
                    (false, _) => None,
                    (true, false) => Some(Fate::LostRandom),
                    (true, true) => Some(Fate::LostBurst),
                }
            }
        }
    }

    /// FIFO transmission on the directed link: the end of transmission of the new frame, or
    /// `None` if `queue_limit` frames are still waiting or on the air.
    fn enqueue(&mut self, from: NodeId, to: NodeId, now: f64, tx_time: f64) -> Option<f64> {
        let link = self.links.entry((from, to)).or_default();
        while link.tx_ends.front().is_some_and(|&end| end <= now) {
            link.tx_ends.pop_front();
        }
        if link.tx_ends.len() >= self.config.queue_limit {
            return None;
        }
        let start = link.tx_ends.back().map_or(now, |&end| end.max(now));
        let end = start + tx_time;
        link.tx_ends.push_back(end);
        Some(end)
    }

    /// The next delivery due at or before `now`, in (time, sequence) order. A copy whose
    /// receiver is crashed at its arrival time is dropped (counted `lost_crashed`); this is
    /// decided from the crash intervals, so polling late gives the same result as polling at
    /// every instant.
    pub fn poll_delivery(&mut self, now: f64) -> Option<Delivery> {
        self.advance_faults(now);
        loop {
            match self.pending.peek() {
                Some(Reverse(next)) if next.at <= now => {}
                _ => return None,
            }
            let Reverse(copy) = self.pending.pop()?;
            if self.was_crashed_at(copy.to, copy.at) {
                self.counters.record(copy.to, Fate::CrashedOnArrival);
                continue;
            }
            self.counters.record(copy.to, Fate::Delivered);
            return Some(Delivery {
                at: copy.at,
                from: copy.from,
                to: copy.to,
                bytes: copy.bytes,
            });
        }
    }

    fn was_crashed_at(&self, node: NodeId, t: f64) -> bool {
        self.crash_history
            .get(&node)
            .is_some_and(|intervals| intervals.iter().any(|&(start, end)| start <= t && t < end))
    }

    /// Arrival time of the next scheduled copy (it may still be dropped if its receiver is
    /// crashed by then).
    pub fn next_delivery_time(&self) -> Option<f64> {
        self.pending.peek().map(|Reverse(next)| next.at)
    }

    /// Copies scheduled and not yet delivered or dropped.
    pub fn in_flight(&self) -> usize {
        self.pending.len()
    }

    /// Time of the next timeline event not yet applied.
    pub fn next_fault_time(&self) -> Option<f64> {
        self.timeline.get(self.next_fault).map(|e| e.at)
    }

    /// Applies the timeline events with `at <= now`, in time order, each at its own time (also
    /// called by `broadcast` and `poll_delivery`).
    pub fn advance_faults(&mut self, now: f64) {
        while let Some(event) = self.timeline.get(self.next_fault) {
            // `at` is finite (validated); a NaN `now` applies nothing.
            let due = event.at <= now;
            if !due {
                break;
            }
            let (at, fault) = (event.at, event.fault.clone());
            self.next_fault += 1;
            self.apply_fault_at(at, &fault);
        }
        self.observe(now);
    }

    /// Advances the radio's clock (never backwards, never to a non-finite time).
    fn observe(&mut self, now: f64) {
        if now.is_finite() && now > self.clock {
            self.clock = now;
        }
    }

    /// Applies one fault now, at the latest time passed in (live injection).
    pub fn apply_fault(&mut self, fault: &Fault) {
        self.apply_fault_at(self.clock, fault);
    }

    fn apply_fault_at(&mut self, at: f64, fault: &Fault) {
        match fault {
            Fault::Partition { groups } => self.partition = Some(Partition::new(groups)),
            Fault::OneWayPartition { groups } => {
                self.one_way = Some(OneWayPartition::new(groups));
            }
            Fault::Heal => self.heal(),
            Fault::Loss { p } => self.set_loss(*p),
            Fault::Latency { latency } => self.latency = *latency,
            Fault::Crash { node } => self.crash_at(at, *node),
            Fault::Restart { node } => self.restart_at(at, *node),
        }
    }

    fn crash_at(&mut self, at: f64, node: NodeId) {
        if self.crashed.insert(node) {
            self.crash_history
                .entry(node)
                .or_default()
                .push((at, f64::INFINITY));
        }
    }

    fn restart_at(&mut self, at: f64, node: NodeId) {
        if !self.crashed.remove(&node) {
            return;
        }
        let horizon = self
            .next_delivery_time()
            .map_or(self.clock, |t| t.min(self.clock));
        if let Some(intervals) = self.crash_history.get_mut(&node) {
            if let Some(last) = intervals.last_mut() {
                last.1 = at;
            }
            // Intervals over before every pending and every future arrival no longer matter.
            intervals.retain(|&(_, end)| end > horizon);
        }
    }

    /// Whether `node` is crashed now.
    pub fn is_crashed(&self, node: NodeId) -> bool {
        self.crashed.contains(&node)
    }

    /// Whether a frame from `a` to `b` sent now would pass the crash and partition checks
    /// (range and loss still apply).
    pub fn can_talk(&self, a: NodeId, b: NodeId) -> bool {
        !self.crashed.contains(&a)
            && !self.crashed.contains(&b)
            && self.partition.as_ref().is_none_or(|p| p.same_group(a, b))
            && self.one_way.as_ref().is_none_or(|p| p.passes(a, b))
    }

    /// Counters of every fate, in total and per node.
    pub fn counters(&self) -> &RadioCounters {
        &self.counters
    }

    /// Only same-group pairs talk from now on; unlisted nodes together form one more group. A
    /// node listed twice keeps its first group (the timeline rejects that instead).
    pub fn set_partition(&mut self, groups: Vec<Vec<NodeId>>) {
        self.partition = Some(Partition::new(&groups));
    }

    /// Removes the partition and the one-way partition.
    pub fn heal(&mut self) {
        self.partition = None;
        self.one_way = None;
    }

    /// Replaces the random-loss model by Bernoulli loss `p`, clamped to `[0, 1]`; a NaN `p`
    /// leaves the model unchanged.
    pub fn set_loss(&mut self, p: f64) {
        if !p.is_nan() {
            self.loss = Loss::Bernoulli {
                p: p.clamp(0.0, 1.0),
            };
        }
    }

    /// From the latest time passed in, `node` neither sends nor receives until restarted;
    /// copies to it arriving meanwhile are dropped. Frames it has already sent are on their way
    /// and still arrive.
    pub fn crash(&mut self, node: NodeId) {
        self.crash_at(self.clock, node);
    }

    /// From the latest time passed in, `node` sends and receives again (its links keep their
    /// queue and loss state). Copies sent to it before the crash and arriving after the restart
    /// are delivered.
    pub fn restart(&mut self, node: NodeId) {
        self.restart_at(self.clock, node);
    }
}

/// What one attempt needs to know about its broadcast.
struct Frame {
    now: f64,
    from: NodeId,
    to: NodeId,
    origin: Option<Vector3<f64>>,
    position: Vector3<f64>,
    tx_time: Option<f64>,
    sender_crashed: bool,
}

/// One latency draw (s): fixed uses no random number, uniform one, normal two (Box-Muller).
fn sample_latency(latency: &Latency, rng: &mut ChaCha8Rng) -> f64 {
    match *latency {
        Latency::Fixed { s } => s,
        Latency::Uniform { lo, hi } => (lo + (hi - lo) * rng.random::<f64>()).min(hi),
        Latency::Normal { mean, std } => {
            let u1: f64 = rng.random();
            let u2: f64 = rng.random();
            // 1 - u1 lies in (0, 1], so the logarithm is finite.
            let z = (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            (mean + std * z).max(0.0)
        }
    }
}
