//! The swarm's certificate authority and its peers' certificates (rcgen, ECDSA P-256).
//!
//! What Zenoh's TLS link (rustls + webpki, ring provider, TLS 1.3 when mutual) needs to
//! admit a peer, and what this module therefore makes:
//!
//! - a self-signed CA certificate (basic constraints CA:true, key usage keyCertSign and
//!   cRLSign) that every peer loads as `root_ca_certificate`;
//! - per identity, a certificate signed by that CA with subject CN = the identity (the
//!   ACL matches peers by `cert_common_names`, read from the CN), key usage
//!   digitalSignature and extended key usage serverAuth *and* clientAuth: every peer both
//!   listens (server) and connects (client), and webpki checks the EKU of each role;
//! - subject alternative names `localhost`, `127.0.0.1`, the identity and any extra host
//!   names or addresses: webpki checks names against the SANs only, never the CN. Peers
//!   connect with `verify_name_on_connect: false` (see [`crate::apply`]), so the SANs
//!   matter only to other TLS clients;
//! - private keys as PKCS#8 PEM (`-----BEGIN PRIVATE KEY-----`), which zenoh-link-tls
//!   reads after trying RSA.

use std::net::IpAddr;

use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose, PKCS_ECDSA_P256_SHA256, SanType, SerialNumber,
};
use time::{Duration, OffsetDateTime};

use crate::{AccessError, Identity};

/// How long certificates are valid: ten years from a day before they were made (a clock
/// a little behind must not refuse a fresh certificate).
const VALIDITY_DAYS: i64 = 3650;

/// The common name of the CA.
pub const CA_COMMON_NAME: &str = "swarm ca";

/// A certificate and its private key, both PEM.
#[derive(Debug, Clone)]
pub struct Pem {
    pub cert: String,
    /// PKCS#8.
    pub key: String,
}

/// The certificate authority of one swarm, able to sign peer certificates.
pub struct Authority {
    params: CertificateParams,
    key: KeyPair,
    pem: Pem,
}

impl Authority {
    /// A fresh CA for swarm `swarm_id` (named in its subject's organisational unit).
    pub fn generate(swarm_id: u32) -> Result<Self, AccessError> {
        let key = new_key("ca")?;
        let mut params = base_params(CA_COMMON_NAME, &[], "ca")?;
        params
            .distinguished_name
            .push(DnType::OrganizationalUnitName, format!("swarm {swarm_id}"));
        params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        let cert = params.self_signed(&key).map_err(|e| cert_error("ca", e))?;
        let pem = Pem {
            cert: cert.pem(),
            key: key.serialize_pem(),
        };
        Ok(Self { params, key, pem })
    }

    /// The CA's certificate and key.
    pub fn pem(&self) -> &Pem {
        &self.pem
    }

    /// A certificate for `who`, signed by this CA, with the SANs `localhost`,
    /// `127.0.0.1`, the identity and `extra_sans` (host names or IP addresses).
    pub fn issue(&self, who: &Identity, extra_sans: &[String]) -> Result<Pem, AccessError> {
        let cn = who.to_string();
        let key = new_key(&cn)?;
        let mut sans = vec!["localhost".to_string(), "127.0.0.1".to_string(), cn.clone()];
        for san in extra_sans {
            if !sans.contains(san) {
                sans.push(san.clone());
            }
        }
        let mut params = base_params(&cn, &sans, &cn)?;
        params.is_ca = IsCa::ExplicitNoCa;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        params.use_authority_key_identifier_extension = true;
        let issuer = Issuer::from_params(&self.params, &self.key);
        let cert = params
            .signed_by(&key, &issuer)
            .map_err(|e| cert_error(&cn, e))?;
        Ok(Pem {
            cert: cert.pem(),
            key: key.serialize_pem(),
        })
    }
}

fn new_key(who: &str) -> Result<KeyPair, AccessError> {
    KeyPair::generate_for(&PKCS_ECDSA_P256_SHA256).map_err(|e| cert_error(who, e))
}

fn cert_error(who: &str, e: rcgen::Error) -> AccessError {
    AccessError::Certificate {
        who: who.into(),
        reason: e.to_string(),
    }
}

