//! The hardware gateway: one real vehicle behind one agent (design: "peers/gateway").
//!
//! It subscribes to the agent's setpoints and the operator's emergency keys, flies the
//! vehicle through its autopilot (PX4 or ArduPilot over MAVLink; a Parrot Bebop 2 over
//! ARSDK3, [`bebop`]), and publishes the vehicle's pose as `world/pose/<agent>` and its
//! own health as `gateway/<agent>/state`. The safety logic ([`safety`]) and the vehicle
//! sessions ([`autopilot::vehicle`], [`bebop::session`]) are sans-IO state machines,
//! driven with a fake clock in the tests and by the tokio loop of [`run`] in flight. It decides nothing about the formation: the agent does.

pub mod autopilot;
pub mod bebop;
pub mod config;
pub mod frames;
pub mod messages;
pub mod natnet_source;
pub mod run;
pub mod safety;
