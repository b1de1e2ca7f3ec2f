//! The relay between real Zenoh sessions on loopback: a test peer plays the world (clock,
//! poses) and the agents (`radio/<id>/out`, `radio/<id>/in`); the relay runs in its own
//! session connected to it. Free ports only; multicast scouting off (loopback config).

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use geom::Vec3;
use net_emulator::RadioConfig;
use net_emulator_peer::{CountersReport, Relay, RelayConfig, RelayError};
use protocol::TeamId;
use protocol::wire::{self, Body, Envelope};
use serde_json::Value;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use transport::keys::Keys;
use transport::messages::{self, Clock, FaultCommand, Pose};
use zenoh::Session;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

const DEADLINE: Duration = Duration::from_secs(8);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn config(listen: &str, connect: &str) -> zenoh::Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/zenoh/loopback.json5");
    let mut c = zenoh::Config::from_file(&path).expect("loopback config");
    c.insert_json5("listen/endpoints", listen).expect("listen");
    c.insert_json5("connect/endpoints", connect)
        .expect("connect");
    c
}

fn envelope(swarm: u32, sender: u32, round: u16) -> Vec<u8> {
    let env = Envelope {
        version: wire::FORMAT_VERSION,
        swarm,
        sender,
        team: TeamId(7),
        epoch: 1,
        round,
        body: Body::default(),
    };
    let bytes = wire::encode(&env).expect("encodes");
    assert!(wire::decode(&bytes, swarm).is_ok());
    bytes
}

/// The world and the agents on one side, the relay on the other.
struct Harness {
    hub: Session,
    keys: Keys,
    swarm: u32,
    positions: Arc<Mutex<Vec<(u32, Vec3)>>>,
    stop: Option<oneshot::Sender<()>>,
    relay: JoinHandle<Result<CountersReport, RelayError>>,
    world: JoinHandle<()>,
}

