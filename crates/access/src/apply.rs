//! Turning a Zenoh configuration into one of a closed swarm: mutual TLS with the swarm's
//! CA and the identity's certificate, and the swarm's access-control list.

use std::path::{Path, PathBuf};

use crate::signing::read_text;
use crate::{AccessError, Identity, layout};

/// Sets, in `config`, the TLS credentials of `who` from the credentials directory `dir`
/// and the access-control list `DIR/acl.json5`:
///
/// | key | value |
/// | --- | --- |
/// | `transport/link/tls/root_ca_certificate` | `DIR/ca.pem` |
/// | `transport/link/tls/listen_certificate`, `connect_certificate` | `DIR/<who>/cert.pem` |
/// | `transport/link/tls/listen_private_key`, `connect_private_key` | `DIR/<who>/key.pem` |
/// | `transport/link/tls/enable_mtls` | `true`: a listener admits only clients with a certificate of the CA, and a connecting peer presents its own |
/// | `transport/link/tls/verify_name_on_connect` | `false` (below) |
/// | `transport/link/tls/close_link_on_expiration` | `true`: a link ends when a certificate on it expires |
/// | `access_control` | the content of `DIR/acl.json5` |
///
/// Name verification is off because a peer is identified by the CN of its certificate
/// (which the ACL checks), not by the address it was reached at: gossip hands each peer
/// the locators others listen on (`tls/<ip>:<port>`, any of their interfaces), which no
/// certificate made in advance can list reliably. The chain is still verified against the
/// root store. Beware that zenoh-link-tls's *client* root store also holds the public
/// Web PKI roots: a listener with a publicly issued certificate passes the TLS
/// handshake, and only the ACL (whose subjects are our CNs, with `deny` by default)
/// keeps it out.
///
/// Also refuses (typed error) a configuration that listens or connects on anything but
/// `tls/` (a `tcp/` listener would admit peers without a certificate), and an identity
/// that is not a subject of the ACL. File paths are made absolute.
pub fn apply(config: &mut zenoh::Config, dir: &Path, who: &Identity) -> Result<(), AccessError> {
    let dir = absolute(dir)?;
    let own = layout::identity_dir(&dir, who);
    let ca = existing(dir.join(layout::CA_CERT))?;
    let cert = existing(own.join(layout::CERT))?;
    let key = existing(own.join(layout::KEY))?;
    let acl_path = dir.join(layout::ACL);
    let acl = read_text(&acl_path)?;

    for key_name in ["listen/endpoints", "connect/endpoints"] {
        check_endpoints(config, key_name)?;
    }
    let path_json = |p: &Path| serde_json::Value::String(p.display().to_string()).to_string();
    let settings: [(&str, String); 8] = [
        ("transport/link/tls/root_ca_certificate", path_json(&ca)),
        ("transport/link/tls/listen_certificate", path_json(&cert)),
        ("transport/link/tls/listen_private_key", path_json(&key)),
        ("transport/link/tls/connect_certificate", path_json(&cert)),
        ("transport/link/tls/connect_private_key", path_json(&key)),
        ("transport/link/tls/enable_mtls", "true".into()),
        ("transport/link/tls/verify_name_on_connect", "false".into()),
        ("transport/link/tls/close_link_on_expiration", "true".into()),
    ];
    for (k, v) in settings {
        insert(config, k, &v)?;
    }
    config
        .insert_json5("access_control", &acl)
        .map_err(|e| AccessError::BadFile {
            path: acl_path.clone(),
            reason: e.to_string(),
        })?;

    let cn = who.to_string();
    let subjects = config
        .get_json("access_control/subjects")
        .unwrap_or_default();
    let subjects: serde_json::Value = serde_json::from_str(&subjects).unwrap_or_default();
    let listed = subjects.as_array().into_iter().flatten().any(|s| {
        s["cert_common_names"]
            .as_array()
            .is_some_and(|names| names.iter().any(|n| n == cn.as_str()))
    });
    if !listed {
        return Err(AccessError::NotInAcl {
            who: *who,
            path: acl_path,
        });
    }
    Ok(())
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), AccessError> {
    config
        .insert_json5(key, value)
        .map_err(|e| AccessError::Config {
            key: key.into(),
            reason: e.to_string(),
        })
}

