//! The NatNet decoder and receiver against an independent implementation:
//! `tests/oracles/natnet_server.py`, a stand-in for OptiTrack Motive whose every frame is
//! first decoded by the third-party `natnet` package (pinned in
//! `tests/oracles/requirements.txt`, a port of OptiTrack's own Python client) and which
//! logs what that package decoded, with each datagram's bytes.
//!
//! Checked, for NatNet 2.11, 3.0, 3.1, 4.0 and 4.1 (4.1 also over multicast): that
//! `natnet::decode` reads from every frame the frame number, timestamp and rigid bodies
//! (ids, positions, quaternions, errors, tracking flags) the package reads, through
//! marker sets, a skeleton, assets, labeled markers, force plates and devices; that the
//! datagrams the stand-in spoils are errors; and that the receiver, connected to the
//! stand-in like to Motive, sends one ENU pose per frame where the configured body is
//! tracked, equal to the conversion of the package's values, counts every bad datagram
//! and goes on.
//!
//! The interpreter is `SWARM_ORACLE_PYTHON`, by default `<workspace>/.venv/bin/python`
//! as created by `scripts/setup-test-venv.sh`.

mod common;

use common::{python, wall, workspace_root};
use std::net::Ipv4Addr;
use std::process::Stdio;
use std::time::Duration;

use geom::Vec3;
use natnet::{Message, Version};
use serde_json::Value;
use swarm_gateway::frames::{self, Quaternion};
use swarm_gateway::messages::MocapPose;
use swarm_gateway::natnet_source::{
    self, NatNetConfig, NatNetCounters, NatNetStatus, NatNetTransport,
};
use tokio::io::AsyncBufReadExt;
use tokio::sync::mpsc;

/// The body the receiver is configured for; the stand-in also streams 2 and 3.
const OUR_BODY: i32 = 1;

struct Session {
    log: Vec<Value>,
    /// Each pose with the wall time it reached the test.
    poses: Vec<(MocapPose, f64)>,
    counters: NatNetCounters,
}

