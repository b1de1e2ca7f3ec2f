//! One onboard core under two shells: a drone's life in the embedded simulation, replayed
//! through the Zenoh driver's shell (encoded samples, a fake clock, no network), gives
//! the same broadcasts, setpoints and events. And the core keeps its schedule on
//! present-day Unix times, counted from a swarm epoch as the driver counts them.

use std::collections::BTreeMap;
use std::path::PathBuf;

use ed25519_dalek::SigningKey;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use geom::SensedObstacle;
use onboard::{Input, Onboard, OnboardConfig, Output, Pose, Setpoint, Stopwatch, Telemetry};
use protocol::{AgentId, Event, wire};
use scenario::Scenario;
use sim::Probe;
use transport::keys::Keys;
use transport::messages::{self, Sensed};
use transport::{Publication, RadioMode, Shell};

/// Counts instead of reading a clock: the same compute times in every shell.
struct Counter(f64);

impl Stopwatch for Counter {
    fn now_us(&mut self) -> f64 {
        self.0 += 1.0;
        self.0
    }
}

/// An input of the core, owned.
#[derive(Debug, Clone)]
enum Recorded {
    Poses(f64, Vec<(AgentId, Pose)>),
    Sensed(f64, Vec<SensedObstacle>),
    Radio(f64, Vec<u8>),
    Tick(f64),
}

#[derive(Default)]
struct Recorder {
    agent: AgentId,
    inputs: Vec<Recorded>,
    broadcasts: Vec<Vec<u8>>,
    setpoints: Vec<Setpoint>,
    events: Vec<Event>,
}

impl Probe for Recorder {
    fn input(&mut self, agent: AgentId, input: &Input<'_>) {
        if agent != self.agent {
            return;
        }
        self.inputs.push(match *input {
            Input::Poses { now, poses } => Recorded::Poses(now, poses.to_vec()),
            Input::Sensed { now, obstacles, .. } => Recorded::Sensed(now, obstacles.to_vec()),
            Input::Radio { now, bytes, .. } => Recorded::Radio(now, bytes.to_vec()),
            Input::Tick { now } => Recorded::Tick(now),
            Input::Reference { .. } => panic!("the scenario sends no reference"),
        });
    }

    fn output(&mut self, agent: AgentId, output: &Output) {
        if agent != self.agent {
            return;
        }
        match output {
            Output::Broadcast(b) => self.broadcasts.push(b.clone()),
            Output::Setpoint(s) => self.setpoints.push(*s),
            Output::Event(e) => self.events.push(e.clone()),
            _ => {}
        }
    }
}

