//! One onboard core under two shells: a drone's life in the embedded simulation, replayed
//! through the Zenoh driver's shell (encoded samples, a fake clock, no network), gives
//! the same broadcasts, setpoints and events. And the core keeps its schedule on
//! present-day Unix times, counted from a swarm epoch as the driver counts them.

use std::path::PathBuf;

use geom::SensedObstacle;
use onboard::{Input, Onboard, OnboardConfig, Output, Pose, Setpoint, Stopwatch, Telemetry};
use protocol::{AgentId, Event};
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

#[test]
fn a_drone_replayed_through_the_driver_shell_does_what_it_did_embedded() {
    let s = load("thesis-static.toml");
    let (variant, agent) = (6, 2); // the frontal start: a split and a merge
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

    let keys = Keys::new(s.swarm_id);
    let mut shell = shell_for(&s, agent, variant);
    let (mut broadcasts, mut setpoints, mut events) = (Vec::new(), Vec::new(), Vec::new());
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
            Recorded::Radio(now, bytes) => shell.on_radio(&keys.radio_in(agent), bytes, Some(*now)),
            Recorded::Tick(now) => shell.on_tick(*now),
        }
        for p in shell.outbox() {
            match p {
                Publication::Radio(b) => broadcasts.push(b),
                Publication::Setpoint(b) => {
                    setpoints.push(messages::decode::<Setpoint>(&b).unwrap())
                }
                Publication::Telemetry(b) => {
                    events.extend(messages::decode::<Telemetry>(&b).unwrap().events)
                }
            }
        }
    }
    assert!(
        shell.stats().dropped.is_empty(),
        "{:?}",
        shell.stats().dropped
    );
    assert_eq!(broadcasts.len(), rec.broadcasts.len());
    assert!(broadcasts == rec.broadcasts, "the radio bytes differ");
    assert_eq!(events, rec.events);
    assert_eq!(setpoints.len(), rec.setpoints.len());
    for (a, b) in setpoints.iter().zip(&rec.setpoints) {
        assert_eq!(a.time, b.time);
        assert_eq!(a.target, b.target);
        // The shell rebuilds the obstacles' hulls from their vertices: the planner's
        // velocity agrees to float noise.
        assert!((a.velocity - b.velocity).norm() < 1e-9, "{a:?} vs {b:?}");
    }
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