/// Runs the stand-in for `version` and the receiver against it until the stand-in has
/// sent everything.
async fn stream(version: &str, transport: NatNetTransport) -> Session {
    let dir = std::env::temp_dir().join(format!(
        "natnet-test-{}-{version}-{transport:?}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let log_path = dir.join("server.jsonl");
    let mut config = NatNetConfig::new(Ipv4Addr::LOCALHOST, OUR_BODY);
    config.transport = transport;
    let mut cmd = tokio::process::Command::new(python());
    cmd.arg(workspace_root().join("tests/oracles/natnet_server.py"))
        .args(["--natnet", version, "--frames", "60", "--rate", "100"])
        .arg("--log")
        .arg(&log_path)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .kill_on_drop(true);
    if transport == NatNetTransport::Multicast {
        // A free port for the group, on loopback.
        let probe = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        config.data_port = probe.local_addr().unwrap().port();
        drop(probe);
        config.interface = Ipv4Addr::LOCALHOST;
        cmd.args([
            "--multicast",
            &format!("{}:{}", config.multicast_group, config.data_port),
        ]);
    }
    let mut server = cmd.spawn().expect("starting the NatNet stand-in");
    let mut first = String::new();
    tokio::io::BufReader::new(server.stdout.take().unwrap())
        .read_line(&mut first)
        .await
        .unwrap();
    let port: Value = serde_json::from_str(&first).expect("the stand-in's command port");
    config.command_port = port["command_port"].as_u64().unwrap() as u16;

    let (tx, mut rx) = mpsc::channel(256);
    let status = NatNetStatus::default();
    let receiver = tokio::spawn(natnet_source::run(config, wall, tx, status.clone()));
    let mut poses = Vec::new();
    let deadline = tokio::time::sleep(Duration::from_secs(15));
    tokio::pin!(deadline);
    let exit = loop {
        tokio::select! {
            Some(pose) = rx.recv() => poses.push((pose, wall())),
            exit = server.wait() => break exit.unwrap(),
            () = &mut deadline => panic!("{version}: the stand-in did not finish"),
        }
    };
    assert!(exit.success(), "{version}: the stand-in failed: {exit}");
    // The stand-in lingers after its last frame: everything has arrived.
    while let Ok(pose) = rx.try_recv() {
        poses.push((pose, wall()));
    }
    let counters = status.snapshot();
    drop(rx);
    receiver.await.unwrap().expect("the receiver stops cleanly");
    let log = std::fs::read_to_string(&log_path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    Session {
        log,
        poses,
        counters,
    }
}

fn f32s(v: &Value) -> Vec<f32> {
    // JSON carries the package's float32 values widened to doubles: narrowing them back
    // is exact.
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn hex(s: &Value) -> Vec<u8> {
    let s = s.as_str().unwrap();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn events<'a>(log: &'a [Value], kind: &'a str) -> impl Iterator<Item = &'a Value> + 'a {
    log.iter().filter(move |e| e["event"] == kind)
}

/// Our decoder reads exactly what the package read, and refuses the spoiled datagrams.
fn check_decoder(version: Version, log: &[Value]) {
    let mut frames = 0;
    for entry in events(log, "frame") {
        frames += 1;
        let bytes = hex(&entry["hex"]);
        let frame = match natnet::decode(&bytes, version) {
            Ok(Message::FrameOfData(f)) => f,
            other => panic!("{version}: frame {}: {other:?}", entry["frame_number"]),
        };
        assert_eq!(
            u64::from(frame.frame_number),
            entry["frame_number"].as_u64().unwrap()
        );
        let timestamp = entry["timestamp"].as_f64().unwrap();
        assert!((frame.timestamp - timestamp).abs() <= 1e-12 * timestamp.abs());
        let bodies = entry["rigid_bodies"].as_array().unwrap();
        assert_eq!(frame.rigid_bodies.len(), bodies.len());
        for (ours, theirs) in frame.rigid_bodies.iter().zip(bodies) {
            assert_eq!(i64::from(ours.id), theirs["id"].as_i64().unwrap());
            assert_eq!(ours.position.to_vec(), f32s(&theirs["pos"]));
            assert_eq!(ours.orientation.to_vec(), f32s(&theirs["rot"]));
            assert_eq!(ours.mean_error, theirs["error"].as_f64().unwrap() as f32);
            assert_eq!(
                ours.tracking_valid,
                theirs["tracking_valid"].as_bool().unwrap()
            );
        }
    }
    assert_eq!(frames, 60, "{version}");
    for entry in events(log, "garbage") {
        let bytes = hex(&entry["hex"]);
        assert!(
            natnet::decode(&bytes, version).is_err(),
            "{version}: the {} datagram decoded",
            entry["kind"]
        );
    }
}

/// The ENU pose of our body in a logged frame, as the package decoded it.
fn expected_pose(body: &Value) -> (Vec3, [f64; 4]) {
    let p = f32s(&body["pos"]);
    let q = f32s(&body["rot"]);
    let position = frames::optitrack_to_enu(Vec3::new(p[0].into(), p[1].into(), p[2].into()));
    let a = frames::optitrack_attitude_to_enu(&Quaternion {
        w: q[3].into(),
        x: q[0].into(),
        y: q[1].into(),
        z: q[2].into(),
    });
    (position, [a.w, a.x, a.y, a.z])
}

fn check_receiver(version: &str, transport: NatNetTransport, s: &Session) {
    let frames: Vec<&Value> = events(&s.log, "frame").collect();
    let ours: Vec<&Value> = frames
        .iter()
        .filter_map(|f| {
            f["rigid_bodies"]
                .as_array()
                .unwrap()
                .iter()
                .find(|b| b["id"] == OUR_BODY)
        })
        .collect();
    let tracked: Vec<&Value> = ours
        .iter()
        .copied()
        .filter(|b| b["tracking_valid"] == true)
        .collect();
    assert_eq!(ours.len(), frames.len());
    assert!(
        tracked.len() < ours.len(),
        "the stand-in hides our body sometimes"
    );
    let c = &s.counters;
    let garbage = events(&s.log, "garbage").count() as u64;
    assert_eq!(c.frames_decoded, frames.len() as u64, "{version}: {c:?}");
    assert_eq!(c.frames_rejected, garbage, "{version}: {c:?}");
    assert!(c.last_error.is_some());
    assert_eq!(
        c.other_messages, 1,
        "the text message is no frame and no error"
    );
    assert_eq!(c.body_untracked, (ours.len() - tracked.len()) as u64);
    assert_eq!((c.body_missing, c.poses_dropped), (0, 0));
    assert_eq!(c.poses_sent, tracked.len() as u64);
    assert_eq!(
        c.server.as_deref(),
        Some(format!("Motive 3.1.0.0, NatNet {version}.0.0").as_str())
    );
    assert_eq!(
        s.poses.len(),
        tracked.len(),
        "{version}: one pose per tracked frame"
    );
    for (k, ((pose, reached), body)) in s.poses.iter().zip(&tracked).enumerate() {
        let (position, attitude) = expected_pose(body);
        assert_eq!(pose.position, position, "{version}: pose {k}");
        for (a, b) in pose.attitude.iter().zip(attitude) {
            assert!(
                (a - b).abs() < 1e-12,
                "{version}: pose {k}: {:?}",
                pose.attitude
            );
        }
        // Dated at the exposure: before the pose reached us, and not long before.
        assert!(
            pose.time <= *reached && pose.time > reached - 1.0,
            "{version}: {k}"
        );
        assert!(pose.is_finite());
    }
    let summary = &s.log.last().unwrap()["summary"];
    assert!(summary["connects"].as_u64().unwrap() >= 1);
    if transport == NatNetTransport::Unicast {
        assert!(
            summary["keepalives"].as_u64().unwrap() >= 1,
            "unicast keeps the subscription alive"
        );
    }
}

async fn against_the_package(version: &str, transport: NatNetTransport) {
    let s = stream(version, transport).await;
    check_decoder(version.parse().unwrap(), &s.log);
    check_receiver(version, transport, &s);
}

#[tokio::test]
async fn natnet_2_11_unicast() {
    against_the_package("2.11", NatNetTransport::Unicast).await;
}

#[tokio::test]
async fn natnet_3_0_unicast() {
    against_the_package("3.0", NatNetTransport::Unicast).await;
}

#[tokio::test]
async fn natnet_3_1_unicast() {
    against_the_package("3.1", NatNetTransport::Unicast).await;
}

#[tokio::test]
async fn natnet_4_0_unicast() {
    against_the_package("4.0", NatNetTransport::Unicast).await;
}

#[tokio::test]
async fn natnet_4_1_unicast() {
    against_the_package("4.1", NatNetTransport::Unicast).await;
}

#[tokio::test]
async fn natnet_4_1_multicast_on_loopback() {
    against_the_package("4.1", NatNetTransport::Multicast).await;
}
