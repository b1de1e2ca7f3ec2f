//! `NAT_FRAMEOFDATA`: one frame of the motion-capture stream.
//!
//! The sections, in order: frame number; marker sets; the legacy unlabeled markers;
//! rigid bodies; skeletons (2.1+); assets (4.1+); labeled markers (2.3+); force plates
//! (2.9+); devices (2.11+); then the suffix: timecode, timestamp (a double since 2.7),
//! the camera mid-exposure, data-received and transmit stamps (3.0+), the precision
//! timestamp (4.0+), the frame's parameters, and the end-of-data tag. From 4.1 each
//! section is a count then its size in bytes.

use crate::reader::Reader;
use crate::{NatNetError, OLDEST_SUPPORTED, Version};

/// One rigid body of a frame, as Motive streams it (its own y-up frame and units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBody {
    pub id: i32,
    pub position: [f32; 3],
    /// `[qx, qy, qz, qw]`, the order of the wire.
    pub orientation: [f32; 4],
    /// Mean distance between the body's markers and their solved positions.
    pub mean_error: f32,
    /// Bit 0 of the body's parameters: Motive tracked it in this frame. Versions before
    /// 2.6 have no such bit and every body counts as tracked.
    pub tracking_valid: bool,
}

/// How many entries the sections we do not keep held (walked through and checked).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SectionCounts {
    pub marker_sets: u32,
    pub unlabeled_markers: u32,
    pub skeletons: u32,
    pub assets: u32,
    pub labeled_markers: u32,
    pub force_plates: u32,
    pub devices: u32,
}

/// A decoded frame of data: its rigid bodies and its suffix.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameOfData {
    pub frame_number: u32,
    pub rigid_bodies: Vec<RigidBody>,
    pub counts: SectionCounts,
    pub timecode: u32,
    pub timecode_sub: u32,
    /// Seconds since Motive started streaming (or the take's start in playback).
    pub timestamp: f64,
    /// Stamps of the server's clock, in ticks of `ServerInfo::clock_frequency` (3.0+).
    pub camera_mid_exposure: Option<u64>,
    pub data_received: Option<u64>,
    pub transmit: Option<u64>,
    /// Seconds and fractional seconds of the precision (PTP) clock (4.0+).
    pub precision_timestamp: Option<(u32, u32)>,
    /// Bit 0: recording; bit 1: the tracked models changed.
    pub params: u16,
}

impl FrameOfData {
    pub fn rigid_body(&self, id: i32) -> Option<&RigidBody> {
        self.rigid_bodies.iter().find(|b| b.id == id)
    }

    pub fn is_recording(&self) -> bool {
        self.params & 0x01 != 0
    }

    pub fn tracked_models_changed(&self) -> bool {
        self.params & 0x02 != 0
    }
}

/// Walks one section: its count (and from 4.1 its byte size, which must be exactly what
/// the entries take), then `each` once per entry of at least `min_size` bytes.
fn section<'a>(
    r: &mut Reader<'a>,
    sized: bool,
    what: &'static str,
    min_size: usize,
    mut each: impl FnMut(&mut Reader<'a>) -> Result<(), NatNetError>,
) -> Result<u32, NatNetError> {
    if !sized {
        let count = r.count(min_size, what)?;
        for _ in 0..count {
            each(r)?;
        }
        return Ok(count);
    }
    let count = r.u32(what)?;
    let declared = r.u32(what)?;
    let body = r.bytes(declared as usize, what)?;
    let mut inner = Reader::new(body);
    let fits = (count as usize)
        .checked_mul(min_size)
        .is_some_and(|n| n <= body.len());
    if !fits {
        return Err(NatNetError::CountTooLarge {
            what,
            count,
            left: body.len(),
        });
    }
    for _ in 0..count {
        // Every way an entry can fail inside the section is running out of its bytes:
        // the declared size is what is wrong.
        each(&mut inner).map_err(|_| NatNetError::SectionOverrun { what, declared })?;
    }
    if inner.left() != 0 {
        return Err(NatNetError::SectionSize {
            what,
            declared,
            actual: body.len() - inner.left(),
        });
    }
    Ok(count)
}

fn rigid_body_min_size(v: Version) -> usize {
    let mut n = 4 + 12 + 16 + 4;
    if !v.at_least(3, 0) {
        n += 4;
    }
    if v.at_least(2, 6) {
        n += 2;
    }
    n
}

fn rigid_body(r: &mut Reader<'_>, v: Version) -> Result<RigidBody, NatNetError> {
    let id = r.i32("rigid body id")?;
    let position = r.f32s::<3>("rigid body position")?;
    let orientation = r.f32s::<4>("rigid body orientation")?;
    if !v.at_least(3, 0) {
        // Before 3.0 the body's markers came with it: positions, then ids and sizes.
        let markers = r.count(12 + 4 + 4, "rigid body markers")? as usize;
        r.bytes(markers * 20, "rigid body markers")?;
    }
    let mean_error = r.f32("rigid body error")?;
    let tracking_valid = if v.at_least(2, 6) {
        r.u16("rigid body params")? & 0x01 != 0
    } else {
        true
    };
    Ok(RigidBody {
        id,
        position,
        orientation,
        mean_error,
        tracking_valid,
    })
}

