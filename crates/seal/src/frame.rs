//! The sealed frame: a fixed little-endian header, the payload, and an ed25519 signature
//! over both.
//!
//! | bytes | field | why |
//! | --- | --- | --- |
//! | 1 | [`MAGIC`] | a sealed frame is never mistaken for a plain envelope, whose first byte is its format version as a varint (1) |
//! | 1 | [`Channel`] | a radio frame cannot be replayed as a setpoint |
//! | 4 | swarm id | nor a frame of one swarm in another |
//! | 4 | sender | the agent whose key signed |
//! | 8 | boot | the sender's start, increasing across its restarts (the epoch of `seq`) |
//! | 8 | seq | the sender's frame number in this boot, from 1 |
//! | 8 | sent at | the sender's swarm time (s, f64) when it sealed |
//! | n | payload | the envelope or setpoint, untouched |
//! | 64 | signature | ed25519 over everything before it |
//!
//! Parsing reads the header and slices, it never copies.

use crate::SealError;

/// The first byte of every sealed frame.
pub const MAGIC: u8 = 0xF1;
/// Bytes before the payload.
pub const HEADER_LEN: usize = 34;
/// The ed25519 signature at the end.
pub const SIGNATURE_LEN: usize = 64;
/// Bytes a frame adds to its payload.
pub const OVERHEAD: usize = HEADER_LEN + SIGNATURE_LEN;

/// What a frame carries; part of what is signed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Channel {
    /// A radio envelope (`radio/<id>/out`, relayed to `radio/<id>/in`).
    Radio = 1,
    /// A velocity setpoint (`cmd/<id>/setpoint`).
    Setpoint = 2,
}

impl Channel {
    fn from_byte(b: u8) -> Option<Self> {
        match b {
            1 => Some(Channel::Radio),
            2 => Some(Channel::Setpoint),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Channel::Radio => "radio",
            Channel::Setpoint => "setpoint",
        }
    }
}

/// The header of a frame, as sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Header {
    pub channel: Channel,
    pub swarm: u32,
    pub sender: u32,
    pub boot: u64,
    pub seq: u64,
    pub sent_at: f64,
}

impl Header {
    pub(crate) fn write(&self, out: &mut Vec<u8>) {
        out.push(MAGIC);
        out.push(self.channel as u8);
        out.extend_from_slice(&self.swarm.to_le_bytes());
        out.extend_from_slice(&self.sender.to_le_bytes());
        out.extend_from_slice(&self.boot.to_le_bytes());
        out.extend_from_slice(&self.seq.to_le_bytes());
        out.extend_from_slice(&self.sent_at.to_le_bytes());
    }
}

/// A frame split into its parts, borrowing the received bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame<'a> {
    pub header: Header,
    pub payload: &'a [u8],
    /// Header and payload: what the signature covers.
    pub signed: &'a [u8],
    pub signature: &'a [u8; SIGNATURE_LEN],
}

/// Splits `bytes` into a frame; checks only the layout (magic, channel byte, length,
/// a finite time), not the signature.
pub fn parse(bytes: &[u8]) -> Result<Frame<'_>, SealError> {
    if bytes.len() < OVERHEAD {
        return Err(SealError::Truncated { len: bytes.len() });
    }
    if bytes[0] != MAGIC {
        return Err(SealError::NotSealed);
    }
    let channel = Channel::from_byte(bytes[1]).ok_or(SealError::UnknownChannel(bytes[1]))?;
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
    let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
    let sent_at = f64::from_bits(u64_at(26));
    if !sent_at.is_finite() {
        return Err(SealError::NonFiniteTime);
    }
    let header = Header {
        channel,
        swarm: u32_at(2),
        sender: u32_at(6),
        boot: u64_at(10),
        seq: u64_at(18),
        sent_at,
    };
    let (signed, signature) = bytes.split_at(bytes.len() - SIGNATURE_LEN);
    Ok(Frame {
        header,
        payload: &signed[HEADER_LEN..],
        signed,
        signature: signature.try_into().expect("64 bytes"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            channel: Channel::Setpoint,
            swarm: 0xDEAD_BEEF,
            sender: 7,
            boot: 1_700_000_000_000_000,
            seq: 42,
            sent_at: 12.5,
        }
    }

    #[test]
    fn the_header_is_laid_out_as_documented() {
        let mut out = Vec::new();
        header().write(&mut out);
        assert_eq!(out.len(), HEADER_LEN);
        assert_eq!(out[0], MAGIC);
        assert_eq!(out[1], 2);
        assert_eq!(&out[2..6], &0xDEAD_BEEFu32.to_le_bytes());
        assert_eq!(&out[6..10], &7u32.to_le_bytes());
        assert_eq!(&out[18..26], &42u64.to_le_bytes());
        assert_eq!(&out[26..34], &12.5f64.to_le_bytes());
        out.extend_from_slice(b"payload");
        out.extend_from_slice(&[9; SIGNATURE_LEN]);
        let frame = parse(&out).unwrap();
        assert_eq!(frame.header, header());
        assert_eq!(frame.payload, b"payload");
        assert_eq!(frame.signed.len(), HEADER_LEN + 7);
        assert_eq!(frame.signature, &[9; SIGNATURE_LEN]);
    }

    #[test]
    fn bad_layouts_are_typed_errors() {
        assert_eq!(parse(&[]), Err(SealError::Truncated { len: 0 }));
        let mut out = Vec::new();
        header().write(&mut out);
        out.extend_from_slice(&[0; SIGNATURE_LEN]);
        let mut plain = out.clone();
        plain[0] = 1;
        assert_eq!(parse(&plain), Err(SealError::NotSealed));
        let mut channel = out.clone();
        channel[1] = 9;
        assert_eq!(parse(&channel), Err(SealError::UnknownChannel(9)));
        let mut nan = out.clone();
        nan[26..34].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(parse(&nan), Err(SealError::NonFiniteTime));
        assert!(parse(&out).unwrap().payload.is_empty());
    }
}
