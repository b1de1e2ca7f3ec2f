//! The access-control list of a swarm: which identity may publish, subscribe, query or
//! answer on which key, as Zenoh 1.10's `access_control` configuration section.
//!
//! How Zenoh applies it, and why the list looks as it does:
//!
//! - Every peer enforces the list on each of its own transports, against the identity at
//!   the *other* end (`cert_common_names` is matched against the CN of the certificate the
//!   remote presented in the mutual TLS handshake). In peer mode there is no router to
//!   trust, so every peer loads the whole list.
//! - The rules that protect are `ingress` rules: what an honest peer accepts *from* a
//!   remote. That is the protection against a malicious peer, which does not enforce
//!   egress rules. With `default_permission: "deny"` Zenoh filters both directions, so
//!   one more policy allows every identity of the swarm everything `egress`: an honest
//!   peer's own declarations and publications leave unfiltered, and what a remote may
//!   receive is decided by the ingress rule on its `declare_subscriber` (a subscriber
//!   that was never admitted is never routed to).
//! - `default_permission: "deny"`: a message is admitted only if one of the remote's
//!   subjects has a rule that allows that message on a key expression *including* the
//!   message's key (a subscriber on `world/pose/*` needs a rule on `world/pose/*` or
//!   wider; a rule on `world/pose/3` does not include it). Subjects combine by union: the
//!   first subject whose policy allows a message admits it. A remote that matches no
//!   subject (no certificate, a foreign CN) is denied everything.
//! - Message kinds: `put`, `delete`, `declare_subscriber`, `query`, `declare_queryable`,
//!   `reply`, `liveliness_token`, `declare_liveliness_subscriber`, `liveliness_query`.
//!   A denied declaration of a subscriber means the honest peer never routes data to
//!   that subscriber; a denied `declare_queryable` means it never sends queries there.
//! - Zenoh logs each decision at TRACE level under the target
//!   `zenoh::net::routing::interceptor::access_control` (`... is unauthorized to Put
//!   (ingress) on swarm/1/cmd/2/setpoint`), once per key expression (later messages use
//!   a cached decision), and at INFO when a remote matches no subject.
//!
//! The key expressions repeat those of `transport::keys` (which depends on this crate,
//! so it cannot be used here); a test in `transport` checks that every key a role
//! publishes or subscribes is allowed to that role and no other.

use serde::{Deserialize, Serialize};

use crate::Identity;

/// Zenoh's `access_control` section.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccessControl {
    pub enabled: bool,
    pub default_permission: Permission,
    pub rules: Vec<Rule>,
    pub subjects: Vec<Subject>,
    pub policies: Vec<Policy>,
}

/// Messages of some kinds on some keys, allowed or denied in some directions.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rule {
    pub id: String,
    pub messages: Vec<Message>,
    pub flows: Vec<Flow>,
    pub permission: Permission,
    pub key_exprs: Vec<String>,
}

/// Peers matched by the common names of their certificates.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Subject {
    pub id: String,
    pub cert_common_names: Vec<String>,
}

/// Which rules apply to which subjects.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Policy {
    pub id: String,
    pub rules: Vec<String>,
    pub subjects: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Permission {
    Allow,
    Deny,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Flow {
    Ingress,
    Egress,
}

/// Zenoh's ACL message kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Message {
    Put,
    Delete,
    DeclareSubscriber,
    Query,
    DeclareQueryable,
    Reply,
    LivelinessToken,
    DeclareLivelinessSubscriber,
    LivelinessQuery,
}

use Message::*;

const ALL: &[Message] = &[
    Put,
    Delete,
    DeclareSubscriber,
    Query,
    DeclareQueryable,
    Reply,
    LivelinessToken,
    DeclareLivelinessSubscriber,
    LivelinessQuery,
];

/// Publishing on a key (and deleting it).
const PUBLISH: &[Message] = &[Put, Delete];

