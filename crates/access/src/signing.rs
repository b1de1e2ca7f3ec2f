//! Message-signing keys: one ed25519 key per identity, and the roster of their public
//! halves that every peer loads to verify the others.
//!
//! File formats:
//!
//! - `DIR/<identity>/signing.key`: the 32-byte ed25519 secret key (RFC 8032's seed) as 64
//!   hexadecimal digits and a newline; mode 0600.
//! - `DIR/roster.toml`: the swarm id and every identity's 32-byte public key in hex:
//!
//!   ```toml
//!   swarm_id = 1
//!
//!   [keys]
//!   agent-0 = "3d4017c3e843895a92b70aa74d1b7ebc9c982ccf2ec4968cc0cd55f12af4660c"
//!   world = "..."
//!   ```

use std::collections::BTreeMap;
use std::path::Path;

use ed25519_dalek::{SigningKey, VerifyingKey};
use serde::{Deserialize, Serialize};

use crate::{AccessError, Identity, layout};

/// Every identity's public signing key, as read from `DIR/roster.toml`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keyring {
    swarm_id: u32,
    keys: BTreeMap<Identity, VerifyingKey>,
}

/// `roster.toml` as written.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RosterFile {
    pub swarm_id: u32,
    pub keys: BTreeMap<String, String>,
}

impl Keyring {
    /// Reads `DIR/roster.toml`.
    pub fn load(dir: &Path) -> Result<Keyring, AccessError> {
        let path = dir.join(layout::ROSTER);
        let text = read_text(&path)?;
        Self::from_toml_str(&text).map_err(|reason| AccessError::BadFile { path, reason })
    }

    fn from_toml_str(text: &str) -> Result<Keyring, String> {
        let file: RosterFile = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut keys = BTreeMap::new();
        for (name, hex) in &file.keys {
            let who: Identity = name.parse().map_err(|e| format!("keys: {e}"))?;
            let bytes =
                decode_hex32(hex).ok_or_else(|| format!("keys.{name}: not 64 hex digits"))?;
            let key = VerifyingKey::from_bytes(&bytes)
                .map_err(|e| format!("keys.{name}: not an ed25519 public key: {e}"))?;
            keys.insert(who, key);
        }
        Ok(Keyring {
            swarm_id: file.swarm_id,
            keys,
        })
    }

    /// A keyring of the given keys (for tests and for the writer).
    pub fn new(swarm_id: u32, keys: impl IntoIterator<Item = (Identity, VerifyingKey)>) -> Self {
        Self {
            swarm_id,
            keys: keys.into_iter().collect(),
        }
    }

    /// The swarm these keys belong to.
    pub fn swarm_id(&self) -> u32 {
        self.swarm_id
    }

    /// The public signing key of `who`, if it is in the roster.
    pub fn get(&self, who: &Identity) -> Option<&VerifyingKey> {
        self.keys.get(who)
    }

    /// Every identity and its key, in identity order.
    pub fn iter(&self) -> impl Iterator<Item = (&Identity, &VerifyingKey)> {
        self.keys.iter()
    }

    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// `roster.toml`'s text.
    pub(crate) fn to_toml_string(&self) -> String {
        let file = RosterFile {
            swarm_id: self.swarm_id,
            keys: self
                .keys
                .iter()
                .map(|(who, key)| (who.to_string(), encode_hex(key.as_bytes())))
                .collect(),
        };
        // Serialising a map of strings and an integer cannot fail.
        toml::to_string(&file).unwrap_or_default()
    }
}

/// Reads the signing key of `who` from `DIR/<identity>/signing.key`.
pub fn load_signing_key(dir: &Path, who: &Identity) -> Result<SigningKey, AccessError> {
    let path = layout::identity_dir(dir, who).join(layout::SIGNING_KEY);
    let text = read_text(&path)?;
    let seed = decode_hex32(text.trim()).ok_or_else(|| AccessError::BadKey {
        path: path.clone(),
        reason: "not 64 hex digits".into(),
    })?;
    Ok(SigningKey::from_bytes(&seed))
}

