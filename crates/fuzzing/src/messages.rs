//! The world and command channels: every message type of `transport::messages`, and the
//! gateway's own ones, which are encoded alike.

use serde::Serialize;
use serde::de::DeserializeOwned;
use swarm_gateway::messages::{GatewayState, MocapPose};
use swarm_gateway::safety::Emergency;
use transport::messages::{
    self, Clock, FaultCommand, Pose, ReferenceUpdate, Sensed, Setpoint, StepDone, StepGrant,
    Telemetry, WindowDone, WindowGrant,
};

/// The message types, in the order of the selector byte.
const KINDS: u8 = 14;

/// The first byte picks the message type (modulo the number of types), the rest is the
/// message as it arrives on its key. What decodes is checked as its receiver checks it,
/// and must round-trip: re-encoded, it decodes again and encodes to the same bytes (and
/// to the same value when it holds no NaN).
pub fn world_messages(data: &[u8]) {
    let _ = world_message_decodes(data);
}

/// [`world_messages`], telling whether the message decoded (a seed must).
pub fn world_message_decodes(data: &[u8]) -> bool {
    let Some((&kind, bytes)) = data.split_first() else {
        return false;
    };
    match kind % KINDS {
        0 => round_trip::<Pose>(bytes)
            .map(|p| {
                if p.check().is_ok() {
                    let _ = p.position_at(p.time + 0.1);
                }
            })
            .is_some(),
        1 => round_trip::<Sensed>(bytes).map(|s| s.check()).is_some(),
        2 => round_trip::<Clock>(bytes).map(|c| c.check()).is_some(),
        3 => round_trip::<Setpoint>(bytes).map(|s| s.check()).is_some(),
        // As the agent's shell takes it: where the reference is now.
        4 => round_trip::<ReferenceUpdate>(bytes)
            .map(|u| {
                for t in [0.0, 1.0, 1e6] {
                    let _ = u.reference.position_at(t);
                }
                let _ = u.reference.is_moving();
            })
            .is_some(),
        5 => round_trip::<Telemetry>(bytes).is_some(),
        6 => round_trip::<FaultCommand>(bytes).is_some(),
        7 => round_trip::<Emergency>(bytes).is_some(),
        8 => round_trip::<MocapPose>(bytes)
            .map(|m| m.is_finite())
            .is_some(),
        9 => round_trip::<GatewayState>(bytes).is_some(),
        // Lockstep's: the world's grant of a step, the emulator's of a window, their
        // answers.
        10 => round_trip::<StepGrant>(bytes).map(|g| g.check()).is_some(),
        11 => round_trip::<StepDone>(bytes).map(|d| d.check()).is_some(),
        12 => round_trip::<WindowGrant>(bytes)
            .map(|g| {
                if g.check().is_ok() {
                    let _ = g.deliveries_to(0);
                }
            })
            .is_some(),
        _ => round_trip::<WindowDone>(bytes).map(|d| d.check()).is_some(),
    }
}

/// Decodes `bytes` as a `T`; if it does, checks the round trip (module doc).
fn round_trip<T>(bytes: &[u8]) -> Option<T>
where
    T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug,
{
    let value: T = messages::decode(bytes).ok()?;
    let encoded = messages::encode(&value);
    let again: T = match messages::decode(&encoded) {
        Ok(v) => v,
        Err(e) => panic!("{value:?} encodes to bytes that do not decode: {e}"),
    };
    assert_eq!(
        messages::encode(&again),
        encoded,
        "{value:?}: encoding not stable"
    );
    // NaN is not equal to itself: compare values only when they are (the bytes agree).
    #[allow(clippy::eq_op)]
    if value == value {
        assert_eq!(again, value, "a message changed in a round trip");
    }
    Some(value)
}