impl Harness {
    async fn start(swarm: u32, radio: RadioConfig, positions: Vec<(u32, Vec3)>) -> Self {
        let port = free_port();
        let hub = zenoh::open(config(&format!(r#"["tcp/127.0.0.1:{port}"]"#), "[]"))
            .await
            .expect("hub session");
        let relay_session = zenoh::open(config(
            r#"["tcp/127.0.0.1:0"]"#,
            &format!(r#"["tcp/127.0.0.1:{port}"]"#),
        ))
        .await
        .expect("relay session");
        let relay = Relay::new(RelayConfig {
            swarm_id: swarm,
            radio,
            faults: Vec::new(),
            seed: 1,
        })
        .expect("relay");
        let (stop, stopped) = oneshot::channel::<()>();
        let relay = tokio::spawn(async move {
            let report = relay
                .run(&relay_session, async {
                    let _ = stopped.await;
                })
                .await;
            let _ = relay_session.close().await;
            report
        });
        let keys = Keys::new(swarm);
        let positions = Arc::new(Mutex::new(positions));
        let world = {
            let hub = hub.clone();
            let keys = keys.clone();
            let positions = positions.clone();
            tokio::spawn(async move {
                let start = Instant::now();
                loop {
                    let time = start.elapsed().as_secs_f64();
                    let clock = messages::encode(&Clock { time, scale: 1.0 });
                    let _ = hub.put(keys.clock(), clock).await;
                    let now: Vec<(u32, Vec3)> = positions.lock().expect("lock").clone();
                    for (id, position) in now {
                        let pose = Pose {
                            time,
                            position,
                            velocity: Vec3::zeros(),
                        };
                        let _ = hub.put(keys.pose(id), messages::encode(&pose)).await;
                    }
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            })
        };
        Harness {
            hub,
            keys,
            swarm,
            positions,
            stop: Some(stop),
            relay,
            world,
        }
    }

    fn move_agent(&self, id: u32, to: Vec3) {
        let mut p = self.positions.lock().expect("lock");
        for entry in p.iter_mut().filter(|e| e.0 == id) {
            entry.1 = to;
        }
    }

    async fn counters(&self) -> Option<Value> {
        let replies = self
            .hub
            .get(self.keys.emulator_counters())
            .timeout(Duration::from_secs(1))
            .await
            .ok()?;
        let sample = replies.recv_async().await.ok()?.into_result().ok()?;
        serde_json::from_slice(&sample.payload().to_bytes()).ok()
    }

    /// Queries until `pred` holds on the counters.
    async fn counters_until(&self, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let until = Instant::now() + DEADLINE;
        loop {
            if let Some(c) = self.counters().await
                && pred(&c)
            {
                return c;
            }
            assert!(Instant::now() < until, "counters never showed {what}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    async fn fault(&self, command: &FaultCommand) -> Result<String, String> {
        let until = Instant::now() + DEADLINE;
        loop {
            let replies = self
                .hub
                .get(self.keys.emulator_fault())
                .payload(messages::encode(command))
                .timeout(Duration::from_secs(1))
                .await
                .expect("query");
            if let Ok(reply) = replies.recv_async().await {
                return match reply.into_result() {
                    Ok(s) => Ok(s.payload().try_to_string().expect("text").into_owned()),
                    Err(e) => Err(e.payload().try_to_string().expect("text").into_owned()),
                };
            }
            assert!(Instant::now() < until, "the fault queryable never answered");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    async fn inbox(&self, id: u32) -> Subscriber<FifoChannelHandler<Sample>> {
        self.hub
            .declare_subscriber(self.keys.radio_in(id))
            .await
            .expect("subscriber")
    }

    /// Publishes a fresh envelope from `from` every 100 ms until one arrives in `inbox`.
    async fn deliver(&self, from: u32, inbox: &Subscriber<FifoChannelHandler<Sample>>) -> Vec<u8> {
        let until = Instant::now() + DEADLINE;
        let mut round = 0u16;
        loop {
            round += 1;
            let bytes = envelope(self.swarm, from, round);
            self.hub
                .put(self.keys.radio_out(from), bytes)
                .await
                .expect("put");
            if let Ok(Ok(sample)) =
                tokio::time::timeout(Duration::from_millis(100), inbox.recv_async()).await
            {
                return sample.payload().to_bytes().into_owned();
            }
            assert!(Instant::now() < until, "nothing was ever delivered");
        }
    }

    /// Nothing arrives in `inbox` within `wait`.
    async fn silent(inbox: &Subscriber<FifoChannelHandler<Sample>>, wait: Duration) -> bool {
        tokio::time::timeout(wait, inbox.recv_async())
            .await
            .is_err()
    }

    fn drain(inbox: &Subscriber<FifoChannelHandler<Sample>>) {
        while let Ok(Some(_)) = inbox.try_recv() {}
    }

    async fn stop(mut self) -> CountersReport {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        self.world.abort();
        let report = self.relay.await.expect("relay task").expect("relay");
        let _ = self.hub.close().await;
        report
    }
}

fn at(x: f64) -> Vec3 {
    Vec3::new(x, 0.0, 2.0)
}

fn num(v: &Value, path: &[&str]) -> u64 {
    let mut v = v;
    for p in path {
        v = &v[p];
    }
    v.as_u64().unwrap_or(0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn relays_within_range_and_not_beyond() {
    let h = Harness::start(
        101,
        RadioConfig {
            range: 3.0,
            ..RadioConfig::default()
        },
        vec![(0, at(0.0)), (1, at(2.0))],
    )
    .await;
    let inbox = h.inbox(1).await;
    let got = h.deliver(0, &inbox).await;
    let env = wire::decode(&got, h.swarm).expect("the relayed bytes are the envelope");
    assert_eq!(env.sender, 0);

    // Out of range: the next broadcasts are lost to range and nothing arrives.
    h.move_agent(1, at(10.0));
    let until = Instant::now() + DEADLINE;
    loop {
        h.hub
            .put(h.keys.radio_out(0), envelope(h.swarm, 0, 900))
            .await
            .expect("put");
        let c = h.counters().await;
        if c.as_ref()
            .is_some_and(|c| num(c, &["radio", "lost_range"]) >= 1)
        {
            break;
        }
        assert!(Instant::now() < until, "never lost to range");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    Harness::drain(&inbox);
    for round in 0..5 {
        h.hub
            .put(h.keys.radio_out(0), envelope(h.swarm, 0, 1000 + round))
            .await
            .expect("put");
    }
    assert!(Harness::silent(&inbox, Duration::from_millis(500)).await);
    let c = h
        .counters_until("five more range losses", |c| {
            num(c, &["radio", "lost_range"]) >= 6
        })
        .await;
    assert_eq!(
        num(&c, &["radio", "per_node", "1", "lost_range"]),
        num(&c, &["radio", "lost_range"])
    );

    // Back in range: delivered again.
    h.move_agent(1, at(1.0));
    h.deliver(0, &inbox).await;
    let report = h.stop().await;
    assert!(report.radio.total.delivered >= 2);
    assert!(report.radio.total.is_balanced(), "{report:?}");
    assert_eq!(report.relay.published, report.radio.total.delivered);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_live_partition_stops_delivery_and_heal_restores_it() {
    let h = Harness::start(
        102,
        RadioConfig::default(),
        vec![(0, at(0.0)), (1, at(1.0)), (2, at(2.0))],
    )
    .await;
    let inbox = h.inbox(1).await;
    h.deliver(0, &inbox).await;

    let ok = h
        .fault(&FaultCommand::Partition {
            groups: vec![vec![0], vec![1, 2]],
        })
        .await
        .expect("partition accepted");
    assert!(ok.starts_with("ok"), "{ok}");
    tokio::time::sleep(Duration::from_millis(50)).await;
    Harness::drain(&inbox);
    for round in 0..5 {
        h.hub
            .put(h.keys.radio_out(0), envelope(h.swarm, 0, 500 + round))
            .await
            .expect("put");
    }
    assert!(Harness::silent(&inbox, Duration::from_millis(500)).await);
    let c = h
        .counters_until("partition losses", |c| {
            num(c, &["radio", "lost_partition"]) >= 10
        })
        .await;
    assert_eq!(num(&c, &["relay", "faults_applied"]), 1);

    // Inside a group the radio still works.
    let inbox2 = h.inbox(2).await;
    h.deliver(1, &inbox2).await;

    // A bad command is refused and changes nothing.
    let err = h
        .fault(&FaultCommand::Loss { p: 2.0 })
        .await
        .expect_err("p = 2 is refused");
    assert!(err.contains("not in [0, 1]"), "{err}");

    h.fault(&FaultCommand::Heal).await.expect("heal accepted");
    h.deliver(0, &inbox).await;
    let report = h.stop().await;
    assert_eq!(report.relay.bad_fault, 1);
    assert_eq!(report.relay.faults_applied, 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn malformed_and_oversized_payloads_are_counted_and_dropped() {
    let h = Harness::start(
        103,
        RadioConfig::default(),
        vec![(0, at(0.0)), (1, at(1.0))],
    )
    .await;
    let inbox = h.inbox(1).await;
    // Wait until the relay hears the world, so that a relayed rogue frame would arrive.
    h.deliver(0, &inbox).await;
    Harness::drain(&inbox);
    let prefix = h.keys.prefix().to_string();
    let until = Instant::now() + DEADLINE;
    let c = loop {
        // Garbage, an oversized frame, another swarm's envelope, a forged sender and a
        // key without an agent id.
        let rogue: Vec<(String, Vec<u8>)> = vec![
            (h.keys.radio_out(0), vec![0xff; 40]),
            (h.keys.radio_out(0), vec![0u8; wire::MAX_MESSAGE_BYTES + 1]),
            (h.keys.radio_out(0), envelope(h.swarm + 1, 0, 1)),
            (h.keys.radio_out(0), envelope(h.swarm, 1, 1)),
            (format!("{prefix}/radio/x/out"), envelope(h.swarm, 0, 1)),
        ];
        for (key, bytes) in rogue {
            h.hub.put(key, bytes).await.expect("put");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        if let Some(c) = h.counters().await
            && num(&c, &["relay", "malformed"]) >= 2
            && num(&c, &["relay", "oversized"]) >= 1
            && num(&c, &["relay", "wrong_sender"]) >= 1
            && num(&c, &["relay", "bad_key"]) >= 1
        {
            break c;
        }
        assert!(Instant::now() < until, "rogue payloads never counted");
    };
    // The radio saw only the one good frame of `deliver` (or a few, if it retried).
    let sent_before = num(&c, &["radio", "sent"]);
    assert!(sent_before >= 1);
    assert_eq!(num(&c, &["relay", "relayed"]), sent_before);
    assert!(Harness::silent(&inbox, Duration::from_millis(300)).await);

    // The team is unaffected: good frames still go through.
    h.deliver(0, &inbox).await;
    let report = h.stop().await;
    assert!(report.relay.malformed >= 2);
    assert!(report.relay.oversized >= 1);
    assert_eq!(report.relay.relayed, report.radio.total.sent);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_counters_queryable_answers_json() {
    let h = Harness::start(
        104,
        RadioConfig::default(),
        vec![(0, at(0.0)), (1, at(1.0))],
    )
    .await;
    let c = h.counters_until("an answer", |_| true).await;
    for key in ["time", "radio", "relay", "in_flight"] {
        assert!(c.get(key).is_some(), "{key} missing in {c}");
    }
    assert!(c["radio"].get("delivered").is_some(), "{c}");
    assert!(c["radio"].get("per_node").is_some(), "{c}");
    let inbox = h.inbox(1).await;
    h.deliver(0, &inbox).await;
    let c = h
        .counters_until("a delivery", |c| num(c, &["radio", "delivered"]) >= 1)
        .await;
    assert!(c["time"].as_f64().is_some_and(|t| t > 0.0), "{c}");
    h.stop().await;
}
