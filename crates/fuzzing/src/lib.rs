//! One plain function per decoder of bytes that come from outside the process: the radio
//! wire envelope, the sealed frame around it, the world and command messages, the gateway's own messages, the
//! scenario, agent and gateway files, the gateway's MAVLink link, its Bebop's ARSDK3 datagrams and NatNet motion capture. Each takes any byte
//! string and must return normally: a decoder's error is an answer, a panic, an abort, an
//! endless loop or an unbounded allocation is a bug.
//!
//! The coverage-guided targets in `fuzz/` (cargo-fuzz, nightly) are three-line wrappers
//! around these functions; on stable, `tests/corpus.rs` runs every file of the seed corpora
//! and of the regressions through them, so the targets are exercised in every test run.
//! Where a decoder promises more than "no panic", the function checks it: what decodes
//! re-encodes and decodes to the same value, a validated file builds its drones'
//! configurations, the gateway's commands stay finite and inside the geofence.
//!
//! It deliberately tests nothing else: the decoders' behaviour on valid input is tested
//! beside them.

mod bebop;
mod files;
mod gateway;
mod messages;
mod mocap;
mod sealed;
pub mod seeds;
mod wire;

pub use bebop::bebop_datagram;
pub use files::{agent_file, gateway_file, scenario_file};
pub use gateway::{gateway_inputs, gateway_mavlink};
pub use messages::{world_message_decodes, world_messages};
pub use mocap::natnet_datagram;
pub use sealed::sealed_frame;
pub use wire::{agent_message, wire_envelope};

/// A target's function: any bytes, no panic.
pub type Target = fn(&[u8]);

/// Every target: its name (the directory of its corpus and regressions, and the name of
/// its fuzz target) and its function.
pub const TARGETS: &[(&str, Target)] = &[
    ("wire_envelope", wire_envelope),
    ("agent_message", agent_message),
    ("world_messages", world_messages),
    ("scenario_file", scenario_file),
    ("agent_file", agent_file),
    ("gateway_file", gateway_file),
    ("gateway_inputs", gateway_inputs),
    ("gateway_mavlink", gateway_mavlink),
    ("natnet_datagram", natnet_datagram),
    ("bebop_datagram", bebop_datagram),
    ("sealed_frame", sealed_frame),
];
