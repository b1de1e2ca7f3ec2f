//! The radio model of the swarm: for a message broadcast at time `t` by node `a`, it decides
//! which nodes receive it and when. It models range (unit disk of radius `r_C` on true
//! positions, optionally with a loss band towards the edge), latency with jitter, random loss
//! (Bernoulli or Gilbert-Elliott bursts per directed link), duplication, per-link bandwidth with
//! FIFO queues, partitions (both ways or one way) and crashed nodes, from a fault timeline or
//! injected live, and it counts the fate of every frame. The same library serves the in-process deterministic
//! simulator and the emulator peer that relays agent traffic, so a fault experiment means the
//! same thing in both. It does no I/O, reads no clock and starts no threads: time is passed in,
//! and all randomness comes from one ChaCha8 generator seeded by the caller. It does not model
//! packets below the message level (fragmentation, MAC contention, interference between
//! links): each directed link is independent.
//!
//! # The pipeline of a broadcast
//!
//! At `broadcast(now, from, ..)` the timeline faults due by `now` are applied, then every node
//! of `positions` other than the sender is an *attempt*, taken in ascending node order, and goes
//! through these steps; the first that fails decides its fate:
//!
//! 1. sender or receiver crashed → `lost_crashed`;
//! 2. different partition groups, or a one-way partition keeps the sender's frames within a
//!    group the receiver is not in → `lost_partition` (a partition lists groups; all nodes not
//!    listed together form one further group);
//! 3. distance from the true positions at send time `> range` (or sender without a position)
//!    → `lost_range`; a receiver at exactly `range` is in range; with a loss band, loss rises
//!    linearly from 0 at `inner` to 1 at `range` (so a band makes the edge itself lossy), also
//!    `lost_range`;
//! 4. random loss of the directed link → `lost_random`, or `lost_burst` in the Gilbert-Elliott
//!    bad state;
//! 5. duplication: with probability `duplication` a second copy (`duplicated`);
//! 6. each copy enters the directed link's FIFO queue (only with `bandwidth_bps`): it is sent
//!    when the previous frame has left and occupies the link for `size * 8 / bandwidth_bps`; if
//!    `queue_limit` frames are still queued or on the air it is dropped (`dropped_queue`);
//! 7. each copy arrives one latency draw after leaving the queue (from the latency model in
//!    force at send time: the configured one, or the last `Latency` fault's), and is delivered
//!    by `poll_delivery` unless its receiver is crashed at that time (`lost_crashed`).
//!
//! The order follows Linux netem (loss, duplication, queue limit, delay). Lost frames take no
//! air time. Range and partition are decided at send time: a receiver moving out of range or
//! into another group during the latency still receives. Crashes are also checked at arrival:
//! the radio keeps each node's crash intervals, so a copy is dropped exactly when its receiver
//! was down at its arrival time, however late it is polled. Timeline faults take effect at
//! their own time; live faults (`set_partition`, `heal`, `set_loss`, `crash`, `restart`,
//! `apply_fault`) at the latest time passed to the radio. Reordering comes only from latency
//! jitter (there is no separate reordering probability): two frames on one link swap when the
//! later one draws a latency shorter by more than the gap between them.
//!
//! # Determinism
//!
//! Identical configuration, timeline, seed and call sequence give identical deliveries. Random
//! numbers are drawn in a fixed order (attempts by ascending receiver; per attempt: loss band,
//! loss, duplication, latency per copy, each only when that step is reached and configured), and
//! deliveries come out in (arrival time, sequence number) order, the sequence number counting
//! scheduled copies. Callers should pass non-decreasing times.

mod config;
mod counters;
mod fault;
mod radio;

pub use config::{Latency, Loss, LossBand, RadioConfig, RadioError};
pub use counters::{Counters, RadioCounters};
pub use fault::{Fault, FaultEvent};
pub use radio::{Delivery, Radio};

/// Identifier of a node (an agent's radio).
pub type NodeId = u32;
