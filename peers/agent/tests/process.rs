//! The `swarm-agent` binary as a process against an in-test hub peer on loopback: it
//! plans against a fake world, stops cleanly on SIGTERM, and a frozen (SIGSTOPped)
//! agent's liveliness token disappears within the configured lease (1 s).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use transport::keys::Keys;
use transport::messages::{self, Clock, Pose, Setpoint};
use transport::session::{self, SessionOverrides};
use zenoh::Session;
use zenoh::sample::SampleKind;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

async fn open_hub() -> (Session, u16) {
    let port = free_port();
    let overrides = SessionOverrides {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        connect: vec![],
        credentials: None,
    };
    let s = session::open(&repo().join("configs/zenoh/loopback.json5"), &overrides)
        .await
        .unwrap();
    (s, port)
}

fn spawn_agent(id: u32, hub: u16) -> Child {
    Command::new(env!("CARGO_BIN_EXE_swarm-agent"))
        .args(["--id", &id.to_string()])
        .arg("--scenario")
        .arg(repo().join("configs/scenarios/quick.toml"))
        .arg("--zenoh-config")
        .arg(repo().join("configs/zenoh/loopback.json5"))
        .args(["--emulated", "--connect", &format!("tcp/127.0.0.1:{hub}")])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn swarm-agent")
}

fn swarm_id() -> u32 {
    let text = std::fs::read_to_string(repo().join("configs/scenarios/quick.toml")).unwrap();
    scenario::Scenario::from_toml_str(&text).unwrap().swarm_id
}

async fn wait_exit(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    None
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn agent_process_publishes_setpoints_and_stops_cleanly_on_sigterm() {
    let (hub, port) = open_hub().await;
    let keys = Keys::new(swarm_id());
    let alive = hub
        .liveliness()
        .declare_subscriber(keys.alive(0))
        .history(true)
        .await
        .unwrap();
    let setpoints = hub.declare_subscriber(keys.setpoint(0)).await.unwrap();
    let mut child = spawn_agent(0, port);

    let put = tokio::time::timeout(Duration::from_secs(10), alive.recv_async())
        .await
        .expect("the agent's token appears")
        .unwrap();
    assert_eq!(put.kind(), SampleKind::Put);

    // A fake world: clock and pose at 50 Hz until a setpoint comes back.
    let start = Instant::now();
    let setpoint = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            let now = start.elapsed().as_secs_f64();
            let clock = Clock {
                time: now,
                scale: 1.0,
            };
            hub.put(keys.clock(), messages::encode(&clock))
                .await
                .unwrap();
            let pose = Pose {
                time: now,
                position: geom::Vec3::new(0.0, -1.5, 2.0),
                velocity: geom::Vec3::zeros(),
            };
            hub.put(keys.pose(0), messages::encode(&pose))
                .await
                .unwrap();
            if let Ok(Ok(s)) =
                tokio::time::timeout(Duration::from_millis(20), setpoints.recv_async()).await
            {
                break messages::decode::<Setpoint>(&s.payload().to_bytes()).unwrap();
            }
        }
    })
    .await
    .expect("a setpoint within 10 s");
    assert!(setpoint.check().is_ok());

    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let exit = wait_exit(&mut child, Duration::from_secs(5))
        .await
        .expect("exits within 5 s of SIGTERM");
    assert!(exit.success(), "exit status {exit}");
    let gone = tokio::time::timeout(Duration::from_secs(3), alive.recv_async())
        .await
        .expect("token withdrawn")
        .unwrap();
    assert_eq!(gone.kind(), SampleKind::Delete);
    hub.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_frozen_agent_is_noticed_within_the_lease() {
    let (hub, port) = open_hub().await;
    let keys = Keys::new(swarm_id());
    let alive = hub
        .liveliness()
        .declare_subscriber(keys.alive(1))
        .history(true)
        .await
        .unwrap();
    let mut child = spawn_agent(1, port);
    let put = tokio::time::timeout(Duration::from_secs(10), alive.recv_async())
        .await
        .expect("the agent's token appears")
        .unwrap();
    assert_eq!(put.kind(), SampleKind::Put);

    // SIGSTOP: the process hangs with its sockets open, as a drone that froze or flew out
    // of radio range; only the lease can tell.
    let status = Command::new("kill")
        .args(["-STOP", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let frozen = Instant::now();
    let gone = tokio::time::timeout(Duration::from_secs(5), alive.recv_async()).await;
    let after = frozen.elapsed();
    child.kill().unwrap();
    child.wait().unwrap();
    let gone = gone.expect("token gone within 5 s").unwrap();
    assert_eq!(gone.kind(), SampleKind::Delete);
    // Lease 1 s in loopback.json5 (Zenoh's default would be 10 s).
    assert!(
        after < Duration::from_millis(2500),
        "noticed after {after:?}"
    );
    assert!(
        after > Duration::from_millis(300),
        "noticed after {after:?}: not the lease"
    );
    hub.close().await.unwrap();
}
