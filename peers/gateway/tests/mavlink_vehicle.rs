//! The gateway against an independent autopilot: `tests/oracles/mavlink_vehicle.py`, a
//! vehicle stand-in built on pymavlink (pinned in `tests/oracles/requirements.txt`) that
//! plays PX4, ArduPilot or a GENERIC autopilot over MAVLink 2 on loopback UDP. The
//! gateway's loop (`run::drive`) gets the agent's setpoints through its input channel,
//! as the Zenoh subscriber gives them; the stand-in logs every message it receives.
//!
//! Checked: the handshake and its order per stack, the setpoint rate, frame and type
//! masks, the ENU to NED conversion both ways, the geofence, the watchdog's hold and
//! landing after the agent goes silent, a signed link, and a serial link (two
//! pseudo-terminals joined as by a null-modem cable, pymavlink on pyserial at the other
//! end) whose device appears only after the gateway started.
//!
//! The interpreter is `SWARM_ORACLE_PYTHON`, by default `<workspace>/.venv/bin/python`
//! as created by `scripts/setup-test-venv.sh`.

mod common;

use common::{python, read_log, wall, workspace_root};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::PathBuf;
use std::process::Stdio;
use std::time::Duration;

use geom::Vec3;
use serde_json::Value;
use swarm_gateway::autopilot::link::Link;
use swarm_gateway::autopilot::vehicle::{TYPE_MASK_HOLD, TYPE_MASK_TRACK};
use swarm_gateway::config::GatewaySetup;
use swarm_gateway::config::{LinkUrl, MavlinkConfig, MocapConfig, SafetyConfig, StackChoice};
use swarm_gateway::messages::GatewayState;
use swarm_gateway::run::{Input, Output, drive};
use swarm_gateway::safety::Fence;
use tokio::sync::mpsc;
use transport::messages::{Pose, Setpoint};

/// The fence: the vehicle starts at ENU (2, 1, 0) and is sent east, into the wall at 3 m.
fn fence() -> Fence {
    Fence {
        min: Vec3::new(0.0, 0.0, 0.2),
        max: Vec3::new(3.0, 6.0, 3.0),
    }
}

fn setup(port: u16, stack: StackChoice, key: Option<[u8; 32]>) -> GatewaySetup {
    GatewaySetup {
        agent: 0,
        swarm_id: 1,
        epoch_unix_s: None,
        fence: fence(),
        safety: SafetyConfig::default(),
        mavlink: MavlinkConfig {
            url: format!("udpin:127.0.0.1:{port}"),
            stack,
            system_id: 1,
            component_id: 191,
            takeoff_height: 1.0,
            setpoint_rate: 20.0,
            local_origin: [0.0; 3],
            yaw_deg: 0.0,
            signing_key: None,
            link_timeout: 2.0,
        },
        signing_key: key,
        mocap: MocapConfig::default(),
    }
}

/// A pseudo-terminal in raw mode: its master, its slave kept open (a master reads EIO
/// while no slave is open), and the slave's device path.
struct Pty {
    master: OwnedFd,
    _slave: OwnedFd,
    path: PathBuf,
}

fn pty() -> Pty {
    let (mut master, mut slave) = (0, 0);
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: openpty writes two descriptors and a NUL-terminated name of at most a
    // few dozen bytes into the buffers given; termios and winsize may be null.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            name.as_mut_ptr(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both descriptors were just opened and are owned by nobody else.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    // SAFETY: a zeroed termios is valid storage for tcgetattr to fill.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        assert_eq!(libc::tcgetattr(slave.as_raw_fd(), &mut t), 0);
        libc::cfmakeraw(&mut t);
        assert_eq!(libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t), 0);
    }
    // SAFETY: openpty NUL-terminated the name.
    let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) };
    Pty {
        master,
        _slave: slave,
        path: PathBuf::from(path.to_str().expect("a UTF-8 device name")),
    }
}

/// Copies what one master reads to the other until either side fails.
fn bridge(from: &OwnedFd, to: &OwnedFd) {
    use std::io::{Read, Write};
    let mut from = std::fs::File::from(from.try_clone().expect("dup"));
    let mut to = std::fs::File::from(to.try_clone().expect("dup"));
    std::thread::spawn(move || {
        let mut buf = [0u8; 1024];
        while let Ok(n) = from.read(&mut buf) {
            if n == 0 || to.write_all(&buf[..n]).is_err() {
                break;
            }
        }
    });
}

