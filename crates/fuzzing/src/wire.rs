//! The radio: [`protocol::wire`] envelopes, and an agent that is handed them.

use geom::Vec3;
use protocol::wire::{self, WireError};
use protocol::{Agent, AgentConfig, Input, Reference, SensedObstacle};

/// The swarm of the agents that make the seeds and of [`agent_message`]'s agent.
pub const SWARM: u32 = 0;

/// `protocol::wire::decode` for the swarm the header names; what decodes must encode,
/// and its encoding must decode to the same envelope and encode to the same bytes.
pub fn wire_envelope(data: &[u8]) {
    let (swarm, decoded) = match wire::decode(data, SWARM) {
        Err(WireError::WrongSwarm { got, .. }) => (got, wire::decode(data, got)),
        other => (SWARM, other),
    };
    let Ok(envelope) = decoded else { return };
    let bytes = match wire::encode(&envelope) {
        Ok(bytes) => bytes,
        Err(e) => panic!("a decoded envelope does not encode: {e}"),
    };
    assert!(
        bytes.len() <= data.len(),
        "the encoding ({} bytes) is longer than what decoded to it ({} bytes)",
        bytes.len(),
        data.len()
    );
    match wire::decode(&bytes, swarm) {
        Ok(again) => {
            assert_eq!(again, envelope, "an envelope changed in a round trip");
            assert_eq!(
                wire::encode(&again).ok(),
                Some(bytes),
                "encoding not stable"
            );
        }
        Err(e) => panic!("the encoding of a decoded envelope does not decode: {e}"),
    }
}

/// The agents of [`agent_message`] and of the seeds: a team of three of the thesis's
/// defaults heading for one fixed reference.
pub fn team() -> Vec<u32> {
    vec![1, 2, 3]
}

pub fn reference() -> Reference {
    Reference::Fixed {
        position: Vec3::new(14.0, 8.0, 6.0),
    }
}

/// Where agent `id` is and what it senses, for the seeds and [`agent_message`].
pub fn observation(id: u32) -> (Vec3, Vec<SensedObstacle>) {
    let position = Vec3::new(2.0, 2.0 + 1.5 * f64::from(id), 2.0);
    let obstacle = SensedObstacle {
        id: 7,
        vertices: [
            (5.0, 3.0, 0.0),
            (6.0, 3.0, 0.0),
            (6.0, 5.0, 0.0),
            (5.0, 5.0, 0.0),
            (5.0, 3.0, 4.0),
            (6.0, 3.0, 4.0),
            (6.0, 5.0, 4.0),
            (5.0, 5.0, 4.0),
        ]
        .iter()
        .map(|&(x, y, z)| Vec3::new(x, y, z))
        .collect(),
        velocity: Vec3::zeros(),
    };
    (position, vec![obstacle])
}

/// Agent 2 of [`team`], observed and ticked, is handed the bytes as a neighbour's message
/// in the middle of an epoch and runs on to the next: nothing the bytes say may panic it.
pub fn agent_message(data: &[u8]) {
    let Ok(mut agent) = Agent::new(AgentConfig::with_defaults(2, team()), reference()) else {
        return;
    };
    let (position, sensed) = observation(2);
    agent.handle(Input::Tick { now: 0.0 });
    agent.handle(Input::Observation {
        now: 0.0,
        position,
        velocity: Vec3::zeros(),
        sensed: &sensed,
    });
    agent.handle(Input::Message {
        now: 0.01,
        bytes: data,
    });
    // The next round, the next epoch (the bytes heard again, now stale or not) and a
    // round of it.
    agent.handle(Input::Tick { now: 0.06 });
    agent.handle(Input::Tick { now: 1.0 });
    agent.handle(Input::Message {
        now: 1.01,
        bytes: data,
    });
    agent.handle(Input::Tick { now: 1.06 });
    while agent.poll_output().is_some() {}
}
