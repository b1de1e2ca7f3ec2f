//! What can go wrong in a run, with the value or the path that was wrong.

use std::path::PathBuf;
use std::process::ExitStatus;
use std::time::Duration;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum LaunchError {
    #[error("lockstep is for open swarms: its sync/ keys are not in the access-control list")]
    LockstepClosed,
    #[error(
        "lockstep needs a positive radio latency: a frame must not arrive in the window it \
         was sent in"
    )]
    LockstepLatency,
    #[error("time scale {0} must be a positive number")]
    TimeScale(f64),
    #[error("radio latency {0} must be a finite number of seconds, at least 0")]
    RadioLatency(f64),
    #[error("pose rate {0} must be a positive number of poses per second")]
    PoseRate(f64),
    #[error("zenoh config {} not found", .0.display())]
    ZenohConfig(PathBuf),
    #[error("locating the swarm executable")]
    CurrentExe(#[source] std::io::Error),
    #[error("{} not found next to {} (build the workspace: cargo build --release --workspace)", .path.display(), .beside.display())]
    MissingBinary { path: PathBuf, beside: PathBuf },
    #[error("{what} {}", .path.display())]
    Io {
        /// What was being done, e.g. `cannot create`.
        what: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("finding a free port")]
    FreePort(#[source] std::io::Error),
    #[error("starting {name} ({command})")]
    Spawn {
        name: String,
        command: String,
        #[source]
        source: std::io::Error,
    },
    #[error("no Zenoh session to the world at {endpoint}")]
    Session {
        endpoint: String,
        #[source]
        source: transport::SessionError,
    },
    #[error("no Zenoh session to the world at {endpoint} within {within:?}")]
    SessionTimeout { endpoint: String, within: Duration },
    #[error("declaring {key}: {reason}")]
    Declare { key: String, reason: String },
    #[error("the emulator exited at start ({0})")]
    EmulatorExited(ExitStatus),
    #[error("the emulator did not answer within {0:?}")]
    EmulatorSilent(Duration),
    #[error("waiting for the world")]
    WorldWait(#[source] std::io::Error),
    #[error("the world did not finish within {0:?}")]
    WorldTimeout(Duration),
    #[error("the world exited with {status}; see {}", .log.display())]
    WorldFailed { status: ExitStatus, log: PathBuf },
    #[error("the world wrote no record {}", .path.display())]
    NoRecord {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("reading {}", .path.display())]
    Record {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("writing {}", .path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("interrupted")]
    Interrupted,
}
