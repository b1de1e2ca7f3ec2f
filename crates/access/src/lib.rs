//! The swarm's credentials and what they allow (design: "Key expressions"; README: "A
//! closed swarm").
//!
//! Every process of a swarm is a Zenoh peer with an [`Identity`] (`agent-3`, `world`,
//! `emulator`, `gateway-3`, `operator`). This crate makes and reads what proves an
//! identity and what it may do:
//!
//! - a certificate authority and, per identity, a TLS certificate whose common name is the
//!   identity ([`pki`]): Zenoh's mutual TLS admits only peers holding one;
//! - per identity, an ed25519 key that signs its messages, and the roster of every
//!   identity's public key ([`signing`], [`Keyring`]);
//! - the access-control list, generated from the scenario's agents, that says which
//!   identity may publish, subscribe, query or answer on which key ([`acl`]);
//! - the credentials directory that `swarm keys` writes ([`credentials`]) and the one call
//!   that turns a Zenoh configuration into a closed one ([`apply`]).
//!
//! It does not sign or verify messages (the transport does, with the keys loaded here),
//! it does not open sessions, and it holds no key in memory longer than a call.

pub mod acl;
pub mod apply;
pub mod credentials;
mod error;
mod identity;
pub mod pki;
pub mod signing;

pub use acl::{AccessControl, acl_config};
pub use apply::apply;
pub use credentials::{CredentialsOptions, Swarm, TempCredentials, Written, write_credentials};
pub use error::AccessError;
pub use identity::{Identity, IdentityError};
pub use signing::{Keyring, load_signing_key};

/// The file names of a credentials directory (`swarm keys --out DIR`).
pub mod layout {
    use std::path::{Path, PathBuf};

    use crate::Identity;

    /// The CA's certificate: every peer trusts it.
    pub const CA_CERT: &str = "ca.pem";
    /// The CA's private key: only `swarm keys` needs it; keep it off the drones.
    pub const CA_KEY: &str = "ca.key";
    /// Every identity's public signing key and the swarm id.
    pub const ROSTER: &str = "roster.toml";
    /// Zenoh's `access_control` section, shared by every peer.
    pub const ACL: &str = "acl.json5";
    /// An identity's certificate (in its own directory).
    pub const CERT: &str = "cert.pem";
    /// An identity's TLS private key (PKCS#8 PEM).
    pub const KEY: &str = "key.pem";
    /// An identity's ed25519 message-signing key (hex).
    pub const SIGNING_KEY: &str = "signing.key";

    /// `DIR/<identity>/`.
    pub fn identity_dir(dir: &Path, who: &Identity) -> PathBuf {
        dir.join(who.to_string())
    }
}
