//! Layout tests against frames assembled here field by field, following OptiTrack's
//! published packet layout; `peers/gateway/tests/natnet_mocap.rs` checks the decoder
//! against an independent implementation.

use proptest::prelude::*;

use super::*;

/// Assembles a frame of data of `version` with every kind of section.
struct FrameBytes {
    v: Version,
    out: Vec<u8>,
}

impl FrameBytes {
    fn new(v: Version) -> Self {
        Self { v, out: Vec::new() }
    }
    fn u16(&mut self, x: u16) {
        self.out.extend_from_slice(&x.to_le_bytes());
    }
    fn u32(&mut self, x: u32) {
        self.out.extend_from_slice(&x.to_le_bytes());
    }
    fn f32(&mut self, x: f32) {
        self.out.extend_from_slice(&x.to_le_bytes());
    }
    /// A section: its count, its size from 4.1, then what `fill` writes.
    fn section(&mut self, count: u32, fill: impl FnOnce(&mut Self)) {
        self.u32(count);
        let size_at = self.out.len();
        if self.v.at_least(4, 1) {
            self.u32(0);
        }
        let start = self.out.len();
        fill(self);
        if self.v.at_least(4, 1) {
            let size = (self.out.len() - start) as u32;
            self.out[size_at..size_at + 4].copy_from_slice(&size.to_le_bytes());
        }
    }
    fn rigid_body(&mut self, id: i32, p: [f32; 3], q: [f32; 4], tracked: bool) {
        self.u32(id as u32);
        p.iter().chain(&q).for_each(|&x| self.f32(x));
        if !self.v.at_least(3, 0) {
            self.u32(2);
            (0..6).for_each(|i| self.f32(i as f32));
            (0..2).for_each(|i| self.u32(i));
            (0..2).for_each(|_| self.f32(0.01));
        }
        self.f32(0.0005);
        if self.v.at_least(2, 6) {
            self.u16(if tracked { 1 } else { 0 });
        }
    }

    /// Frame 42: two marker sets, three unlabeled markers, bodies 1 (tracked) and 2
    /// (not), a skeleton of two bones, an asset, two labeled markers, a force plate and a
    /// device, timestamp 12.5 s.
    fn full(v: Version) -> Vec<u8> {
        let mut f = Self::new(v);
        f.u32(42);
        f.section(2, |f| {
            for name in [&b"drone\0"[..], b"all\0"] {
                f.out.extend_from_slice(name);
                f.u32(2);
                (0..6).for_each(|i| f.f32(i as f32));
            }
        });
        f.section(3, |f| (0..9).for_each(|i| f.f32(i as f32)));
        f.section(2, |f| {
            f.rigid_body(1, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0], true);
            f.rigid_body(2, [-1.0, 0.5, 0.0], [0.5, 0.5, 0.5, 0.5], false);
        });
        if v.at_least(2, 1) {
            f.section(1, |f| {
                f.u32(7);
                f.u32(2);
                f.rigid_body((7 << 16) | 1, [0.0; 3], [0.0, 0.0, 0.0, 1.0], true);
                f.rigid_body((7 << 16) | 2, [0.1; 3], [0.0, 0.0, 0.0, 1.0], true);
            });
        }
        if v.at_least(4, 1) {
            f.section(1, |f| {
                f.u32(9);
                f.u32(1);
                f.out.extend_from_slice(&[0u8; 38]);
                f.u32(2);
                f.out.extend_from_slice(&[0u8; 52]);
            });
        }
        if v.at_least(2, 3) {
            f.section(2, |f| {
                for id in [0x0001_0001u32, 0x0001_0002] {
                    f.u32(id);
                    (0..4).for_each(|i| f.f32(i as f32));
                    if v.at_least(2, 6) {
                        f.u16(0x04);
                    }
                    if v.at_least(3, 0) {
                        f.f32(0.0002);
                    }
                }
            });
        }
        let channels = |f: &mut Self| {
            f.u32(3);
            f.u32(2);
            f.u32(1);
            f.f32(9.81);
            f.u32(2);
            f.f32(1.0);
            f.f32(2.0);
        };
        if v.at_least(2, 9) {
            f.section(1, channels);
        }
        if v.at_least(2, 11) {
            f.section(1, channels);
        }
        f.u32(0x0102_0304);
        f.u32(5);
        if v.at_least(2, 7) {
            f.out.extend_from_slice(&12.5f64.to_le_bytes());
        } else {
            f.f32(12.5);
        }
        if v.at_least(3, 0) {
            for stamp in [1000u64, 1100, 1250] {
                f.out.extend_from_slice(&stamp.to_le_bytes());
            }
        }
        if v.at_least(4, 0) {
            f.u32(1_700_000_000);
            f.u32(123);
        }
        f.u16(0x02);
        f.u32(0);
        f.out
    }
}

