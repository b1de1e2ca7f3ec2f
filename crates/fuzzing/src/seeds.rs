//! The seed corpora, made by the project's own encoders from real inputs: the envelopes
//! three agents send each other over a few epochs, messages of every type, the shipped
//! scenario, agent and gateway files, and MAVLink frames of a vehicle's take-off. The
//! same every time: `cargo run --release -p fuzzing --example seeds` writes them into
//! `fuzz/corpus/<target>/seed-<name>`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use geom::Vec3;
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, COMMAND_ACK_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA,
    LOCAL_POSITION_NED_DATA, MavAutopilot, MavCmd, MavFrame, MavLandedState, MavMessage,
    MavModeFlag, MavResult, MavState, MavType, ODOMETRY_DATA, SYS_STATUS_DATA,
};
use protocol::wire::{
    self, Announce, Body, Candidate, DigestEntry, Envelope, Item, Key, MergeOffer, TeamSummary,
    Version, WireGoalRegion, WireReference,
};
use protocol::{Agent, AgentConfig, Event, Input, Output, Reference, TeamId};
use regions::goal::AvoidanceAction;
use swarm_gateway::autopilot::codec::Codec;
use swarm_gateway::messages::{GatewayState, LinkCounters, MocapPose};
use swarm_gateway::safety::{Emergency, SafetyMode};
use transport::messages::{
    self, Clock, FaultCommand, Pose, ReferenceUpdate, Sensed, Setpoint, StepDone, StepGrant,
    Telemetry, WindowDone, WindowGrant,
};

use crate::gateway::SIGNING_KEY;
use crate::wire::{observation, reference, team};

/// One seed: the target it is for, its name, its bytes.
pub struct Seed {
    pub target: &'static str,
    pub name: String,
    pub bytes: Vec<u8>,
    /// The same bytes every time; MAVLink 2 signatures hold the time of signing.
    pub stable: bool,
}

fn seed(target: &'static str, name: impl Into<String>, bytes: Vec<u8>) -> Seed {
    Seed {
        target,
        name: name.into(),
        bytes,
        stable: true,
    }
}

/// The repository's root (for the shipped configuration files and the corpora).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Every seed of every target.
pub fn all() -> Vec<Seed> {
    let mut out = Vec::new();
    let envelopes = agent_envelopes();
    for (name, bytes) in &envelopes {
        out.push(seed("wire_envelope", name.clone(), bytes.clone()));
        out.push(seed("agent_message", name.clone(), bytes.clone()));
    }
    let built = built_envelope();
    // Sealed frames of the fuzz key: a radio round (numbered 1, so that the target can
    // rebuild it) and a setpoint.
    let key = ed25519_dalek::SigningKey::from_bytes(&[3; 32]);
    let mut sealer = seal::Sealer::new(1, 0, 7, key.clone());
    let radio = sealer
        .seal(seal::Channel::Radio, 2.5, &built)
        .expect("finite");
    out.push(seed("sealed_frame", "radio-round", radio));
    let mut sealer = seal::Sealer::new(1, 0, 7, key);
    let setpoint = sealer
        .seal(seal::Channel::Setpoint, 2.5, &[0u8; 40])
        .expect("finite");
    out.push(seed("sealed_frame", "setpoint", setpoint));
    out.push(seed("wire_envelope", "built-summary-offer", built.clone()));
    out.push(seed("agent_message", "built-summary-offer", built));
    out.extend(world_messages());
    out.extend(files("scenario_file", "configs/scenarios"));
    // A scenario with a patch after the NUL byte, as `--motion quadrotor` applies it.
    let quick = read(&repo_root().join("configs/scenarios/quick.toml"));
    let mut patched = quick.clone();
    patched.push(0);
    patched.extend_from_slice(b"simulation = { motion = \"quadrotor\" }\n");
    out.push(seed("scenario_file", "quick-patched", patched));
    out.extend(files("agent_file", "configs/agents"));
    out.extend(files("gateway_file", "configs/deploy"));
    out.extend(gateway_inputs());
    out.extend(mavlink_streams());
    out.extend(bebop_streams());
    out
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every `*.toml` of `dir` (relative to the repository), by name.
fn files(target: &'static str, dir: &str) -> Vec<Seed> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(repo_root().join(dir))
        .unwrap_or_else(|e| panic!("{dir}: {e}"))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| {
            let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned());
            seed(target, stem.unwrap_or_default(), read(p))
        })
        .collect()
}

