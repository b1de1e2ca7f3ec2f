//! Real Zenoh sessions on loopback (no multicast): the shipped `loopback.json5`, the
//! driver against a fake world, malformed input, liveliness.
//!
//! Every test picks free ports, opens a "hub" peer (in a run: the simulator) that the
//! others connect to, and is bounded in time.

use std::collections::BTreeMap;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use geom::Vec3;
use protocol::{Agent, AgentId};
use scenario::agent_setup;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use transport::keys::Keys;
use transport::messages::{self, Clock, Pose, Sensed, Setpoint, Telemetry};
use transport::session::{self, SessionOverrides};
use transport::{ClockSource, Driver, DriverConfig, DriverStats, RadioMode};
use zenoh::Session;
use zenoh::sample::SampleKind;

fn loopback_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/zenoh/loopback.json5")
}

fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    l.local_addr().expect("local address").port()
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// The first peer: listens on a known (free) port.
async fn open_hub() -> (Session, u16) {
    let port = free_port();
    let overrides = SessionOverrides {
        listen: vec![endpoint(port)],
        connect: vec![],
        credentials: None,
    };
    let s = session::open(&loopback_config(), &overrides)
        .await
        .expect("open the hub session");
    (s, port)
}

/// Any other peer: listens on an ephemeral port, connects to the hub.
async fn open_peer(hub: u16) -> Session {
    let overrides = SessionOverrides {
        listen: vec![],
        connect: vec![endpoint(hub)],
        credentials: None,
    };
    session::open(&loopback_config(), &overrides)
        .await
        .expect("open a peer session")
}

fn quick_scenario() -> scenario::Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/scenarios/quick.toml");
    scenario::Scenario::from_toml_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

struct Running {
    id: AgentId,
    stats: Arc<Mutex<DriverStats>>,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<DriverStats, transport::DriverError>>,
}

impl Running {
    fn stats(&self) -> DriverStats {
        self.stats.lock().unwrap().clone()
    }

    async fn stop(mut self) -> DriverStats {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        tokio::time::timeout(Duration::from_secs(5), self.task)
            .await
            .expect("driver stops")
            .expect("driver task")
            .expect("driver result")
    }
}

/// Starts agent `id` of the quick scenario on its own session.
async fn start_agent(hub: u16, id: AgentId, radio: RadioMode) -> Running {
    let scenario = quick_scenario();
    let setup = agent_setup(&scenario, 0, id).unwrap();
    let config = DriverConfig::from_setup(&setup, radio, ClockSource::World, true);
    let agent = Agent::new(setup.config, setup.reference).unwrap();
    let driver = Driver::new(agent, config).unwrap();
    let stats = driver.stats_handle();
    let session = open_peer(hub).await;
    let (tx, rx) = oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let r = driver
            .run(&session, async {
                let _ = rx.await;
            })
            .await;
        let _ = session.close().await;
        r
    });
    Running {
        id,
        stats,
        stop: Some(tx),
        task,
    }
}

/// A fake world on the hub session: the clock (simulated time at `scale`), and every
/// agent's pose integrated from its setpoints (point mass, no limits), at 50 Hz; no
/// obstacles in sight. Runs until the returned sender is dropped or fired.
fn spawn_world(
    session: Session,
    keys: Keys,
    starts: Vec<(AgentId, Vec3)>,
    scale: f64,
) -> (oneshot::Sender<()>, JoinHandle<BTreeMap<AgentId, u64>>) {
    let (tx, mut rx) = oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let setpoints = session
            .declare_subscriber(keys.setpoint_all())
            .await
            .unwrap();
        let mut state: BTreeMap<AgentId, (Vec3, Vec3)> = starts
            .iter()
            .map(|(id, p)| (*id, (*p, Vec3::zeros())))
            .collect();
        let mut received: BTreeMap<AgentId, u64> = BTreeMap::new();
        let start = Instant::now();
        let mut last = 0.0;
        let mut interval = tokio::time::interval(Duration::from_millis(20));
        loop {
            tokio::select! {
                _ = &mut rx => break,
                s = setpoints.recv_async() => {
                    let Ok(s) = s else { break };
                    let Some(id) = keys.agent_of(s.key_expr().as_str()) else { continue };
                    let Ok(sp) = messages::decode::<Setpoint>(&s.payload().to_bytes()) else { continue };
                    if let Some(st) = state.get_mut(&id) {
                        st.1 = sp.velocity;
                        *received.entry(id).or_default() += 1;
                    }
                }
                _ = interval.tick() => {
                    let now = start.elapsed().as_secs_f64() * scale;
                    let dt = now - last;
                    last = now;
                    let clock = Clock { time: now, scale };
                    session.put(keys.clock(), messages::encode(&clock)).await.unwrap();
                    for (id, (p, v)) in state.iter_mut() {
                        *p += *v * dt;
                        let pose = Pose { time: now, position: *p, velocity: *v };
                        session.put(keys.pose(*id), messages::encode(&pose)).await.unwrap();
                        let sensed = Sensed { time: now, obstacles: vec![] };
                        session.put(keys.sensed(*id), messages::encode(&sensed)).await.unwrap();
                    }
                }
            }
        }
        received
    });
    (tx, task)
}

