//! Decoding is bounded and total: arbitrary bytes, and valid messages mutated, never
//! panic the decoder or the agent; every dropped message is counted by reason.

mod common;

use common::*;
use geom::Vec3;
use proptest::prelude::*;
use protocol::wire::{self, Envelope, MAX_MESSAGE_BYTES};
use protocol::*;

/// Real messages of a small team facing an obstacle for two iterations (claims,
/// neighbour lists, obstacles, regions, rows, choices, digests).
fn real_messages() -> Vec<Vec<u8>> {
    let team = [1, 2, 3];
    let agents = (1..=3)
        .map(|i| (config(i, &team, 6.0), Vec3::new(2.0, 7.0 + i as f64, 6.0)))
        .collect();
    let reference = Reference::Fixed {
        position: Vec3::new(14.0, 8.0, 6.0),
    };
    let mut w = World::new(agents, &reference, ideal(3.0), 9);
    w.obstacles
        .push(cuboid(1, [5.0, 6.5, 3.0], [7.0, 9.5, 9.0]));
    w.capture = true;
    w.run_until(2.5, |_| {});
    let out = w.captured;
    assert!(out.len() > 20);
    out
}

fn fresh_agent() -> Agent {
    let mut a = Agent::new(
        config(2, &[1, 2, 3], 6.0),
        Reference::Fixed {
            position: Vec3::new(14.0, 8.0, 6.0),
        },
    )
    .unwrap();
    a.handle(Input::Tick { now: 0.0 });
    while a.poll_output().is_some() {}
    a
}

fn dropped(a: &Agent) -> u64 {
    a.stats().dropped.values().sum()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_bytes_never_panic_the_decoder_or_the_agent(
        bytes in proptest::collection::vec(any::<u8>(), 0..2048)
    ) {
        let decoded = wire::decode(&bytes, 0);
        let mut a = fresh_agent();
        a.handle(Input::Message { now: 0.01, bytes: &bytes });
        while a.poll_output().is_some() {}
        // Either accepted or counted as dropped.
        prop_assert_eq!(dropped(&a) == 1, decoded.is_err() || decoded.as_ref().is_ok_and(|e| e.sender == 2));
    }

    #[test]
    fn mutated_valid_messages_never_panic_the_decoder_or_the_agent(
        which in 0usize..1000,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in proptest::option::of(any::<prop::sample::Index>()),
        insert in proptest::option::of((any::<prop::sample::Index>(), any::<u8>())),
    ) {
        thread_local! {
            static MESSAGES: Vec<Vec<u8>> = real_messages();
        }
        let mut bytes = MESSAGES.with(|m| m[which % m.len()].clone());
        for (i, v) in flips {
            let i = i.index(bytes.len());
            bytes[i] ^= v;
        }
        if let Some((i, v)) = insert {
            let i = i.index(bytes.len() + 1);
            bytes.insert(i, v);
        }
        if let Some(c) = cut {
            bytes.truncate(c.index(bytes.len() + 1));
        }
        let _ = wire::decode(&bytes, 0);
        let mut a = fresh_agent();
        a.handle(Input::Message { now: 0.01, bytes: &bytes });
        a.handle(Input::Tick { now: 2.5 });
        while a.poll_output().is_some() {}
    }

    #[test]
    fn decoded_envelopes_encode_back_to_the_same_bytes(which in 0usize..1000) {
        thread_local! {
            static MESSAGES: Vec<Vec<u8>> = real_messages();
        }
        let bytes = MESSAGES.with(|m| m[which % m.len()].clone());
        let env: Envelope = wire::decode(&bytes, 0).unwrap();
        prop_assert_eq!(wire::encode(&env).unwrap(), bytes);
    }
}