/// The envelopes agents 1, 2 and 3 of one team broadcast over three epochs, every one
/// heard by both others; of each (sender, epoch) the first, a middle and the last round.
fn agent_envelopes() -> Vec<(String, Vec<u8>)> {
    let mut agents: Vec<Agent> = team()
        .into_iter()
        .filter_map(|id| Agent::new(AgentConfig::with_defaults(id, team()), reference()).ok())
        .collect();
    assert_eq!(
        agents.len(),
        3,
        "the agents of the seeds refuse their configuration"
    );
    let mut sent: BTreeMap<(u32, u64, u16), Vec<u8>> = BTreeMap::new();
    let round = 0.05;
    for step in 0..=60 {
        let now = f64::from(step) * round;
        let mut radio = Vec::new();
        for agent in &mut agents {
            let id = agent.id();
            let (position, sensed) = observation(id);
            agent.handle(Input::Tick { now });
            agent.handle(Input::Observation {
                now,
                position,
                velocity: Vec3::zeros(),
                sensed: &sensed,
            });
            while let Some(out) = agent.poll_output() {
                if let Output::Send { bytes } = out {
                    radio.push((id, bytes));
                }
            }
        }
        for (from, bytes) in radio {
            for agent in agents.iter_mut().filter(|a| a.id() != from) {
                agent.handle(Input::Message {
                    now: now + 0.001,
                    bytes: &bytes,
                });
            }
            if let Ok(env) = wire::decode(&bytes, crate::wire::SWARM) {
                sent.entry((env.sender, env.epoch, env.round))
                    .or_insert(bytes);
            }
        }
    }
    let mut out = Vec::new();
    let mut by_epoch: BTreeMap<(u32, u64), Vec<u16>> = BTreeMap::new();
    for &(sender, epoch, round) in sent.keys() {
        by_epoch.entry((sender, epoch)).or_default().push(round);
    }
    for ((sender, epoch), rounds) in by_epoch {
        let mut picks = vec![
            rounds[0],
            rounds[rounds.len() / 2],
            rounds[rounds.len() - 1],
        ];
        picks.dedup();
        for r in picks {
            let bytes = sent[&(sender, epoch, r)].clone();
            out.push((format!("agent{sender}-epoch{epoch}-round{r:02}"), bytes));
        }
    }
    out
}

/// An envelope with what three agents of one team seldom send: a team summary of every
/// kind of reference, merge offers and stages, a choice, a row.
fn built_envelope() -> Vec<u8> {
    let rows = vec![
        [1.0, 0.0, 0.0, 0.0, 2.0],
        [0.0, -1.0, 0.0, 0.0, 1.5],
        [0.0, 0.0, 0.6, 0.8, 3.0],
    ];
    let env = Envelope {
        version: wire::FORMAT_VERSION,
        swarm: crate::wire::SWARM,
        sender: 4,
        team: TeamId(77),
        epoch: 3,
        round: 5,
        body: Body {
            announce: Announce {
                members: vec![4, 5],
                next_team: Some(TeamId(78)),
                known_summaries: vec![(TeamId(12), 2)],
            },
            digest: vec![
                DigestEntry {
                    key: Key::Claim { epoch: 4, agent: 4 },
                    version: Version(0, 0),
                },
                DigestEntry {
                    key: Key::Stage {
                        from: TeamId(77),
                        to: TeamId(12),
                        effective: 5,
                    },
                    version: Version(2, 0),
                },
            ],
            items: vec![
                Item::Region {
                    agent: 4,
                    epoch: 3,
                    goal: Some(WireGoalRegion {
                        rows: rows.clone(),
                        additional: Some([0.0, 1.0, 0.0, 0.0, 4.0]),
                        action: AvoidanceAction::Right,
                    }),
                    original: Some(rows.clone()),
                },
                Item::Row {
                    agent: 4,
                    epoch: 3,
                    entries: vec![(5, 1.25)],
                    split: 0,
                },
                Item::Choice {
                    agent: 4,
                    epoch: 3,
                    candidate: Some(Candidate {
                        team: TeamId(12),
                        volume: 3.5,
                        members: vec![1, 2, 3],
                    }),
                },
                Item::Neighbours {
                    agent: 4,
                    version: 9,
                    list: vec![2, 5],
                },
                Item::Stage {
                    from: TeamId(77),
                    to: TeamId(12),
                    effective: 5,
                    stage: protocol::merge::Stage::PeerOffered,
                },
            ],
            summary: Some(TeamSummary {
                team: TeamId(77),
                epoch: 3,
                members: vec![4, 5],
                size: 2,
                centroid: [3.0, 4.0, 2.0],
                reference: WireReference::Setpoints(vec![
                    (0.0, [1.0, 2.0, 3.0]),
                    (5.0, [4.0, 5.0, 6.0]),
                ]),
                rows,
            }),
            offers: vec![MergeOffer {
                from: TeamId(77),
                to: TeamId(12),
                effective: 5,
                peer_seen: true,
            }],
        },
    };
    wire::encode(&env).unwrap_or_else(|e| panic!("the built envelope: {e}"))
}