/// Polls `cond` every 50 ms until it holds or `limit` passes.
async fn eventually(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if cond() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    cond()
}

fn starts() -> Vec<(AgentId, Vec3)> {
    quick_scenario()
        .agents
        .iter()
        .map(|a| (a.id, a.position))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_loopback_peers_exchange_a_publication() {
    let (hub, port) = open_hub().await;
    let peer = open_peer(port).await;
    let sub = peer.declare_subscriber("swarm/test/hello").await.unwrap();
    let got = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            hub.put("swarm/test/hello", "hi").await.unwrap();
            if let Ok(Ok(s)) =
                tokio::time::timeout(Duration::from_millis(200), sub.recv_async()).await
            {
                break s.payload().to_bytes().to_vec();
            }
        }
    })
    .await
    .expect("a publication arrives within 10 s");
    assert_eq!(got, b"hi");
    peer.close().await.unwrap();
    hub.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn agents_in_direct_mode_talk_and_fly_against_a_fake_world() {
    let (hub, port) = open_hub().await;
    let keys = Keys::new(quick_scenario().swarm_id);
    let telemetry = hub.declare_subscriber(keys.telemetry_all()).await.unwrap();
    let mut agents = Vec::new();
    for (id, _) in starts() {
        agents.push(start_agent(port, id, RadioMode::Direct).await);
    }
    let (stop_world, world) = spawn_world(hub.clone(), keys.clone(), starts(), 2.0);

    // Messages flow between the agents directly (peer to peer through the gossiped mesh),
    // iterations complete, setpoints go out.
    let ok = eventually(Duration::from_secs(12), || {
        agents.iter().all(|a| {
            let s = a.stats();
            s.messages_in > 0 && s.messages_out > 0 && s.setpoints > 5 && s.iterations >= 2
        })
    })
    .await;
    let all: Vec<_> = agents.iter().map(|a| (a.id, a.stats())).collect();
    assert!(ok, "agents did not all talk and plan: {all:#?}");
    for (id, s) in &all {
        assert_eq!(s.members, vec![0, 1, 2], "agent {id} lost its team");
        assert!(s.target.is_some(), "agent {id} has no target");
        // Only radio messages that arrived before the agent's first clock sample may be
        // dropped (the agents hear the world's clock at slightly different instants), and
        // in direct mode those of a sender beyond r_C: agents 0 and 2 start exactly r_C
        // (3 m) apart, and the range filter holds the radio to the method's r_C.
        assert!(
            s.dropped
                .keys()
                .all(|k| k == "radio/no_clock" || k == "radio/out_of_range"),
            "agent {id} dropped {:?}",
            s.dropped
        );
        // The middle drone is 1.5 m from both others: it hears everything.
        if *id == 1 {
            assert!(
                !s.dropped.contains_key("radio/out_of_range"),
                "agent 1 dropped {:?}",
                s.dropped
            );
        }
        assert!(
            s.agent_dropped.is_empty(),
            "agent {id}: {:?}",
            s.agent_dropped
        );
        assert_eq!(s.neighbours_seen.len(), 2, "agent {id}");
    }

    // Telemetry arrives and decodes.
    let mut from = std::collections::BTreeSet::new();
    tokio::time::timeout(Duration::from_secs(5), async {
        while from.len() < 3 {
            let s = telemetry.recv_async().await.unwrap();
            let t: Telemetry = messages::decode(&s.payload().to_bytes()).unwrap();
            assert_eq!(Some(t.agent), keys.agent_of(s.key_expr().as_str()));
            assert_eq!(t.members, vec![0, 1, 2]);
            from.insert(t.agent);
        }
    })
    .await
    .expect("telemetry from every agent");

    let _ = stop_world.send(());
    let received = world.await.unwrap();
    assert_eq!(
        received.len(),
        3,
        "the world received setpoints from {received:?}"
    );
    for a in agents {
        a.stop().await;
    }
    hub.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn malformed_payloads_are_counted_and_dropped_in_emulated_mode() {
    let (hub, port) = open_hub().await;
    let keys = Keys::new(quick_scenario().swarm_id);
    let a = start_agent(port, 0, RadioMode::Emulated).await;
    let b = start_agent(port, 1, RadioMode::Emulated).await;
    let starts: Vec<_> = starts().into_iter().filter(|(id, _)| *id <= 1).collect();
    let (stop_world, world) = spawn_world(hub.clone(), keys.clone(), starts, 1.0);

    // A minimal emulator: relay every `out` to the other agent's `in`.
    let relay_keys = keys.clone();
    let relay_session = hub.clone();
    let relay = tokio::spawn(async move {
        let outs = relay_session
            .declare_subscriber(relay_keys.radio_out_all())
            .await
            .unwrap();
        while let Ok(s) = outs.recv_async().await {
            let to = match relay_keys.agent_of(s.key_expr().as_str()) {
                Some(0) => 1,
                Some(1) => 0,
                _ => continue,
            };
            let bytes = s.payload().to_bytes().to_vec();
            if relay_session
                .put(relay_keys.radio_in(to), bytes)
                .await
                .is_err()
            {
                break;
            }
        }
    });

    assert!(
        eventually(Duration::from_secs(10), || a.stats().setpoints > 2
            && a.stats().messages_in > 0
            && b.stats().messages_in > 0)
        .await,
        "agents did not start: {:#?} {:#?}",
        a.stats(),
        b.stats()
    );

    // Garbage on the radio and on the world's pose key of agent 0.
    for bytes in [&b""[..], b"\x00\x01garbage", &[0xff; 64][..]] {
        hub.put(keys.radio_in(0), bytes.to_vec()).await.unwrap();
        hub.put(keys.pose(0), bytes.to_vec()).await.unwrap();
    }
    let mut nan = messages::encode(&Pose {
        time: 1.0,
        position: Vec3::new(f64::NAN, 0.0, 0.0),
        velocity: Vec3::zeros(),
    });
    hub.put(keys.pose(0), std::mem::take(&mut nan))
        .await
        .unwrap();

    assert!(
        eventually(Duration::from_secs(5), || {
            let s = a.stats();
            let pose_drops: u64 = s
                .dropped
                .iter()
                .filter(|(k, _)| k.starts_with("pose/"))
                .map(|(_, n)| n)
                .sum();
            let radio_drops: u64 = s.agent_dropped.values().sum();
            pose_drops >= 4 && radio_drops >= 3
        })
        .await,
        "drops not counted: {:#?}",
        a.stats()
    );
    let s = a.stats();
    assert!(s.dropped.contains_key("pose/non_finite"), "{:?}", s.dropped);

    // The agent keeps running: more setpoints and radio traffic after the garbage.
    let (setpoints, messages) = (s.setpoints, s.messages_in);
    assert!(
        eventually(Duration::from_secs(5), || a.stats().setpoints
            > setpoints + 3
            && a.stats().messages_in > messages)
        .await,
        "agent stalled after malformed input: {:#?}",
        a.stats()
    );

    let _ = stop_world.send(());
    world.await.unwrap();
    relay.abort();
    let final_a = a.stop().await;
    b.stop().await;
    assert!(final_a.iterations >= 1);
    hub.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn liveliness_token_disappears_when_the_agent_session_closes() {
    let (hub, port) = open_hub().await;
    let keys = Keys::new(quick_scenario().swarm_id);
    let alive = hub
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .await
        .unwrap();
    let a = start_agent(port, 2, RadioMode::Emulated).await;
    let put = tokio::time::timeout(Duration::from_secs(10), alive.recv_async())
        .await
        .expect("token appears")
        .unwrap();
    assert_eq!(put.kind(), SampleKind::Put);
    assert_eq!(put.key_expr().as_str(), keys.alive(2));

    // Stopping the driver closes its session; the token goes within the lease (1 s).
    let stopped = Instant::now();
    a.stop().await;
    let gone = tokio::time::timeout(Duration::from_secs(3), alive.recv_async())
        .await
        .expect("token disappears within the lease")
        .unwrap();
    assert_eq!(gone.kind(), SampleKind::Delete);
    assert_eq!(gone.key_expr().as_str(), keys.alive(2));
    assert!(stopped.elapsed() < Duration::from_millis(1500));
    hub.close().await.unwrap();
}
