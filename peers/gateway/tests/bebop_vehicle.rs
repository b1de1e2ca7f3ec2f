//! The Bebop gateway against an independent drone side: `tests/oracles/fake_bebop.py`,
//! a Bebop 2 stand-in that checks every frame it receives against pyparrot's own encoder
//! (pinned in `tests/oracles/requirements.txt`) and encodes its states so that pyparrot's
//! sensor parser reads them back. The gateway's loop (`run::drive_bebop`) gets the
//! agent's setpoints and the motion-capture poses (the stand-in's, from its stdout)
//! through its input channel, as the Zenoh subscribers give them.
//!
//! Checked: the discovery handshake, the start-up commands, take-off only after the
//! pose and the first setpoint, a dropped TakeOff sent again until acknowledged, the
//! PCMD rate and the sign and frame of roll, pitch and gaz for a known ENU velocity and
//! heading, the watchdog's hover and landing after the agent goes silent, garbage
//! datagrams counted and survived, a lost link found again by a new handshake, and the
//! operator's motor cut as Emergency frames.
//!
//! The interpreter is `SWARM_ORACLE_PYTHON`, by default `<workspace>/.venv/bin/python`
//! as created by `scripts/setup-test-venv.sh`.

mod common;

use common::{python, read_log, wall, workspace_root};
use std::process::Stdio;
use std::time::Duration;

use geom::Vec3;
use serde_json::Value;
use swarm_gateway::bebop::bind_d2c;
use swarm_gateway::config::{BebopConfig, BebopSetup, MocapConfig, MocapSource, SafetyConfig};
use swarm_gateway::messages::{GatewayState, MocapPose};
use swarm_gateway::run::{Input, Output, drive_bebop};
use swarm_gateway::safety::{Emergency, Fence, SafetyMode};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::sync::mpsc;
use transport::messages::Setpoint;

/// The agent's velocity while tracking: east and up. The drone faces north (ENU yaw
/// 90 degrees, the configured heading too), so east is to its right: roll right, no
/// pitch, positive gaz.
const VELOCITY: [f64; 3] = [0.6, 0.0, 0.2];

fn setup(discovery_port: u16) -> BebopSetup {
    BebopSetup {
        agent: 0,
        swarm_id: 1,
        epoch_unix_s: None,
        fence: Fence {
            min: Vec3::new(0.0, 0.0, 0.2),
            max: Vec3::new(8.0, 8.0, 3.0),
        },
        safety: SafetyConfig::default(),
        bebop: BebopConfig {
            address: "127.0.0.1".into(),
            discovery_port,
            d2c_port: 0,
            yaw_deg: 90.0,
            ..BebopConfig::default()
        },
        mocap: MocapConfig {
            source: MocapSource::Zenoh { key: None },
            ..MocapConfig::default()
        },
    }
}

#[derive(Default)]
struct Scenario {
    /// Seconds after the start before the agent's first setpoint / the first pose.
    setpoints_after: f64,
    mocap_after: f64,
    /// Seconds of tracking after the gateway reports `flying`; then the agent is silent.
    track_for: f64,
    /// The stand-in goes silent this long after it first flies (until a new handshake).
    silence_after: Option<f64>,
    /// Seconds after the reconnection before the operator's motor cut.
    cut_after_reconnect: Option<f64>,
}

struct Flight {
    /// Every frame and handshake the stand-in logged, and its summary.
    log: Vec<Value>,
    summary: Value,
    states: Vec<GatewayState>,
    setpoints_from: f64,
    mocap_from: f64,
    flying_at: Option<f64>,
    /// Wall time of the agent's last setpoint, once it went silent.
    silent_at: Option<f64>,
    reconnected_at: Option<f64>,
    cut_at: Option<f64>,
}