/// One message of every type of `world_messages`, behind its selector byte.
fn world_messages() -> Vec<Seed> {
    fn m<T: serde::Serialize>(kind: u8, value: &T) -> Vec<u8> {
        let mut b = vec![kind];
        b.extend(messages::encode(value));
        b
    }
    let (_, sensed) = observation(1);
    let circle = Reference::Circle {
        centre: Vec3::new(5.0, 5.0, 3.0),
        radius: 2.0,
        speed: 0.5,
        phase: 0.0,
    };
    let setpoints = Reference::Setpoints {
        points: vec![
            (0.0, Vec3::new(1.0, 1.0, 2.0)),
            (10.0, Vec3::new(6.0, 1.0, 2.0)),
        ],
    };
    let telemetry = Telemetry {
        time: 12.5,
        agent: 2,
        team: 77,
        members: vec![1, 2, 3],
        target: Some(Vec3::new(4.0, 5.0, 2.0)),
        in_region: true,
        events: vec![
            Event::TeamChanged {
                team: TeamId(77),
                members: vec![1, 2, 3],
            },
            Event::Split {
                from: TeamId(77),
                into: [TeamId(78), TeamId(79)],
            },
            Event::Dropped {
                reason: protocol::DropReason::Stale,
            },
        ],
        compute_us: 410.0,
        decision_delay: Some(0.6),
        messages_sent: 120,
        bytes_sent: 40_000,
        iterations: 12,
        messages_received: 230,
        dropped: BTreeMap::from([
            ("pose/malformed".to_string(), 1),
            ("radio/Stale".to_string(), 3),
        ]),
    };
    let state = GatewayState {
        time: 3.5,
        agent: 0,
        link_up: true,
        stack: Some("px4".into()),
        phase: "flying".into(),
        safety: SafetyMode::Tracking,
        armed: true,
        landed_state: 2,
        battery_voltage: Some(15.2),
        battery_remaining: Some(80),
        setpoint_age: Some(0.05),
        counters: LinkCounters {
            frames_in: 100,
            ..LinkCounters::default()
        },
    };
    let w = "world_messages";
    vec![
        seed(
            w,
            "pose",
            m(
                0,
                &Pose {
                    time: 1.5,
                    position: Vec3::new(1.0, 2.0, 3.0),
                    velocity: Vec3::new(0.5, 0.0, -0.1),
                },
            ),
        ),
        seed(
            w,
            "sensed",
            m(
                1,
                &Sensed {
                    time: 1.5,
                    obstacles: sensed,
                },
            ),
        ),
        seed(
            w,
            "clock",
            m(
                2,
                &Clock {
                    time: 4.0,
                    scale: 1.0,
                },
            ),
        ),
        seed(
            w,
            "setpoint",
            m(
                3,
                &Setpoint {
                    time: 1.6,
                    velocity: Vec3::new(0.4, 0.0, 0.0),
                    target: Some(Vec3::new(5.0, 2.0, 3.0)),
                },
            ),
        ),
        seed(
            w,
            "reference-fixed",
            m(
                4,
                &ReferenceUpdate {
                    reference: reference(),
                },
            ),
        ),
        seed(
            w,
            "reference-circle",
            m(4, &ReferenceUpdate { reference: circle }),
        ),
        seed(
            w,
            "reference-setpoints",
            m(
                4,
                &ReferenceUpdate {
                    reference: setpoints,
                },
            ),
        ),
        seed(w, "telemetry", m(5, &telemetry)),
        seed(
            w,
            "fault-partition",
            m(
                6,
                &FaultCommand::Partition {
                    groups: vec![vec![0, 1], vec![2, 3]],
                },
            ),
        ),
        seed(w, "fault-loss", m(6, &FaultCommand::Loss { p: 0.3 })),
        seed(w, "fault-crash", m(6, &FaultCommand::Crash { agent: 2 })),
        seed(w, "emergency-land", m(7, &Emergency::Land)),
        seed(w, "emergency-cut", m(7, &Emergency::MotorCut)),
        seed(w, "mocap", m(8, &mocap())),
        seed(w, "gateway-state", m(9, &state)),
        seed(
            w,
            "step-grant",
            m(
                10,
                &StepGrant {
                    time: 1.0,
                    until: 1.01,
                    poses: 404,
                    sensed: 6,
                },
            ),
        ),
        seed(w, "step-done", m(11, &StepDone { until: 1.01 })),
        seed(
            w,
            "window-grant",
            m(
                12,
                &WindowGrant {
                    from: 1.003,
                    until: 1.005,
                    poses: 404,
                    sensed: 6,
                    deliveries: vec![(0, 17), (1, 20), (3, 2)],
                },
            ),
        ),
        seed(
            w,
            "window-done",
            m(
                13,
                &WindowDone {
                    until: 1.005,
                    broadcasts: 31,
                    next_wake: Some(1.05),
                },
            ),
        ),
    ]
}

