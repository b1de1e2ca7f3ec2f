//! The access-control list (`access::acl_config`) spells the swarm's keys itself, since
//! `access` sits below this crate; this test holds it to `transport::keys`: every key a
//! role publishes, subscribes, declares or queries is allowed to that role, and every key
//! that is published is allowed to no other identity.

use access::Identity;
use access::acl::{AccessControl, Message};
use transport::keys::Keys;
use zenoh::key_expr::KeyExpr;

const AGENTS: [u32; 4] = [0, 1, 2, 3];
const GATEWAYS: [u32; 1] = [2];

fn allowed(acl: &AccessControl, who: &Identity, message: Message, key: &str) -> bool {
    let key = KeyExpr::try_from(key.to_string()).expect("a key expression");
    acl.allowed(who, message).iter().any(|pattern| {
        KeyExpr::try_from(pattern.to_string())
            .expect("the ACL's key expressions parse")
            .includes(&key)
    })
}

/// What each role does, in the words of `Keys` and of the peers' code.
fn uses(k: &Keys) -> Vec<(Identity, Message, String)> {
    use Message::*;
    let mut u = Vec::new();
    for n in AGENTS {
        let a = Identity::Agent(n);
        for key in [k.radio_out(n), k.setpoint(n), k.telemetry(n)] {
            u.push((a, Put, key));
        }
        u.push((a, LivelinessToken, k.alive(n)));
        for key in [
            k.radio_in(n),
            k.radio_out_all(),
            k.pose_all(),
            k.sensed(n),
            k.clock(),
            k.reference_all(),
        ] {
            u.push((a, DeclareSubscriber, key));
        }
        u.push((Identity::World, Put, k.pose(n)));
        u.push((Identity::World, Put, k.sensed(n)));
        u.push((Identity::World, Put, k.mocap(n)));
        u.push((Identity::Emulator, Put, k.radio_in(n)));
        u.push((Identity::Operator, Put, k.emergency(n)));
    }
    u.push((Identity::World, Put, k.clock()));
    u.push((Identity::World, DeclareSubscriber, k.setpoint_all()));
    u.push((Identity::World, DeclareLivelinessSubscriber, k.alive_all()));
    for key in [k.radio_out_all(), k.pose_all(), k.clock()] {
        u.push((Identity::Emulator, DeclareSubscriber, key));
    }
    for key in [k.emulator_fault(), k.emulator_counters()] {
        u.push((Identity::Emulator, DeclareQueryable, key.clone()));
        u.push((Identity::Emulator, Reply, key.clone()));
        u.push((Identity::Operator, Query, key));
    }
    for n in GATEWAYS {
        let g = Identity::Gateway(n);
        u.push((g, Put, k.pose(n)));
        u.push((g, Put, k.gateway_state(n)));
        for key in [k.setpoint(n), k.emergency(n), k.emergency_all(), k.mocap(n)] {
            u.push((g, DeclareSubscriber, key));
        }
    }
    for key in [k.reference(None), k.reference(Some(12)), k.emergency_all()] {
        u.push((Identity::Operator, Put, key));
    }
    for key in [
        k.telemetry_all(),
        k.radio_out_all(),
        k.radio_in_all(),
        k.clock(),
        k.gateway_state_all(),
    ] {
        u.push((Identity::Operator, DeclareSubscriber, key));
    }
    u.push((
        Identity::Operator,
        DeclareLivelinessSubscriber,
        k.alive_all(),
    ));
    u
}

#[test]
fn every_role_may_do_what_its_code_does_and_only_it_publishes_its_keys() {
    let keys = Keys::new(5);
    let acl = access::acl_config(5, &AGENTS, &GATEWAYS);
    let uses = uses(&keys);
    for (who, message, key) in &uses {
        assert!(
            allowed(&acl, who, *message, key),
            "{who} may not {message:?} {key}"
        );
    }
    let everyone = acl.identities();
    assert_eq!(everyone.len(), AGENTS.len() + GATEWAYS.len() + 3);
    for (_, message, key) in uses
        .iter()
        .filter(|(_, m, _)| *m == Message::Put || *m == Message::LivelinessToken)
    {
        let publishers: Vec<Identity> = uses
            .iter()
            .filter(|(_, m, k)| m == message && k == key)
            .map(|(w, _, _)| *w)
            .collect();
        for who in &everyone {
            assert_eq!(
                allowed(&acl, who, *message, key),
                publishers.contains(who),
                "{who} {message:?} {key} (publishers {publishers:?})"
            );
        }
    }
    // Nobody but the operator queries the emulator, and nobody but the emulator answers.
    for who in &everyone {
        assert_eq!(
            allowed(&acl, who, Message::Query, &keys.emulator_fault()),
            *who == Identity::Operator
        );
        assert_eq!(
            allowed(&acl, who, Message::Reply, &keys.emulator_fault()),
            *who == Identity::Emulator
        );
    }
}
