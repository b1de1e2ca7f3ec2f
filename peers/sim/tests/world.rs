//! The world peer between real Zenoh sessions on loopback: a test peer plays the agents
//! (setpoints) and watches the world (clock, poses, sensed obstacles). Free ports only;
//! multicast scouting off (loopback config).

use std::path::Path;
use std::time::{Duration, Instant};

use geom::Vec3;
use swarm_sim::{WorldConfig, WorldPeer};
use tokio::sync::oneshot;
use transport::keys::Keys;
use transport::messages::{self, Clock, Pose, Sensed, Setpoint};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn config(listen: &str, connect: &str) -> zenoh::Config {
    let mut c = zenoh::Config::from_file(root().join("configs/zenoh/loopback.json5"))
        .expect("loopback config");
    c.insert_json5("listen/endpoints", listen).expect("listen");
    c.insert_json5("connect/endpoints", connect)
        .expect("connect");
    c
}

/// The latest sample of `sub` within `wait`, draining the queue.
async fn latest(sub: &Subscriber<FifoChannelHandler<Sample>>, wait: Duration) -> Option<Vec<u8>> {
    let first = tokio::time::timeout(wait, sub.recv_async())
        .await
        .ok()?
        .ok()?;
    let mut last = first;
    while let Ok(Some(s)) = sub.try_recv() {
        last = s;
    }
    Some(last.payload().to_bytes().into_owned())
}

async fn pose(sub: &Subscriber<FifoChannelHandler<Sample>>) -> Pose {
    let bytes = latest(sub, Duration::from_secs(5)).await.expect("a pose");
    messages::decode::<Pose>(&bytes).expect("pose decodes")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn publishes_clock_poses_and_sensed_and_flies_by_setpoints() {
    let text = std::fs::read_to_string(root().join("configs/scenarios/quick.toml"))
        .expect("quick scenario");
    let scenario = scenario::Scenario::from_toml_str(&text).expect("parses");
    let swarm = 201;
    let world = WorldPeer::new(
        scenario,
        WorldConfig {
            variant: 0,
            seed: 1,
            time_scale: 1.0,
            duration: Some(60.0),
            swarm_id: Some(swarm),
            pose_rate: None,
            epoch_unix_s: None,
            mavlink_to: None,
            lockstep: false,
        },
    )
    .expect("world");
    let keys = Keys::new(swarm);

    let port = free_port();
    let hub = zenoh::open(config(&format!(r#"["tcp/127.0.0.1:{port}"]"#), "[]"))
        .await
        .expect("hub session");
    let clock_sub = hub.declare_subscriber(keys.clock()).await.expect("sub");
    let pose0 = hub.declare_subscriber(keys.pose(0)).await.expect("sub");
    let pose1 = hub.declare_subscriber(keys.pose(1)).await.expect("sub");
    let sensed0 = hub.declare_subscriber(keys.sensed(0)).await.expect("sub");

    let world_session = zenoh::open(config(
        r#"["tcp/127.0.0.1:0"]"#,
        &format!(r#"["tcp/127.0.0.1:{port}"]"#),
    ))
    .await
    .expect("world session");
    let (stop, stopped) = oneshot::channel::<()>();
    let running = tokio::spawn(async move {
        let record = world
            .run(&world_session, async {
                let _ = stopped.await;
            })
            .await;
        let _ = world_session.close().await;
        record
    });

    // The clock runs, the poses are the scenario's start positions, the box is sensed.
    let c = latest(&clock_sub, Duration::from_secs(5))
        .await
        .expect("a clock");
    let c = messages::decode::<Clock>(&c).expect("clock decodes");
    assert_eq!(c.scale, 1.0);
    let p1 = pose(&pose1).await;
    assert!(
        (p1.position - Vec3::new(0.0, 0.0, 2.0)).norm() < 1e-9,
        "{p1:?}"
    );
    let p0_start = pose(&pose0).await.position;
    assert!((p0_start - Vec3::new(0.0, -1.5, 2.0)).norm() < 1e-9);
    let s = latest(&sensed0, Duration::from_secs(5))
        .await
        .expect("sensed");
    let s = messages::decode::<Sensed>(&s).expect("sensed decodes");
    assert_eq!(s.obstacles.len(), 1, "the box is within r_B = 6 m");

    // A setpoint of 1 m/s along x for drone 1, with rogue setpoints beside it.
    let publisher = hub.declare_publisher(keys.setpoint(1)).await.expect("pub");
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(1200) {
        let sp = Setpoint {
            time: 0.0,
            velocity: Vec3::new(1.0, 0.0, 0.0),
            target: None,
        };
        publisher.put(messages::encode(&sp)).await.expect("put");
        hub.put(keys.setpoint(1), vec![0xde, 0xad])
            .await
            .expect("put");
        let nan = Setpoint {
            velocity: Vec3::new(f64::NAN, 0.0, 0.0),
            ..sp
        };
        hub.put(keys.setpoint(1), messages::encode(&nan))
            .await
            .expect("put");
        hub.put(keys.setpoint(9), messages::encode(&sp))
            .await
            .expect("put");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let moving = pose(&pose1).await;
    assert!(moving.position.x > 0.4, "{moving:?}");
    assert!((moving.velocity.x - 1.0).abs() < 1e-6, "{moving:?}");
    assert!(moving.position.y.abs() < 1e-9 && (moving.position.z - 2.0).abs() < 1e-9);
    // Drone 0 had no setpoint: it hovers where it started.
    let p0 = pose(&pose0).await;
    assert!((p0.position - p0_start).norm() < 1e-9, "{p0:?}");

    // Without setpoints the drone brakes to a hover (0.5 s hold, then 0.25 s of braking).
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let stopped_pose = pose(&pose1).await;
    assert!(stopped_pose.velocity.norm() < 1e-9, "{stopped_pose:?}");

    let _ = stop.send(());
    let record = running.await.expect("world task").expect("world");
    assert!(record.setpoints >= 5, "{}", record.setpoints);
    // Undecodable, non-finite and unknown-drone setpoints, once per good one.
    assert!(record.malformed_setpoints >= 3 * 5, "{record:?}");
    assert_eq!(record.collisions.robot_robot, 0);
    assert_eq!(record.collisions.robot_obstacle, 0);
    assert!(record.end_time > 2.0);
    assert!(record.samples.iter().any(|s| s.agent == 1 && s.commanded));
    assert!(record.samples.iter().all(|s| s.agent != 0 || !s.commanded));
    let _ = hub.close().await;
}
