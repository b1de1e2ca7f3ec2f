//! The distributed swarm across separate network stacks: a testbed of hosts in Linux
//! network namespaces on one bridge (`netns/testbed.rs`), the world and the radio
//! emulator on h0, the agents of `configs/scenarios/faults.toml` two on h1 and two on
//! h2, every one a Zenoh peer talking TCP over the veth links. Faults are made on the
//! links themselves: one host's link cut and restored, another's throttled by a token
//! bucket.
//!
//! The team is watched by observers that run inside the hosts, one per host: this very
//! test binary, started with `ip netns exec` on its test `observer_inside_a_testbed_host`
//! and told what to do by environment variables. Each is a Zenoh peer of the testbed that
//! prints every telemetry sample it receives as one line, read here. One per host, so
//! that the telemetry of agents cut off from h0 is still seen, from their own host.
//!
//! A link that goes silent (no FIN, no RST) costs more than the emulated partition of
//! tests/zenoh_e2e.rs: when the 1 s lease closes a dead TCP link, zenoh-link-tcp's
//! default `SO_LINGER` of 10 s makes the `close` block a thread of the peer's receiving
//! runtime (two threads by default) until unsent data times out, so a peer with dead
//! links to the cut-off host received nothing for about 10 s, on every host
//! (eclipse-zenoh/zenoh #1101, #2718). The workspace builds Zenoh with a linger of 0
//! (`.cargo/config.toml`); the run asserts that the agents not cut off keep being heard.
//!
//! Needs root (namespaces, veth, bridge, `tc`) and the peer binaries next to `swarm`
//! (`cargo build --release --workspace --bins`).
//! Where namespaces cannot be made the tests say why on stderr and pass, unless
//! `SWARM_REQUIRE_NETNS=1`.

#[path = "netns/testbed.rs"]
mod testbed;

mod common;

use common::{peer_binary, repo};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{ChildStdin, Stdio};
use std::sync::Mutex;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use testbed::Testbed;
use transport::keys::Keys;
use transport::messages::{self, Telemetry};
use transport::session::SessionOverrides;

/// One swarm at a time: the runs are real time and the CI machine has two cores.
static SERIAL: Mutex<()> = Mutex::new(());

const FAULTS: &str = "configs/scenarios/faults.toml";
const MULTI_HOST: &str = "configs/zenoh/multi-host.json5";
const LAN: &str = "configs/zenoh/lan.json5";

/// The world's port, the one endpoint the other hosts are told.
const WORLD_PORT: u16 = 7447;

/// Which host runs which agent: h0 has the world and the emulator.
const AGENT_HOSTS: [(u32, usize); 4] = [(0, 1), (1, 1), (2, 2), (3, 2)];

/// What an observer is told (environment variables of its process).
const OBSERVE_CONFIG: &str = "SWARM_NETNS_OBSERVE_CONFIG";
const OBSERVE_LISTEN: &str = "SWARM_NETNS_OBSERVE_LISTEN";
const OBSERVE_CONNECT: &str = "SWARM_NETNS_OBSERVE_CONNECT";
const OBSERVE_SWARM: &str = "SWARM_NETNS_OBSERVE_SWARM";

/// The prefix of an observer's telemetry lines.
const TELEMETRY_LINE: &str = "telemetry ";

fn swarm_id() -> u32 {
    let text = std::fs::read_to_string(repo().join(FAULTS)).expect("scenario");
    sim::Scenario::from_toml_str(&text)
        .expect("scenario parses")
        .swarm_id
}

fn tempdir(name: &str) -> PathBuf {
    common::tempdir("netns", name)
}