fn datagram(id: u16, payload: &[u8]) -> Vec<u8> {
    let mut d = id.to_le_bytes().to_vec();
    d.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    d.extend_from_slice(payload);
    d
}

const VERSIONS: [Version; 7] = [
    Version::new(2, 5),
    Version::new(2, 11),
    Version::new(3, 0),
    Version::new(3, 1),
    Version::new(4, 0),
    Version::new(4, 1),
    Version::new(4, 4),
];

fn frame(bytes: &[u8], v: Version) -> Result<FrameOfData, NatNetError> {
    match decode(&datagram(message_id::FRAMEOFDATA, bytes), v)? {
        Message::FrameOfData(f) => Ok(f),
        other => panic!("not a frame: {other:?}"),
    }
}

#[test]
fn every_version_keeps_the_rigid_bodies_and_walks_past_the_rest() {
    for v in VERSIONS {
        let f = frame(&FrameBytes::full(v), v).unwrap_or_else(|e| panic!("{v}: {e}"));
        assert_eq!(f.frame_number, 42, "{v}");
        assert_eq!(f.rigid_bodies.len(), 2, "{v}");
        let one = f.rigid_body(1).unwrap();
        assert_eq!(one.position, [1.0, 2.0, 3.0]);
        assert_eq!(one.orientation, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(one.mean_error, 0.0005);
        assert!(one.tracking_valid);
        // Before 2.6 there is no tracking bit: every body counts as tracked.
        assert_eq!(f.rigid_body(2).unwrap().tracking_valid, !v.at_least(2, 6));
        assert_eq!(f.timestamp, 12.5);
        assert_eq!((f.timecode, f.timecode_sub), (0x0102_0304, 5));
        assert_eq!(f.counts.marker_sets, 2);
        assert_eq!(f.counts.unlabeled_markers, 3);
        assert_eq!(f.counts.skeletons, 1);
        assert_eq!(f.counts.assets, u32::from(v.at_least(4, 1)));
        assert_eq!(f.counts.labeled_markers, 2);
        assert_eq!(f.counts.force_plates, u32::from(v.at_least(2, 9)));
        assert_eq!(f.counts.devices, u32::from(v.at_least(2, 11)));
        assert!(f.tracked_models_changed() && !f.is_recording());
        let stamps = (f.camera_mid_exposure, f.data_received, f.transmit);
        if v.at_least(3, 0) {
            assert_eq!(stamps, (Some(1000), Some(1100), Some(1250)));
        } else {
            assert_eq!(stamps, (None, None, None));
        }
        let precision = v.at_least(4, 0).then_some((1_700_000_000, 123));
        assert_eq!(f.precision_timestamp, precision);
    }
}

#[test]
fn the_end_of_data_tag_may_be_missing_but_nothing_else_may_follow() {
    let v = Version::new(3, 1);
    let full = FrameBytes::full(v);
    assert!(frame(&full[..full.len() - 4], v).is_ok());
    let mut longer = full.clone();
    longer.push(0);
    assert_eq!(frame(&longer, v), Err(NatNetError::TrailingBytes(5)));
}

#[test]
fn a_timestamp_that_is_not_a_finite_number_is_refused() {
    // Found by the fuzzer: a NaN timestamp gave the receiver's poses a NaN time.
    let v = Version::new(3, 1);
    let full = FrameBytes::full(v);
    let at = full
        .windows(8)
        .position(|w| w == 12.5f64.to_le_bytes())
        .expect("the timestamp's bytes");
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut spoiled = full.clone();
        spoiled[at..at + 8].copy_from_slice(&bad.to_le_bytes());
        assert_eq!(
            frame(&spoiled, v),
            Err(NatNetError::NotFinite("timestamp")),
            "{bad}"
        );
    }
}

