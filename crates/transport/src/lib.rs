//! The Zenoh binding of the formation swarm (design: "Radio overlay", "Key expressions").
//!
//! Every drone's agent, the simulated world and the radio emulator are Zenoh peers — no
//! router, no broker. This crate owns what they share: every key expression
//! ([`keys`]), the messages of the world and the command channel ([`messages`]; the
//! radio carries the protocol crate's own envelope, untouched), opening sessions from
//! the JSON5 configurations in `configs/zenoh/` with command-line endpoint overrides
//! ([`session`]), the [`shell`] that turns samples into inputs of one drone's sans-IO
//! `onboard` core and its outputs into publications, and the async [`driver`] that
//! runs that shell on tokio, in real time or in [`lockstep`] with the world.
//!
//! It does not decide anything about the method: the agent does. It does not model the
//! radio: in emulated mode the `net-emulator` peer does, on hardware the real radio.

pub mod driver;
pub mod keys;
pub mod lockstep;
pub mod messages;
pub mod seals;
pub mod session;
pub mod shell;

pub use driver::{ClockSource, Driver, DriverConfig, DriverError, sleep_until_opt, swarm_time};
pub use session::{SessionError, SessionOverrides};
pub use shell::{DriverStats, Publication, RadioMode, Seals, Shell};

/// Logs of a peer binary to standard error, filtered by `RUST_LOG` (default: info, and
/// Zenoh's own at warn).
pub fn init_logging() {
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        // Plain text when the log goes to a file (`swarm run --zenoh` keeps them).
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .init();
}

/// Resolves on Ctrl-C (SIGINT) or SIGTERM: how every peer binary and `swarm run --zenoh`
/// learn that they should close their Zenoh session and stop.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT"),
                    _ = term.recv() => tracing::info!("SIGTERM"),
                }
                return;
            }
            Err(e) => tracing::warn!(error = %e, "cannot watch SIGTERM; only SIGINT stops"),
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}