#[test]
fn every_dropped_message_is_counted_by_reason() {
    let messages = real_messages();
    let mut a = fresh_agent();
    let feed = |a: &mut Agent, bytes: &[u8]| {
        a.handle(Input::Message { now: 0.01, bytes });
        let mut reasons = Vec::new();
        while let Some(o) = a.poll_output() {
            if let Output::Event(Event::Dropped { reason }) = o {
                reasons.push(reason);
            }
        }
        reasons
    };
    assert_eq!(feed(&mut a, &[0xff; 3]), vec![DropReason::Malformed]);
    assert_eq!(
        feed(&mut a, &vec![0; MAX_MESSAGE_BYTES + 1]),
        vec![DropReason::Oversized]
    );
    let mut env = wire::decode(&messages[0], 0).unwrap();
    env.swarm = 5;
    assert_eq!(
        feed(&mut a, &wire::encode(&env).unwrap()),
        vec![DropReason::WrongSwarm]
    );
    env.swarm = 0;
    env.version = 99;
    assert_eq!(
        feed(&mut a, &wire::encode(&env).unwrap()),
        vec![DropReason::WrongVersion]
    );
    env.version = wire::FORMAT_VERSION;
    env.sender = 2;
    assert_eq!(
        feed(&mut a, &wire::encode(&env).unwrap()),
        vec![DropReason::FromSelf]
    );
    env.sender = 1;
    env.epoch = 40;
    assert_eq!(
        feed(&mut a, &wire::encode(&env).unwrap()),
        vec![DropReason::Stale]
    );
    env.epoch = 0;
    assert!(feed(&mut a, &wire::encode(&env).unwrap()).is_empty());
    let d = &a.stats().dropped;
    for reason in [
        "Malformed",
        "Oversized",
        "WrongSwarm",
        "WrongVersion",
        "FromSelf",
        "Stale",
    ] {
        assert_eq!(d.get(reason), Some(&1), "{reason}: {d:?}");
    }
}

#[test]
fn extreme_times_and_epochs_are_harmless() {
    let messages = real_messages();
    // Epochs and summary epochs at the edge of u64 in otherwise valid messages.
    let mut a = fresh_agent();
    for bytes in messages.iter().take(40) {
        let mut env = wire::decode(bytes, 0).unwrap();
        for epoch in [u64::MAX, u64::MAX - 1, 1] {
            env.epoch = epoch;
            if let Some(s) = &mut env.body.summary {
                s.epoch = u64::MAX;
            }
            let b = wire::encode(&env).unwrap();
            a.handle(Input::Message {
                now: 0.02,
                bytes: &b,
            });
        }
    }
    while a.poll_output().is_some() {}
    // Times far out, backwards, negative and not finite.
    for now in [
        1e300,
        f64::MAX,
        5.0,
        -3.0,
        f64::NAN,
        f64::INFINITY,
        1e300 + 1.0,
    ] {
        a.handle(Input::Tick { now });
        a.handle(Input::Observation {
            now,
            position: Vec3::new(2.0, 8.0, 6.0),
            velocity: Vec3::zeros(),
            sensed: &[],
        });
        for bytes in messages.iter().take(5) {
            a.handle(Input::Message { now, bytes });
        }
        while a.poll_output().is_some() {}
    }
    // A non-finite reference is refused, not sent.
    a.handle(Input::Reference(&Reference::Fixed {
        position: Vec3::new(f64::NAN, 0.0, 0.0),
    }));
    assert!(
        Agent::new(
            config(1, &[1], 6.0),
            Reference::Fixed {
                position: Vec3::new(f64::NAN, 0.0, 0.0)
            }
        )
        .is_err()
    );
}

#[test]
fn a_message_with_an_unknown_merge_stage_is_dropped_as_malformed() {
    let env = Envelope {
        version: wire::FORMAT_VERSION,
        swarm: 0,
        sender: 1,
        team: TeamId(7),
        epoch: 0,
        round: 0,
        body: wire::Body {
            items: vec![wire::Item::Stage {
                from: TeamId(7),
                to: TeamId(8),
                effective: 2,
                stage: merge::Stage::PeerSeen,
            }],
            ..wire::Body::default()
        },
    };
    let bytes = wire::encode(&env).unwrap();
    // The item's stage, before the absent summary and the empty offers.
    let at = bytes.len() - 3;
    assert_eq!(bytes[at], 3);
    for n in [0u8, 4, 0xff] {
        let mut b = bytes.clone();
        b[at] = n;
        let mut a = fresh_agent();
        a.handle(Input::Message {
            now: 0.01,
            bytes: &b,
        });
        let mut reasons = Vec::new();
        while let Some(o) = a.poll_output() {
            if let Output::Event(Event::Dropped { reason }) = o {
                reasons.push(reason);
            }
        }
        assert_eq!(reasons, vec![DropReason::Malformed], "stage {n}");
        assert_eq!(a.stats().dropped.get("Malformed"), Some(&1), "stage {n}");
    }
}