#[test]
fn every_cut_short_frame_is_an_error() {
    for v in VERSIONS {
        let full = FrameBytes::full(v);
        // Without the end-of-data tag a frame is still whole: cut before it.
        for len in 0..full.len() - 4 {
            assert!(frame(&full[..len], v).is_err(), "{v}: {len} bytes decoded");
        }
    }
}

#[test]
fn a_frame_read_with_the_wrong_version_is_refused() {
    // The 3.x layout read as 4.x misses the precision timestamp, and 4.1's section sizes
    // are not 4.0's counts: the strict end check catches both.
    let cases = [
        (Version::new(3, 1), Version::new(4, 0)),
        (Version::new(4, 0), Version::new(3, 1)),
        (Version::new(4, 1), Version::new(4, 0)),
        (Version::new(4, 0), Version::new(4, 1)),
    ];
    for (sent, read) in cases {
        assert!(
            frame(&FrameBytes::full(sent), read).is_err(),
            "{sent} read as {read}"
        );
    }
}

#[test]
fn section_sizes_of_4_1_must_match_their_contents() {
    let v = Version::new(4, 1);
    let full = FrameBytes::full(v);
    // The marker sets' size is at offset 8 (after the frame number and the count).
    for delta in [-1i64, 1, 1000] {
        let mut bad = full.clone();
        let size = u32::from_le_bytes(bad[8..12].try_into().unwrap());
        let size = (i64::from(size) + delta) as u32;
        bad[8..12].copy_from_slice(&size.to_le_bytes());
        let e = frame(&bad, v).unwrap_err();
        assert!(
            matches!(
                e,
                NatNetError::SectionSize {
                    what: "marker sets",
                    ..
                } | NatNetError::SectionOverrun {
                    what: "marker sets",
                    ..
                } | NatNetError::Truncated {
                    what: "marker sets",
                    ..
                }
            ),
            "{delta}: {e}"
        );
    }
}

#[test]
fn counts_beyond_the_packet_are_refused_before_any_allocation() {
    let v = Version::new(3, 0);
    let mut bad = FrameBytes::full(v);
    // The marker set count.
    bad[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        frame(&bad, v),
        Err(NatNetError::CountTooLarge {
            what: "marker sets",
            count: u32::MAX,
            ..
        })
    ));
    // 4.1: a count that its declared size cannot hold.
    let v = Version::new(4, 1);
    let mut bad = FrameBytes::full(v);
    bad[4..8].copy_from_slice(&1_000_000u32.to_le_bytes());
    assert!(matches!(
        frame(&bad, v),
        Err(NatNetError::CountTooLarge { .. })
    ));
}

#[test]
fn headers_must_agree_with_the_datagram() {
    assert_eq!(
        decode(&[7, 0, 0], Version::new(3, 0)),
        Err(NatNetError::NoHeader(3))
    );
    let mut d = datagram(
        message_id::FRAMEOFDATA,
        &FrameBytes::full(Version::new(3, 0)),
    );
    d.pop();
    assert!(matches!(
        decode(&d, Version::new(3, 0)),
        Err(NatNetError::PayloadSize { .. })
    ));
    assert_eq!(
        decode(
            &datagram(message_id::UNRECOGNIZED_REQUEST, &[]),
            Version::new(3, 0)
        ),
        Ok(Message::UnrecognizedRequest)
    );
    assert_eq!(
        decode(&datagram(message_id::MODELDEF, &[1, 2]), Version::new(3, 0)),
        Ok(Message::Other(message_id::MODELDEF))
    );
    assert_eq!(
        frame(&FrameBytes::full(Version::new(3, 0)), Version::new(1, 9)),
        Err(NatNetError::UnsupportedVersion(Version::new(1, 9)))
    );
}

