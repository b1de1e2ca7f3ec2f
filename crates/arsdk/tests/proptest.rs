//! The decoders never panic on arbitrary bytes, and what we encode decodes to itself.

use arsdk::command::{Command, Pcmd, State, StateMessage};
use arsdk::frame::{DataType, Frame, Frames};
use arsdk::network::{Network, NetworkConfig};
use arsdk::{FlyingState, discovery};
use proptest::prelude::*;

fn pcmd() -> impl Strategy<Value = Pcmd> {
    (
        0u8..=1,
        any::<i8>(),
        any::<i8>(),
        any::<i8>(),
        any::<i8>(),
        any::<u32>(),
    )
        .prop_map(|(flag, roll, pitch, yaw, gaz, timestamp)| Pcmd {
            flag,
            roll,
            pitch,
            yaw,
            gaz,
            timestamp,
        })
}

fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        Just(Command::TakeOff),
        Just(Command::Landing),
        Just(Command::Emergency),
        Just(Command::AllStates),
        Just(Command::AllSettings),
        pcmd().prop_map(Command::Pcmd),
        any::<f32>()
            .prop_filter("NaN != NaN", |v| !v.is_nan())
            .prop_map(Command::MaxTilt),
        "[a-zA-Z0-9:+-]{0,40}".prop_map(Command::CurrentTime),
    ]
}

fn state() -> impl Strategy<Value = State> {
    let f = any::<f32>().prop_filter("not NaN", |v| !v.is_nan());
    let d = any::<f64>().prop_filter("not NaN", |v| !v.is_nan());
    prop_oneof![
        any::<u32>().prop_map(|v| State::FlyingStateChanged(FlyingState::from_u32(v))),
        any::<u8>().prop_map(State::BatteryStateChanged),
        (f.clone(), f.clone(), f.clone()).prop_map(|(north, east, down)| State::SpeedChanged {
            north,
            east,
            down
        }),
        (f.clone(), f.clone(), f).prop_map(|(roll, pitch, yaw)| State::AttitudeChanged {
            roll,
            pitch,
            yaw
        }),
        d.clone().prop_map(State::AltitudeChanged),
        (d.clone(), d.clone(), d).prop_map(|(latitude, longitude, altitude)| {
            State::PositionChanged {
                latitude,
                longitude,
                altitude,
            }
        }),
        Just(State::AllStatesChanged),
    ]
}

proptest! {
    #[test]
    fn decoders_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        for f in Frames::new(&bytes) {
            let _ = f;
        }
        let _ = State::decode(&bytes);
        let _ = Command::decode(&bytes);
        let _ = discovery::parse_response(&bytes);
        let mut n = Network::new(NetworkConfig::default());
        let _ = n.handle_datagram(0.0, &bytes);
        n.tick(10.0);
        while n.poll_transmit().is_some() {}
        while n.poll_received().is_some() {}
    }

    #[test]
    fn commands_round_trip(c in command()) {
        prop_assert_eq!(Command::decode(&c.encode()), Ok(Some(c)));
    }

    #[test]
    fn states_round_trip(s in state()) {
        prop_assert_eq!(State::decode(&s.encode()), Ok(StateMessage::Known(s)));
    }

    #[test]
    fn frames_round_trip(
        frames in proptest::collection::vec(
            (1u8..=4, any::<u8>(), any::<u8>(), proptest::collection::vec(any::<u8>(), 0..64)),
            1..6,
        )
    ) {
        let mut datagram = Vec::new();
        for (t, buffer, sequence, payload) in &frames {
            Frame { data_type: DataType::from_u8(*t).unwrap(), buffer: *buffer, sequence: *sequence, payload }
                .encode_into(&mut datagram);
        }
        let decoded: Vec<_> = Frames::new(&datagram).collect::<Result<_, _>>().unwrap();
        prop_assert_eq!(decoded.len(), frames.len());
        for (f, (t, buffer, sequence, payload)) in decoded.iter().zip(&frames) {
            prop_assert_eq!(f.data_type as u8, *t);
            prop_assert_eq!((f.buffer, f.sequence), (*buffer, *sequence));
            prop_assert_eq!(f.payload, &payload[..]);
        }
    }
}