/// A testbed of three hosts, or `None` (after one line on stderr) where namespaces
/// cannot be made and `SWARM_REQUIRE_NETNS=1` is not set.
fn testbed_or_skip(test: &str) -> Option<Testbed> {
    match Testbed::build(3) {
        Ok(bed) => Some(bed),
        Err(testbed::Unavailable(why)) => {
            assert!(
                std::env::var("SWARM_REQUIRE_NETNS").as_deref() != Ok("1"),
                "SWARM_REQUIRE_NETNS=1 but no network namespaces: {why}"
            );
            eprintln!("{test}: skipped, network namespaces are not available here: {why}");
            None
        }
    }
}

/// Not a test of its own: the observer that the runs start inside a testbed host. Without
/// its environment variables it does nothing. It prints one line per telemetry sample
/// until its standard input closes, then closes its session.
#[test]
fn observer_inside_a_testbed_host() {
    let Ok(config) = std::env::var(OBSERVE_CONFIG) else {
        return;
    };
    let list = |var: &str| -> Vec<String> {
        std::env::var(var)
            .unwrap_or_default()
            .split(',')
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect()
    };
    let overrides = SessionOverrides {
        listen: list(OBSERVE_LISTEN),
        connect: list(OBSERVE_CONNECT),
        credentials: None,
    };
    let swarm: u32 = std::env::var(OBSERVE_SWARM)
        .expect("swarm id")
        .parse()
        .expect("swarm id is a number");
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async {
        let session = transport::session::open(Path::new(&config), &overrides)
            .await
            .expect("observer session");
        let sub = session
            .declare_subscriber(Keys::new(swarm).telemetry_all())
            .await
            .expect("telemetry subscriber");
        let (closed_tx, mut closed) = tokio::sync::oneshot::channel::<()>();
        std::thread::spawn(move || {
            let mut sink = Vec::new();
            let _ = std::io::stdin().read_to_end(&mut sink);
            let _ = closed_tx.send(());
        });
        loop {
            tokio::select! {
                s = sub.recv_async() => {
                    let Ok(s) = s else { break };
                    match messages::decode::<Telemetry>(&s.payload().to_bytes()) {
                        Ok(t) => println!(
                            "{TELEMETRY_LINE}{}",
                            json!({"agent": t.agent, "time": t.time, "team": t.team, "members": t.members})
                        ),
                        Err(e) => println!("malformed telemetry: {e}"),
                    }
                }
                _ = &mut closed => break,
            }
        }
        session.close().await.expect("observer closes");
    });
}

/// One telemetry sample as an observer saw it.
#[derive(Debug, Clone)]
struct Seen {
    /// When it arrived here.
    arrived: Instant,
    host: usize,
    agent: u32,
    time: f64,
    team: u64,
    members: Vec<u32>,
}

/// The telemetry of every observer, merged: the latest of each agent, and all of it.
struct Feed {
    rx: Receiver<Seen>,
    tx: Sender<Seen>,
    latest: BTreeMap<u32, Seen>,
    history: Vec<Seen>,
    /// The standard input of each observer: closing it ends the observer.
    stdins: Vec<(String, ChildStdin)>,
}

impl Feed {
    fn new() -> Self {
        let (tx, rx) = channel();
        Self {
            rx,
            tx,
            latest: BTreeMap::new(),
            history: Vec::new(),
            stdins: Vec::new(),
        }
    }