fn server_info_payload(extension: bool) -> Vec<u8> {
    let mut p = vec![0u8; 256];
    p[..6].copy_from_slice(b"Motive");
    p.extend_from_slice(&[3, 1, 0, 2]);
    p.extend_from_slice(&[4, 1, 0, 0]);
    if extension {
        p.extend_from_slice(&10_000_000u64.to_le_bytes());
        p.extend_from_slice(&1511u16.to_le_bytes());
        p.push(1);
        p.extend_from_slice(&[239, 255, 42, 99]);
    }
    p
}

#[test]
fn server_info_gives_the_stream_version_and_the_clock() {
    let d = datagram(message_id::SERVERINFO, &server_info_payload(true));
    let Ok(Message::ServerInfo(info)) = decode(&d, Version::default()) else {
        panic!("not server info");
    };
    assert_eq!(info.application, "Motive");
    assert_eq!(
        info.application_version,
        Version {
            major: 3,
            minor: 1,
            revision: 0,
            build: 2
        }
    );
    assert_eq!(info.natnet_version, Version::new(4, 1));
    assert_eq!(info.clock_frequency, Some(10_000_000));
    assert_eq!(info.data_port, Some(1511));
    assert_eq!(info.multicast, Some(true));
    assert_eq!(info.multicast_group, Some([239, 255, 42, 99]));
    let short = decode_server_info(&server_info_payload(false)).unwrap();
    assert_eq!(
        (short.natnet_version, short.clock_frequency),
        (Version::new(4, 1), None)
    );
    assert!(decode_server_info(&server_info_payload(false)[..263]).is_err());
    let unterminated = [b'M'; 264];
    assert_eq!(
        decode_server_info(&unterminated),
        Err(NatNetError::UnterminatedString {
            what: "server name"
        })
    );
}

#[test]
fn requests_are_what_optitrack_clients_send() {
    assert_eq!(encode_connect(), [0, 0, 5, 0, b'P', b'i', b'n', b'g', 0]);
    assert_eq!(encode_keepalive(), [10, 0, 1, 0, 0]);
}

#[test]
fn versions_parse_and_order_by_major_then_minor() {
    assert_eq!("4.1".parse::<Version>(), Ok(Version::new(4, 1)));
    assert_eq!(
        "3.0.1.2".parse::<Version>().map(|v| (v.revision, v.build)),
        Ok((1, 2))
    );
    assert!("4".parse::<Version>().is_err());
    assert!("4.x".parse::<Version>().is_err());
    assert!("4.256".parse::<Version>().is_err());
    assert!(Version::new(2, 11).at_least(2, 9) && !Version::new(2, 9).at_least(2, 11));
    assert!(Version::new(4, 0).at_least(3, 1) && Version::new(3, 1) < Version::new(4, 0));
}

fn any_version() -> impl Strategy<Value = Version> {
    (0u8..6, 0u8..13).prop_map(|(major, minor)| Version::new(major, minor))
}

proptest! {
    #[test]
    fn any_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048), v in any_version()) {
        let _ = decode(&bytes, v);
        let _ = decode(&datagram(message_id::FRAMEOFDATA, &bytes), v);
        let _ = decode_server_info(&bytes);
    }

    #[test]
    fn corrupted_frames_never_panic(
        which in 0usize..VERSIONS.len(),
        read_as in any_version(),
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = FrameBytes::full(VERSIONS[which]);
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        let len = cut.index(bytes.len() + 1);
        let _ = decode(&datagram(message_id::FRAMEOFDATA, &bytes[..len]), read_as);
    }
}
