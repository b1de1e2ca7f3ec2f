//! What an agent sends stays within the limits its receivers decode, whatever it was
//! sent: many (or spoofed) senders, floods of foreign claims.

mod common;

use common::*;
use geom::Vec3;
use protocol::wire::{self, Body, Envelope, Item};
use protocol::*;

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

fn envelope(sender: AgentId, items: Vec<Item>) -> Vec<u8> {
    wire::encode(&Envelope {
        version: wire::FORMAT_VERSION,
        swarm: 0,
        sender,
        team: TeamId(7),
        epoch: 0,
        round: 0,
        body: Body {
            items,
            ..Body::default()
        },
    })
    .unwrap()
}

/// Ticks through the next rounds and decodes every message sent, as a receiver would.
fn sent_messages_decode(a: &mut Agent, from: f64) {
    let mut sent = 0;
    for r in 0..4 {
        a.handle(Input::Tick {
            now: from + 0.05 * f64::from(r),
        });
        while let Some(o) = a.poll_output() {
            if let Output::Send { bytes } = o {
                sent += 1;
                if let Err(e) = wire::decode(&bytes, 0) {
                    panic!("a receiver drops the agent's message: {e}");
                }
            }
        }
    }
    assert!(sent > 0);
}

#[test]
fn more_senders_than_a_neighbour_list_holds_do_not_make_messages_undecodable() {
    let mut a = fresh_agent();
    let n = u32::try_from(wire::limits::IDS).unwrap() + 50;
    for s in 0..n {
        a.handle(Input::Message {
            now: 0.01,
            bytes: &envelope(1000 + s, Vec::new()),
        });
    }
    while a.poll_output().is_some() {}
    sent_messages_decode(&mut a, 0.05);
}

#[test]
fn a_flood_of_foreign_claims_does_not_make_messages_undecodable() {
    let mut a = fresh_agent();
    let per = wire::limits::ITEMS;
    for m in 0..5 {
        let items = (0..per)
            .map(|i| Item::Claim {
                agent: 10_000 + u32::try_from(m * per + i).unwrap(),
                epoch: 1,
                team: TeamId(7),
            })
            .collect();
        a.handle(Input::Message {
            now: 0.01,
            bytes: &envelope(1, items),
        });
    }
    while a.poll_output().is_some() {}
    sent_messages_decode(&mut a, 0.05);
}