/// A fresh signing key from the operating system's randomness (an ed25519 secret key is
/// 32 uniformly random bytes, RFC 8032 5.1.5).
pub fn generate_signing_key() -> Result<SigningKey, AccessError> {
    let mut seed = [0u8; 32];
    fill_random(&mut seed)?;
    Ok(SigningKey::from_bytes(&seed))
}

/// `signing.key`'s text.
pub(crate) fn signing_key_text(key: &SigningKey) -> String {
    format!("{}\n", encode_hex(key.as_bytes()))
}

pub(crate) fn fill_random(buf: &mut [u8]) -> Result<(), AccessError> {
    getrandom::fill(buf).map_err(|e| AccessError::Random {
        reason: e.to_string(),
    })
}

pub(crate) fn read_text(path: &Path) -> Result<String, AccessError> {
    std::fs::read_to_string(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            AccessError::Missing {
                path: path.to_path_buf(),
            }
        } else {
            AccessError::Read {
                path: path.to_path_buf(),
                source,
            }
        }
    })
}

fn encode_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn decode_hex32(text: &str) -> Option<[u8; 32]> {
    let digits = text.as_bytes();
    if digits.len() != 64 {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, pair) in digits.chunks_exact(2).enumerate() {
        let hi = (pair[0] as char).to_digit(16)?;
        let lo = (pair[1] as char).to_digit(16)?;
        out[i] = (hi * 16 + lo) as u8;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use ed25519_dalek::{Signer, Verifier};

    use super::*;

    #[test]
    fn a_roster_reads_back_what_was_written_and_keys_verify_signatures() {
        let a = generate_signing_key().unwrap();
        let w = generate_signing_key().unwrap();
        let ring = Keyring::new(
            4,
            [
                (Identity::Agent(1), a.verifying_key()),
                (Identity::World, w.verifying_key()),
            ],
        );
        let back = Keyring::from_toml_str(&ring.to_toml_string()).unwrap();
        assert_eq!(back, ring);
        assert_eq!(back.swarm_id(), 4);
        let sig = a.sign(b"envelope");
        let key = back.get(&Identity::Agent(1)).unwrap();
        assert!(key.verify(b"envelope", &sig).is_ok());
        assert!(
            back.get(&Identity::World)
                .unwrap()
                .verify(b"envelope", &sig)
                .is_err()
        );
        assert!(back.get(&Identity::Agent(2)).is_none());
        let names: Vec<String> = back.iter().map(|(who, _)| who.to_string()).collect();
        assert_eq!(names, ["agent-1", "world"]);

        let seed_text = signing_key_text(&a);
        assert_eq!(decode_hex32(seed_text.trim()), Some(a.to_bytes()));
    }

    #[test]
    fn bad_rosters_are_refused_with_the_key_that_was_wrong() {
        let good = encode_hex(generate_signing_key().unwrap().verifying_key().as_bytes());
        for (text, needle) in [
            (
                format!("swarm_id = 1\n[keys]\nagent-x = \"{good}\"\n"),
                "agent-x",
            ),
            (
                "swarm_id = 1\n[keys]\nworld = \"abcd\"\n".to_string(),
                "keys.world",
            ),
            (
                format!("swarm_id = 1\n[keys]\nworld = \"{}\"\n", "zz".repeat(32)),
                "keys.world",
            ),
            (format!("[keys]\nworld = \"{good}\"\n"), "swarm_id"),
            (
                format!("swarm_id = 1\nextra = 2\n[keys]\nworld = \"{good}\"\n"),
                "extra",
            ),
        ] {
            let err = Keyring::from_toml_str(&text).unwrap_err();
            assert!(err.contains(needle), "{text}: {err}");
        }
    }
}
