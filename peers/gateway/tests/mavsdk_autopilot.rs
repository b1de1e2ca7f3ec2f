//! The gateway against a second, independent autopilot: `tests/oracles/mavsdk_autopilot.py`,
//! built on MAVSDK's server plugins (the `mavsdk` 4.1.0 package pinned in
//! `tests/oracles/requirements.txt`). MAVSDK's ActionServer answers the arm and mode
//! commands and keeps the heartbeat's PX4 custom mode, its TelemetryServer publishes the
//! position and the landed state, and the script flies the setpoints MAVSDK hands it. The
//! gateway's loop (`run::drive`) gets the agent's setpoints through its input channel, as
//! the Zenoh subscriber gives them; the script logs what MAVSDK saw as JSON lines.
//!
//! Checked against MAVSDK: the PX4 offboard handshake (setpoints streamed above 2 Hz for
//! more than 1 s before the switch, the switch taken by MAVSDK as OFFBOARD the first
//! time, the arming accepted by its ActionServer, and their order), the climb to the
//! take-off height, the vehicle following the agent's setpoints up to the fence, the
//! watchdog's landing, and the phases the gateway reports on the way.
//!
//! MAVSDK 4.1.0 announces its autopilot as MAV_AUTOPILOT_GENERIC (its C API has no
//! setter for that field) and reads every custom mode as PX4's, so it cannot play an
//! ArduPilot in GUIDED: only the PX4 handshake is flown here.
//!
//! The interpreter is `SWARM_ORACLE_PYTHON`, by default `<workspace>/.venv/bin/python`
//! as created by `scripts/setup-test-venv.sh`.

mod common;

use common::{python, wall, workspace_root};
use std::process::Stdio;
use std::time::Duration;

use geom::Vec3;
use serde_json::Value;
use swarm_gateway::autopilot::link::Link;
use swarm_gateway::autopilot::vehicle::{TYPE_MASK_HOLD, TYPE_MASK_TRACK};
use swarm_gateway::config::{
    GatewaySetup, LinkUrl, MavlinkConfig, MocapConfig, SafetyConfig, StackChoice,
};
use swarm_gateway::messages::GatewayState;
use swarm_gateway::run::{Input, Output, drive};
use swarm_gateway::safety::Fence;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, BufReader};
use tokio::sync::mpsc;
use transport::messages::{Pose, Setpoint};

const TAKEOFF_HEIGHT: f64 = 1.0;
const DO_SET_MODE: u64 = 176;
const ARM_DISARM: u64 = 400;
const NAV_TAKEOFF: u64 = 22;
/// The gateway's phases in the order a flight goes through them.
const PHASES: [&str; 10] = [
    "waiting-for-heartbeat",
    "waiting-for-agent",
    "prestreaming",
    "switching-mode",
    "arming",
    "taking-off",
    "climbing",
    "flying",
    "landing",
    "landed",
];

/// The vehicle starts at NED (1, 2, 0), ENU (2, 1, 0), and is sent east into the wall
/// at 3 m.
fn setup(port: u16) -> GatewaySetup {
    GatewaySetup {
        agent: 0,
        swarm_id: 1,
        epoch_unix_s: None,
        fence: Fence {
            min: Vec3::new(0.0, 0.0, 0.2),
            max: Vec3::new(3.0, 6.0, 3.0),
        },
        safety: SafetyConfig::default(),
        mavlink: MavlinkConfig {
            url: format!("udpin:127.0.0.1:{port}"),
            stack: StackChoice::Auto,
            system_id: 1,
            component_id: 191,
            takeoff_height: TAKEOFF_HEIGHT,
            setpoint_rate: 20.0,
            local_origin: [0.0; 3],
            yaw_deg: 0.0,
            signing_key: None,
            link_timeout: 2.0,
        },
        signing_key: None,
        mocap: MocapConfig::default(),
    }
}