fn load(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("configs/scenarios")
        .join(name);
    Scenario::from_toml_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn shell_for(s: &Scenario, agent: AgentId, variant: usize) -> Shell<Counter> {
    let setup = scenario::agent_setup(s, variant, agent).unwrap();
    // The driver's own schedule: a step waits for the poses of its instant.
    let config = OnboardConfig::new(setup.planner, setup.planner_rate, setup.slow_radius);
    let agent_sm = protocol::Agent::new(setup.config, setup.reference).unwrap();
    let core = Onboard::with_stopwatch(agent_sm, config, Counter(0.0)).unwrap();
    Shell::new(core, Keys::new(s.swarm_id), RadioMode::Emulated)
}

/// What a shell published over a replayed life: broadcasts (as the envelopes inside,
/// when sealed), setpoints and events.
#[derive(Default)]
struct Life {
    broadcasts: Vec<Vec<u8>>,
    setpoints: Vec<Setpoint>,
    events: Vec<Event>,
}

/// Feeds `rec`'s inputs to `shell` as the driver would, each radio input as the samples
/// `radio` makes of it (the recorded bytes, sealed, with attacks beside them).
fn replay<S: Stopwatch>(
    shell: &mut Shell<S>,
    keys: &Keys,
    rec: &Recorder,
    mut radio: impl FnMut(f64, &[u8]) -> Vec<Vec<u8>>,
) -> Life {
    let agent = rec.agent;
    let mut life = Life::default();
    for input in &rec.inputs {
        match input {
            Recorded::Poses(now, poses) => {
                // As samples arrive: the neighbours', then its own (the world's order).
                let mut ordered: Vec<_> = poses.iter().filter(|(a, _)| *a != agent).collect();
                ordered.extend(poses.iter().filter(|(a, _)| *a == agent));
                for (a, pose) in ordered {
                    shell.on_pose(&keys.pose(*a), &messages::encode(pose), Some(*now));
                }
            }
            Recorded::Sensed(now, obstacles) => {
                let sensed = Sensed {
                    time: *now,
                    obstacles: obstacles.clone(),
                };
                shell.on_sensed(&messages::encode(&sensed), Some(*now));
            }
            Recorded::Radio(now, bytes) => {
                for sample in radio(*now, bytes) {
                    shell.on_radio(&keys.radio_in(agent), &sample, Some(*now));
                }
            }
            Recorded::Tick(now) => shell.on_tick(*now),
        }
        let sealed = shell.is_sealed();
        for p in shell.outbox() {
            let open = |b: Vec<u8>| {
                if sealed {
                    seal::frame::parse(&b).unwrap().payload.to_vec()
                } else {
                    b
                }
            };
            match p {
                Publication::Radio(b) => life.broadcasts.push(open(b)),
                Publication::Setpoint(b) => life
                    .setpoints
                    .push(messages::decode::<Setpoint>(&open(b)).unwrap()),
                Publication::Telemetry(b) => life
                    .events
                    .extend(messages::decode::<Telemetry>(&b).unwrap().events),
            }
        }
    }
    life
}

/// Asserts that `life` is the recorded one.
fn assert_same_life(life: &Life, rec: &Recorder) {
    assert_eq!(life.broadcasts.len(), rec.broadcasts.len());
    assert!(life.broadcasts == rec.broadcasts, "the radio bytes differ");
    assert_eq!(life.events, rec.events);
    assert_eq!(life.setpoints.len(), rec.setpoints.len());
    for (a, b) in life.setpoints.iter().zip(&rec.setpoints) {
        assert_eq!(a.time, b.time);
        assert_eq!(a.target, b.target);
        // The shell rebuilds the obstacles' hulls from their vertices: the planner's
        // velocity agrees to float noise.
        assert!((a.velocity - b.velocity).norm() < 1e-9, "{a:?} vs {b:?}");
    }
}

/// Agent 2's life at the frontal start of thesis-static: a split and a merge.
fn frontal_life() -> (Scenario, usize, Recorder) {
    let s = load("thesis-static.toml");
    let (variant, agent) = (6, 2);
    let mut rec = Recorder {
        agent,
        ..Recorder::default()
    };
    let run = sim::run_scenario_probed(&s, variant, s.seed, &mut rec).unwrap();
    assert!(
        run.metrics.splits >= 1,
        "the replayed life should hold a split"
    );
    assert!(rec.broadcasts.len() > 100 && rec.setpoints.len() > 50);
    (s, variant, rec)
}

#[test]
fn a_drone_replayed_through_the_driver_shell_does_what_it_did_embedded() {
    let (s, variant, rec) = frontal_life();
    let keys = Keys::new(s.swarm_id);
    let mut shell = shell_for(&s, rec.agent, variant);
    let life = replay(&mut shell, &keys, &rec, |_, bytes| vec![bytes.to_vec()]);
    assert!(
        shell.stats().dropped.is_empty(),
        "{:?}",
        shell.stats().dropped
    );
    assert_same_life(&life, &rec);
}

fn signing_key(agent: AgentId) -> SigningKey {
    SigningKey::from_bytes(&[agent as u8 + 1; 32])
}

/// Under attack, a sealed drone lives the life it lived in peace: replays of recorded
/// rounds 5 s later, envelopes re-sealed in a neighbour's name with the wrong key, a
/// member's valid frame naming another sender inside, and a member flooding, all at
/// seeded times, change no broadcast, setpoint, team, region or target of it.
#[test]
fn a_sealed_drone_under_replays_forgeries_and_a_flood_lives_the_same_life() {
    let (s, variant, rec) = frontal_life();
    let keys = Keys::new(s.swarm_id);
    let swarm = s.swarm_id;
    // The scenario's agents, and a spare member (a compromised drone) that floods.
    let flooder: AgentId = 99;
    let members: Vec<AgentId> = s.agents.iter().map(|a| a.id).chain([flooder]).collect();
    let opener = seal::Opener::new(
        swarm,
        seal::Channel::Radio,
        members.iter().map(|&a| (a, signing_key(a).verifying_key())),
        seal::Freshness::default(),
        seal::RateLimit::default(),
    );
    let seals = transport::Seals {
        sealer: seal::Sealer::new(swarm, rec.agent, 1, signing_key(rec.agent)),
        radio: opener,
        swarm,
    };
    let mut shell = shell_for(&s, rec.agent, variant).with_seals(seals);
    let mut sealers: BTreeMap<AgentId, seal::Sealer> = members
        .iter()
        .map(|&a| (a, seal::Sealer::new(swarm, a, 1, signing_key(a))))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut sent: Vec<(f64, Vec<u8>)> = Vec::new();
    let mut attacks = BTreeMap::<&str, u64>::new();
    let life = replay(&mut shell, &keys, &rec, |now, bytes| {
        let sender = wire::peek_sender(bytes, swarm).unwrap();
        let sent_at = now - 0.01;
        let sealed = sealers
            .get_mut(&sender)
            .unwrap()
            .seal(seal::Channel::Radio, sent_at, bytes)
            .unwrap();
        let mut samples = vec![sealed.clone()];
        // A recorded round, replayed 5 s (or more) after it was sent.
        if let Some((_, old)) = sent.iter().rev().find(|(t, _)| now - t >= 5.0)
            && rng.random_bool(0.3)
        {
            samples.push(old.clone());
            *attacks.entry("replay").or_default() += 1;
        }
        // And one replayed within the freshness window, caught by its number.
        if let Some((_, recent)) = sent
            .iter()
            .rev()
            .find(|(t, _)| (0.2..1.5).contains(&(now - t)))
            && rng.random_bool(0.3)
        {
            samples.push(recent.clone());
            *attacks.entry("replay_recent").or_default() += 1;
        }
        // The round re-sealed in its sender's name by another member's key: the header
        // is valid, the signature is not its sender's.
        let forger = members[rng.random_range(0..members.len())];
        if forger != sender && rng.random_bool(0.3) {
            let mut forged = seal::Sealer::new(swarm, sender, 2, signing_key(forger));
            samples.push(forged.seal(seal::Channel::Radio, sent_at, bytes).unwrap());
            *attacks.entry("forged_signature").or_default() += 1;
        }
        // A member speaking for another: its own valid frame around the round.
        if forger != sender && rng.random_bool(0.3) {
            let own = sealers.get_mut(&forger).unwrap();
            samples.push(own.seal(seal::Channel::Radio, sent_at, bytes).unwrap());
            *attacks.entry("speaks_for_another").or_default() += 1;
        }
        // Bursts of a flooding member: valid, fresh, new frames, far over its rate.
        if rng.random_bool(0.05) {
            let f = sealers.get_mut(&flooder).unwrap();
            for _ in 0..500 {
                samples.push(f.seal(seal::Channel::Radio, now, bytes).unwrap());
            }
            *attacks.entry("flood").or_default() += 500;
        }
        sent.push((sent_at, sealed));
        samples
    });
    assert_same_life(&life, &rec);
    let dropped = &shell.stats().dropped;
    let n = |k: &str| dropped.get(k).copied().unwrap_or(0);
    // 5 s is past the freshness window: such a replay is refused as stale before its
    // number is looked at; a recent one by its number.
    assert_eq!(n("radio/stale"), attacks["replay"], "{dropped:?}");
    assert_eq!(n("radio/replayed"), attacks["replay_recent"], "{dropped:?}");
    assert_eq!(n("radio/bad_signature"), attacks["forged_signature"]);
    // A member's own valid frame opens; the envelope inside names someone else.
    assert!(n("radio/envelope_sender_mismatch") >= attacks["speaks_for_another"]);
    assert!(
        n("radio/rate_limited") > attacks["flood"] / 2,
        "{dropped:?}"
    );
    assert_eq!(
        n("radio/stale")
            + n("radio/replayed")
            + n("radio/bad_signature")
            + n("radio/envelope_sender_mismatch")
            + n("radio/rate_limited"),
        dropped.values().sum::<u64>(),
        "nothing else was dropped: {dropped:?}"
    );
}

#[test]
fn the_core_keeps_its_schedule_on_present_day_unix_times() {
    // 2026-12-17T00:00:00Z, and the driver's reading of a system clock an hour later.
    let epoch = 1_797_465_600u64;
    let unix_ns = |t: f64| i128::from(epoch + 3600) * 1_000_000_000 + (t * 1e9).round() as i128;
    let s = load("quick.toml");
    let setup = scenario::agent_setup(&s, 0, 0).unwrap();
    let mut config = OnboardConfig::new(setup.planner, setup.planner_rate, setup.slow_radius);
    config.pose_wait = 0.0; // system clock
    let agent_sm = protocol::Agent::new(setup.config, setup.reference).unwrap();
    let mut core = Onboard::with_stopwatch(agent_sm, config, Counter(0.0)).unwrap();
    let period = 1.0 / setup.planner_rate;
    let mut steps = Vec::new();
    let mut wakes = 0;
    // 3 s of a lone drone at 100 Hz of motion capture, ticked whenever it asks.
    for k in 0..300 {
        let now = transport::swarm_time(unix_ns(k as f64 * 0.01), epoch);
        let pose = Pose {
            time: now,
            position: geom::Vec3::new(0.0, 0.0, 1.0),
            velocity: geom::Vec3::zeros(),
        };
        core.handle(Input::Poses {
            now,
            poses: &[(0, pose)],
        });
        while core.poll_timeout().is_some_and(|at| at <= now) {
            core.handle(Input::Tick { now });
            wakes += 1;
            assert!(wakes < 10_000, "the core asks for the same time forever");
        }
        while let Some(out) = core.poll_output() {
            if let Output::Setpoint(sp) = out {
                steps.push(sp.time);
            }
        }
    }
    // One planner step per period, each at its instant: none skipped, none twice.
    assert_eq!(steps.len(), 15, "{steps:?}");
    for (k, t) in steps.iter().enumerate() {
        let instant = 3600.0 + k as f64 * period;
        assert!(
            (t - instant).abs() < 1e-6,
            "step {k} at {t}, instant {instant}"
        );
    }
    // The agent ran its iterations (f_f = 1 Hz: epochs 3600, 3601, 3602).
    assert!(core.agent().stats().iterations >= 2);
}
