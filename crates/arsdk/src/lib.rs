//! Parrot ARSDK3 for the Bebop 2, sans-IO: nothing here opens a socket or reads a clock.
//!
//! - [`discovery`]: the JSON handshake on TCP 44444 that tells the drone where to send
//!   (our d2c port) and tells us where to send (its c2d port).
//! - [`frame`]: ARNetworkAL frames (7-byte header) and a decoder over one datagram.
//! - [`network`]: the ARNetwork buffers: sequence numbers, acknowledgements and
//!   retransmission, ping/pong, duplicate suppression.
//! - [`command`]: the ardrone3/common commands a controller sends and the states it
//!   reads, with the ids and argument layouts of Parrot's `ardrone3.xml`/`common.xml`.

pub mod command;
pub mod discovery;
pub mod frame;
pub mod network;

pub use command::{Command, CommandError, CommandId, FlyingState, Pcmd, State, StateMessage};
pub use discovery::{ConnectionRequest, ConnectionResponse, DiscoveryError};
pub use frame::{DataType, Frame, FrameError, Frames};
pub use network::{Network, NetworkConfig, NetworkCounters, OutBuffer, Received};