async fn fly(name: &str, scenario: Scenario, timeout: f64) -> Flight {
    let dir = std::env::temp_dir().join(format!("bebop-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log_path = dir.join("bebop.jsonl");
    let mut cmd = tokio::process::Command::new(python());
    cmd.arg(workspace_root().join("tests/oracles/fake_bebop.py"))
        .arg("--log")
        .arg(&log_path)
        .args(["--duration", &format!("{}", timeout + 5.0)])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .kill_on_drop(true);
    if let Some(s) = scenario.silence_after {
        cmd.args(["--silence-after", &format!("{s}")]);
    }
    let mut drone = cmd.spawn().expect("starting the Bebop stand-in");
    let stdin = drone.stdin.take();
    let mut lines = BufReader::new(drone.stdout.take().unwrap()).lines();
    let first = lines
        .next_line()
        .await
        .unwrap()
        .expect("the stand-in's port");
    let port: u16 = serde_json::from_str::<Value>(&first).unwrap()["port"]
        .as_u64()
        .unwrap() as u16;

    let (tx, rx) = mpsc::channel(256);
    let (out_tx, mut out_rx) = mpsc::channel(1024);
    let socket = bind_d2c(0).await.unwrap();
    let gateway = tokio::spawn(drive_bebop(setup(port), socket, rx, out_tx));
    let start = wall();
    let setpoints_from = start + scenario.setpoints_after;
    let mocap_from = start + scenario.mocap_after;
    let mut states = Vec::new();
    let mut flying_at = None;
    let mut silent_at = None;
    let mut reconnected_at = None;
    let mut cut_at = None;
    let mut drone_state = String::new();
    let mut ticker = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            line = lines.next_line() => {
                let Ok(Some(line)) = line else { break };
                let Ok(v) = serde_json::from_str::<Value>(&line) else { continue };
                let pose = &v["pose"];
                let num = |x: &Value| x.as_f64().unwrap();
                drone_state = pose["state"].as_str().unwrap_or_default().to_string();
                if wall() >= mocap_from {
                    let p: Vec<f64> = pose["p"].as_array().unwrap().iter().map(num).collect();
                    let q: Vec<f64> = pose["q"].as_array().unwrap().iter().map(num).collect();
                    let m = MocapPose { time: num(&pose["t"]), position: Vec3::new(p[0], p[1], p[2]), attitude: [q[0], q[1], q[2], q[3]] };
                    let _ = tx.try_send(Input::Mocap(m));
                }
            },
            out = out_rx.recv() => match out {
                Some(Output::State(s)) => {
                    if s.phase == "flying" && flying_at.is_none() {
                        flying_at = Some(wall());
                    }
                    if s.counters.reconnects >= 1 && s.phase == "flying" && reconnected_at.is_none() {
                        reconnected_at = Some(wall());
                    }
                    let landed = s.phase == "landed";
                    states.push(*s);
                    if landed { break; }
                }
                Some(Output::Pose(_)) => {}
                None => break,
            },
            _ = ticker.tick() => {
                let now = wall();
                if now - start > timeout { break; }
                if let (Some(after), Some(r), None) = (scenario.cut_after_reconnect, reconnected_at, cut_at)
                    && now - r >= after {
                    let _ = tx.send(Input::Emergency(Emergency::MotorCut)).await;
                    cut_at = Some(now);
                }
                if cut_at.is_some_and(|c| now - c > 0.5) && drone_state == "landed" {
                    break;
                }
                let talking = now >= setpoints_from && flying_at.is_none_or(|f| now - f < scenario.track_for);
                if talking {
                    let v = Vec3::from(VELOCITY);
                    let _ = tx.send(Input::Setpoint(Setpoint { time: now, velocity: v, target: None })).await;
                    silent_at = Some(now);
                } else if flying_at.is_none() {
                    silent_at = None;
                }
            }
        }
    }
    let _ = tx.send(Input::Shutdown).await;
    let last = tokio::time::timeout(Duration::from_secs(5), gateway)
        .await
        .expect("the gateway stops")
        .unwrap();
    states.push(last);
    // Closing the stand-in's stdin ends it; it writes its summary.
    drop(stdin);
    let _ = tokio::time::timeout(Duration::from_secs(5), drone.wait()).await;
    let _ = drone.kill().await;
    let (log, summary) = read_log(&log_path);
    let _ = std::fs::remove_dir_all(&dir);
    if flying_at.is_none() {
        silent_at = None;
    }
    Flight {
        log,
        summary,
        states,
        setpoints_from,
        mocap_from,
        flying_at,
        silent_at,
        reconnected_at,
        cut_at,
    }
}

fn t(m: &Value) -> f64 {
    m["wall"].as_f64().unwrap()
}

fn commands<'a>(log: &'a [Value], name: &str) -> Vec<&'a Value> {
    log.iter().filter(|m| m["cmd"] == name).collect()
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    sum / n.max(1) as f64
}