/// Every endpoint under `key` (a list, or one list per mode) must be `tls/...`. An absent
/// list counts: Zenoh's default listener of a peer is `tcp/[::]:0`.
fn check_endpoints(config: &zenoh::Config, key: &'static str) -> Result<(), AccessError> {
    let json = config.get_json(key).map_err(|e| AccessError::Config {
        key: key.into(),
        reason: e.to_string(),
    })?;
    let value: serde_json::Value =
        serde_json::from_str(&json).map_err(|e| AccessError::Config {
            key: key.into(),
            reason: e.to_string(),
        })?;
    let mut endpoints = Vec::new();
    strings(&value, &mut endpoints);
    match endpoints.into_iter().find(|e| !e.starts_with("tls/")) {
        Some(endpoint) => Err(AccessError::PlainEndpoint { key, endpoint }),
        None => Ok(()),
    }
}

fn strings(value: &serde_json::Value, out: &mut Vec<String>) {
    match value {
        serde_json::Value::String(s) => out.push(s.clone()),
        serde_json::Value::Array(a) => a.iter().for_each(|v| strings(v, out)),
        serde_json::Value::Object(o) => o.values().for_each(|v| strings(v, out)),
        _ => {}
    }
}

fn existing(path: PathBuf) -> Result<PathBuf, AccessError> {
    if path.is_file() {
        Ok(path)
    } else {
        Err(AccessError::Missing { path })
    }
}

fn absolute(dir: &Path) -> Result<PathBuf, AccessError> {
    std::path::absolute(dir).map_err(|source| AccessError::Read {
        path: dir.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Swarm, TempCredentials};

    fn tls_config() -> zenoh::Config {
        let mut c = zenoh::Config::default();
        c.insert_json5("listen/endpoints", r#"["tls/127.0.0.1:0"]"#)
            .unwrap();
        c.insert_json5("connect/endpoints", r#"["tls/127.0.0.1:7447"]"#)
            .unwrap();
        c
    }

    #[test]
    fn credentials_set_tls_and_the_acl() {
        let creds = TempCredentials::new(&Swarm::new(5, &[0, 1], &[]).unwrap()).unwrap();
        let mut c = tls_config();
        apply(&mut c, creds.path(), &Identity::Agent(1)).unwrap();
        let get = |k: &str| c.get_json(k).unwrap();
        assert!(get("transport/link/tls/listen_certificate").ends_with("agent-1/cert.pem\""));
        assert!(get("transport/link/tls/connect_private_key").ends_with("agent-1/key.pem\""));
        assert!(get("transport/link/tls/root_ca_certificate").ends_with("ca.pem\""));
        assert_eq!(get("transport/link/tls/enable_mtls"), "true");
        assert_eq!(get("transport/link/tls/verify_name_on_connect"), "false");
        assert_eq!(get("access_control/enabled"), "true");
        assert_eq!(get("access_control/default_permission"), "\"deny\"");
    }

    #[test]
    fn plain_endpoints_unknown_identities_and_missing_files_are_refused() {
        let creds = TempCredentials::new(&Swarm::new(5, &[0, 1], &[]).unwrap()).unwrap();

        let mut plain = tls_config();
        plain
            .insert_json5("connect/endpoints", r#"["tcp/127.0.0.1:7447"]"#)
            .unwrap();
        let e = apply(&mut plain, creds.path(), &Identity::Agent(0));
        assert!(matches!(e, Err(AccessError::PlainEndpoint { .. })), "{e:?}");

        // Zenoh's default listener is tcp/.
        let e = apply(
            &mut zenoh::Config::default(),
            creds.path(),
            &Identity::Agent(0),
        );
        assert!(
            matches!(
                e,
                Err(AccessError::PlainEndpoint {
                    key: "listen/endpoints",
                    ..
                })
            ),
            "{e:?}"
        );

        let e = apply(&mut tls_config(), creds.path(), &Identity::Agent(7));
        assert!(matches!(e, Err(AccessError::Missing { .. })), "{e:?}");

        // A certificate without a subject in the list (a stale acl.json5).
        std::fs::create_dir(creds.path().join("gateway-0")).unwrap();
        for f in ["cert.pem", "key.pem"] {
            std::fs::copy(
                creds.path().join("agent-0").join(f),
                creds.path().join("gateway-0").join(f),
            )
            .unwrap();
        }
        let e = apply(&mut tls_config(), creds.path(), &Identity::Gateway(0));
        assert!(matches!(e, Err(AccessError::NotInAcl { .. })), "{e:?}");

        std::fs::write(
            creds.path().join("acl.json5"),
            "{ enabled: true, default_permission: \"maybe\" }",
        )
        .unwrap();
        let e = apply(&mut tls_config(), creds.path(), &Identity::Agent(0));
        assert!(matches!(e, Err(AccessError::BadFile { .. })), "{e:?}");
    }
}
