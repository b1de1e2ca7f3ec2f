//! Real Zenoh peers on loopback with the shipped `secure.json5` and credentials made by
//! this crate: mutual TLS keeps out peers without a certificate of the swarm's CA, and
//! the access-control list keeps every admitted peer to its own keys.
//!
//! Every test picks free ports, connects its peers directly (no gossip needed) and is
//! bounded in time. Each negative test has a positive control on the same link, so that a
//! broken link cannot pass for a denial.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use access::{Identity, Swarm, TempCredentials};
use zenoh::Session;

const SWARM: u32 = 9;

fn secure_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/zenoh/secure.json5")
}

fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    l.local_addr().expect("local address").port()
}

fn key(rest: &str) -> String {
    format!("swarm/{SWARM}/{rest}")
}

fn credentials() -> TempCredentials {
    TempCredentials::new(&Swarm::new(SWARM, &[1, 2, 3], &[]).unwrap()).unwrap()
}

/// `secure.json5` listening on `listen` (0: ephemeral) and connecting to `connect`.
fn base_config(listen: u16, connect: &[u16]) -> zenoh::Config {
    let mut c = zenoh::Config::from_file(secure_config()).expect("secure.json5 loads");
    c.insert_json5(
        "listen/endpoints",
        &format!(r#"["tls/127.0.0.1:{listen}"]"#),
    )
    .unwrap();
    let connect: Vec<String> = connect
        .iter()
        .map(|p| format!(r#""tls/127.0.0.1:{p}""#))
        .collect();
    c.insert_json5("connect/endpoints", &format!("[{}]", connect.join(",")))
        .unwrap();
    c
}

async fn open_as(dir: &Path, who: Identity, listen: u16, connect: &[u16]) -> Session {
    let mut c = base_config(listen, connect);
    access::apply(&mut c, dir, &who).expect("credentials apply");
    zenoh::open(c).await.expect("open a session")
}

/// Waits until `session` is connected to `n` peers; false after `within`.
async fn wait_peers(session: &Session, n: usize, within: Duration) -> bool {
    let until = Instant::now() + within;
    while Instant::now() < until {
        if session.info().peers_zid().await.count() >= n {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    false
}

/// The keys of the samples a subscriber received, shared with its callback.
#[derive(Clone, Default)]
struct Heard(Arc<Mutex<Vec<String>>>);

impl Heard {
    fn has(&self, key: &str) -> bool {
        self.0.lock().unwrap().iter().any(|k| k == key)
    }
    fn all(&self) -> Vec<String> {
        self.0.lock().unwrap().clone()
    }
}

async fn listen(session: &Session, keyexpr: &str) -> (Heard, zenoh::pubsub::Subscriber<()>) {
    let heard = Heard::default();
    let h = heard.clone();
    let sub = session
        .declare_subscriber(keyexpr.to_string())
        .callback(move |s| h.0.lock().unwrap().push(s.key_expr().to_string()))
        .await
        .unwrap();
    (heard, sub)
}

/// Puts on every key every 50 ms until `done` or `within` passes; true if `done`.
async fn put_until(
    session: &Session,
    keys: &[String],
    within: Duration,
    done: impl Fn() -> bool,
) -> bool {
    let until = Instant::now() + within;
    while Instant::now() < until {
        for k in keys {
            session.put(k.clone(), "x").await.unwrap();
        }
        if done() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    done()
}

/// Zenoh's access-control decisions (TRACE, target
/// `zenoh::net::routing::interceptor::access_control`), captured for the whole test
/// process.
fn acl_log() -> &'static Mutex<Vec<u8>> {
    static LOG: OnceLock<Mutex<Vec<u8>>> = OnceLock::new();
    static INIT: OnceLock<()> = OnceLock::new();
    let log = LOG.get_or_init(|| Mutex::new(Vec::new()));
    INIT.get_or_init(|| {
        struct Capture;
        impl std::io::Write for Capture {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                if let Some(log) = LOG.get() {
                    log.lock().unwrap().extend_from_slice(buf);
                }
                Ok(buf.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::new(
                std::env::var("RUST_LOG").unwrap_or_else(|_| {
                    "warn,zenoh::net::routing::interceptor::access_control=trace".into()
                }),
            ))
            .with_ansi(false)
            .with_writer(|| Capture)
            .try_init();
    });
    log
}

fn acl_log_text() -> String {
    String::from_utf8_lossy(&acl_log().lock().unwrap()).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_peer_with_credentials_connects_and_its_put_arrives() {
    acl_log();
    let creds = credentials();
    let port = free_port();
    let world = open_as(creds.path(), Identity::World, port, &[]).await;
    let (heard, _sub) = listen(&world, &key("cmd/*/setpoint")).await;
    let agent = open_as(creds.path(), Identity::Agent(1), 0, &[port]).await;
    assert!(
        wait_peers(&world, 1, Duration::from_secs(5)).await,
        "no link:\n{}",
        tail(&acl_log_text())
    );

    let setpoint = key("cmd/1/setpoint");
    let arrived = put_until(
        &agent,
        std::slice::from_ref(&setpoint),
        Duration::from_secs(5),
        || heard.has(&setpoint),
    )
    .await;
    assert!(
        arrived,
        "heard {:?}\n{}",
        heard.all(),
        tail(&acl_log_text())
    );

    // The agent's liveliness token reaches the world's liveliness subscriber.
    let alive = world
        .liveliness()
        .declare_subscriber(key("alive/*"))
        .history(true)
        .await
        .unwrap();
    let _token = agent
        .liveliness()
        .declare_token(key("alive/1"))
        .await
        .unwrap();
    let sample = tokio::time::timeout(Duration::from_secs(5), alive.recv_async())
        .await
        .expect("token within 5 s")
        .unwrap();
    assert_eq!(sample.key_expr().as_str(), key("alive/1"));
    agent.close().await.unwrap();
    world.close().await.unwrap();
}

/// A hub (the world) and an intruder: the intruder must neither link nor exchange data.
async fn assert_kept_out(hub_dir: &Path, intruder: zenoh::Config, port: u16, hub: Session) {
    let (hub_heard, _s1) = listen(&hub, &key("**")).await;
    let intruder = zenoh::open(intruder)
        .await
        .expect("the intruder opens its session");
    let (intruder_heard, _s2) = listen(&intruder, &key("**")).await;
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        hub.put(key("world/clock"), "t").await.unwrap();
        intruder.put(key("world/pose/1"), "p").await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(
        hub.info().peers_zid().await.count(),
        0,
        "the hub linked to the intruder"
    );
    assert_eq!(intruder.info().peers_zid().await.count(), 0);
    // The hub hears its own clock (local delivery), never the intruder's pose.
    assert!(
        !hub_heard.has(&key("world/pose/1")),
        "the hub heard the intruder"
    );
    assert!(hub_heard.has(&key("world/clock")));
    assert!(
        !intruder_heard.has(&key("world/clock")),
        "the intruder heard the hub"
    );

    // Positive control: a peer with credentials links to the same hub at once.
    let friend = open_as(hub_dir, Identity::Agent(2), 0, &[port]).await;
    assert!(
        wait_peers(&hub, 1, Duration::from_secs(5)).await,
        "the control did not link"
    );
    friend.close().await.unwrap();
    intruder.close().await.unwrap();
    hub.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_peer_without_a_certificate_cannot_connect() {
    let creds = credentials();
    let port = free_port();
    let hub = open_as(creds.path(), Identity::World, port, &[]).await;
    // TLS that trusts the swarm's CA (so only the missing client certificate fails), but
    // presents none. It needs a listener certificate of its own: a foreign self-signed one.
    let other = credentials();
    let mut c = base_config(0, &[port]);
    let dir = other.path().join("agent-1");
    for (k, v) in [
        (
            "transport/link/tls/root_ca_certificate",
            creds.path().join("ca.pem"),
        ),
        (
            "transport/link/tls/listen_certificate",
            dir.join("cert.pem"),
        ),
        ("transport/link/tls/listen_private_key", dir.join("key.pem")),
    ] {
        c.insert_json5(k, &format!("{:?}", v.display().to_string()))
            .unwrap();
    }
    c.insert_json5("transport/link/tls/enable_mtls", "false")
        .unwrap();
    c.insert_json5("transport/link/tls/verify_name_on_connect", "false")
        .unwrap();
    assert_kept_out(creds.path(), c, port, hub).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_peer_certified_by_another_ca_cannot_connect() {
    let creds = credentials();
    let foreign = credentials();
    let port = free_port();
    let hub = open_as(creds.path(), Identity::World, port, &[]).await;
    // A complete set of credentials, ACL included, for the same identities: only the CA
    // differs.
    let mut c = base_config(0, &[port]);
    access::apply(&mut c, foreign.path(), &Identity::Agent(1)).unwrap();
    assert_kept_out(creds.path(), c, port, hub).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_cannot_publish_another_agents_keys() {
    acl_log();
    let creds = credentials();
    let (world_port, agent2_port) = (free_port(), free_port());
    let world = open_as(creds.path(), Identity::World, world_port, &[]).await;
    let agent2 = open_as(creds.path(), Identity::Agent(2), agent2_port, &[]).await;
    let (world_heard, _s1) = listen(&world, &key("cmd/*/setpoint")).await;
    let (agent2_heard, _s2) = listen(&agent2, &key("radio/*/out")).await;
    let alive = world
        .liveliness()
        .declare_subscriber(key("alive/*"))
        .history(true)
        .await
        .unwrap();

    let agent3 = open_as(
        creds.path(),
        Identity::Agent(3),
        0,
        &[world_port, agent2_port],
    )
    .await;
    assert!(
        wait_peers(&agent3, 2, Duration::from_secs(5)).await,
        "agent 3 did not link"
    );
    let _own_token = agent3
        .liveliness()
        .declare_token(key("alive/3"))
        .await
        .unwrap();
    let _forged_token = agent3
        .liveliness()
        .declare_token(key("alive/2"))
        .await
        .unwrap();

    let (own_out, own_setpoint) = (key("radio/3/out"), key("cmd/3/setpoint"));
    let (forged_out, forged_setpoint) = (key("radio/2/out"), key("cmd/2/setpoint"));
    let keys = [
        forged_setpoint.clone(),
        forged_out.clone(),
        own_out.clone(),
        own_setpoint.clone(),
    ];
    let own_arrived = put_until(&agent3, &keys, Duration::from_secs(8), || {
        agent2_heard.has(&own_out) && world_heard.has(&own_setpoint)
    })
    .await;
    // A little longer, so that a forged sample would have had its chance too.
    put_until(&agent3, &keys, Duration::from_millis(500), || false).await;

    assert!(
        own_arrived,
        "agent 2 heard {:?}, the world {:?}",
        agent2_heard.all(),
        world_heard.all()
    );
    assert!(
        !agent2_heard.has(&forged_out),
        "agent 2 heard {:?}",
        agent2_heard.all()
    );
    assert!(
        !world_heard.has(&forged_setpoint),
        "the world heard {:?}",
        world_heard.all()
    );

    // Liveliness: agent 3's own token arrives, the one it forged for agent 2 does not.
    let mut tokens = Vec::new();
    let until = Instant::now() + Duration::from_secs(2);
    while let Ok(Ok(s)) =
        tokio::time::timeout(until - Instant::now().min(until), alive.recv_async()).await
    {
        tokens.push(s.key_expr().to_string());
    }
    assert!(tokens.contains(&key("alive/3")), "tokens {tokens:?}");
    assert!(!tokens.contains(&key("alive/2")), "tokens {tokens:?}");

    // The denial is Zenoh's access control, and it says so in its log.
    let text = acl_log_text();
    for denied in [
        format!("is unauthorized to Put (ingress) on {forged_setpoint}"),
        format!("is unauthorized to Put (ingress) on {forged_out}"),
    ] {
        assert!(
            text.contains(&denied),
            "no `{denied}` in the ACL log:\n{}",
            tail(&text)
        );
    }
    assert!(text.contains(&format!("is authorized to Put (ingress) on {own_out}")));
    agent3.close().await.unwrap();
    agent2.close().await.unwrap();
    world.close().await.unwrap();
}

fn tail(text: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(40)..].join("\n")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_operator_sets_references() {
    let creds = credentials();
    let port = free_port();
    let agent2 = open_as(creds.path(), Identity::Agent(2), port, &[]).await;
    let (heard, _sub) = listen(&agent2, &key("ref/*")).await;
    let agent1 = open_as(creds.path(), Identity::Agent(1), 0, &[port]).await;
    let operator = open_as(creds.path(), Identity::Operator, 0, &[port]).await;
    assert!(
        wait_peers(&agent2, 2, Duration::from_secs(5)).await,
        "no links"
    );

    let (all, team, forged) = (key("ref/all"), key("ref/17"), key("ref/5"));
    let arrived = put_until(
        &operator,
        &[all.clone(), team.clone()],
        Duration::from_secs(5),
        || heard.has(&all) && heard.has(&team),
    )
    .await;
    assert!(arrived, "heard {:?}", heard.all());
    // The same link, the same subscriber, agent 1's certificate: refused.
    let set = put_until(
        &agent1,
        std::slice::from_ref(&forged),
        Duration::from_secs(1),
        || heard.has(&forged),
    )
    .await;
    assert!(!set, "agent 1 set a reference: {:?}", heard.all());
    agent1.close().await.unwrap();
    operator.close().await.unwrap();
    agent2.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_operator_may_query_the_emulator() {
    let creds = credentials();
    let port = free_port();
    let emulator = open_as(creds.path(), Identity::Emulator, port, &[]).await;
    let asked: Arc<Mutex<Vec<String>>> = Arc::default();
    let a = asked.clone();
    let fault = key("emulator/fault");
    let _queryable = emulator
        .declare_queryable(fault.clone())
        .callback(move |q| {
            a.lock().unwrap().push(q.key_expr().to_string());
            let k = q.key_expr().clone();
            tokio::spawn(async move {
                let _ = q.reply(k, "ok").await;
            });
        })
        .await
        .unwrap();
    let agent1 = open_as(creds.path(), Identity::Agent(1), 0, &[port]).await;
    let operator = open_as(creds.path(), Identity::Operator, 0, &[port]).await;
    assert!(
        wait_peers(&emulator, 2, Duration::from_secs(5)).await,
        "no links"
    );

    /// The first reply's payload within a few tries, if any.
    async fn ask(session: &Session, fault: &str, tries: usize) -> Option<String> {
        for _ in 0..tries {
            let replies = session
                .get(fault)
                .timeout(Duration::from_millis(500))
                .await
                .unwrap();
            if let Ok(reply) = replies.recv_async().await
                && let Ok(sample) = reply.into_result()
            {
                return Some(String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned());
            }
        }
        None
    }
    assert_eq!(ask(&operator, &fault, 10).await.as_deref(), Some("ok"));
    assert_eq!(asked.lock().unwrap().len(), 1);
    assert_eq!(ask(&agent1, &fault, 3).await, None, "agent 1 was answered");
    assert_eq!(
        asked.lock().unwrap().len(),
        1,
        "agent 1's query reached the emulator"
    );
    agent1.close().await.unwrap();
    operator.close().await.unwrap();
    emulator.close().await.unwrap();
}