    /// Starts an observer on every host of `bed`, with `config`; `connect` to the world
    /// unless scouting is to find it.
    fn observe(&mut self, bed: &mut Testbed, dir: &Path, config: &str, connect: Option<&str>) {
        let exe = std::env::current_exe().expect("test binary");
        let args: Vec<String> = [
            "observer_inside_a_testbed_host",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ]
        .map(String::from)
        .to_vec();
        for host in 0..bed.hosts.len() {
            let name = format!("observer-h{host}");
            // Its own port: other peers reach it through gossip or scouting.
            let listen = match connect {
                Some(_) => format!("tcp/{}:0", bed.hosts[host].ip),
                None => String::new(),
            };
            bed.spawn(
                host,
                &name,
                &exe,
                &args,
                &dir.join(format!("{name}.log")),
                |c| {
                    c.current_dir(repo())
                        .env(OBSERVE_CONFIG, repo().join(config))
                        .env(OBSERVE_LISTEN, &listen)
                        .env(OBSERVE_CONNECT, connect.unwrap_or(""))
                        .env(OBSERVE_SWARM, swarm_id().to_string())
                        .env("RUST_LOG", "warn")
                        .stdin(Stdio::piped())
                        .stdout(Stdio::piped());
                },
            );
            let child = &mut bed.process(&name).child;
            self.stdins
                .push((name, child.stdin.take().expect("observer stdin")));
            let stdout = child.stdout.take().expect("observer stdout");
            let tx = self.tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stdout).lines() {
                    let Ok(line) = line else { break };
                    let Some(json) = line.strip_prefix(TELEMETRY_LINE) else {
                        continue;
                    };
                    let v: Value = serde_json::from_str(json).expect("observer line parses");
                    let seen = Seen {
                        arrived: Instant::now(),
                        host,
                        agent: v["agent"].as_u64().expect("agent") as u32,
                        time: v["time"].as_f64().expect("time"),
                        team: v["team"].as_u64().expect("team"),
                        members: serde_json::from_value(v["members"].clone()).expect("members"),
                    };
                    if tx.send(seen).is_err() {
                        break;
                    }
                }
            });
        }
    }

    /// Takes telemetry until `done` holds of the latest of every agent, within `limit`;
    /// panics with the latest teams otherwise.
    fn until(
        &mut self,
        what: &str,
        limit: Duration,
        done: impl Fn(&BTreeMap<u32, Seen>) -> bool,
    ) -> f64 {
        let until = Instant::now() + limit;
        loop {
            if done(&self.latest) {
                return self.now();
            }
            let left = until.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(s) => self.take(s),
                Err(RecvTimeoutError::Timeout) => panic!(
                    "not within {limit:?}: {what}; latest (agent, time, team, members, \
                     host): {:?}; last seen by each observer (host, agent, time): {:?}",
                    self.latest
                        .values()
                        .map(|t| (t.agent, t.time, t.team, t.members.clone(), t.host))
                        .collect::<Vec<_>>(),
                    self.last_by_observer()
                ),
                Err(RecvTimeoutError::Disconnected) => panic!("every observer has ended"),
            }
        }
    }

    /// The latest time each observer saw of each agent.
    fn last_by_observer(&self) -> BTreeMap<(usize, u32), f64> {
        let mut last = BTreeMap::new();
        for s in &self.history {
            let t = last.entry((s.host, s.agent)).or_insert(s.time);
            *t = f64::max(*t, s.time);
        }
        last
    }

    /// The longest wall time without telemetry from any of `agents`, among the samples
    /// from `from` on.
    fn longest_silence(&self, from: usize, agents: &[u32]) -> Duration {
        let mut last: Option<Instant> = None;
        let mut longest = Duration::ZERO;
        for s in self.history[from..]
            .iter()
            .filter(|s| agents.contains(&s.agent))
        {
            if let Some(l) = last {
                longest = longest.max(s.arrived.saturating_duration_since(l));
            }
            last = Some(last.map_or(s.arrived, |l| l.max(s.arrived)));
        }
        longest
    }

    /// Takes telemetry for `wall` time.
    fn pass(&mut self, wall: Duration) {
        let until = Instant::now() + wall;
        while let Some(left) = until.checked_duration_since(Instant::now()) {
            match self.rx.recv_timeout(left) {
                Ok(s) => self.take(s),
                Err(_) => break,
            }
        }
    }

    fn take(&mut self, s: Seen) {
        // Two observers may deliver the same sample: the newest of an agent wins.
        if self.latest.get(&s.agent).is_none_or(|l| l.time < s.time) {
            self.latest.insert(s.agent, s.clone());
        }
        self.history.push(s);
    }

    /// The latest shared-clock time any agent reported.
    fn now(&self) -> f64 {
        self.latest.values().map(|t| t.time).fold(0.0, f64::max)
    }

    /// Ends the observers (their standard input closes); they exit by themselves.
    fn close(&mut self) {
        self.stdins.clear();
    }
}

