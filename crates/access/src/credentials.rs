//! The credentials directory of a swarm, as `swarm keys` writes it:
//!
//! ```text
//! DIR/ca.pem                  the CA certificate (every peer)
//! DIR/ca.key                  the CA private key (0600; keep it off the drones)
//! DIR/roster.toml             every identity's public signing key and the swarm id
//! DIR/acl.json5               Zenoh's access_control section (every peer)
//! DIR/<identity>/cert.pem     the identity's certificate, CN = identity
//! DIR/<identity>/key.pem      its TLS private key (PKCS#8 PEM, 0600)
//! DIR/<identity>/signing.key  its ed25519 signing key (hex, 0600)
//! ```
//!
//! A drone needs `ca.pem`, `roster.toml`, `acl.json5` and its own `<identity>/`.

use std::fs;
use std::path::{Path, PathBuf};

use crate::pki::Authority;
use crate::signing::{Keyring, generate_signing_key, signing_key_text};
use crate::{AccessError, Identity, acl_config, layout};

/// Who is in a swarm.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Swarm {
    pub swarm_id: u32,
    /// Agent ids, sorted, no duplicates.
    pub agents: Vec<u32>,
    /// Agents flown by a hardware gateway, sorted, each one of `agents`.
    pub gateways: Vec<u32>,
}

impl Swarm {
    /// Checks and sorts the ids.
    pub fn new(swarm_id: u32, agents: &[u32], gateways: &[u32]) -> Result<Self, AccessError> {
        let mut a = agents.to_vec();
        a.sort_unstable();
        if let Some(w) = a.windows(2).find(|w| w[0] == w[1]) {
            return Err(AccessError::DuplicateAgent { id: w[0] });
        }
        let mut g = gateways.to_vec();
        g.sort_unstable();
        g.dedup();
        if let Some(&id) = g.iter().find(|id| a.binary_search(id).is_err()) {
            return Err(AccessError::UnknownGateway { id });
        }
        Ok(Self {
            swarm_id,
            agents: a,
            gateways: g,
        })
    }

    /// The scenario's swarm id and agents.
    pub fn from_scenario(
        scenario: &scenario::Scenario,
        gateways: &[u32],
    ) -> Result<Self, AccessError> {
        let agents: Vec<u32> = scenario.agents.iter().map(|a| a.id).collect();
        Self::new(scenario.swarm_id, &agents, gateways)
    }

    /// Every identity that gets credentials: the agents, the world, the emulator, the
    /// gateways and the operator.
    pub fn identities(&self) -> Vec<Identity> {
        let mut all: Vec<Identity> = self.agents.iter().map(|&n| Identity::Agent(n)).collect();
        all.push(Identity::World);
        all.push(Identity::Emulator);
        all.extend(self.gateways.iter().map(|&n| Identity::Gateway(n)));
        all.push(Identity::Operator);
        all
    }
}

/// Options of `swarm keys`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CredentialsOptions {
    /// Host names or IP addresses added to every certificate's SANs.
    pub extra_sans: Vec<String>,
    /// Replace the credentials already in the directory.
    pub force: bool,
}

/// What [`write_credentials`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Written {
    pub dir: PathBuf,
    pub identities: Vec<Identity>,
    /// Every file, in the order written.
    pub files: Vec<PathBuf>,
}

