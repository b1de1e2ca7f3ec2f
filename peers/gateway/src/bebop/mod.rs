//! A Parrot Bebop 2 behind the gateway, over its native protocol (crate `arsdk`): the
//! velocity loop that turns the safety core's commands into PCMD ([`control`]), the
//! sans-IO session ([`session`]) and the tokio loop around it ([`drive_bebop`]).

pub mod control;
pub mod drive;
pub mod session;

pub use drive::{bind_d2c, drive_bebop};