/// The access-control list of swarm `swarm_id` with these agents and hardware gateways
/// (by agent id). Every identity gets one policy with its own subject:
///
/// | identity | publishes | subscribes to | also |
/// | --- | --- | --- | --- |
/// | `agent-N` | `radio/N/out`, `telemetry/N`, `cmd/N/setpoint` | `radio/N/in`, `radio/*/out`, `world/pose/*`, `world/sensed/N`, `world/clock`, `ref/*` | liveliness token `alive/N` |
/// | `world` | `world/pose/*`, `world/sensed/*`, `world/clock`, `mocap/*` | `cmd/*/setpoint` | liveliness subscriber and query on `alive/*` |
/// | `emulator` | `radio/*/in` | `radio/*/out`, `world/pose/*`, `world/clock` | queryables `emulator/fault`, `emulator/counters` and their replies |
/// | `gateway-N` | `world/pose/N`, `gateway/N/state` | `cmd/N/setpoint`, `cmd/N/emergency`, `cmd/all/emergency`, `mocap/N` | |
/// | `operator` | `ref/**`, `cmd/*/emergency` (so `cmd/all/emergency`) | everything under the prefix | queries `emulator/fault`, `emulator/counters`; liveliness on `alive/*` |
///
/// `mocap/*` is the world's because the ground truth of a real flight (motion capture)
/// comes from the ground station, as the simulated one comes from the simulator.
pub fn acl_config(swarm_id: u32, agents: &[u32], gateways: &[u32]) -> AccessControl {
    let p = format!("swarm/{swarm_id}");
    let mut acl = Builder::default();

    let mut agents = agents.to_vec();
    agents.sort_unstable();
    agents.dedup();
    for &n in &agents {
        let who = Identity::Agent(n);
        acl.policy(
            who,
            &[
                (
                    PUBLISH,
                    vec![
                        format!("{p}/radio/{n}/out"),
                        format!("{p}/telemetry/{n}"),
                        format!("{p}/cmd/{n}/setpoint"),
                    ],
                ),
                (&[LivelinessToken], vec![format!("{p}/alive/{n}")]),
                (
                    &[DeclareSubscriber],
                    vec![
                        format!("{p}/radio/{n}/in"),
                        // Direct mode (hardware): every agent hears every `out`.
                        format!("{p}/radio/*/out"),
                        format!("{p}/world/pose/*"),
                        format!("{p}/world/sensed/{n}"),
                        format!("{p}/world/clock"),
                        format!("{p}/ref/*"),
                    ],
                ),
            ],
        );
    }

    acl.policy(
        Identity::World,
        &[
            (
                PUBLISH,
                vec![
                    format!("{p}/world/pose/*"),
                    format!("{p}/world/sensed/*"),
                    format!("{p}/world/clock"),
                    format!("{p}/mocap/*"),
                ],
            ),
            (&[DeclareSubscriber], vec![format!("{p}/cmd/*/setpoint")]),
            (
                &[DeclareLivelinessSubscriber, LivelinessQuery],
                vec![format!("{p}/alive/*")],
            ),
        ],
    );

    let emulator_queryables = vec![
        format!("{p}/emulator/fault"),
        format!("{p}/emulator/counters"),
    ];
    acl.policy(
        Identity::Emulator,
        &[
            (PUBLISH, vec![format!("{p}/radio/*/in")]),
            (
                &[DeclareSubscriber],
                vec![
                    format!("{p}/radio/*/out"),
                    format!("{p}/world/pose/*"),
                    format!("{p}/world/clock"),
                ],
            ),
            (&[DeclareQueryable, Reply], emulator_queryables.clone()),
        ],
    );

    let mut gateways = gateways.to_vec();
    gateways.sort_unstable();
    gateways.dedup();
    for &n in &gateways {
        acl.policy(
            Identity::Gateway(n),
            &[
                (
                    PUBLISH,
                    vec![
                        format!("{p}/world/pose/{n}"),
                        format!("{p}/gateway/{n}/state"),
                    ],
                ),
                (
                    &[DeclareSubscriber],
                    vec![
                        format!("{p}/cmd/{n}/setpoint"),
                        format!("{p}/cmd/{n}/emergency"),
                        format!("{p}/cmd/all/emergency"),
                        format!("{p}/mocap/{n}"),
                    ],
                ),
            ],
        );
    }

    acl.policy(
        Identity::Operator,
        &[
            (
                PUBLISH,
                // `*` matches the chunk `all`: this covers `cmd/all/emergency`.
                vec![format!("{p}/ref/**"), format!("{p}/cmd/*/emergency")],
            ),
            (&[Query], emulator_queryables),
            (&[DeclareSubscriber], vec![format!("{p}/**")]),
            (
                &[DeclareLivelinessSubscriber, LivelinessQuery],
                vec![format!("{p}/alive/*")],
            ),
        ],
    );

    // Egress: everything, to every identity of the swarm (see the module's doc).
    let everyone: Vec<String> = acl.subjects.iter().map(|s| s.id.clone()).collect();
    acl.rules.push(Rule {
        id: "egress".into(),
        messages: ALL.to_vec(),
        flows: vec![Flow::Egress],
        permission: Permission::Allow,
        key_exprs: vec!["**".into()],
    });
    acl.subjects.push(Subject {
        id: "swarm".into(),
        cert_common_names: everyone,
    });
    acl.policies.push(Policy {
        id: "egress".into(),
        rules: vec!["egress".into()],
        subjects: vec!["swarm".into()],
    });

    AccessControl {
        enabled: true,
        default_permission: Permission::Deny,
        rules: acl.rules,
        subjects: acl.subjects,
        policies: acl.policies,
    }
}

