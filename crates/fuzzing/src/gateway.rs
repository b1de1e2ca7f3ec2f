//! The gateway's inputs: the MAVLink bytes of the vehicle link into the codec and the
//! vehicle session, and the Zenoh samples (setpoints, emergencies, motion capture) into
//! the safety core.

use geom::Vec3;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use swarm_gateway::autopilot::codec::Codec;
use swarm_gateway::autopilot::vehicle::{VehicleEvent, VehicleSession};
use swarm_gateway::config::{MavlinkConfig, SafetyConfig, StackChoice};
use swarm_gateway::messages::MocapPose;
use swarm_gateway::safety::{Command, Emergency, Fence, Supervisor};
use transport::messages::{self, Pose, Setpoint};

/// The key of a signed link in [`gateway_mavlink`] (and of the seeds' signed frames).
pub const SIGNING_KEY: [u8; 32] = [3; 32];
/// Seconds between two frames of [`gateway_mavlink`]: the session's timeouts and
/// retries happen within an input of a few hundred frames.
const FRAME_PERIOD: f64 = 0.02;

pub fn mavlink_config(stack: StackChoice) -> MavlinkConfig {
    MavlinkConfig {
        url: "udpin:0.0.0.0:14540".into(),
        stack,
        system_id: 1,
        component_id: 191,
        takeoff_height: 1.0,
        setpoint_rate: 20.0,
        local_origin: [0.5, -0.5, 0.0],
        yaw_deg: 30.0,
        signing_key: None,
        link_timeout: 2.0,
    }
}

pub fn fence() -> Fence {
    Fence {
        min: Vec3::new(-5.0, -5.0, 0.0),
        max: Vec3::new(5.0, 5.0, 4.0),
    }
}

/// The first byte configures the link: bit 0 a signed link, bits 1-2 the stack, bit 3
/// datagrams (each chunk ends its frames) instead of a stream, bits 4-7 the chunk size
/// (1 to 16 times 16 bytes); the rest are the bytes from the vehicle. Every frame the
/// codec accepts goes to the vehicle session, as the gateway's loop does it, with the
/// safety core's commands and the session's replies in between; every frame must
/// re-encode to bytes that decode to the same frame, and every message the session
/// sends must encode and decode alike.
pub fn gateway_mavlink(data: &[u8]) {
    let Some((&control, bytes)) = data.split_first() else {
        return;
    };
    let key = (control & 1 != 0).then_some(SIGNING_KEY);
    let stack = match (control >> 1) & 3 {
        1 => StackChoice::Px4,
        2 => StackChoice::Ardupilot,
        _ => StackChoice::Auto,
    };
    let datagrams = control & 8 != 0;
    let chunk = 16 * (1 + usize::from(control >> 4));

    let mut rx = Codec::new(1, 191, key);
    let mut tx = Codec::new(1, 191, key);
    let mut session = VehicleSession::new(mavlink_config(stack));
    let mut supervisor = Supervisor::new(SafetyConfig::default(), fence());
    let mut now = 0.0;
    for piece in bytes.chunks(chunk) {
        rx.push(piece);
        while let Some(frame) = rx.next_frame() {
            now += FRAME_PERIOD;
            let Ok((header, message)) = frame else {
                continue;
            };
            frame_round_trip(header, &message);
            if let Some(VehicleEvent::Position { position, velocity }) =
                session.handle(now, header, &message)
            {
                supervisor.on_pose(Pose {
                    time: now,
                    position,
                    velocity,
                });
            }
            if session.ready() {
                supervisor.on_ready(now);
            }
            // The agent talks: a setpoint towards the fence's middle.
            supervisor.on_setpoint(
                now,
                Setpoint {
                    time: now,
                    velocity: Vec3::new(0.3, -0.2, 0.1),
                    target: Some(Vec3::new(0.0, 0.0, 2.0)),
                },
            );
            let command = supervisor.command(now);
            check_command(&command, supervisor.fence());
            session.step(now, command, supervisor.agent_alive(now));
            while let Some(out) = session.poll_transmit() {
                message_round_trip(&mut tx, &out);
            }
        }
        if datagrams {
            rx.discard_partial();
        }
    }
}

