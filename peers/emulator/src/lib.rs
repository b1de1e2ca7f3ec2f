//! The radio emulator as a Zenoh peer (design: "Radio overlay for the emulator").
//!
//! In emulated mode every agent publishes its broadcasts on `radio/<id>/out` and listens
//! only on `radio/<id>/in`. The relay subscribes to every `out`, to the true poses
//! (`world/pose/*`, extrapolated with their velocities between two poses) and to the simulator's clock (`world/clock`), runs each broadcast
//! through the same [`net_emulator::Radio`] the in-process simulator uses (range on the
//! true positions, latency, loss, duplication, bandwidth, partitions, crashes, the
//! scenario's fault timeline) and publishes every delivery on the receiver's `in` at its
//! delivery time. It answers the radio's counters as JSON on `emulator/counters` and
//! takes live faults ([`transport::messages::FaultCommand`]) on `emulator/fault`.
//!
//! # Time
//!
//! The time base is the simulator's clock: between two `world/clock` samples it is
//! extrapolated at the clock's scale from the wall time of the last one. Before the first
//! clock sample it stands at zero: nothing is delivered and no fault of the timeline
//! applies until the world runs (the world holds its clock until every agent is alive,
//! and a provisional wall-clock time would hold every early broadcast back by that
//! wait). It never goes backwards: a clock behind the relay's time holds it until the
//! clock catches up.
//!
//! # What is dropped
//!
//! A payload on `radio/<id>/out` is relayed only if `<id>` is a number, the payload is at
//! most [`protocol::wire::MAX_MESSAGE_BYTES`], decodes as an envelope of this swarm and
//! names `<id>` as its sender; anything else is counted in [`RelayCounters`] and dropped,
//! so a rogue publisher changes nothing. Malformed poses, clocks and queries are counted
//! and dropped likewise.

//!
//! # Lockstep
//!
//! With `--lockstep` the relay is the clock of the agents instead: it runs each motion
//! step the world grants as windows of shared time ([`lockstep`], `transport::lockstep`),
//! so that a run decides the same whatever the host's load.

pub mod lockstep;
mod relay;

pub use relay::{
    CountersReport, FaultRejected, Relay, RelayConfig, RelayCounters, RelayError, fault_of,
};
