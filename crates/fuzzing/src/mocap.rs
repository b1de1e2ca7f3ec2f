//! Motion capture: NatNet datagrams (OptiTrack Motive) into the decoder and into the
//! gateway's receiver, as they come off the network.

use std::net::Ipv4Addr;

use natnet::Version;
use swarm_gateway::natnet_source::{NatNetConfig, NatNetTracker};

/// The versions a datagram is read as, by the first byte of the input.
const VERSIONS: [Version; 6] = [
    Version::new(2, 11),
    Version::new(3, 0),
    Version::new(3, 1),
    Version::new(4, 0),
    Version::new(4, 1),
    Version::new(4, 4),
];

/// The first byte picks the NatNet version the frames are read as; the rest are
/// datagrams, each prefixed by its length (two bytes, little-endian), so that an input
/// holds several: a server description before frames changes how they are read. Each goes to the
/// decoder and to the receiver of rigid body 1; a pose the receiver gives must be
/// finite with a unit attitude, and the counters must add up.
pub fn natnet_datagram(data: &[u8]) {
    let Some((&control, mut rest)) = data.split_first() else {
        return;
    };
    let version = VERSIONS[usize::from(control) % VERSIONS.len()];
    let mut config = NatNetConfig::new(Ipv4Addr::LOCALHOST, 1);
    config.assume_version = Some(version);
    let mut tracker = NatNetTracker::new(config);
    let mut now = 0.0;
    let mut datagrams = 0u64;
    while let [lo, hi, tail @ ..] = rest {
        let len = usize::from(u16::from_le_bytes([*lo, *hi])).min(tail.len());
        let (datagram, tail) = tail.split_at(len);
        rest = tail;
        datagrams += 1;
        let _ = natnet::decode(datagram, version);
        now += 0.01;
        if let Some(pose) = tracker.on_datagram(now, now, datagram) {
            assert!(pose.is_finite(), "{pose:?}");
            let norm = pose.attitude.iter().map(|q| q * q).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-3, "attitude norm {norm}");
        }
        let _ = tracker.poll_request(now);
    }
    let c = tracker.counters();
    assert!(c.frames_decoded + c.frames_rejected <= datagrams);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The corpus's captures of the test's Motive stand-in (`tests/oracles/natnet_server.py`)
    /// are real streams: the server's description, then frames with body 1 tracked.
    #[test]
    fn the_committed_captures_decode_to_frames_and_poses() {
        let dir = crate::seeds::repo_root().join("fuzz/corpus/natnet_datagram");
        let mut captures = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if !path
                .file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("motive-")
            {
                continue;
            }
            captures += 1;
            let data = std::fs::read(&path).unwrap();
            let mut rest = &data[1..];
            let mut tracker = NatNetTracker::new(NatNetConfig::new(Ipv4Addr::LOCALHOST, 1));
            let mut poses = 0;
            while let [lo, hi, tail @ ..] = rest {
                let len = usize::from(u16::from_le_bytes([*lo, *hi]));
                let (datagram, tail) = tail.split_at(len);
                rest = tail;
                poses += usize::from(tracker.on_datagram(0.0, 0.0, datagram).is_some());
            }
            let c = tracker.counters();
            assert!(tracker.server_info().is_some(), "{}", path.display());
            assert!(c.frames_decoded >= 10, "{}: {c:?}", path.display());
            assert!(poses >= 8, "{}: {poses} poses", path.display());
        }
        assert_eq!(captures, 5);
    }
}