fn mocap() -> MocapPose {
    MocapPose {
        time: 2.0,
        position: Vec3::new(0.5, 0.5, 1.2),
        attitude: [1.0, 0.0, 0.0, 0.0],
    }
}

/// Records of `gateway_inputs`: readiness, setpoints, a motion-capture pose, silence and
/// an emergency.
fn gateway_inputs() -> Vec<Seed> {
    fn record(out: &mut Vec<u8>, kind: u8, sample: &[u8]) {
        out.push(kind);
        out.push(u8::try_from(sample.len()).unwrap_or(u8::MAX));
        out.extend_from_slice(sample);
    }
    let setpoint = messages::encode(&Setpoint {
        time: 0.1,
        velocity: Vec3::new(1.0, 0.5, 0.0),
        target: Some(Vec3::new(4.0, 4.0, 2.0)),
    });
    let mut flight = Vec::new();
    record(&mut flight, 3, &[]);
    record(&mut flight, 2, &messages::encode(&mocap()));
    for _ in 0..6 {
        record(&mut flight, 0, &setpoint);
    }
    let mut silent = flight.clone();
    for _ in 0..12 {
        record(&mut silent, 3, &[]);
    }
    let mut emergency = flight.clone();
    record(&mut emergency, 1, &messages::encode(&Emergency::Land));
    record(&mut emergency, 0, &setpoint);
    record(&mut emergency, 1, &messages::encode(&Emergency::MotorCut));
    vec![
        seed("gateway_inputs", "flight", flight),
        seed("gateway_inputs", "silence", silent),
        seed("gateway_inputs", "emergency", emergency),
    ]
}

/// What an autopilot of `autopilot` says during a take-off: heartbeats, positions,
/// acknowledgements of the mode switch, the arming and the take-off, its states.
fn vehicle_messages(autopilot: MavAutopilot, custom_mode: u32) -> Vec<MavMessage> {
    let heartbeat = |armed: bool| {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: if armed {
                MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            } else {
                MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            },
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    };
    let position = |z: f32| {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1000,
            x: 0.2,
            y: -0.1,
            z,
            vx: 0.0,
            vy: 0.0,
            vz: -0.2,
        })
    };
    let ack = |command| {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result: MavResult::MAV_RESULT_ACCEPTED,
        })
    };
    vec![
        heartbeat(false),
        position(0.0),
        MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            landed_state: MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            ..EXTENDED_SYS_STATE_DATA::default()
        }),
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            voltage_battery: 15_200,
            battery_remaining: 80,
            ..SYS_STATUS_DATA::default()
        }),
        ack(MavCmd::MAV_CMD_DO_SET_MODE),
        heartbeat(true),
        ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        ack(MavCmd::MAV_CMD_NAV_TAKEOFF),
        position(-0.5),
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            roll: 0.01,
            pitch: -0.02,
            yaw: 1.2,
            ..ATTITUDE_DATA::default()
        }),
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            x: 0.2,
            y: -0.1,
            z: -1.0,
            q: [1.0, 0.0, 0.0, 0.0],
            vx: 0.1,
            ..ODOMETRY_DATA::default()
        }),
        heartbeat(true),
        position(-1.0),
        MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
            ..EXTENDED_SYS_STATE_DATA::default()
        }),
    ]
}