/// Makes a new CA, a certificate and a signing key for every identity of `swarm`, the
/// roster and the access-control list, in `dir` (created if missing). Refuses a
/// directory that already holds files unless `options.force`.
pub fn write_credentials(
    dir: &Path,
    swarm: &Swarm,
    options: &CredentialsOptions,
) -> Result<Written, AccessError> {
    let occupied = match fs::read_dir(dir) {
        Ok(mut entries) => entries.next().is_some(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => false,
        Err(source) => {
            return Err(AccessError::Read {
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    if occupied && !options.force {
        return Err(AccessError::Exists {
            path: dir.to_path_buf(),
        });
    }
    make_dir(dir)?;

    let mut files = Vec::new();
    let ca = Authority::generate(swarm.swarm_id)?;
    write_file(
        &dir.join(layout::CA_CERT),
        &ca.pem().cert,
        false,
        &mut files,
    )?;
    write_file(&dir.join(layout::CA_KEY), &ca.pem().key, true, &mut files)?;

    let identities = swarm.identities();
    let mut public = Vec::new();
    for who in &identities {
        let sub = layout::identity_dir(dir, who);
        make_dir(&sub)?;
        let pem = ca.issue(who, &options.extra_sans)?;
        write_file(&sub.join(layout::CERT), &pem.cert, false, &mut files)?;
        write_file(&sub.join(layout::KEY), &pem.key, true, &mut files)?;
        let signing = generate_signing_key()?;
        write_file(
            &sub.join(layout::SIGNING_KEY),
            &signing_key_text(&signing),
            true,
            &mut files,
        )?;
        public.push((*who, signing.verifying_key()));
    }
    let roster = Keyring::new(swarm.swarm_id, public);
    write_file(
        &dir.join(layout::ROSTER),
        &roster.to_toml_string(),
        false,
        &mut files,
    )?;
    let acl = acl_config(swarm.swarm_id, &swarm.agents, &swarm.gateways);
    write_file(&dir.join(layout::ACL), &acl.to_json5(), false, &mut files)?;
    Ok(Written {
        dir: dir.to_path_buf(),
        identities,
        files,
    })
}

/// A credentials directory in a fresh temporary directory, removed when dropped: what a
/// launcher needs to run a closed swarm on one machine.
#[derive(Debug)]
pub struct TempCredentials {
    dir: tempfile::TempDir,
    pub written: Written,
}

impl TempCredentials {
    /// Credentials for `swarm` (SANs `localhost`, `127.0.0.1` and the identity).
    pub fn new(swarm: &Swarm) -> Result<Self, AccessError> {
        let dir = tempfile::Builder::new()
            .prefix("swarm-credentials-")
            .tempdir()
            .map_err(|source| AccessError::Write {
                path: std::env::temp_dir(),
                source,
            })?;
        let written = write_credentials(dir.path(), swarm, &CredentialsOptions::default())?;
        Ok(Self { dir, written })
    }

    /// Credentials for the agents of `scenario` (no gateways).
    pub fn for_scenario(scenario: &scenario::Scenario) -> Result<Self, AccessError> {
        Self::new(&Swarm::from_scenario(scenario, &[])?)
    }

    /// The credentials directory (`--credentials DIR` of every peer).
    pub fn path(&self) -> &Path {
        self.dir.path()
    }
}

fn make_dir(dir: &Path) -> Result<(), AccessError> {
    let write_error = |source| AccessError::Write {
        path: dir.to_path_buf(),
        source,
    };
    fs::create_dir_all(dir).map_err(write_error)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        fs::set_permissions(dir, fs::Permissions::from_mode(0o700)).map_err(write_error)?;
    }
    Ok(())
}

/// Writes `text` to `path`; a private file is created with mode 0600 (and set to 0600
/// if it existed), so that its content is never readable by others.
fn write_file(
    path: &Path,
    text: &str,
    private: bool,
    files: &mut Vec<PathBuf>,
) -> Result<(), AccessError> {
    use std::io::Write;
    let write_error = |source| AccessError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut open = fs::OpenOptions::new();
    open.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
        let mode = if private { 0o600 } else { 0o644 };
        open.mode(mode);
        let mut file = open.open(path).map_err(write_error)?;
        file.set_permissions(fs::Permissions::from_mode(mode))
            .map_err(write_error)?;
        file.write_all(text.as_bytes()).map_err(write_error)?;
    }
    #[cfg(not(unix))]
    {
        let _ = private;
        let mut file = open.open(path).map_err(write_error)?;
        file.write_all(text.as_bytes()).map_err(write_error)?;
    }
    files.push(path.to_path_buf());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_swarm_refuses_duplicate_agents_and_gateways_without_agents() {
        assert!(matches!(
            Swarm::new(1, &[0, 1, 1], &[]),
            Err(AccessError::DuplicateAgent { id: 1 })
        ));
        assert!(matches!(
            Swarm::new(1, &[0, 1], &[2]),
            Err(AccessError::UnknownGateway { id: 2 })
        ));
        let s = Swarm::new(1, &[2, 0], &[2, 2]).unwrap();
        assert_eq!(s.agents, [0, 2]);
        let names: Vec<String> = s.identities().iter().map(|i| i.to_string()).collect();
        assert_eq!(
            names,
            [
                "agent-0",
                "agent-2",
                "world",
                "emulator",
                "gateway-2",
                "operator"
            ]
        );
    }

    #[test]
    fn the_directory_holds_every_file_private_keys_are_0600_and_is_not_overwritten() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("creds");
        let swarm = Swarm::new(3, &[0, 1], &[1]).unwrap();
        let written = write_credentials(&dir, &swarm, &CredentialsOptions::default()).unwrap();
        assert_eq!(written.files.len(), 2 + 3 * 6 + 2);
        for name in [
            "ca.pem",
            "ca.key",
            "roster.toml",
            "acl.json5",
            "agent-1/cert.pem",
            "gateway-1/signing.key",
            "operator/key.pem",
        ] {
            assert!(dir.join(name).is_file(), "{name}");
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            for f in &written.files {
                let mode = fs::metadata(f).unwrap().permissions().mode() & 0o777;
                let private =
                    f.ends_with("ca.key") || f.ends_with("key.pem") || f.ends_with("signing.key");
                assert_eq!(mode, if private { 0o600 } else { 0o644 }, "{}", f.display());
            }
        }
        let ring = Keyring::load(&dir).unwrap();
        assert_eq!(ring.swarm_id(), 3);
        assert_eq!(ring.len(), 6);
        for who in swarm.identities() {
            let key = crate::load_signing_key(&dir, &who).unwrap();
            assert_eq!(ring.get(&who), Some(&key.verifying_key()), "{who}");
        }

        let again = write_credentials(&dir, &swarm, &CredentialsOptions::default());
        assert!(
            matches!(again, Err(AccessError::Exists { .. })),
            "{again:?}"
        );
        let forced = CredentialsOptions {
            force: true,
            ..Default::default()
        };
        write_credentials(&dir, &swarm, &forced).unwrap();
        assert_ne!(Keyring::load(&dir).unwrap(), ring, "new keys");
    }

    #[test]
    fn missing_and_bad_key_files_are_typed_errors() {
        let tmp = TempCredentials::new(&Swarm::new(1, &[0], &[]).unwrap()).unwrap();
        let missing = crate::load_signing_key(tmp.path(), &Identity::Agent(9));
        assert!(
            matches!(missing, Err(AccessError::Missing { .. })),
            "{missing:?}"
        );
        fs::write(tmp.path().join("agent-0/signing.key"), "not hex\n").unwrap();
        let bad = crate::load_signing_key(tmp.path(), &Identity::Agent(0));
        assert!(matches!(bad, Err(AccessError::BadKey { .. })), "{bad:?}");
        let none = Keyring::load(Path::new("/nonexistent/credentials"));
        assert!(matches!(none, Err(AccessError::Missing { .. })), "{none:?}");
    }
}
