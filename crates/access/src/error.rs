//! What can go wrong with credentials, with the file or value that was wrong.

use std::path::PathBuf;

use thiserror::Error;

use crate::{Identity, IdentityError};

#[derive(Debug, Error)]
pub enum AccessError {
    #[error("{path}: missing (make the credentials with `swarm keys`)")]
    Missing { path: PathBuf },
    #[error("reading {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("writing {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} already holds credentials; pass --force to replace them")]
    Exists { path: PathBuf },
    #[error("{path}: {reason}")]
    BadFile { path: PathBuf, reason: String },
    #[error("{path}: bad key: {reason}")]
    BadKey { path: PathBuf, reason: String },
    #[error(transparent)]
    BadIdentity(#[from] IdentityError),
    #[error("{who} has no key in {path}")]
    NotInRoster { who: Identity, path: PathBuf },
    #[error("{who} is not a subject of the access-control list {path}")]
    NotInAcl { who: Identity, path: PathBuf },
    #[error("gateway {id} has no agent {id} in the swarm")]
    UnknownGateway { id: u32 },
    #[error("agent {id} appears twice")]
    DuplicateAgent { id: u32 },
    #[error("the certificate of {who}: {reason}")]
    Certificate { who: String, reason: String },
    #[error("no randomness from the operating system: {reason}")]
    Random { reason: String },
    #[error("zenoh config key {key}: {reason}")]
    Config { key: String, reason: String },
    #[error(
        "zenoh config key {key} has the endpoint {endpoint}, not TLS: a closed swarm listens and connects on tls/ only"
    )]
    PlainEndpoint { key: &'static str, endpoint: String },
}
