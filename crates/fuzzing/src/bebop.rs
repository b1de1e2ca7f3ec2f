//! The Parrot Bebop 2's datagrams (ARSDK3 on UDP) into the gateway's Bebop session, as
//! they come from the drone.

use geom::Vec3;
use swarm_gateway::bebop::control::Measured;
use swarm_gateway::bebop::session::BebopSession;
use swarm_gateway::config::BebopConfig;
use swarm_gateway::safety::Command;

/// Datagrams, each prefixed by its length (two bytes, little-endian), to a session that
/// has done its handshake; between two datagrams the session steps 50 ms on a command
/// picked by the datagram's first byte (track, hold, land, cut), with a pose and a live
/// agent, so that its acknowledgements, retransmissions and phases run. Every datagram
/// it sends must be whole ARNetworkAL frames (which the `arsdk` decoder reads back).
pub fn bebop_datagram(data: &[u8]) {
    let mut session = BebopSession::new(BebopConfig::default());
    session.on_connected(0.0, 1_797_465_600);
    let measured = Measured {
        position: Vec3::new(1.0, 2.0, 1.0),
        velocity: Vec3::zeros(),
        yaw: 0.0,
    };
    let mut now = 0.0;
    let mut rest = data;
    while let [lo, hi, tail @ ..] = rest {
        let len = usize::from(u16::from_le_bytes([*lo, *hi])).min(tail.len());
        let (datagram, tail) = tail.split_at(len);
        rest = tail;
        session.handle_datagram(now, datagram);
        now += 0.05;
        let command = match datagram.first().map(|b| b % 4) {
            Some(0) | None => Command::Track {
                position: Vec3::new(1.5, 2.0, 1.0),
                velocity: Vec3::new(0.5, 0.0, 0.0),
            },
            Some(1) => Command::Hold {
                position: measured.position,
            },
            Some(2) => Command::Land,
            _ => Command::MotorCut,
        };
        session.step(now, command, Some(&measured), true);
        while let Some(out) = session.poll_transmit() {
            let mut frames = arsdk::Frames::new(&out);
            for frame in frames.by_ref() {
                assert!(frame.is_ok(), "the session sent a bad frame: {out:02x?}");
            }
            assert_eq!(frames.remaining(), 0, "{out:02x?}");
        }
    }
}