#[derive(Default)]
struct Builder {
    rules: Vec<Rule>,
    subjects: Vec<Subject>,
    policies: Vec<Policy>,
}

impl Builder {
    /// A subject for `who` and one ingress `allow` rule per group of messages.
    fn policy(&mut self, who: Identity, groups: &[(&[Message], Vec<String>)]) {
        let name = who.to_string();
        self.subjects.push(Subject {
            id: name.clone(),
            cert_common_names: vec![name.clone()],
        });
        let mut rule_ids = Vec::new();
        for (messages, key_exprs) in groups {
            let id = format!("{name}/{}", rule_name(messages));
            self.rules.push(Rule {
                id: id.clone(),
                messages: messages.to_vec(),
                flows: vec![Flow::Ingress],
                permission: Permission::Allow,
                key_exprs: key_exprs.clone(),
            });
            rule_ids.push(id);
        }
        self.policies.push(Policy {
            id: name.clone(),
            rules: rule_ids,
            subjects: vec![name],
        });
    }
}

fn rule_name(messages: &[Message]) -> &'static str {
    match messages.first() {
        Some(Put) => "publish",
        Some(LivelinessToken) => "liveliness-token",
        Some(DeclareSubscriber) => "subscribe",
        Some(DeclareQueryable) => "answer",
        Some(Query) => "query",
        Some(DeclareLivelinessSubscriber) => "liveliness-watch",
        _ => "other",
    }
}

impl AccessControl {
    /// The rules of the policies that name `who`'s subject.
    pub fn rules_of(&self, who: &Identity) -> Vec<&Rule> {
        let name = who.to_string();
        let subjects: Vec<&str> = self
            .subjects
            .iter()
            .filter(|s| s.cert_common_names.contains(&name))
            .map(|s| s.id.as_str())
            .collect();
        self.policies
            .iter()
            .filter(|p| p.subjects.iter().any(|s| subjects.contains(&s.as_str())))
            .flat_map(|p| p.rules.iter())
            .filter_map(|id| self.rules.iter().find(|r| &r.id == id))
            .collect()
    }

    /// The key expressions on which an honest peer accepts `message` from `who`
    /// (ingress rules).
    pub fn allowed(&self, who: &Identity, message: Message) -> Vec<&str> {
        let mut keys: Vec<&str> = self
            .rules_of(who)
            .into_iter()
            .filter(|r| {
                r.permission == Permission::Allow
                    && r.flows.contains(&Flow::Ingress)
                    && r.messages.contains(&message)
            })
            .flat_map(|r| r.key_exprs.iter().map(String::as_str))
            .collect();
        keys.sort_unstable();
        keys
    }

    /// Every identity with a subject, in the list's order.
    pub fn identities(&self) -> Vec<Identity> {
        let mut all: Vec<Identity> = Vec::new();
        for who in self
            .subjects
            .iter()
            .flat_map(|s| s.cert_common_names.iter())
            .filter_map(|cn| cn.parse().ok())
        {
            if !all.contains(&who) {
                all.push(who);
            }
        }
        all
    }