struct Flight {
    /// What MAVSDK saw and did, in the order it was written.
    events: Vec<Value>,
    /// Lines on the script's stdout that were not events (a Python error, say).
    stray: Vec<String>,
    /// The gateway's state reports, with the wall time they arrived.
    states: Vec<(f64, GatewayState)>,
    poses: Vec<Pose>,
    /// Wall time of the agent's last setpoint.
    silent_at: Option<f64>,
}

/// Flies the MAVSDK autopilot: the agent sends east at 1 m/s at 5 Hz from the start
/// until `track_for` seconds after the gateway reports `flying`, then goes silent; the
/// flight ends once the gateway reports the vehicle landed or the take-off failed (or at
/// `timeout`).
async fn fly(track_for: f64, timeout: f64) -> Flight {
    let link = Link::open(&LinkUrl::UdpIn("127.0.0.1:0".into()))
        .await
        .unwrap();
    let port = link.local_addr().unwrap().port();
    let mut autopilot = tokio::process::Command::new(python())
        .arg(workspace_root().join("tests/oracles/mavsdk_autopilot.py"))
        .args(["--connect", &format!("127.0.0.1:{port}")])
        .args(["--duration", &format!("{}", timeout + 5.0)])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("starting the MAVSDK autopilot");
    let stdout = autopilot.stdout.take().unwrap();
    let mut stderr = autopilot.stderr.take().unwrap();
    let reader = tokio::spawn(async move {
        let mut lines = BufReader::new(stdout).lines();
        let (mut events, mut stray) = (Vec::new(), Vec::new());
        while let Ok(Some(line)) = lines.next_line().await {
            match serde_json::from_str::<Value>(&line) {
                Ok(v) if v.get("event").is_some() => events.push(v),
                _ => stray.push(line),
            }
        }
        (events, stray)
    });
    let stderr_reader = tokio::spawn(async move {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text).await;
        text
    });

    let (tx, rx) = mpsc::channel(64);
    let (out_tx, mut out_rx) = mpsc::channel(1024);
    let gateway = tokio::spawn(drive(setup(port), link, rx, out_tx));
    let mut states = Vec::new();
    let mut poses = Vec::new();
    let start = wall();
    let mut flying_at: Option<f64> = None;
    let mut silent_at = None;
    let mut ticker = tokio::time::interval(Duration::from_millis(200));
    loop {
        tokio::select! {
            out = out_rx.recv() => match out {
                Some(Output::State(s)) => {
                    if s.phase == "flying" && flying_at.is_none() {
                        flying_at = Some(wall());
                    }
                    // Landed, or a refusal that ends the take-off: nothing more to see.
                    let landed = s.phase == "landed" || s.phase.starts_with("failed");
                    states.push((wall(), *s));
                    if landed { break; }
                }
                Some(Output::Pose(p)) => poses.push(p),
                None => break,
            },
            _ = ticker.tick() => {
                let now = wall();
                if now - start > timeout { break; }
                if flying_at.is_none_or(|f| now - f < track_for) {
                    let _ = tx.send(Input::Setpoint(Setpoint { time: now, velocity: Vec3::new(1.0, 0.0, 0.0), target: None })).await;
                    silent_at = Some(now);
                }
            }
        }
    }
    if flying_at.is_none() {
        silent_at = None;
    }
    let _ = tx.send(Input::Shutdown).await;
    let last = tokio::time::timeout(Duration::from_secs(5), gateway)
        .await
        .expect("the gateway stops")
        .unwrap();
    states.push((wall(), last));
    // The script ends a second after the vehicle is down and disarmed; past that, it is
    // stopped.
    if tokio::time::timeout(Duration::from_secs(5), autopilot.wait())
        .await
        .is_err()
    {
        let _ = autopilot.kill().await;
    }
    let (events, stray) = reader.await.unwrap();
    let stderr = stderr_reader.await.unwrap();
    // Shown only when the test fails.
    eprintln!("MAVSDK autopilot stderr:\n{stderr}");
    Flight {
        events,
        stray,
        states,
        poses,
        silent_at,
    }
}