/// Frames of a vehicle's take-off, behind `gateway_mavlink`'s control byte: PX4 and
/// ArduPilot, unsigned and signed, as a stream and as datagrams.
fn mavlink_streams() -> Vec<Seed> {
    let px4 = vehicle_messages(MavAutopilot::MAV_AUTOPILOT_PX4, 6 << 16);
    let ardupilot = vehicle_messages(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4);
    let stream = |control: u8, messages: &[MavMessage]| {
        let key = (control & 1 != 0).then_some(SIGNING_KEY);
        let mut vehicle = Codec::new(1, 1, key);
        let mut out = vec![control];
        // Repeated, so that the session's timeouts and retries run.
        for _ in 0..3 {
            for m in messages {
                out.extend_from_slice(vehicle.encode(m));
            }
        }
        out
    };
    vec![
        seed("gateway_mavlink", "px4-stream", stream(0x72, &px4)),
        Seed {
            stable: false,
            ..seed("gateway_mavlink", "px4-signed", stream(0x73, &px4))
        },
        seed(
            "gateway_mavlink",
            "ardupilot-stream",
            stream(0x74, &ardupilot),
        ),
        seed(
            "gateway_mavlink",
            "ardupilot-datagrams",
            stream(0xfc, &ardupilot),
        ),
    ]
}

/// A Bebop's datagrams over a flight, behind `bebop_datagram`'s length prefixes: pings,
/// its states (acknowledged and not), the acknowledgement of our first take-off, and
/// two frames in one datagram.
fn bebop_streams() -> Vec<Seed> {
    use arsdk::{DataType, FlyingState, Frame, State};
    let frame = |data_type, buffer, sequence, payload: &[u8]| {
        Frame {
            data_type,
            buffer,
            sequence,
            payload,
        }
        .to_bytes()
    };
    let state = |sequence, s: State| {
        frame(
            DataType::DataWithAck,
            arsdk::network::D2C_ACK,
            sequence,
            &s.encode(),
        )
    };
    let report = |sequence, s: State| {
        frame(
            DataType::Data,
            arsdk::network::D2C_NON_ACK,
            sequence,
            &s.encode(),
        )
    };
    let ping = frame(
        DataType::Data,
        arsdk::network::PING,
        1,
        &[0x10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    );
    let mut two = report(
        2,
        State::SpeedChanged {
            north: 0.5,
            east: 0.0,
            down: -0.1,
        },
    );
    two.extend(report(
        3,
        State::AttitudeChanged {
            roll: 0.01,
            pitch: -0.05,
            yaw: 1.5,
        },
    ));
    let datagrams = [
        ping,
        state(1, State::AllStatesChanged),
        report(1, State::BatteryStateChanged(87)),
        // The acknowledgement of our acknowledged buffer's first frame (the take-off).
        frame(DataType::Ack, 128 + 11, 0, &[0]),
        state(2, State::FlyingStateChanged(FlyingState::TakingOff)),
        state(3, State::FlyingStateChanged(FlyingState::Hovering)),
        two,
        // The same acknowledged state again: a retransmission, acked and not applied.
        state(3, State::FlyingStateChanged(FlyingState::Hovering)),
        state(4, State::FlyingStateChanged(FlyingState::Flying)),
        state(5, State::AltitudeChanged(1.2)),
        state(6, State::FlyingStateChanged(FlyingState::Landing)),
        state(7, State::FlyingStateChanged(FlyingState::Landed)),
    ];
    let mut flight = Vec::new();
    for d in &datagrams {
        flight.extend_from_slice(&(d.len() as u16).to_le_bytes());
        flight.extend_from_slice(d);
    }
    vec![seed("bebop_datagram", "flight", flight)]
}

/// Writes every seed into `fuzz/corpus/<target>/seed-<name>`, replacing the old seeds.
pub fn write(root: &Path) -> std::io::Result<usize> {
    let seeds = all();
    for (target, _) in crate::TARGETS {
        let dir = root.join("fuzz/corpus").join(target);
        std::fs::create_dir_all(&dir)?;
        for entry in std::fs::read_dir(&dir)? {
            let path = entry?.path();
            if path
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("seed-"))
            {
                std::fs::remove_file(path)?;
            }
        }
    }
    for s in &seeds {
        std::fs::write(
            root.join("fuzz/corpus")
                .join(s.target)
                .join(format!("seed-{}", s.name)),
            &s.bytes,
        )?;
    }
    Ok(seeds.len())
}