    /// `acl.json5`'s text: a comment and the section as JSON (which is JSON5).
    pub fn to_json5(&self) -> String {
        let body = serde_json::to_string_pretty(self).unwrap_or_default();
        format!(
            "// Zenoh `access_control` of the swarm, generated by `swarm keys` from the scenario's agents.\n\
             // Every peer loads all of it (access::apply); regenerate rather than edit.\n{body}\n"
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_agent_may_publish_exactly_its_own_keys() {
        let acl = acl_config(7, &[0, 1, 2, 3], &[1]);
        assert!(acl.enabled);
        assert_eq!(acl.default_permission, Permission::Deny);
        for n in 0..4 {
            let who = Identity::Agent(n);
            assert_eq!(
                acl.allowed(&who, Put),
                [
                    format!("swarm/7/cmd/{n}/setpoint"),
                    format!("swarm/7/radio/{n}/out"),
                    format!("swarm/7/telemetry/{n}"),
                ]
            );
            assert_eq!(acl.allowed(&who, Delete), acl.allowed(&who, Put));
            assert_eq!(
                acl.allowed(&who, LivelinessToken),
                [format!("swarm/7/alive/{n}")]
            );
            assert!(acl.allowed(&who, Query).is_empty());
            assert!(acl.allowed(&who, DeclareQueryable).is_empty());
            assert!(acl.allowed(&who, Reply).is_empty());
            let subs = acl.allowed(&who, DeclareSubscriber);
            assert!(
                subs.contains(&format!("swarm/7/radio/{n}/in").as_str()),
                "{subs:?}"
            );
            for other in (0..4).filter(|&o| o != n) {
                assert!(!subs.contains(&format!("swarm/7/radio/{other}/in").as_str()));
                assert!(!subs.contains(&format!("swarm/7/world/sensed/{other}").as_str()));
            }
        }
        // Ingress rules per identity; one egress rule for everyone.
        let egress: Vec<&Rule> = acl
            .rules
            .iter()
            .filter(|r| r.flows.contains(&Flow::Egress))
            .collect();
        assert_eq!(egress.len(), 1);
        assert_eq!(egress[0].flows, [Flow::Egress]);
        assert_eq!(egress[0].messages, ALL);
        assert!(acl.rules.iter().all(|r| r.permission == Permission::Allow));
        let swarm = acl.subjects.iter().find(|s| s.id == "swarm").unwrap();
        assert_eq!(swarm.cert_common_names.len(), 4 + 3 + 1);
    }

    #[test]
    fn only_the_world_gateways_operator_and_emulator_speak_for_them() {
        let acl = acl_config(7, &[3, 1, 2, 0], &[2]);
        assert_eq!(
            acl.identities(),
            [
                Identity::Agent(0),
                Identity::Agent(1),
                Identity::Agent(2),
                Identity::Agent(3),
                Identity::World,
                Identity::Emulator,
                Identity::Gateway(2),
                Identity::Operator,
            ]
        );
        assert_eq!(
            acl.allowed(&Identity::Gateway(2), Put),
            ["swarm/7/gateway/2/state", "swarm/7/world/pose/2"]
        );
        assert_eq!(
            acl.allowed(&Identity::Emulator, Put),
            ["swarm/7/radio/*/in"]
        );
        assert_eq!(
            acl.allowed(&Identity::Operator, Put),
            ["swarm/7/cmd/*/emergency", "swarm/7/ref/**"]
        );
        assert_eq!(
            acl.allowed(&Identity::Operator, Query),
            ["swarm/7/emulator/counters", "swarm/7/emulator/fault"]
        );
        assert_eq!(
            acl.allowed(&Identity::Emulator, Reply),
            acl.allowed(&Identity::Operator, Query)
        );
        assert!(
            acl.allowed(&Identity::World, Put)
                .contains(&"swarm/7/world/clock")
        );
        assert!(
            acl.rules_of(&Identity::Gateway(1)).is_empty(),
            "no gateway 1"
        );
        // Ids are unique, and every policy names existing rules and subjects.
        let mut ids: Vec<&str> = acl.rules.iter().map(|r| r.id.as_str()).collect();
        ids.sort_unstable();
        let n = ids.len();
        ids.dedup();
        assert_eq!(ids.len(), n);
        for p in &acl.policies {
            assert!(p.rules.iter().all(|r| acl.rules.iter().any(|x| &x.id == r)));
            assert!(
                p.subjects
                    .iter()
                    .all(|s| acl.subjects.iter().any(|x| &x.id == s))
            );
        }
    }

    #[test]
    fn the_list_is_what_zenoh_reads() {
        let acl = acl_config(1, &[0, 1], &[]);
        let mut config = zenoh::Config::default();
        config
            .insert_json5("access_control", &acl.to_json5())
            .unwrap();
        let back: serde_json::Value =
            serde_json::from_str(&config.get_json("access_control").unwrap()).unwrap();
        assert_eq!(back["enabled"], true);
        assert_eq!(back["default_permission"], "deny");
        assert_eq!(back["rules"].as_array().unwrap().len(), acl.rules.len());
        assert_eq!(back["subjects"][0]["cert_common_names"][0], "agent-0");
        assert_eq!(back["rules"][0]["flows"][0], "ingress");
    }
}