/// How the gateway reaches the vehicle.
enum Transport {
    Udp,
    /// A serial port whose device appears this long after the gateway starts.
    Serial {
        plugged_after: Duration,
    },
}

struct Flight {
    /// Every message the vehicle received, and its summary.
    log: Vec<Value>,
    summary: Value,
    states: Vec<GatewayState>,
    poses: Vec<Pose>,
    /// Wall time of the agent's last setpoint.
    silent_at: Option<f64>,
}

/// Flies one vehicle: the agent sends east at 1 m/s at 5 Hz from the start until
/// `track_for` seconds after the gateway reports `flying`, then goes silent; the flight
/// ends once the vehicle has landed (or at `timeout`).
async fn fly(
    vehicle_stack: &str,
    choice: StackChoice,
    keys: (Option<[u8; 32]>, Option<[u8; 32]>),
    track_for: f64,
    timeout: f64,
) -> Flight {
    fly_over(
        Transport::Udp,
        vehicle_stack,
        choice,
        keys,
        track_for,
        timeout,
    )
    .await
}

async fn fly_over(
    transport: Transport,
    vehicle_stack: &str,
    choice: StackChoice,
    keys: (Option<[u8; 32]>, Option<[u8; 32]>),
    track_for: f64,
    timeout: f64,
) -> Flight {
    let (gateway_key, vehicle_key) = keys;
    let dir = std::env::temp_dir().join(format!(
        "gateway-test-{}-{vehicle_stack}-{}",
        std::process::id(),
        wall().to_bits()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let log_path = dir.join("vehicle.jsonl");
    let mut cmd = tokio::process::Command::new(python());
    cmd.arg(workspace_root().join("tests/oracles/mavlink_vehicle.py"))
        .args(["--stack", vehicle_stack]);
    // The vehicle's end of a serial link is there from the start; the gateway's
    // device (a symbolic link to the other pseudo-terminal) comes later.
    let vehicle_pty = matches!(transport, Transport::Serial { .. }).then(pty);
    let gateway_device = dir.join("ttyAutopilot");
    let (link, port) = match &transport {
        Transport::Udp => {
            let link = Link::open(&LinkUrl::UdpIn("127.0.0.1:0".into()))
                .await
                .unwrap();
            let port = link.local_addr().unwrap().port();
            cmd.args(["--connect", &format!("127.0.0.1:{port}")]);
            (link, port)
        }
        Transport::Serial { .. } => {
            let path = gateway_device.to_string_lossy().into_owned();
            let link = Link::open(&LinkUrl::Serial { path, baud: 57600 })
                .await
                .unwrap();
            cmd.arg("--device")
                .arg(&vehicle_pty.as_ref().unwrap().path)
                .args(["--baud", "57600"]);
            (link, 0)
        }
    };
    let plug = async {
        if let Transport::Serial { plugged_after } = transport {
            tokio::time::sleep(plugged_after).await;
            let gateway_pty = pty();
            let vehicle_pty = vehicle_pty.as_ref().unwrap();
            bridge(&gateway_pty.master, &vehicle_pty.master);
            bridge(&vehicle_pty.master, &gateway_pty.master);
            std::os::unix::fs::symlink(&gateway_pty.path, &gateway_device).unwrap();
            Some(gateway_pty)
        } else {
            std::future::pending().await
        }
    };
    tokio::pin!(plug);
    let mut plugged = None;
    cmd.args(["--duration", &format!("{timeout}")])
        .arg("--log")
        .arg(&log_path)
        .stdin(Stdio::null())
        .kill_on_drop(true);
    if let Some(k) = vehicle_key {
        cmd.args([
            "--signing-key",
            &k.iter().map(|b| format!("{b:02x}")).collect::<String>(),
        ]);
    }
    let mut vehicle = cmd.spawn().expect("starting the vehicle stand-in");

    let (tx, rx) = mpsc::channel(64);
    let (out_tx, mut out_rx) = mpsc::channel(1024);
    let gateway = tokio::spawn(drive(setup(port, choice, gateway_key), link, rx, out_tx));
    let mut states = Vec::new();
    let mut poses = Vec::new();
    let start = wall();
    let mut flying_at: Option<f64> = None;
    let mut silent_at = None;
    let mut ticker = tokio::time::interval(Duration::from_millis(200));
    loop {
        tokio::select! {
            pty = &mut plug, if plugged.is_none() => plugged = Some(pty),
            out = out_rx.recv() => match out {
                Some(Output::State(s)) => {
                    if s.phase == "flying" && flying_at.is_none() {
                        flying_at = Some(wall());
                    }
                    let landed = s.phase == "landed";
                    states.push(*s);
                    if landed { break; }
                }
                Some(Output::Pose(p)) => poses.push(p),
                None => break,
            },
            _ = ticker.tick() => {
                let now = wall();
                if now - start > timeout { break; }
                let talking = flying_at.is_none_or(|f| now - f < track_for);
                if talking {
                    let _ = tx.send(Input::Setpoint(Setpoint { time: now, velocity: Vec3::new(1.0, 0.0, 0.0), target: None })).await;
                    silent_at = Some(now);
                } else if flying_at.is_none() {
                    silent_at = None;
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
    states.push(last);
    let _ = tokio::time::timeout(Duration::from_secs(5), vehicle.wait()).await;
    let _ = vehicle.kill().await;
    let (log, summary) = read_log(&log_path);
    let _ = std::fs::remove_dir_all(&dir);
    drop(plugged);
    Flight {
        log,
        summary,
        states,
        poses,
        silent_at,
    }
}

fn of_type<'a>(log: &'a [Value], kind: &str) -> Vec<&'a Value> {
    log.iter().filter(|m| m["msg"] == kind).collect()
}

fn commands(log: &[Value], command: u64) -> Vec<&Value> {
    log.iter()
        .filter(|m| m["msg"] == "COMMAND_LONG" && m["command"] == command)
        .collect()
}

const DO_SET_MODE: u64 = 176;
const ARM_DISARM: u64 = 400;
const NAV_TAKEOFF: u64 = 22;
const NAV_LAND: u64 = 21;

fn t(m: &Value) -> f64 {
    m["wall"].as_f64().unwrap()
}

/// What every flight must show: frames, masks, conversion, fence, watchdog, landing.
fn check_common(f: &Flight, stack: &str) {
    let setpoints = of_type(&f.log, "SET_POSITION_TARGET_LOCAL_NED");
    assert!(
        !setpoints.is_empty(),
        "no setpoints: states {:?}",
        f.states.last()
    );
    for s in &setpoints {
        assert_eq!(s["coordinate_frame"], 1, "MAV_FRAME_LOCAL_NED: {s}");
        let mask = s["type_mask"].as_u64().unwrap() as u16;
        assert!(
            mask == TYPE_MASK_TRACK || mask == TYPE_MASK_HOLD,
            "mask {mask:#b}"
        );
        assert_eq!(s["sys"], 1);
        assert_eq!(s["comp"], 191);
        // The fence in NED: east (y) below 3 m, up (-z) within [0.2, 3] once flying.
        assert!(
            s["y"].as_f64().unwrap() <= 3.0 + 1e-5,
            "beyond the fence: {s}"
        );
    }
    // ENU (1, 0, 0) m/s out is NED (0, 1, 0): east is NED's y.
    let tracking: Vec<_> = setpoints
        .iter()
        .filter(|s| s["type_mask"] == u64::from(TYPE_MASK_TRACK))
        .collect();
    assert!(!tracking.is_empty(), "never tracked");
    assert!(
        tracking.iter().any(|s| s["vy"].as_f64().unwrap() > 0.5),
        "never east"
    );
    // The hand-over starts from the vehicle's measured velocity (the end of its climb)
    // and changes at most at the acceleration limit: after 1 s (20 setpoints) only the
    // agent's east velocity is left.
    for s in tracking.iter().skip(20) {
        assert!(
            s["vx"].as_f64().unwrap().abs() < 1e-6 && s["vz"].as_f64().unwrap().abs() < 1e-6,
            "{s}"
        );
        assert!(s["vy"].as_f64().unwrap() <= SafetyConfig::default().max_speed + 1e-6);
        let up = -s["z"].as_f64().unwrap();
        assert!((0.2 - 1e-5..=3.0 + 1e-5).contains(&up), "height {up}");
    }
    // It reached the fence's wall and stopped there.
    assert!(
        tracking
            .iter()
            .any(|s| (s["y"].as_f64().unwrap() - 3.0).abs() < 1e-4),
        "the fence was not reached"
    );
    // The rate while flying: 20 Hz, never a gap PX4 would notice (0.5 s).
    let times: Vec<f64> = setpoints.iter().map(|s| t(s)).collect();
    let span = times.last().unwrap() - times[0];
    let rate = (times.len() - 1) as f64 / span;
    // Above 15 Hz: a tick the loop skips now and then on a loaded machine is allowed,
    // a stream at part of the rate (12 Hz, when jittery ticks were skipped) is not.
    assert!(rate > 15.0, "setpoint rate {rate} Hz");
    let max_gap = times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(max_gap < 0.5, "a gap of {max_gap} s in the setpoint stream");
    // The watchdog: the agent's last setpoint, then a hold within 0.5 s, a landing
    // within 3 s. (Designed: 0.4 s plus one 50 ms period, and 2.5 s; the tolerance is
    // scheduling on a shared machine.)
    let silent = f.silent_at.expect("the agent never went silent");
    let hold = setpoints
        .iter()
        .find(|s| t(s) > silent && s["type_mask"] == u64::from(TYPE_MASK_HOLD))
        .map(|s| t(s))
        .expect("no hold after the agent went silent");
    let land = commands(&f.log, NAV_LAND);
    assert!(!land.is_empty(), "never landed: {:?}", f.states.last());
    let land = t(land[0]);
    assert!(
        hold - silent <= 0.5 + 0.05,
        "held {:.3} s after the agent went silent",
        hold - silent
    );
    assert!(
        hold - silent >= 0.35,
        "held too early: {:.3} s",
        hold - silent
    );
    assert!(
        land - silent <= 3.0,
        "landed {:.3} s after the agent went silent",
        land - silent
    );
    assert!(
        land - silent >= 2.4,
        "landed too early: {:.3} s",
        land - silent
    );
    // No setpoint after the landing command: the autopilot lands on its own.
    assert!(setpoints.iter().all(|s| t(s) <= land + 0.06));
    // The vehicle landed and disarmed, and the gateway said so.
    assert_eq!(f.summary["armed"], false, "{}", f.summary);
    let last = f.states.last().unwrap();
    assert_eq!(last.phase, "landed");
    assert_eq!(last.stack.as_deref(), Some(stack));
    assert_eq!(
        last.counters.bad_crc + last.counters.malformed + last.counters.unknown_message,
        0
    );
    // The vehicle's NED (1, 2, 0) start is ENU (2, 1, 0) in the poses.
    let first = f.poses.first().expect("no pose");
    assert!(
        (first.position - Vec3::new(2.0, 1.0, 0.0)).norm() < 1e-5,
        "{first:?}"
    );
    // The gateway's heartbeat: an onboard controller (18), autopilot INVALID (8).
    let hb = of_type(&f.log, "HEARTBEAT");
    assert!(
        hb.iter()
            .all(|h| h["type"] == 18 && h["autopilot"] == 8 && h["comp"] == 191)
    );
    assert!(!hb.is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_prestreams_switches_to_offboard_arms_and_the_watchdog_lands_it() {
    let f = fly("px4", StackChoice::Auto, (None, None), 2.5, 25.0).await;
    check_common(&f, "px4");
    let setpoints = of_type(&f.log, "SET_POSITION_TARGET_LOCAL_NED");
    let mode = commands(&f.log, DO_SET_MODE);
    let arm = commands(&f.log, ARM_DISARM);
    assert_eq!(
        mode.len(),
        1,
        "one switch, accepted the first time (PX4 denies it without a stream)"
    );
    assert_eq!(
        (mode[0]["param1"].as_f64(), mode[0]["param2"].as_f64()),
        (Some(1.0), Some(6.0))
    );
    // More than 1 s of stream above 2 Hz before the switch.
    let before: Vec<f64> = setpoints
        .iter()
        .map(|s| t(s))
        .filter(|&x| x < t(mode[0]))
        .collect();
    let lead = t(mode[0]) - before[0];
    assert!(lead > 1.0, "streamed {lead} s before offboard");
    assert!(
        before.len() as f64 / lead > 2.0,
        "{} setpoints in {lead} s",
        before.len()
    );
    // Take-off setpoints: the start, 1 m up (NED z = -1), position only.
    assert_eq!(setpoints[0]["type_mask"], u64::from(TYPE_MASK_HOLD));
    assert!((setpoints[0]["z"].as_f64().unwrap() + 1.0).abs() < 1e-5);
    assert!(
        (setpoints[0]["x"].as_f64().unwrap() - 1.0).abs() < 1e-5
            && (setpoints[0]["y"].as_f64().unwrap() - 2.0).abs() < 1e-5
    );
    // Then arm (after the switch); no NAV_TAKEOFF for PX4.
    assert!(t(arm[0]) > t(mode[0]) && arm[0]["param1"] == 1.0);
    assert!(commands(&f.log, NAV_TAKEOFF).is_empty());
    assert_eq!(
        f.summary["offboard_lost"], 0,
        "the stream paused: {}",
        f.summary
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_px4_on_a_serial_port_that_appears_late_flies_as_on_udp() {
    let transport = Transport::Serial {
        plugged_after: Duration::from_millis(1500),
    };
    let f = fly_over(transport, "px4", StackChoice::Auto, (None, None), 2.5, 25.0).await;
    check_common(&f, "px4");
    // Before the device appeared the link was down and nothing came in; then the gateway
    // opened it once (no re-open: nothing failed) and flew the same handshake.
    let first = f.states.first().expect("a state report");
    assert!(!first.link_up && first.counters.frames_in == 0, "{first:?}");
    let last = f.states.last().unwrap();
    assert!(last.counters.frames_in > 100, "{:?}", last.counters);
    assert_eq!(last.counters.reconnects, 0);
    let mode = commands(&f.log, DO_SET_MODE);
    assert_eq!(mode.len(), 1);
    assert_eq!(f.summary["offboard_lost"], 0, "{}", f.summary);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_goes_guided_arms_takes_off_and_the_watchdog_lands_it() {
    let f = fly("ardupilot", StackChoice::Auto, (None, None), 2.5, 25.0).await;
    check_common(&f, "ardupilot");
    let setpoints = of_type(&f.log, "SET_POSITION_TARGET_LOCAL_NED");
    let mode = commands(&f.log, DO_SET_MODE);
    let arm = commands(&f.log, ARM_DISARM);
    let takeoff = commands(&f.log, NAV_TAKEOFF);
    assert_eq!(
        (mode[0]["param1"].as_f64(), mode[0]["param2"].as_f64()),
        (Some(1.0), Some(4.0))
    );
    assert!(t(arm[0]) > t(mode[0]) && arm[0]["param1"] == 1.0);
    assert_eq!(takeoff.len(), 1);
    assert!(t(takeoff[0]) > t(arm[0]));
    assert_eq!(takeoff[0]["param7"].as_f64(), Some(1.0));
    // No setpoint interrupts ArduPilot's take-off.
    assert!(t(setpoints[0]) > t(takeoff[0]));
    // ArduPilot lands "here" with latitude and longitude 0.
    let land = commands(&f.log, NAV_LAND);
    assert_eq!(
        (land[0]["param5"].as_f64(), land[0]["param6"].as_f64()),
        (Some(0.0), Some(0.0))
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_link_flies_a_generic_autopilot_and_refuses_unsigned_frames() {
    let key = [0x5a; 32];
    // Both signed: a GENERIC autopilot gets PX4's offboard handshake.
    let f = fly(
        "generic",
        StackChoice::Auto,
        (Some(key), Some(key)),
        0.5,
        25.0,
    )
    .await;
    assert!(
        f.states.iter().any(|s| s.phase == "flying"),
        "{:?}",
        f.states.last()
    );
    assert_eq!(f.states.last().unwrap().stack.as_deref(), Some("px4"));
    assert!(!commands(&f.log, DO_SET_MODE).is_empty());
    assert!(
        f.log.iter().all(|m| m["signed"] == true),
        "an unsigned frame went out"
    );
    assert!(f.summary["goodsig"].as_u64().unwrap() > 10, "{}", f.summary);
    assert_eq!(f.summary["badsig"], 0);
    assert_eq!(f.summary["unsigned"], 0);
    assert_eq!(f.states.last().unwrap().counters.unsigned_rejected, 0);
    // A signed gateway and an unsigned vehicle: every frame refused, nothing flies.
    let f = fly("px4", StackChoice::Auto, (Some(key), None), 0.5, 2.5).await;
    let last = f.states.last().unwrap();
    assert_eq!(last.phase, "waiting-for-heartbeat");
    assert!(last.counters.unsigned_rejected > 20, "{:?}", last.counters);
    assert_eq!(last.counters.frames_in, 0);
    assert!(f.poses.is_empty());
    // A vehicle with another key: refused as badly signed.
    let f = fly(
        "px4",
        StackChoice::Auto,
        (Some(key), Some([0x11; 32])),
        0.5,
        2.5,
    )
    .await;
    let last = f.states.last().unwrap();
    assert_eq!(last.phase, "waiting-for-heartbeat");
    assert!(last.counters.bad_signature > 20, "{:?}", last.counters);
}
