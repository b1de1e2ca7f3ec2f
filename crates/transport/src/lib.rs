//! The Zenoh binding of the formation swarm (design: "Radio overlay", "Key expressions").
//!
//! Every drone's agent, the simulated world and the radio emulator are Zenoh peers — no
//! router, no broker. This crate owns what they share: every key expression
//! ([`keys`]), the messages of the world and the command channel ([`messages`]; the
//! radio carries the protocol crate's own envelope, untouched), opening sessions from
//! the JSON5 configurations in `configs/zenoh/` with command-line endpoint overrides
//! ([`session`]), one agent's configuration from a scenario file as the embedded
//! simulator builds it ([`scenario`]), and the async [`driver`] that runs one sans-IO
//! [`protocol::Agent`] and its local planner on tokio.
//!
//! It does not decide anything about the method: the agent does. It does not model the
//! radio: in emulated mode the `net-emulator` peer does, on hardware the real radio.

pub mod driver;
pub mod keys;
pub mod messages;
pub mod scenario;
pub mod session;

pub use driver::{ClockSource, Driver, DriverConfig, DriverError, DriverStats, RadioMode};
pub use scenario::{AgentSetup, SetupError, agent_setup};
pub use session::{SessionError, SessionOverrides};
