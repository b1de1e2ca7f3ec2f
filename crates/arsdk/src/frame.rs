//! ARNetworkAL frames as the Bebop sends them over UDP: a 7-byte header (data type u8,
//! buffer id u8, sequence number u8, total size u32 little-endian, header included) and
//! the payload. One datagram may carry several frames back to back.

use thiserror::Error;

pub const HEADER_LEN: usize = 7;
/// The largest frame accepted: a UDP datagram's payload (IPv4).
pub const MAX_FRAME_LEN: usize = 65_507;

/// The frame's data type (`eARNETWORKAL_FRAME_TYPE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    /// An acknowledgement: the payload is the acknowledged sequence number.
    Ack = 1,
    /// Data that is not acknowledged.
    Data = 2,
    /// Data that is not acknowledged and goes first (emergencies).
    LowLatency = 3,
    /// Data the receiver acknowledges on buffer `128 + id`.
    DataWithAck = 4,
}

impl DataType {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            1 => Some(Self::Ack),
            2 => Some(Self::Data),
            3 => Some(Self::LowLatency),
            4 => Some(Self::DataWithAck),
            _ => None,
        }
    }
}

/// One frame, borrowing its payload from the datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    pub data_type: DataType,
    pub buffer: u8,
    pub sequence: u8,
    pub payload: &'a [u8],
}

#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum FrameError {
    #[error("{have} bytes left, a frame header needs {HEADER_LEN}")]
    TruncatedHeader { have: usize },
    #[error("the frame says {size} bytes, {have} are left in the datagram")]
    Truncated { size: usize, have: usize },
    #[error("the frame says {size} bytes, less than its own header")]
    Undersized { size: usize },
    #[error("the frame says {size} bytes, more than {MAX_FRAME_LEN}")]
    Oversized { size: usize },
    #[error("unknown data type {0}")]
    UnknownDataType(u8),
}

impl Frame<'_> {
    /// Appends the frame's bytes to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        let size = (HEADER_LEN + self.payload.len()) as u32;
        out.extend_from_slice(&[self.data_type as u8, self.buffer, self.sequence]);
        out.extend_from_slice(&size.to_le_bytes());
        out.extend_from_slice(self.payload);
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + self.payload.len());
        self.encode_into(&mut out);
        out
    }
}

/// The frames of one datagram, in order. After an error the rest of the datagram cannot
/// be framed (the sizes chain the frames), so the iterator ends.
#[derive(Debug, Clone)]
pub struct Frames<'a> {
    rest: &'a [u8],
    failed: bool,
}

impl<'a> Frames<'a> {
    pub fn new(datagram: &'a [u8]) -> Self {
        Self {
            rest: datagram,
            failed: false,
        }
    }

    /// Bytes not framed yet (after an error: the bytes that were given up).
    pub fn remaining(&self) -> usize {
        self.rest.len()
    }
}

impl<'a> Iterator for Frames<'a> {
    type Item = Result<Frame<'a>, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.rest.is_empty() {
            return None;
        }
        match decode_one(self.rest) {
            Ok((frame, used)) => {
                self.rest = &self.rest[used..];
                Some(Ok(frame))
            }
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }
}

/// The frame at the start of `bytes` and its length.
pub fn decode_one(bytes: &[u8]) -> Result<(Frame<'_>, usize), FrameError> {
    let Some(header) = bytes.first_chunk::<HEADER_LEN>() else {
        return Err(FrameError::TruncatedHeader { have: bytes.len() });
    };
    let data_type = DataType::from_u8(header[0]).ok_or(FrameError::UnknownDataType(header[0]))?;
    let size = u32::from_le_bytes([header[3], header[4], header[5], header[6]]) as usize;
    if size < HEADER_LEN {
        return Err(FrameError::Undersized { size });
    }
    if size > MAX_FRAME_LEN {
        return Err(FrameError::Oversized { size });
    }
    if size > bytes.len() {
        return Err(FrameError::Truncated {
            size,
            have: bytes.len(),
        });
    }
    Ok((
        Frame {
            data_type,
            buffer: header[1],
            sequence: header[2],
            payload: &bytes[HEADER_LEN..size],
        },
        size,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_datagram_of_two_frames_decodes_to_both() {
        // A ping as the Bebop sends it (buffer 0, 8-byte timespec), then an ack.
        let ping = Frame {
            data_type: DataType::Data,
            buffer: 0,
            sequence: 9,
            payload: &[1, 0, 0, 0, 2, 0, 0, 0],
        };
        let bytes = ping.to_bytes();
        assert_eq!(&bytes[..7], &[2, 0, 9, 15, 0, 0, 0]);
        let mut datagram = bytes.clone();
        datagram.extend_from_slice(&[1, 139, 3, 8, 0, 0, 0, 42]);
        let frames: Vec<_> = Frames::new(&datagram).collect();
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0], Ok(ping));
        let ack = frames[1].clone().unwrap();
        assert_eq!(
            (ack.data_type, ack.buffer, ack.sequence, ack.payload),
            (DataType::Ack, 139, 3, &[42u8][..])
        );
    }

    #[test]
    fn bad_frames_are_typed_errors_and_end_the_datagram() {
        let good = [2u8, 10, 1, 8, 0, 0, 0, 5];
        let cases: [(&[u8], FrameError); 5] = [
            (&[2, 10, 1], FrameError::TruncatedHeader { have: 3 }),
            (
                &[2, 10, 1, 20, 0, 0, 0, 1],
                FrameError::Truncated { size: 20, have: 8 },
            ),
            (&[2, 10, 1, 3, 0, 0, 0], FrameError::Undersized { size: 3 }),
            (
                &[2, 10, 1, 0, 0, 0, 1],
                FrameError::Oversized { size: 1 << 24 },
            ),
            (&[9, 10, 1, 7, 0, 0, 0], FrameError::UnknownDataType(9)),
        ];
        for (bad, error) in cases {
            // A good frame, the bad one, then a good one that is never reached.
            let mut datagram = good.to_vec();
            datagram.extend_from_slice(bad);
            if matches!(
                error,
                FrameError::UnknownDataType(_) | FrameError::Undersized { .. }
            ) {
                datagram.extend_from_slice(&good);
            }
            let frames: Vec<_> = Frames::new(&datagram).collect();
            assert_eq!(frames.len(), 2, "{bad:?}");
            assert!(frames[0].is_ok());
            assert_eq!(frames[1], Err(error));
        }
    }
}