/// What every flight must show: the handshake, the start-up, the take-off and its
/// retransmission, pyparrot's agreement on every frame, the protocol's answers.
fn check_common(f: &Flight) {
    assert!(f.summary.is_object(), "no summary: {:?}", f.states.last());
    let handshakes: Vec<_> = f
        .log
        .iter()
        .filter(|m| m.get("handshake").is_some())
        .collect();
    assert!(!handshakes.is_empty());
    for h in &handshakes {
        let request = &h["handshake"];
        assert_eq!(request["controller_type"], "computer", "{h}");
        assert_eq!(request["controller_name"], "swarm-gateway", "{h}");
        assert!(request["d2c_port"].as_u64().is_some_and(|p| p > 0), "{h}");
    }
    // Every frame came from the announced d2c port.
    assert_eq!(f.summary["d2c_source_mismatches"], 0, "{}", f.summary);
    // Each frame pyparrot can encode is byte for byte pyparrot's, but the sequence
    // numbers (and PCMD's timestamp).
    for m in f.log.iter().filter(|m| m.get("cmd").is_some()) {
        assert_ne!(m["pyparrot"], false, "differs from pyparrot: {m}");
        assert_ne!(m["cmd"], "unknown", "{m}");
    }
    assert_eq!(f.summary["pyparrot_mismatches"], 0, "{}", f.summary);
    // The start-up: the drone's limits as configured, its clock, all settings and states.
    let value = |name: &str| commands(&f.log, name)[0]["value"].as_f64().unwrap();
    assert_eq!(value("MaxTilt"), 10.0);
    assert_eq!(value("MaxVerticalSpeed"), 1.0);
    assert_eq!(value("MaxRotationSpeed"), 90.0);
    for name in ["AllStates", "AllSettings", "CurrentDate", "CurrentTime"] {
        let c = commands(&f.log, name);
        assert!(!c.is_empty(), "no {name}");
        assert_eq!(
            (c[0]["buffer"].as_u64(), c[0]["type"].as_u64()),
            (Some(11), Some(4))
        );
    }
    let date = commands(&f.log, "CurrentDate")[0];
    let text = date["text"].as_str().unwrap();
    assert!(
        text.len() == 10 && &text[4..5] == "-" && &text[7..8] == "-",
        "{date}"
    );
    assert_eq!(date["nul_terminated"], true);
    let time = commands(&f.log, "CurrentTime")[0]["text"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        time.starts_with('T') && time.ends_with("+0000") && time.len() == 12,
        "{time}"
    );
    // Pings answered by pongs with their payload; our flying states acknowledged.
    assert!(
        f.summary["pongs_ok"].as_u64().unwrap() >= 2,
        "{}",
        f.summary
    );
    assert_eq!(f.summary["pongs_bad"], 0, "{}", f.summary);
    assert!(f.summary["acks_ok"].as_u64().unwrap() >= 2, "{}", f.summary);
    assert_eq!(f.summary["acks_bad"], 0, "{}", f.summary);
    assert_eq!(
        f.summary["sensor_parser_mismatches"],
        Value::Array(vec![]),
        "pyparrot's sensor parser reads the states otherwise"
    );

    // Take-off only once both the pose and the agent's setpoints are there.
    let takeoffs = commands(&f.log, "TakeOff");
    assert!(takeoffs.len() >= 2, "{takeoffs:?}");
    let first = t(takeoffs[0]);
    assert!(
        first > f.setpoints_from && first > f.mocap_from,
        "took off at {first}"
    );
    // The first was lost (no ACK): sent again with the same sequence number until
    // acknowledged, and never as a new command.
    assert_eq!(takeoffs[0]["dropped"], true);
    assert_eq!(takeoffs[1]["retransmission"], true);
    assert!(
        takeoffs.iter().all(|c| c["seq"] == takeoffs[0]["seq"]),
        "{takeoffs:?}"
    );
    assert!(takeoffs.iter().all(|c| c["buffer"] == 11 && c["type"] == 4));
    assert!(t(takeoffs[1]) - first < 0.5, "retransmitted late");

    // Garbage datagrams: counted, never fatal; the drone's unknown commands skipped.
    let garbage = f.summary["garbage_sent"].as_u64().unwrap();
    assert!(garbage >= 4, "{}", f.summary);
    let last = f.states.last().unwrap();
    assert!(last.counters.malformed >= 4, "{:?}", last.counters);
    assert!(last.counters.garbage_bytes > 0, "{:?}", last.counters);
    assert!(last.counters.unknown_message >= 1, "{:?}", last.counters);
    assert!(last.counters.frames_in > 20, "{:?}", last.counters);
    assert_eq!(last.stack.as_deref(), Some("bebop"));
    assert_eq!(last.battery_remaining, Some(87));
    assert!(f.flying_at.is_some(), "never flying: {:?}", f.states.last());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bebop_tracks_on_mocap_then_the_watchdog_hovers_and_lands_it() {
    let scenario = Scenario {
        setpoints_after: 1.0,
        track_for: 3.0,
        ..Scenario::default()
    };
    let f = fly("track", scenario, 25.0).await;
    check_common(&f);
    let silent = f.silent_at.expect("the agent never went silent");
    let flying = f.flying_at.unwrap();
    let pcmds = commands(&f.log, "PCMD");
    assert!(pcmds.iter().all(|p| p["buffer"] == 10 && p["type"] == 2));

    // The rate while flying, over the tracking window.
    let window: Vec<_> = pcmds
        .iter()
        .filter(|p| t(p) > flying && t(p) <= silent)
        .collect();
    let span = t(window.last().unwrap()) - t(window[0]);
    let rate = (window.len() - 1) as f64 / span;
    assert!(
        span > 2.0 && rate >= 18.0,
        "PCMD at {rate:.1} Hz over {span:.2} s"
    );

    // East and up while facing north: roll right, little pitch, climbing.
    let tracking: Vec<_> = window.iter().filter(|p| t(p) > flying + 1.0).collect();
    assert!(tracking.iter().all(|p| p["flag"] == 1));
    let roll = mean(tracking.iter().map(|p| p["roll"].as_f64().unwrap()));
    let pitch = mean(tracking.iter().map(|p| p["pitch"].as_f64().unwrap()));
    let gaz = mean(tracking.iter().map(|p| p["gaz"].as_f64().unwrap()));
    eprintln!("PCMD {rate:.1} Hz; roll {roll:.1} %, pitch {pitch:.1} %, gaz {gaz:.1} %");
    assert!(roll > 5.0, "roll {roll:.1} %");
    assert!(
        pitch.abs() < roll / 2.0,
        "pitch {pitch:.1} % against roll {roll:.1} %"
    );
    assert!(gaz > 5.0, "gaz {gaz:.1} %");
    let x = f.summary["position"][0].as_f64().unwrap();
    assert!(x > 2.0 + 0.8, "the drone did not go east: x = {x:.2}");

    // The watchdog: hover (flag 0) within 0.5 s of the agent's last setpoint, Landing
    // within 3 s. (Designed: 0.4 s plus one 50 ms period, and 2.5 s; the tolerance is
    // scheduling on a shared machine.)
    let hover = pcmds
        .iter()
        .find(|p| t(p) > silent && p["flag"] == 0)
        .map(|p| t(p))
        .expect("no hover after the agent went silent");
    assert!(
        (0.35..=0.55).contains(&(hover - silent)),
        "hovered {:.3} s after the agent went silent",
        hover - silent
    );
    let landing = commands(&f.log, "Landing");
    assert!(!landing.is_empty(), "never landed: {:?}", f.states.last());
    let land = t(landing[0]);
    assert!(
        (2.4..=3.0).contains(&(land - silent)),
        "Landing {:.3} s after the agent went silent",
        land - silent
    );
    eprintln!(
        "hover {:.3} s, Landing {:.3} s after the agent's last setpoint",
        hover - silent,
        land - silent
    );
    assert!(
        pcmds.iter().all(|p| t(p) <= land + 0.06),
        "PCMD after Landing"
    );
    assert_eq!(f.summary["final_state"], "landed", "{}", f.summary);
    let last = f.states.last().unwrap();
    assert_eq!(last.phase, "landed");
    assert_eq!(last.safety, SafetyMode::WatchdogLanding);
    assert!(
        f.states.iter().skip(2).all(|s| s.link_up),
        "the link dropped"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bebop_finds_a_lost_link_again_and_the_motor_cut_stops_it() {
    let scenario = Scenario {
        mocap_after: 1.0,
        track_for: f64::INFINITY,
        silence_after: Some(1.0),
        cut_after_reconnect: Some(1.0),
        ..Scenario::default()
    };
    let f = fly("cut", scenario, 25.0).await;
    check_common(&f);
    // The link: lost while the drone was silent, found again by a second handshake.
    assert!(
        f.states
            .iter()
            .any(|s| !s.link_up && s.phase == "link-lost")
    );
    assert_eq!(f.summary["handshakes"], 2, "{}", f.summary);
    let reconnected = f.reconnected_at.expect("never flying again after the loss");
    let second = f
        .log
        .iter()
        .find(|m| m["count"] == 2)
        .map(t)
        .expect("no second handshake");
    let pcmds = commands(&f.log, "PCMD");
    assert!(
        pcmds.iter().any(|p| t(p) > second && p["flag"] == 1),
        "no PCMD after the second handshake"
    );
    // The motor cut: Emergency on the high-priority buffer at once, PCMD no more.
    let cut = f.cut_at.expect("no motor cut");
    assert!(cut > reconnected);
    let emergency = commands(&f.log, "Emergency");
    assert!(!emergency.is_empty(), "no Emergency: {:?}", f.states.last());
    assert!(
        emergency
            .iter()
            .all(|e| e["buffer"] == 12 && e["type"] == 3)
    );
    assert!(
        t(emergency[0]) - cut < 0.3,
        "Emergency {:.3} s late",
        t(emergency[0]) - cut
    );
    assert!(
        pcmds.iter().all(|p| t(p) <= t(emergency[0]) + 0.06),
        "PCMD after the cut"
    );
    assert!(commands(&f.log, "Landing").is_empty());
    assert_eq!(f.summary["final_state"], "landed", "{}", f.summary);
    let last = f.states.last().unwrap();
    assert_eq!(last.phase, "motors-cut");
    assert_eq!(last.safety, SafetyMode::MotorCut);
    assert!(last.counters.reconnects >= 1);
}