/// Subject CN, SANs (an IP address where the text parses as one), validity and a random
/// serial number.
fn base_params(cn: &str, sans: &[String], who: &str) -> Result<CertificateParams, AccessError> {
    let mut params = CertificateParams::default();
    let mut name = DistinguishedName::new();
    name.push(DnType::CommonName, cn);
    params.distinguished_name = name;
    params.subject_alt_names = sans
        .iter()
        .map(|s| match s.parse::<IpAddr>() {
            Ok(ip) => Ok(SanType::IpAddress(ip)),
            Err(_) if is_host_name(s) => s
                .clone()
                .try_into()
                .map(SanType::DnsName)
                .map_err(|e| cert_error(who, e)),
            Err(_) => Err(AccessError::Certificate {
                who: who.into(),
                reason: format!("{s:?} is neither a host name nor an IP address"),
            }),
        })
        .collect::<Result<_, _>>()?;
    let now = OffsetDateTime::now_utc();
    params.not_before = now - Duration::days(1);
    params.not_after = now + Duration::days(VALIDITY_DAYS);
    let mut serial = [0u8; 16];
    crate::signing::fill_random(&mut serial)?;
    serial[0] &= 0x7f; // a positive DER integer
    params.serial_number = Some(SerialNumber::from_slice(&serial));
    Ok(params)
}

/// Letters, digits and hyphens in dot-separated labels of 1 to 63 characters, no label
/// starting or ending with a hyphen (RFC 1123).
fn is_host_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 253
        && s.split('.').all(|label| {
            !label.is_empty()
                && label.len() <= 63
                && !label.starts_with('-')
                && !label.ends_with('-')
                && label
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-')
        })
}

#[cfg(test)]
mod tests {
    use x509_parser::extensions::GeneralName;
    use x509_parser::prelude::*;

    use super::*;

    fn der(pem: &str) -> Vec<u8> {
        let (_, p) = parse_x509_pem(pem.as_bytes()).unwrap();
        p.contents
    }

    #[test]
    fn peer_certificates_carry_the_identity_and_chain_to_the_ca() {
        let ca = Authority::generate(7).unwrap();
        let pem = ca.issue(
            &Identity::Agent(3),
            &["drone3.local".into(), "10.0.0.13".into()],
        );
        let pem = pem.unwrap();
        assert!(pem.key.starts_with("-----BEGIN PRIVATE KEY-----"), "PKCS#8");

        let ca_der = der(&ca.pem().cert);
        let (_, ca_cert) = X509Certificate::from_der(&ca_der).unwrap();
        let cert_der = der(&pem.cert);
        let (_, cert) = X509Certificate::from_der(&cert_der).unwrap();

        let cn = |n: &X509Name| {
            n.iter_common_name()
                .next()
                .unwrap()
                .as_str()
                .unwrap()
                .to_string()
        };
        assert_eq!(cn(cert.subject()), "agent-3");
        assert_eq!(cn(cert.issuer()), CA_COMMON_NAME);
        assert_eq!(cert.issuer(), ca_cert.subject());
        cert.verify_signature(Some(ca_cert.public_key())).unwrap();
        ca_cert.verify_signature(None).unwrap();

        assert!(ca_cert.is_ca());
        assert!(ca_cert.key_usage().unwrap().unwrap().value.key_cert_sign());
        assert!(!cert.is_ca());
        assert!(cert.key_usage().unwrap().unwrap().value.digital_signature());
        let eku = cert.extended_key_usage().unwrap().unwrap().value;
        assert!(eku.server_auth && eku.client_auth);

        let sans: Vec<String> = cert
            .subject_alternative_name()
            .unwrap()
            .unwrap()
            .value
            .general_names
            .iter()
            .map(|n| match n {
                GeneralName::DNSName(d) => d.to_string(),
                GeneralName::IPAddress(ip) => ip
                    .iter()
                    .map(|b| b.to_string())
                    .collect::<Vec<_>>()
                    .join("."),
                other => format!("{other:?}"),
            })
            .collect();
        assert_eq!(
            sans,
            [
                "localhost",
                "127.0.0.1",
                "agent-3",
                "drone3.local",
                "10.0.0.13"
            ]
        );
        assert!(cert.validity().is_valid());
    }

    #[test]
    fn a_san_that_is_no_name_is_a_typed_error() {
        let ca = Authority::generate(1).unwrap();
        let bad = ca.issue(&Identity::World, &["not a host name".into()]);
        assert!(
            matches!(bad, Err(AccessError::Certificate { .. })),
            "{bad:?}"
        );
    }
}