/// Every agent of `n` reports the same team of `n`, at or after `since`.
fn one_team(m: &BTreeMap<u32, Seen>, n: usize, since: f64) -> bool {
    let Some(first) = m.values().next() else {
        return false;
    };
    m.len() == n
        && m.values()
            .all(|t| t.team == first.team && t.members.len() == n && t.time >= since)
}

/// Starts the world and the emulator on h0 and the agents on h1 and h2 with `config`;
/// with `endpoints`, the world listens on its fixed port, every other peer on its host's
/// address and connects to the world; without, nobody is told any endpoint.
fn start_swarm(bed: &mut Testbed, dir: &Path, config: &str, duration: f64, endpoints: bool) {
    let world_ep = format!("tcp/{}:{WORLD_PORT}", bed.hosts[0].ip);
    let common: Vec<String> = [
        "--scenario",
        FAULTS,
        "--zenoh-config",
        config,
        "--variant",
        "0",
    ]
    .map(String::from)
    .to_vec();
    let own = |bed: &Testbed, host: usize| -> Vec<String> {
        if endpoints {
            vec![
                "--listen".into(),
                format!("tcp/{}:0", bed.hosts[host].ip),
                "--connect".into(),
                world_ep.clone(),
            ]
        } else {
            Vec::new()
        }
    };
    let mut world = common.clone();
    world.extend(
        [
            "--duration",
            &duration.to_string(),
            "--record",
            &dir.join("record.json").display().to_string(),
            "--wait-agents",
            "4",
            "--wait-timeout",
            "30",
        ]
        .map(String::from),
    );
    if endpoints {
        world.extend(["--listen".to_string(), world_ep.clone()]);
    }
    let env = |c: &mut std::process::Command| {
        c.current_dir(repo()).env("RUST_LOG", "warn");
    };
    bed.spawn(
        0,
        "world",
        &peer_binary("swarm-sim"),
        &world,
        &dir.join("world.log"),
        env,
    );
    let mut emulator = common.clone();
    emulator.extend(own(bed, 0));
    bed.spawn(
        0,
        "emulator",
        &peer_binary("net-emulator"),
        &emulator,
        &dir.join("emulator.log"),
        env,
    );
    for (id, host) in AGENT_HOSTS {
        let mut agent = common.clone();
        agent.extend(["--id".to_string(), id.to_string(), "--emulated".into()]);
        agent.extend(own(bed, host));
        let name = format!("agent-{id}");
        bed.spawn(
            host,
            &name,
            &peer_binary("swarm-agent"),
            &agent,
            &dir.join(format!("{name}.log")),
            env,
        );
    }
}

/// Waits for the world to finish, ends the observers, SIGTERMs the rest; asserts that
/// every process exited cleanly and that the world's record has no collision and
/// reached `duration`.
fn finish(bed: &mut Testbed, feed: &mut Feed, dir: &Path, duration: f64, limit: Duration) {
    let status = bed.wait("world", limit);
    assert!(
        status.success(),
        "the world failed ({status}): {}",
        bed.log_tail("world")
    );
    feed.close();
    for host in 0..bed.hosts.len() {
        let name = format!("observer-h{host}");
        let status = bed.wait(&name, Duration::from_secs(10));
        assert!(
            status.success(),
            "{name} failed ({status}): {}",
            bed.log_tail(&name)
        );
    }
    let ended = bed.terminate_all();
    for (name, status) in &ended {
        assert!(
            status.is_some_and(|s| s.success()),
            "{name} did not exit cleanly after SIGTERM ({status:?}): {}",
            bed.log_tail(name)
        );
    }
    let record: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("record.json")).expect("the world's record"),
    )
    .expect("the record parses");
    assert_eq!(
        record["collisions"]["robot_robot"], 0,
        "{}",
        record["collisions"]
    );
    assert_eq!(
        record["collisions"]["robot_obstacle"], 0,
        "{}",
        record["collisions"]
    );
    let end = record["end_time"].as_f64().expect("end time");
    assert!(end >= duration - 0.02, "the world stopped at {end} s");
    eprintln!(
        "the world: lateness {}, setpoint waits expired {}",
        record["lateness"], record["setpoint_waits_expired"]
    );
}