/// Force plates and devices: an id, then channels of `f32` samples.
fn channels(r: &mut Reader<'_>, what: &'static str) -> Result<(), NatNetError> {
    r.i32(what)?;
    let channels = r.count(4, what)?;
    for _ in 0..channels {
        let samples = r.count(4, what)? as usize;
        r.bytes(samples * 4, what)?;
    }
    Ok(())
}

/// The payload of a `NAT_FRAMEOFDATA` (after the header) of a stream of `version`.
pub fn decode_frame(payload: &[u8], version: Version) -> Result<FrameOfData, NatNetError> {
    let mut frame = FrameOfData::default();
    decode_frame_into(payload, version, &mut frame)?;
    Ok(frame)
}

/// [`decode_frame`] into `frame`, reusing its rigid bodies' storage: a receiver decodes
/// every frame of a stream of a hundred or more a second without allocating. On an
/// error `frame` holds part of the datagram and must not be used.
pub fn decode_frame_into(
    payload: &[u8],
    version: Version,
    frame: &mut FrameOfData,
) -> Result<(), NatNetError> {
    let v = version;
    if !v.at_least(OLDEST_SUPPORTED.major, OLDEST_SUPPORTED.minor) {
        return Err(NatNetError::UnsupportedVersion(v));
    }
    let sized = v.at_least(4, 1);
    let mut r = Reader::new(payload);
    let frame_number = r.u32("frame number")?;
    let mut counts = SectionCounts {
        marker_sets: section(&mut r, sized, "marker sets", 5, |r| {
            r.c_string("marker set name")?;
            let markers = r.count(12, "marker set markers")? as usize;
            r.bytes(markers * 12, "marker set markers")?;
            Ok(())
        })?,
        unlabeled_markers: section(&mut r, sized, "unlabeled markers", 12, |r| {
            r.bytes(12, "unlabeled marker").map(drop)
        })?,
        ..SectionCounts::default()
    };
    let mut rigid_bodies = std::mem::take(&mut frame.rigid_bodies);
    rigid_bodies.clear();
    let bodies = section(&mut r, sized, "rigid bodies", rigid_body_min_size(v), |r| {
        rigid_bodies.push(rigid_body(r, v)?);
        Ok(())
    });
    frame.rigid_bodies = rigid_bodies;
    bodies?;
    if v.at_least(2, 1) {
        counts.skeletons = section(&mut r, sized, "skeletons", 8, |r| {
            r.i32("skeleton id")?;
            let bones = r.count(rigid_body_min_size(v), "skeleton rigid bodies")?;
            for _ in 0..bones {
                rigid_body(r, v)?;
            }
            Ok(())
        })?;
    }
    if v.at_least(4, 1) {
        counts.assets = section(&mut r, sized, "assets", 12, |r| {
            r.i32("asset id")?;
            // Rigid bodies: id, position, orientation, error, params.
            let bodies = r.count(38, "asset rigid bodies")? as usize;
            r.bytes(bodies * 38, "asset rigid bodies")?;
            // Markers: id, position, size, params, residual.
            let markers = r.count(26, "asset markers")? as usize;
            r.bytes(markers * 26, "asset markers")?;
            Ok(())
        })?;
    }
    if v.at_least(2, 3) {
        let mut size = 4 + 12 + 4;
        if v.at_least(2, 6) {
            size += 2;
        }
        if v.at_least(3, 0) {
            size += 4;
        }
        counts.labeled_markers = section(&mut r, sized, "labeled markers", size, |r| {
            r.bytes(size, "labeled marker").map(drop)
        })?;
    }
    if v.at_least(2, 9) {
        counts.force_plates = section(&mut r, sized, "force plates", 8, |r| {
            channels(r, "force plate")
        })?;
    }
    if v.at_least(2, 11) {
        counts.devices = section(&mut r, sized, "devices", 8, |r| channels(r, "device"))?;
    }
    let timecode = r.u32("timecode")?;
    let timecode_sub = r.u32("timecode")?;
    let timestamp = if v.at_least(2, 7) {
        r.f64("timestamp")?
    } else {
        f64::from(r.f32("timestamp")?)
    };
    // The receiver dates its poses by it: a NaN would poison its clock.
    if !timestamp.is_finite() {
        return Err(NatNetError::NotFinite("timestamp"));
    }
    let (mut camera_mid_exposure, mut data_received, mut transmit) = (None, None, None);
    if v.at_least(3, 0) {
        camera_mid_exposure = Some(r.u64("mid-exposure stamp")?);
        data_received = Some(r.u64("data-received stamp")?);
        transmit = Some(r.u64("transmit stamp")?);
    }
    let precision_timestamp = if v.at_least(4, 0) {
        Some((r.u32("precision timestamp")?, r.u32("precision timestamp")?))
    } else {
        None
    };
    let params = r.u16("frame params")?;
    // The end-of-data tag (4 bytes); some servers leave it out.
    match r.left() {
        0 | 4 => {}
        n => return Err(NatNetError::TrailingBytes(n)),
    }
    let rigid_bodies = std::mem::take(&mut frame.rigid_bodies);
    *frame = FrameOfData {
        frame_number,
        rigid_bodies,
        counts,
        timecode,
        timecode_sub,
        timestamp,
        camera_mid_exposure,
        data_received,
        transmit,
        precision_timestamp,
        params,
    };
    Ok(())
}