fn of<'a>(events: &'a [Value], kind: &str) -> Vec<&'a Value> {
    events.iter().filter(|e| e["event"] == kind).collect()
}

fn commands(events: &[Value], command: u64) -> Vec<&Value> {
    events
        .iter()
        .filter(|e| e["event"] == "command" && e["command"] == command)
        .collect()
}

fn t(e: &Value) -> f64 {
    e["wall"].as_f64().unwrap()
}

fn num(e: &Value, key: &str) -> f64 {
    e[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no number {key} in {e}"))
}

/// Height (up) of the vehicle in one of the script's `state` events (NED z is down).
fn up(e: &Value) -> f64 {
    -e["position"][2].as_f64().unwrap()
}

/// The vehicle's state as the script last published it before `at`.
fn state_before(events: &[Value], at: f64) -> &Value {
    of(events, "state")
        .into_iter()
        .rfind(|s| t(s) <= at)
        .expect("no state before")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavsdk_takes_the_px4_offboard_handshake_and_the_vehicle_follows_the_agent() {
    let flight = fly(2.5, 25.0).await;
    let ev = &flight.events[..];
    assert!(flight.stray.is_empty(), "stray output: {:?}", flight.stray);
    let ready = of(ev, "ready");
    assert_eq!(ready.len(), 1, "MAVSDK did not start: {:?}", flight.stray);
    assert_eq!(ready[0]["connection_result"], "SUCCESS");
    assert_eq!(
        (&ready[0]["system_id"], &ready[0]["component_id"]),
        (&Value::from(1), &Value::from(1))
    );
    let last = &flight.states.last().unwrap().1;
    // MAVSDK's heartbeat says MAV_AUTOPILOT_GENERIC: the common offboard protocol.
    assert_eq!(last.stack.as_deref(), Some("px4"), "{last:?}");

    // What MAVSDK saw of the gateway: an onboard controller (18), autopilot INVALID (8).
    let heartbeats = of(ev, "heartbeat");
    assert!(!heartbeats.is_empty());
    for h in &heartbeats {
        assert_eq!(
            (&h["sys"], &h["comp"], &h["type"], &h["autopilot"]),
            (
                &Value::from(1),
                &Value::from(191),
                &Value::from(18),
                &Value::from(8)
            ),
            "{h}"
        );
    }

    // Setpoints, as MAVSDK decoded them: to the autopilot, in MAV_FRAME_LOCAL_NED, with
    // the gateway's two masks.
    let setpoints = of(ev, "setpoint");
    assert!(!setpoints.is_empty(), "no setpoints: {last:?}");
    for s in &setpoints {
        assert_eq!(
            (&s["sys"], &s["comp"]),
            (&Value::from(1), &Value::from(191))
        );
        assert_eq!(
            (&s["target_system"], &s["target_component"]),
            (&Value::from(1), &Value::from(1)),
            "{s}"
        );
        assert_eq!(s["coordinate_frame"], 1, "{s}");
        let mask = s["type_mask"].as_u64().unwrap() as u16;
        assert!(
            mask == TYPE_MASK_TRACK || mask == TYPE_MASK_HOLD,
            "mask {mask:#b}"
        );
    }

    // One DO_SET_MODE, custom main mode 6; MAVSDK's ActionServer took it as OFFBOARD the
    // first time. (The script allows OFFBOARD only once the stream is there, so an early
    // switch would have been refused and retried.)
    let mode = commands(ev, DO_SET_MODE);
    assert_eq!(mode.len(), 1, "{mode:?}");
    assert_eq!(mode[0]["params"][0].as_f64(), Some(1.0));
    assert_eq!(mode[0]["params"][1].as_f64(), Some(6.0));
    let changes = of(ev, "flight_mode_change");
    assert_eq!(changes.len(), 1, "{changes:?}");
    assert_eq!(
        (&changes[0]["result"], &changes[0]["mode"]),
        (&Value::from("SUCCESS"), &Value::from("OFFBOARD"))
    );
    let t_mode = t(mode[0]);

    // More than 1 s of stream above 2 Hz before the switch, without a gap PX4 would
    // notice, at the take-off point: the start, 1 m up, position only.
    let before: Vec<&Value> = setpoints
        .iter()
        .copied()
        .filter(|s| t(s) < t_mode)
        .collect();
    assert!(!before.is_empty(), "no setpoint before the switch");
    let lead = t_mode - t(before[0]);
    assert!(lead > 1.0, "streamed {lead:.3} s before offboard");
    let rate = before.len() as f64 / lead;
    assert!(rate > 2.0, "{} setpoints in {lead:.3} s", before.len());
    for s in &before {
        assert_eq!(s["type_mask"], u64::from(TYPE_MASK_HOLD), "{s}");
        assert!(
            (num(s, "x") - 1.0).abs() < 1e-5
                && (num(s, "y") - 2.0).abs() < 1e-5
                && (num(s, "z") + TAKEOFF_HEIGHT).abs() < 1e-5,
            "{s}"
        );
    }
    let times: Vec<f64> = setpoints.iter().map(|s| t(s)).collect();
    let max_gap = times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(
        max_gap < 0.5,
        "a gap of {max_gap:.3} s in the setpoint stream"
    );

    // Then one arm request, after the switch, accepted by MAVSDK's ActionServer; no
    // NAV_TAKEOFF for PX4.
    let arm = commands(ev, ARM_DISARM);
    assert!(!arm.is_empty(), "never armed: {last:?}");
    assert_eq!(arm[0]["params"][0].as_f64(), Some(1.0));
    assert!(t(arm[0]) > t_mode, "armed before the switch");
    let arming: Vec<_> = of(ev, "arm_disarm")
        .into_iter()
        .filter(|a| a["origin"] == "request")
        .collect();
    assert_eq!(arming.len(), 1, "{arming:?}");
    assert_eq!(
        (&arming[0]["result"], &arming[0]["arm"], &arming[0]["force"]),
        (
            &Value::from("SUCCESS"),
            &Value::from(true),
            &Value::from(false)
        )
    );
    assert!(commands(ev, NAV_TAKEOFF).is_empty());
    assert!(of(ev, "takeoff").is_empty());

    // The climb: the first tracking setpoint comes once the vehicle, as MAVSDK
    // published it, is near the take-off height (the gateway's 10 %, less one 0.1 s step
    // of the script's state log), and setpoints keep the stream up meanwhile.
    let tracking: Vec<&Value> = setpoints
        .iter()
        .copied()
        .filter(|s| s["type_mask"] == u64::from(TYPE_MASK_TRACK))
        .collect();
    assert!(!tracking.is_empty(), "never tracked: {last:?}");
    let t_track = t(tracking[0]);
    assert!(t_track > t(arm[0]));
    let at_handover = up(state_before(ev, t_track));
    assert!(
        at_handover > 0.8 * TAKEOFF_HEIGHT,
        "tracking from {at_handover:.3} m"
    );
    assert!(
        setpoints
            .iter()
            .filter(|s| t(s) < t_track)
            .all(|s| s["type_mask"] == u64::from(TYPE_MASK_HOLD))
    );

    // It followed the agent east (NED y) to the fence's wall at 3 m, and held its height.
    assert!(
        tracking.iter().any(|s| num(s, "vy") > 0.5),
        "never east in the setpoints"
    );
    let land = of(ev, "land");
    assert_eq!(land.len(), 1, "{land:?}");
    let t_land = t(land[0]);
    let flown: Vec<&Value> = of(ev, "state")
        .into_iter()
        .filter(|s| t(s) > t_track + 1.0 && t(s) < t_land)
        .collect();
    assert!(!flown.is_empty());
    let east = flown
        .iter()
        .map(|s| s["position"][1].as_f64().unwrap())
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        (2.9..=3.05).contains(&east),
        "reached {east:.3} m east (fence at 3)"
    );
    for s in &flown {
        assert!((0.8..=1.2).contains(&up(s)), "height {:.3}: {s}", up(s));
        assert_eq!(s["mode"], "OFFBOARD", "{s}");
    }

    // The watchdog landed it after the agent went silent: NAV_LAND, which MAVSDK's
    // ActionServer does not serve (the script takes it through MavlinkDirectServer), then
    // the autopilot's own disarm on the ground.
    let silent = flight.silent_at.expect("the agent never went silent");
    assert!(
        (2.4..=3.0).contains(&(t_land - silent)),
        "landed {:.3} s after the agent went silent",
        t_land - silent
    );
    let landed = of(ev, "landed");
    assert_eq!(landed.len(), 1, "{:?}", of(ev, "summary"));
    assert!(t(landed[0]) > t_land);
    assert!(setpoints.iter().all(|s| t(s) <= t_land + 0.06));
    let summary = of(ev, "summary");
    assert_eq!(summary.len(), 1);
    assert_eq!(summary[0]["armed"], false, "{}", summary[0]);
    assert_eq!(summary[0]["offboard_lost"], 0, "{}", summary[0]);
    assert_eq!(summary[0]["bad_setpoints"], 0, "{}", summary[0]);

    // The gateway's view: its phases in flight order, the handshake's slow ones seen at
    // its 2 Hz reports, nothing failed; armed while flying; a clean link.
    let mut phases: Vec<&str> = Vec::new();
    for (_, s) in &flight.states {
        if phases.last() != Some(&s.phase.as_str()) {
            phases.push(&s.phase);
        }
    }
    let order: Vec<usize> = phases
        .iter()
        .map(|p| {
            PHASES
                .iter()
                .position(|q| q == p)
                .unwrap_or_else(|| panic!("phase {p}: {phases:?}"))
        })
        .collect();
    assert!(order.windows(2).all(|w| w[0] < w[1]), "{phases:?}");
    for needed in ["prestreaming", "climbing", "flying", "landing", "landed"] {
        assert!(phases.contains(&needed), "no {needed}: {phases:?}");
    }
    let flying: Vec<&GatewayState> = flight
        .states
        .iter()
        .filter(|(_, s)| s.phase == "flying")
        .map(|(_, s)| s)
        .collect();
    assert!(flying.iter().all(|s| s.armed && s.link_up), "{flying:?}");
    let (flying_at, _) = flight
        .states
        .iter()
        .find(|(_, s)| s.phase == "flying")
        .unwrap();
    assert!(*flying_at > t(arm[0]));
    // Landed on MAVSDK's EXTENDED_SYS_STATE (ON_GROUND), and the shutdown waited for
    // the disarm, which MAVSDK's heartbeat shows up to a second later.
    assert_eq!(last.phase, "landed");
    assert_eq!(last.landed_state, 1, "{last:?}");
    assert!(
        !last.armed,
        "the gateway stopped with the vehicle armed: {last:?}"
    );
    assert_eq!(
        last.counters.bad_crc + last.counters.malformed + last.counters.unknown_message,
        0,
        "{:?}",
        last.counters
    );
    // MAVSDK's LOCAL_POSITION_NED (1, 2, 0) is ENU (2, 1, 0) in the gateway's poses.
    let first = flight.poses.first().expect("no pose");
    assert!(
        (first.position - Vec3::new(2.0, 1.0, 0.0)).norm() < 1e-5,
        "{first:?}"
    );
    let highest = flight
        .poses
        .iter()
        .map(|p| p.position.z)
        .fold(0.0, f64::max);
    assert!(
        (0.9 * TAKEOFF_HEIGHT..=1.2 * TAKEOFF_HEIGHT).contains(&highest),
        "{highest}"
    );
}