/// A received frame, encoded again, must decode to a frame that encodes to the same
/// bytes (a message holds floats, so bytes are compared rather than values).
fn frame_round_trip(header: MavHeader, message: &MavMessage) {
    let mut tx = Codec::new(header.system_id as u8, header.component_id, None);
    let bytes = tx.encode(message).to_vec();
    let mut rx = Codec::new(1, 191, None);
    rx.push(&bytes);
    match rx.next_frame() {
        Some(Ok((_, again))) => {
            let mut tx2 = Codec::new(header.system_id as u8, header.component_id, None);
            assert_eq!(
                tx2.encode(&again),
                &bytes[..],
                "{message:?}: encoding not stable"
            );
        }
        other => panic!("{message:?} encodes to a frame that does not decode: {other:?}"),
    }
}

/// What the session sends must be a frame the vehicle can read.
fn message_round_trip(tx: &mut Codec, message: &MavMessage) {
    let signed = tx.signed();
    let bytes = tx.encode(message).to_vec();
    let mut rx = Codec::new(1, 1, signed.then_some(SIGNING_KEY));
    rx.push(&bytes);
    match rx.next_frame() {
        Some(Ok(_)) => {}
        other => panic!("the gateway sent {message:?} as a frame that does not decode: {other:?}"),
    }
}

/// The safety core never tells the vehicle to go outside the fence, nor anything but
/// finite numbers, nor faster than its limit.
fn check_command(command: &Command, fence: &Fence) {
    let limits = SafetyConfig::default();
    match command {
        Command::Track { position, velocity } => {
            assert!(
                fence.contains(position),
                "track outside the fence: {command:?}"
            );
            assert!(
                velocity.iter().all(|x| x.is_finite())
                    && velocity.norm() <= limits.max_speed + 1e-9,
                "track velocity: {command:?}"
            );
        }
        Command::Hold { position } => {
            assert!(
                fence.contains(position),
                "hold outside the fence: {command:?}"
            );
        }
        Command::Idle | Command::Land | Command::MotorCut => {}
    }
}

/// The gateway's Zenoh samples, one after another: each record is a kind byte (modulo
/// 4: setpoint, emergency, motion-capture pose, readiness), a length byte and that many
/// bytes of the sample as it arrives (`transport::messages` encoding); between records
/// 50 ms pass and the safety core is asked for its command, which must stay finite,
/// inside the fence and within the speed limit.
pub fn gateway_inputs(data: &[u8]) {
    let mut supervisor = Supervisor::new(SafetyConfig::default(), fence());
    let mut rest = data;
    let mut now = 0.0;
    while let [kind, len, tail @ ..] = rest {
        let n = usize::from(*len).min(tail.len());
        let (sample, after) = tail.split_at(n);
        rest = after;
        now += 0.05;
        match kind % 4 {
            0 => {
                if let Ok(s) = messages::decode::<Setpoint>(sample) {
                    supervisor.on_setpoint(now, s);
                }
            }
            1 => {
                if let Ok(e) = messages::decode::<Emergency>(sample) {
                    supervisor.on_emergency(e);
                }
            }
            2 => {
                // As the gateway's loop takes a motion-capture pose.
                if let Ok(m) = messages::decode::<MocapPose>(sample)
                    && m.is_finite()
                {
                    supervisor.on_pose(Pose {
                        time: m.time,
                        position: m.position,
                        velocity: Vec3::zeros(),
                    });
                }
            }
            _ => supervisor.on_ready(now),
        }
        let command = supervisor.command(now);
        check_command(&command, supervisor.fence());
    }
}