#[test]
fn cut_and_throttled_links_split_the_team_and_it_merges_again() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mut bed) = testbed_or_skip("cut_and_throttled_links") else {
        return;
    };
    let dir = tempdir("links");
    let started = Instant::now();
    let duration = 40.0;
    start_swarm(&mut bed, &dir, MULTI_HOST, duration, true);
    let world_ep = format!("tcp/{}:{WORLD_PORT}", bed.hosts[0].ip);
    let mut feed = Feed::new();
    feed.observe(&mut bed, &dir, MULTI_HOST, Some(&world_ep));
    // The team holds its reference (it arrives at about 5 s): a drone whose agent is cut
    // off is flown by its last setpoint, which is then near zero.
    feed.until(
        "one team of four holding its reference",
        Duration::from_secs(40),
        |m| one_team(m, 4, 8.0),
    );

    // h1 (agents 0 and 1) loses its link: its agents hear nobody (the emulator is on
    // h0), agents 2 and 3 can hear only each other. Every peer that had a link to h1
    // stalls when the lease closes the dead link (see the module doc): the split and the
    // merge take longer than with the emulated partition of tests/zenoh_e2e.rs.
    bed.set_link(1, false);
    let cut = Instant::now();
    let cut_at = feed.now();
    let from_cut = feed.history.len();
    // Agents 2 and 3 leave the team of four. Whether they stay together depends on the
    // stall: their radio goes through the emulator, which stalls too.
    let split_at = feed.until(
        "agents 2 and 3 in teams without 0 and 1 after h1 is cut",
        Duration::from_secs(25),
        |m| {
            [2, 3].iter().all(|a| {
                m.get(a)
                    .is_some_and(|t| t.time > cut_at && t.members.iter().all(|x| *x >= 2))
            })
        },
    );
    let halves = [2, 3].map(|a| feed.latest[&a].members.clone());
    // Cut for at least 4 s of wall time.
    feed.pass(Duration::from_secs(4).saturating_sub(cut.elapsed()));
    bed.set_link(1, true);
    let restored = Instant::now();
    let restored_at = feed.now();
    let merged_at = feed.until(
        "one team of four after the link is back",
        Duration::from_secs(30),
        |m| one_team(m, 4, restored_at),
    );
    // The agents cut off left the team of four as well: each reported a team without
    // agents 2 and 3 (seen by the observer on their own host, h1).
    for a in [0, 1] {
        let apart = feed.history[from_cut..]
            .iter()
            .find(|s| s.agent == a && s.time > cut_at && s.members.iter().all(|x| *x < 2));
        assert!(
            apart.is_some(),
            "agent {a} never left the team of four after the cut: {:?}",
            feed.last_by_observer()
        );
    }
    eprintln!(
        "h1 cut at t = {cut_at:.2} s, 2 and 3 apart at {split_at:.2} s (teams \
         {halves:?}), link back at {restored_at:.2} s ({:.1} s of wall time cut), one team again at {merged_at:.2} s \
         ({:.1} s of wall time after); longest silence of agents 2 and 3 (not cut off): \
         {:.1} s",
        (restored - cut).as_secs_f64(),
        restored.elapsed().as_secs_f64(),
        feed.longest_silence(from_cut, &[2, 3]).as_secs_f64()
    );
    // The agents not cut off are heard throughout (with Zenoh's default linger they fell
    // silent for about 10 s): at most a few planner periods between samples.
    let silence = feed.longest_silence(from_cut, &[2, 3]);
    assert!(
        silence < Duration::from_secs(3),
        "agents 2 and 3 went silent for {:.1} s after h1 was cut (is Zenoh built with \
         TCP_LINGER_TIMEOUT=0, .cargo/config.toml?)",
        silence.as_secs_f64()
    );

    // h2 (agents 2 and 3) throttled both ways for 4 s of wall time, to 1 Mbit/s: about
    // what its peers need here (the world's poses of every drone at every 10 ms step to
    // three sessions, the radio and the telemetry). At 256 kbit/s the link saturates and
    // queues for its full 200 ms: the team splits, and the drones of h2, whose own poses
    // and setpoints cross that link in this test (on a drone they stay on board), came
    // within contact once in three runs (README, "Real links").
    let throttled_at = feed.now();
    // SWARM_NETNS_THROTTLE sets another rate for experiments (`256kbit`: saturated).
    let rate = std::env::var("SWARM_NETNS_THROTTLE").unwrap_or_else(|_| "1mbit".into());
    bed.throttle(2, &rate, "32kb", "100ms");
    let from = feed.history.len();
    feed.pass(Duration::from_secs(4));
    bed.unthrottle(2);
    let unthrottled_at = feed.now();
    let during = feed.history[from..].to_vec();
    for (a, _) in AGENT_HOSTS {
        assert!(
            during.iter().any(|s| s.agent == a && s.time > throttled_at),
            "agent {a} published nothing while h2 was throttled"
        );
    }
    let apart = during.iter().filter(|s| s.members.len() < 4).count();
    let back_at = feed.until(
        "one team of four after the throttle",
        Duration::from_secs(15),
        |m| one_team(m, 4, unthrottled_at),
    );
    eprintln!(
        "h2 throttled from t = {throttled_at:.2} s to {unthrottled_at:.2} s ({apart} of {} \
         samples in a smaller team), one team at {back_at:.2} s",
        during.len()
    );
    // Every agent still publishes at the end.
    feed.until(
        "telemetry of every agent near the end",
        Duration::from_secs(30),
        |m| m.len() == 4 && m.values().all(|t| t.time >= duration - 3.0),
    );
    finish(&mut bed, &mut feed, &dir, duration, Duration::from_secs(30));
    eprintln!(
        "cut and throttled links: {:.1} s of wall time",
        started.elapsed().as_secs_f64()
    );
}

