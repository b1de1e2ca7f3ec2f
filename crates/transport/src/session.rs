//! Opening a Zenoh session from one of the JSON5 files in `configs/zenoh/`, with the
//! endpoints given on the command line replacing the file's, and, in a closed swarm, the
//! peer's credentials (`--credentials DIR`, see the `access` crate).

use std::path::{Path, PathBuf};

use thiserror::Error;
use tracing::{debug, info};
use zenoh::{Config, Session};

/// What the command line may change in a configuration file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SessionOverrides {
    /// Replaces `listen/endpoints` when not empty (e.g. `tcp/127.0.0.1:7447`).
    pub listen: Vec<String>,
    /// Replaces `connect/endpoints` when not empty.
    pub connect: Vec<String>,
    /// The credentials directory made by `swarm keys` and the peer's identity in it:
    /// mutual TLS and the swarm's access-control list ([`access::apply`]), after the
    /// endpoints are replaced.
    pub credentials: Option<(PathBuf, access::Identity)>,
}

#[derive(Debug, Error)]
pub enum SessionError {
    #[error("zenoh config {path}: {reason}")]
    Config { path: PathBuf, reason: String },
    #[error("zenoh config key {key} = {value}: {reason}")]
    Override {
        key: &'static str,
        value: String,
        reason: String,
    },
    #[error("credentials of {who} in {dir}")]
    Credentials {
        dir: PathBuf,
        who: access::Identity,
        #[source]
        source: access::AccessError,
    },
    #[error("opening the zenoh session: {0}")]
    Open(String),
}

/// Reads the configuration at `path` and applies `overrides`.
pub fn load_config(path: &Path, overrides: &SessionOverrides) -> Result<Config, SessionError> {
    let mut config = Config::from_file(path).map_err(|e| SessionError::Config {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    apply_overrides(&mut config, overrides)?;
    Ok(config)
}

/// Applies `overrides` to `config`: the endpoints, then the credentials.
pub fn apply_overrides(
    config: &mut Config,
    overrides: &SessionOverrides,
) -> Result<(), SessionError> {
    for (key, endpoints) in [
        ("listen/endpoints", &overrides.listen),
        ("connect/endpoints", &overrides.connect),
    ] {
        if endpoints.is_empty() {
            continue;
        }
        let value = endpoints_json(endpoints);
        config
            .insert_json5(key, &value)
            .map_err(|e| SessionError::Override {
                key,
                value: value.clone(),
                reason: e.to_string(),
            })?;
    }
    if let Some((dir, who)) = &overrides.credentials {
        access::apply(config, dir, who).map_err(|source| SessionError::Credentials {
            dir: dir.clone(),
            who: *who,
            source,
        })?;
    }
    Ok(())
}

/// Opens a session from the configuration at `path` with `overrides`.
pub async fn open(path: &Path, overrides: &SessionOverrides) -> Result<Session, SessionError> {
    let config = load_config(path, overrides)?;
    info!(config = %path.display(), ?overrides, "opening zenoh session");
    open_config(config).await
}

/// Opens a session from a ready configuration.
pub async fn open_config(config: Config) -> Result<Session, SessionError> {
    let session = zenoh::open(config)
        .await
        .map_err(|e| SessionError::Open(e.to_string()))?;
    debug!(zid = %session.zid(), "zenoh session open");
    Ok(session)
}

/// A JSON array of strings (endpoints contain no characters that need more than `"`
/// and `\` escaped).
fn endpoints_json(endpoints: &[String]) -> String {
    let quoted: Vec<String> = endpoints
        .iter()
        .map(|e| format!("\"{}\"", e.replace('\\', "\\\\").replace('"', "\\\"")))
        .collect();
    format!("[{}]", quoted.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/zenoh")
    }

    #[test]
    fn every_shipped_config_loads_and_takes_overrides() {
        let overrides = SessionOverrides {
            listen: vec!["tcp/127.0.0.1:0".into()],
            connect: vec!["tcp/127.0.0.1:7447".into()],
            credentials: None,
        };
        for name in ["loopback.json5", "lan.json5", "multi-host.json5"] {
            let config = load_config(&config_dir().join(name), &overrides)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let mode = config.get_json("mode").unwrap();
            assert_eq!(mode, "\"peer\"", "{name}");
            let lease = config.get_json("transport/link/tx/lease").unwrap();
            assert_eq!(lease, "1000", "{name}");
            let connect = config.get_json("connect/endpoints").unwrap();
            assert!(connect.contains("7447"), "{name}: {connect}");
        }
        let loopback =
            load_config(&config_dir().join("loopback.json5"), &Default::default()).unwrap();
        assert_eq!(
            loopback.get_json("scouting/multicast/enabled").unwrap(),
            "false"
        );
        assert_eq!(loopback.get_json("scouting/delay").unwrap(), "100");
    }

    #[test]
    fn the_secure_configs_load_with_credentials_and_refuse_plain_endpoints() {
        let swarm = access::Swarm::new(7, &[0, 1], &[]).unwrap();
        let creds = access::TempCredentials::new(&swarm).unwrap();
        let who = access::Identity::Agent(1);
        for name in ["secure.json5", "secure-multi-host.json5"] {
            let overrides = SessionOverrides {
                listen: vec![],
                connect: vec!["tls/127.0.0.1:7447".into()],
                credentials: Some((creds.path().to_path_buf(), who)),
            };
            let config = load_config(&config_dir().join(name), &overrides)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(config.get_json("mode").unwrap(), "\"peer\"", "{name}");
            assert_eq!(config.get_json("transport/link/tx/lease").unwrap(), "1000");
            assert_eq!(
                config.get_json("transport/link/tls/enable_mtls").unwrap(),
                "true"
            );
            assert_eq!(config.get_json("access_control/enabled").unwrap(), "true");
            let plain = SessionOverrides {
                connect: vec!["tcp/127.0.0.1:7447".into()],
                ..overrides
            };
            let refused = load_config(&config_dir().join(name), &plain);
            assert!(
                matches!(refused, Err(SessionError::Credentials { .. })),
                "{name}: {refused:?}"
            );
        }
    }

    #[test]
    fn a_missing_file_and_a_bad_endpoint_are_typed_errors() {
        let missing = load_config(Path::new("/nonexistent/zenoh.json5"), &Default::default());
        assert!(matches!(missing, Err(SessionError::Config { .. })));
        let mut config = Config::default();
        let bad = apply_overrides(
            &mut config,
            &SessionOverrides {
                listen: vec!["not an endpoint".into()],
                connect: vec![],
                credentials: None,
            },
        );
        assert!(matches!(bad, Err(SessionError::Override { .. })), "{bad:?}");
    }
}
