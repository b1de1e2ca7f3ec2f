//! The discovery handshake: on a TCP connection to the drone (port 44444), the
//! controller sends one JSON object and the drone answers with one JSON object
//! (terminated by a NUL byte), then closes. `status` 0 accepts; the answer's `c2d_port`
//! is the UDP port the drone listens on for our frames.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The Bebop's usual discovery port.
pub const DISCOVERY_PORT: u16 = 44444;
/// The longest answer accepted: the drone's is a few hundred bytes.
pub const MAX_RESPONSE_LEN: usize = 4096;

/// What the controller says about itself.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConnectionRequest {
    pub controller_type: String,
    pub controller_name: String,
    /// The UDP port we receive the drone's frames on.
    pub d2c_port: u16,
    /// Video ports; the drone expects them even when no video is read.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arstream2_client_stream_port: Option<u16>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arstream2_client_control_port: Option<u16>,
}

impl ConnectionRequest {
    /// A computer controller named `name`, receiving on `d2c_port`, with the video
    /// ports FreeFlight and pyparrot announce.
    pub fn new(name: &str, d2c_port: u16) -> Self {
        Self {
            controller_type: "computer".into(),
            controller_name: name.into(),
            d2c_port,
            arstream2_client_stream_port: Some(55004),
            arstream2_client_control_port: Some(55005),
        }
    }

    /// The bytes to send on the TCP connection.
    pub fn to_bytes(&self) -> Vec<u8> {
        // Serialising a struct of strings and integers cannot fail.
        serde_json::to_vec(self).unwrap_or_default()
    }
}

/// The drone's answer (fields we do not use are ignored).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct ConnectionResponse {
    pub status: i64,
    /// Where the drone listens for our frames.
    #[serde(default)]
    pub c2d_port: Option<u16>,
    #[serde(default)]
    pub c2d_update_port: Option<u16>,
    #[serde(default)]
    pub c2d_user_port: Option<u16>,
    #[serde(default)]
    pub arstream_fragment_size: Option<u32>,
    #[serde(default)]
    pub arstream_fragment_maximum_number: Option<u32>,
}

#[derive(Debug, Error, PartialEq, Eq)]
pub enum DiscoveryError {
    #[error("the drone refused the connection (status {0})")]
    Refused(i64),
    #[error("the drone's answer is not the expected JSON: {0}")]
    BadJson(String),
    #[error("the drone's answer has no c2d_port")]
    NoPort,
    #[error("the drone's answer is longer than {MAX_RESPONSE_LEN} bytes")]
    TooLong,
    #[error("the drone closed the connection without an answer")]
    Empty,
}

/// Whether `bytes` (read so far) hold a whole answer: a NUL terminator, or a complete
/// JSON object for drones that close without one.
pub fn response_complete(bytes: &[u8]) -> bool {
    bytes.contains(&0) || parse_response(bytes).is_ok()
}

/// Parses the drone's answer: up to the first NUL, surrounding whitespace ignored.
pub fn parse_response(bytes: &[u8]) -> Result<ConnectionResponse, DiscoveryError> {
    if bytes.len() > MAX_RESPONSE_LEN {
        return Err(DiscoveryError::TooLong);
    }
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    let text = bytes[..end].trim_ascii();
    if text.is_empty() {
        return Err(DiscoveryError::Empty);
    }
    let response: ConnectionResponse =
        serde_json::from_slice(text).map_err(|e| DiscoveryError::BadJson(e.to_string()))?;
    if response.status != 0 {
        return Err(DiscoveryError::Refused(response.status));
    }
    if response.c2d_port.is_none_or(|p| p == 0) {
        return Err(DiscoveryError::NoPort);
    }
    Ok(response)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_carries_the_fields_the_drone_reads() {
        let bytes = ConnectionRequest::new("swarm", 43210).to_bytes();
        let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        assert_eq!(v["controller_type"], "computer");
        assert_eq!(v["controller_name"], "swarm");
        assert_eq!(v["d2c_port"], 43210);
        assert_eq!(v["arstream2_client_stream_port"], 55004);
    }

    #[test]
    fn answers_are_accepted_refused_or_rejected() {
        let ok = br#"{ "status": 0, "c2d_port": 54321, "arstream_fragment_size": 65000, "arstream_fragment_maximum_number": 4, "c2d_update_port": 51, "c2d_user_port": 21 }"#;
        let mut with_nul = ok.to_vec();
        with_nul.push(0);
        assert!(response_complete(&with_nul));
        assert!(!response_complete(&ok[..20]));
        assert_eq!(parse_response(&with_nul).unwrap().c2d_port, Some(54321));
        assert_eq!(
            parse_response(br#"{"status": -1}"#),
            Err(DiscoveryError::Refused(-1))
        );
        assert_eq!(
            parse_response(br#"{"status": 0}"#),
            Err(DiscoveryError::NoPort)
        );
        assert!(matches!(
            parse_response(b"{\"status\": 0, \"c2d"),
            Err(DiscoveryError::BadJson(_))
        ));
        assert!(matches!(
            parse_response(&[0xff, 0xfe, 0]),
            Err(DiscoveryError::BadJson(_))
        ));
        assert_eq!(parse_response(b"\0"), Err(DiscoveryError::Empty));
        assert_eq!(
            parse_response(&vec![b' '; MAX_RESPONSE_LEN + 1]),
            Err(DiscoveryError::TooLong)
        );
    }
}