#[test]
fn multicast_scouting_across_the_bridge_finds_every_peer() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mut bed) = testbed_or_skip("multicast_scouting") else {
        return;
    };
    let dir = tempdir("lan");
    let started = Instant::now();
    let duration = 12.0;
    // No endpoint anywhere: the peers on h1 and h2 can only learn of the world on h0
    // (and of each other) from multicast scouting across the bridge.
    start_swarm(&mut bed, &dir, LAN, duration, false);
    let mut feed = Feed::new();
    feed.observe(&mut bed, &dir, LAN, None);
    feed.until("one team of four", Duration::from_secs(30), |m| {
        one_team(m, 4, 2.0)
    });
    // The observer of h0 itself receives every agent: it found the agents' hosts.
    feed.until(
        "telemetry of every agent near the end",
        Duration::from_secs(20),
        |m| m.len() == 4 && m.values().all(|t| t.time >= duration - 3.0),
    );
    for (a, _) in AGENT_HOSTS {
        assert!(
            feed.history.iter().any(|s| s.agent == a && s.host == 0),
            "the observer on h0 never heard agent {a}"
        );
    }
    finish(&mut bed, &mut feed, &dir, duration, Duration::from_secs(20));
    eprintln!(
        "multicast scouting: {:.1} s of wall time",
        started.elapsed().as_secs_f64()
    );
}
