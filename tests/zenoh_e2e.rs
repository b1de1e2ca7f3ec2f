//! `swarm run --zenoh` end to end: real processes (world, radio emulator, one agent per
//! drone, the orchestrating `swarm`), real Zenoh sessions on loopback (free ports, no
//! multicast), faults injected live. The peer binaries must be built next to `swarm`
//! (`cargo build --release --workspace`). The runs share the machine: one at a time.

mod common;

use common::{Children, peer_binary, repo};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::Value;
use transport::keys::Keys;
use transport::messages::{self, Telemetry};
use transport::session::{self, SessionOverrides};
use zenoh::Session;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

/// One swarm at a time: the runs are real time and the CI machine has two cores.
static SERIAL: Mutex<()> = Mutex::new(());

const SCENARIO: &str = "configs/scenarios/thesis-static-hard.toml";

fn swarm() -> &'static str {
    env!("CARGO_BIN_EXE_swarm")
}

fn tempdir(name: &str) -> PathBuf {
    common::tempdir("zenoh-e2e", name)
}

fn zenoh_cmd(variant: usize, time_scale: f64, report: &Path) -> Command {
    zenoh_cmd_of(SCENARIO, variant, time_scale, report)
}

fn zenoh_cmd_of(scenario: &str, variant: usize, time_scale: f64, report: &Path) -> Command {
    let mut c = zenoh_base_cmd(scenario, variant, report);
    c.args(["--time-scale", &time_scale.to_string()]);
    c
}

/// `swarm run --zenoh` of one variant, its peers built, without a time scale.
fn zenoh_base_cmd(scenario: &str, variant: usize, report: &Path) -> Command {
    peer_binary("swarm-sim");
    peer_binary("net-emulator");
    peer_binary("swarm-agent");
    let mut c = Command::new(swarm());
    c.current_dir(repo())
        .args(["run", "--zenoh", scenario, "--only", &variant.to_string()])
        .arg("--report")
        .arg(report)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    c
}

fn metrics(report: &Path) -> Value {
    let text = std::fs::read_to_string(report.join("metrics.json")).expect("metrics.json");
    serde_json::from_str(&text).expect("metrics.json parses")
}

fn embedded(variant: usize) -> Value {
    run_embedded(SCENARIO, variant, &tempdir(&format!("embedded-{variant}")))
}

/// The metrics of variant `variant` of `scenario` run embedded, reported in `dir`.
fn run_embedded(scenario: &str, variant: usize, dir: &Path) -> Value {
    let out: Output = Command::new(swarm())
        .current_dir(repo())
        .args([
            "run",
            scenario,
            "--only",
            &variant.to_string(),
            "--no-plots",
        ])
        .arg("--report")
        .arg(dir)
        .output()
        .expect("swarm run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    metrics(dir)["runs"][0].clone()
}

/// The processes file of a running `swarm run --zenoh`, once written.
fn processes(report: &Path, label: &str, limit: Duration) -> Value {
    let path = report.join(format!("processes-{label}.json"));
    let start = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(&path) {
            return serde_json::from_str(&text).expect("processes file parses");
        }
        assert!(start.elapsed() < limit, "{} not written", path.display());
        std::thread::sleep(Duration::from_millis(50));
    }
}

async fn observer(endpoint: &str) -> Session {
    let overrides = SessionOverrides {
        listen: vec![],
        connect: vec![endpoint.to_string()],
        credentials: None,
    };
    session::open(&repo().join("configs/zenoh/loopback.json5"), &overrides)
        .await
        .expect("observer session")
}

fn swarm_id() -> u32 {
    let text = std::fs::read_to_string(repo().join(SCENARIO)).expect("scenario");
    sim::Scenario::from_toml_str(&text)
        .expect("scenario parses")
        .swarm_id
}

fn keys() -> Keys {
    Keys::new(swarm_id())
}

/// The latest telemetry of every agent, as it arrives.
struct Watch {
    sub: Subscriber<FifoChannelHandler<Sample>>,
    latest: BTreeMap<u32, Telemetry>,
}

impl Watch {
    async fn new(s: &Session) -> Self {
        Self::new_on(s, &keys()).await
    }

    async fn new_on(s: &Session, keys: &Keys) -> Self {
        let sub = s
            .declare_subscriber(keys.telemetry_all())
            .await
            .expect("telemetry subscriber");
        Self {
            sub,
            latest: BTreeMap::new(),
        }
    }

    /// Receives telemetry until `done` holds of the latest per agent, within `limit` of
    /// wall time; the latest telemetry that made it hold.
    async fn until(
        &mut self,
        what: &str,
        limit: Duration,
        done: impl Fn(&BTreeMap<u32, Telemetry>) -> bool,
    ) -> Telemetry {
        let r = tokio::time::timeout(limit, async {
            loop {
                let s = self.sub.recv_async().await.expect("telemetry");
                let t: Telemetry =
                    messages::decode(&s.payload().to_bytes()).expect("telemetry decodes");
                self.latest.insert(t.agent, t.clone());
                if done(&self.latest) {
                    return t;
                }
            }
        })
        .await;
        match r {
            Ok(t) => t,
            Err(_) => panic!(
                "not within {limit:?}: {what}; latest teams: {:?}",
                self.latest
                    .values()
                    .map(|t| (t.agent, t.time, t.team, t.members.clone()))
                    .collect::<Vec<_>>()
            ),
        }
    }
}

fn assert_clean_finish(guard: &mut Children, report: &Path, limit: Duration) -> Value {
    let status = guard.wait_first(limit);
    assert!(status.success(), "swarm run --zenoh failed: {status}");
    let m = metrics(report);
    let run = &m["runs"][0];
    assert_eq!(run["collisions"]["robot_robot"], 0, "{run}");
    assert_eq!(run["collisions"]["robot_obstacle"], 0, "{run}");
    // The world measures the clearances as the embedded simulation does, and a run
    // without contact has none below zero.
    let clearance = &run["min_clearance_m"];
    let robots = clearance["robot_robot"].as_f64();
    assert!(robots.is_some_and(|c| c >= 0.0), "{clearance}");
    m
}

#[test]
fn frontal_case_over_zenoh_reaches_the_reference_without_collision() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let report = tempdir("frontal");
    let started = Instant::now();
    let mut guard = Children::default();
    // Real time: at a time scale of 2 a loaded machine has been seen to split twice.
    guard.spawn(&mut zenoh_cmd(6, 1.0, &report));
    let m = assert_clean_finish(&mut guard, &report, Duration::from_secs(90));
    let wall = started.elapsed();
    let z = &m["runs"][0];
    let e = embedded(6);
    assert_eq!(z["success"], true, "{z}");
    assert_eq!(z["success"], e["success"]);
    assert_eq!(z["collisions"], e["collisions"], "zenoh {z}\nembedded {e}");
    assert_eq!(z["collisions"]["robot_robot"], 0, "{z}");
    assert_eq!(z["collisions"]["robot_obstacle"], 0, "{z}");
    // The agents observe at the instants the embedded simulator uses (multiples of the
    // planner period, from the first), and the world flies each plan from the step it
    // was made for, so the same decisions are taken: the team splits and merges as
    // often as in the embedded run.
    assert_eq!(z["splits"], e["splits"], "zenoh {z}\nembedded {e}");
    assert_eq!(z["merges"], e["merges"], "zenoh {z}\nembedded {e}");
    assert!(
        e["splits"].as_u64().unwrap() >= 1,
        "the frontal team splits: {e}"
    );
    // The time to goal is not compared: it matched the embedded run to the trace
    // sample on an idle machine, and was 0.3 s later on a loaded one (a setpoint that
    // misses the world's wait is flown a planner period late).
    assert_eq!(z["final_teams"], 1, "{z}");
    assert_eq!(z["deadlock"], false);
    // Every RunMetrics field of the embedded run is there.
    for k in e.as_object().unwrap().keys() {
        assert!(z.get(k).is_some(), "metrics.json lacks {k}");
    }
    let extra = &m["zenoh"][0];
    assert!(extra["radio_hop_latency_ms"]["samples"].as_u64().unwrap() > 100);
    for a in 0..4 {
        let cost = &extra["agents"][a.to_string()];
        assert!(cost["iterations"].as_u64().unwrap() >= 15, "{cost}");
        assert!(
            cost["bytes_per_iteration"].as_f64().unwrap() > 0.0,
            "{cost}"
        );
    }
    // CPU time of every process, read from each (the world's from its own record).
    let cpu = &extra["cpu"];
    assert_eq!(cpu["unread"], serde_json::json!([]), "{cpu}");
    let mut names: Vec<String> = (0..4).map(|a| format!("agent-{a}")).collect();
    names.extend(["world", "emulator", "swarm"].map(String::from));
    for n in &names {
        let p = &cpu["processes"][n];
        assert!(p["cpu_s"].as_f64().is_some_and(|x| x >= 0.0), "{n}: {p}");
        assert!(p["clock_share"].as_f64().is_some(), "{n}: {p}");
    }
    assert_eq!(cpu["kinds"]["agents"]["processes"], 4, "{cpu}");
    let cores = cpu["clock_cores"].as_f64().unwrap();
    assert!(
        cores > 0.0 && cores <= cpu["cores"].as_f64().unwrap(),
        "{cpu}"
    );
    // Lateness of every step of the world (20 s of 10 ms steps).
    let late = &extra["world_lateness_ms"];
    assert!(late["steps"].as_u64().unwrap() >= 2000, "{late}");
    assert_eq!(late["motion_step"], 10.0, "{late}");
    assert!(late["p99"].as_f64().is_some(), "{late}");
    assert!(extra["real_time"].is_boolean());
    eprintln!(
        "frontal over zenoh: {:.1} s wall, radio hop latency {}, {cores:.2} cores, world lateness {late}",
        wall.as_secs_f64(),
        extra["radio_hop_latency_ms"]
    );
}

/// Every drone's true position at each trace sample of a run: the embedded run's trace
/// (`trace-<label>.csv`) or the world's record of a distributed one.
type Track = BTreeMap<(u64, u32), [f64; 3]>;

fn embedded_track(dir: &Path, label: &str) -> Track {
    let text = common::read(&dir.join(format!("trace-{label}.csv")));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (t, a, x, y, z) = (col("time"), col("agent"), col("x"), col("y"), col("z"));
    lines
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            let num = |i: usize| f[i].parse::<f64>().expect("number");
            let key = ((num(t) * 1e3).round() as u64, f[a].parse().expect("agent"));
            (key, [num(x), num(y), num(z)])
        })
        .collect()
}

fn record_track(dir: &Path, label: &str) -> Track {
    let record: Value =
        serde_json::from_str(&common::read(&dir.join(format!("record-{label}.json"))))
            .expect("record parses");
    record["samples"]
        .as_array()
        .expect("samples")
        .iter()
        .map(|s| {
            let key = (
                (s["time"].as_f64().unwrap() * 1e3).round() as u64,
                s["agent"].as_u64().unwrap() as u32,
            );
            let p = &s["position"];
            (key, [0, 1, 2].map(|i| p[i].as_f64().unwrap()))
        })
        .collect()
}

/// Runs variant `variant` of `scenario` embedded, then `runs` times in lockstep, and
/// checks that every lockstep run flies the embedded run: every drone's position at every
/// trace sample, and with them the splits, merges, teams and closest bodies.
fn assert_lockstep_flies_the_embedded_run(scenario: &str, variant: usize, runs: usize) {
    let name = Path::new(scenario)
        .file_stem()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    let dir = tempdir(&format!("lockstep-{name}-embedded"));
    let e = run_embedded(scenario, variant, &dir);
    let label = e["label"].as_str().expect("label").to_string();
    let track = embedded_track(&dir, &label);
    assert!(track.len() > 400, "{} trace samples", track.len());
    let mut tracks = Vec::new();
    for k in 0..runs {
        let report = tempdir(&format!("lockstep-{name}-{k}"));
        let mut c = zenoh_base_cmd(scenario, variant, &report);
        c.arg("--lockstep");
        let mut guard = Children::default();
        guard.spawn(&mut c);
        let m = assert_clean_finish(&mut guard, &report, Duration::from_secs(600));
        let z = &m["runs"][0];
        for key in [
            "success",
            "collisions",
            "splits",
            "merges",
            "final_teams",
            "deadlock",
        ] {
            assert_eq!(z[key], e[key], "{key}: lockstep {z}\nembedded {e}");
        }
        let (cz, ce) = (
            z["min_clearance_m"]["robot_robot"].as_f64().unwrap(),
            e["min_clearance_m"]["robot_robot"].as_f64().unwrap(),
        );
        assert!(
            (cz - ce).abs() < 1e-9,
            "closest bodies: lockstep {cz}, embedded {ce}"
        );
        // The time to goal is read off the agents' telemetry (their teams, at the
        // planner rate), so it may fall one telemetry period later than the embedded
        // run's own measure.
        let (tz, te) = (z["time_to_goal_s"].as_f64(), e["time_to_goal_s"].as_f64());
        assert!(
            match (tz, te) {
                (Some(a), Some(b)) => (a - b).abs() <= 0.2 + 1e-9,
                (a, b) => a.is_none() && b.is_none(),
            },
            "time to goal: lockstep {tz:?}, embedded {te:?}"
        );
        tracks.push(record_track(&report, &label));
    }
    for lockstep in &tracks {
        assert_eq!(lockstep.len(), track.len(), "samples");
        for (key, p) in &track {
            let q = lockstep
                .get(key)
                .unwrap_or_else(|| panic!("no sample {key:?}"));
            let d = (0..3).map(|i| (p[i] - q[i]).abs()).fold(0.0, f64::max);
            assert!(
                d < 1e-9,
                "drone {} at {} ms: embedded {p:?}, lockstep {q:?}",
                key.1,
                key.0
            );
        }
    }
    for other in tracks.iter().skip(1) {
        assert_eq!(*other, tracks[0], "two lockstep runs flew differently");
    }
}

/// In lockstep every instant waits until the world, the emulator and every agent have
/// finished it, so the processes take the embedded run's decisions at the embedded run's
/// instants, whatever the host's load: run twice, the frontal case flies the embedded
/// run's trajectories both times (it splits once and merges once).
#[test]
fn the_frontal_case_in_lockstep_flies_the_embedded_run_every_time() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    assert_lockstep_flies_the_embedded_run(SCENARIO, 6, 2);
}

/// Sixteen agents as processes on two cores: in real time their rounds end in wall
/// time and they decide differently from the embedded run; in lockstep they fly it
/// (four splits and four merges).
#[test]
fn sixteen_agents_in_lockstep_fly_the_embedded_run() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    assert_lockstep_flies_the_embedded_run("configs/scenarios/sixteen-static.toml", 0, 1);
}

#[test]
fn a_radio_latency_that_is_no_duration_is_refused_before_anything_starts() {
    for bad in ["-0.001", "NaN", "inf"] {
        let out = Command::new(swarm())
            .current_dir(repo())
            .args([
                "run",
                "--zenoh",
                SCENARIO,
                "--only",
                "6",
                "--radio-latency",
                bad,
            ])
            .stdin(Stdio::null())
            .output()
            .expect("swarm runs");
        assert!(!out.status.success(), "--radio-latency {bad} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--radio-latency"), "{bad}: {err}");
        assert!(err.contains("at least 0"), "{bad}: {err}");
    }
    // Only with --zenoh.
    let out = Command::new(swarm())
        .current_dir(repo())
        .args(["run", SCENARIO, "--radio-latency", "0"])
        .stdin(Stdio::null())
        .output()
        .expect("swarm runs");
    assert!(!out.status.success());
}

#[test]
fn malformed_and_oversized_radio_payloads_are_counted_and_dropped() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let report = tempdir("rogue");
    let mut guard = Children::default();
    guard.spawn(&mut zenoh_cmd(6, 2.0, &report));
    let procs = processes(&report, "06-gdofcr", Duration::from_secs(60));
    let endpoint = procs["endpoint"].as_str().unwrap().to_string();
    const EACH: u64 = 5;
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let rogue = observer(&endpoint).await;
        let keys = keys();
        let mut watch = Watch::new(&rogue).await;
        // Telemetry from every agent means the rogue is connected to each of them (peers
        // deliver only to peers they are directly connected to).
        watch
            .until("telemetry from every agent", Duration::from_secs(60), |m| {
                m.len() == 4
            })
            .await;
        // The emulator answers: connected to it too.
        let counters = rogue
            .get(keys.emulator_counters())
            .timeout(Duration::from_secs(5))
            .await
            .unwrap();
        counters.recv_async().await.expect("the emulator answers");
        let oversized = vec![0xAB_u8; protocol::wire::MAX_MESSAGE_BYTES + 1];
        // Blocking puts: the counts below are the receivers', so every rogue payload must
        // reach them; with Zenoh's default (drop under congestion) a loaded host once
        // lost two of the five 256 KiB payloads on the rogue's own queue.
        let put = |key: String, payload: Vec<u8>| {
            rogue
                .put(key, payload)
                .congestion_control(zenoh::qos::CongestionControl::Block)
        };
        for i in 0..EACH {
            let garbage = vec![0xFF, 0x00, i as u8, 0x13, 0x37];
            // To the emulator, as agent 0 and agent 1.
            put(keys.radio_out(0), garbage.clone()).await.unwrap();
            put(keys.radio_out(1), oversized.clone()).await.unwrap();
            // Straight to agent 2, bypassing the emulator.
            put(keys.radio_in(2), garbage).await.unwrap();
            put(keys.radio_in(3), oversized.clone()).await.unwrap();
        }
        rogue.close().await.unwrap();
    });
    let m = assert_clean_finish(&mut guard, &report, Duration::from_secs(90));
    let run = &m["runs"][0];
    let e = embedded(6);
    // The rogue changes nothing the agents can see: the team still reaches the
    // reference without collision (split and merge counts vary run to run in real
    // time, see the frontal test, so they are not compared).
    assert_eq!(run["success"], true, "{run}");
    assert_eq!(run["success"], e["success"], "{run}");
    assert_eq!(run["collisions"]["robot_robot"], 0, "{run}");
    assert_eq!(run["collisions"]["robot_obstacle"], 0, "{run}");
    let z = &m["zenoh"][0];
    let relay = &z["emulator"]["relay"];
    assert_eq!(relay["malformed"], EACH, "{relay}");
    assert_eq!(relay["oversized"], EACH, "{relay}");
    let dropped = |a: u32| z["agents"][a.to_string()]["dropped"].clone();
    // Drops of payloads that are no valid envelope (a stale or own message is valid).
    let invalid = |a: u32| -> u64 {
        dropped(a)
            .as_object()
            .unwrap()
            .iter()
            .filter(|(k, _)| k.starts_with("radio/") && !k.ends_with("Stale"))
            .filter(|(k, _)| !k.ends_with("FromSelf"))
            .map(|(_, n)| n.as_u64().unwrap())
            .sum()
    };
    assert_eq!(invalid(2), EACH, "{}", dropped(2));
    assert_eq!(dropped(3)["radio/Oversized"], EACH, "{}", dropped(3));
    assert_eq!(invalid(3), EACH, "{}", dropped(3));
    for a in [0, 1] {
        assert_eq!(
            invalid(a),
            0,
            "nothing invalid reached agent {a}: {}",
            dropped(a)
        );
    }
}

/// A session of the closed swarm at `endpoint` as `who`, with the credentials in `dir`.
async fn member(endpoint: &str, dir: &Path, who: access::Identity) -> Session {
    let overrides = SessionOverrides {
        listen: vec![],
        connect: vec![endpoint.to_string()],
        credentials: Some((dir.to_path_buf(), who)),
    };
    session::open(&repo().join("configs/zenoh/secure.json5"), &overrides)
        .await
        .expect("member session")
}

/// A closed swarm under attack flies the frontal start as it flies in peace. The
/// attackers are real peers holding real certificates of the swarm: one with agent 0's
/// certificate (not its signing key) replays agent 0's recorded radio rounds and
/// setpoints 5 s after they were sent, one with agent 3's forges envelopes in agent 0's
/// name, and a spare member (agent 9, in the roster and the access list but flying no
/// drone) floods 10 000 sealed frames per second for 2.5 s and tries keys that are not
/// its own. No attack frame may be believed: the run reaches the reference without a
/// contact as the embedded one does, and every attack is counted where it was stopped.
#[test]
fn a_closed_swarm_under_replays_forgeries_and_a_flood_flies_as_in_peace() {
    // How long the spare floods, and how long the links drain before they close.
    const FLOOD: Duration = Duration::from_millis(2500);
    const DRAIN: Duration = Duration::from_millis(500);
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let report = tempdir("closed");
    let creds = tempdir("closed-credentials").join("swarm");
    let keys = keys();
    let swarm_id = swarm_id();
    let spare = 9;
    let members = access::Swarm::new(swarm_id, &[0, 1, 2, 3, spare], &[]).unwrap();
    access::write_credentials(&creds, &members, &access::CredentialsOptions::default())
        .expect("credentials");
    let mut guard = Children::default();
    let mut cmd = zenoh_cmd(6, 1.0, &report);
    cmd.arg("--secure").arg("--credentials").arg(&creds);
    guard.spawn(&mut cmd);
    let procs = processes(&report, "06-gdofcr", Duration::from_secs(60));
    let endpoint = procs["endpoint"].as_str().unwrap().to_string();
    assert!(endpoint.starts_with("tls/"), "{endpoint}");
    let (mut replayed, mut forged, mut flooded) = (0u64, 0u64, 0u64);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        use access::Identity::{Agent, Operator};
        let recorder = member(&endpoint, &creds, Operator).await;
        let as0 = member(&endpoint, &creds, Agent(0)).await;
        let as3 = member(&endpoint, &creds, Agent(3)).await;
        let spare_peer = member(&endpoint, &creds, Agent(spare)).await;
        let radio0 = recorder
            .declare_subscriber(keys.radio_out(0))
            .await
            .unwrap();
        let setpoint0 = recorder
            .declare_subscriber(keys.setpoint(0))
            .await
            .unwrap();
        let mut watch = Watch::new(&recorder).await;
        // The run is under way once agent 0, whose rounds are recorded, is heard. (The
        // recorder needs no link to the other agents; one to agent 3 has once failed to
        // form within 60 s on a loaded machine, and the run itself flew as in peace.)
        watch
            .until("telemetry from agent 0", Duration::from_secs(60), |m| {
                m.contains_key(&0)
            })
            .await;
        // Record 3 s of agent 0's radio and setpoints, with their arrival times.
        let mut recorded: Vec<(Instant, String, Vec<u8>)> = Vec::new();
        let until = Instant::now() + Duration::from_secs(3);
        while Instant::now() < until {
            tokio::select! {
                Ok(s) = radio0.recv_async() => recorded.push((Instant::now(), keys.radio_out(0), s.payload().to_bytes().to_vec())),
                Ok(s) = setpoint0.recv_async() => recorded.push((Instant::now(), keys.setpoint(0), s.payload().to_bytes().to_vec())),
                () = tokio::time::sleep(Duration::from_millis(20)) => {}
            }
        }
        assert!(recorded.len() > 20, "{} samples recorded", recorded.len());
        // The recorder reads nothing more: every TLS link of this process that reads
        // and writes at once is exposed to zenoh-link-tls's unsound sharing of one
        // rustls connection between its reader and writer tasks (eclipse-zenoh/zenoh
        // #2557), which once aborted this process with a torn error value.
        radio0.undeclare().await.unwrap();
        setpoint0.undeclare().await.unwrap();
        // Replayed on agent 0's own keys (its certificate lets it), 5 s after arrival.
        let forger_key = ed25519_dalek::SigningKey::from_bytes(&[7; 32]);
        let mut forger = seal::Sealer::new(swarm_id, 0, u64::MAX, forger_key);
        let mut flood = seal::Sealer::new(
            swarm_id,
            spare,
            seal::boot_from_system_clock(),
            access::load_signing_key(&creds, &Agent(spare)).unwrap(),
        );
        let flood_until = Instant::now() + FLOOD;
        let mut next = 0;
        let mut frame = Vec::new();
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        loop {
            tick.tick().await;
            let now = Instant::now();
            while next < recorded.len() && now >= recorded[next].0 + Duration::from_secs(5) {
                let (_, key, bytes) = &recorded[next];
                as0.put(key.as_str(), bytes.clone()).await.unwrap();
                replayed += 1;
                if key.ends_with("/out") {
                    // Agent 3 forges the round in agent 0's name: on its own key, and
                    // sealed with a key that is not agent 0's.
                    let envelope = seal::frame::parse(bytes).unwrap().payload;
                    forger
                        .seal_into(seal::Channel::Radio, 0.0, envelope, &mut frame)
                        .unwrap();
                    as3.put(keys.radio_out(3), frame.clone()).await.unwrap();
                    as3.put(keys.radio_out(3), envelope.to_vec()).await.unwrap();
                    forged += 2;
                }
                next += 1;
            }
            if now < flood_until {
                // 100 frames every 10 ms: 10 000 per second, sealed with the spare's
                // own key; and what its certificate does not allow.
                for _ in 0..100 {
                    flood
                        .seal_into(seal::Channel::Radio, 0.0, b"flood", &mut frame)
                        .unwrap();
                    spare_peer
                        .put(keys.radio_out(spare), frame.clone())
                        .await
                        .unwrap();
                    flooded += 1;
                }
                spare_peer.put(keys.radio_out(1), b"x".to_vec()).await.unwrap();
                spare_peer.put(keys.setpoint(1), b"x".to_vec()).await.unwrap();
            } else if next == recorded.len() {
                break;
            }
        }
        // Let the links drain before they close (see the recorder above).
        tokio::time::sleep(DRAIN).await;
        for s in [as0, as3, spare_peer, recorder] {
            s.close().await.unwrap();
        }
    });
    let m = assert_clean_finish(&mut guard, &report, Duration::from_secs(120));
    let run = &m["runs"][0];
    let e = embedded(6);
    assert_eq!(run["success"], true, "{run}");
    assert_eq!(run["success"], e["success"], "{run}");
    assert_eq!(run["collisions"], e["collisions"], "{run}");
    assert_eq!(run["deadlock"], false, "{run}");
    // The team ends as one unless a consensus round was lost to the machine itself:
    // six processes and a flood of 10 000 frames per second on two shared cores can
    // delay a round past its deadline, and the protocol then separates the silent
    // member (counted in `separations`), which no attack frame can cause, since none
    // is believed (the counters below). A separated member may not have merged back
    // by the end of the 20 s run; the team then ends in two.
    if run["separations"] == 0 {
        assert_eq!(run["final_teams"], 1, "{run}");
    } else {
        eprintln!("under attack: a round was lost to the load: {run}");
        assert!(run["final_teams"].as_u64().unwrap() <= 2, "{run}");
    }
    assert!(replayed > 20 && forged > 20 && flooded >= 20_000);
    let z = &m["zenoh"][0];
    let relay = &z["emulator"]["relay"];
    let n = |v: &Value| v.as_u64().unwrap_or(0);
    // The emulator stopped the replayed and forged rounds (stale, or not sealed by the
    // agent of their key) and the flood beyond the spare's rate before reading it.
    assert!(n(&relay["unsealed"]) >= forged, "{relay}");
    // How much of the flood reaches the emulator depends on the host's load (Zenoh drops
    // what its queues cannot take), so the limiter is judged on what arrived: every
    // flood frame it let through is read and refused as malformed (its payload is no
    // envelope), and those are at most the spare's burst and its rate over the flood
    // and the drain, with 2 s to spare for late deliveries; the rest was refused unread.
    let limit = seal::RateLimit::default();
    let late = Duration::from_secs(2);
    let allowance = limit.burst + limit.rate * (FLOOD + DRAIN + late).as_secs_f64();
    assert!(n(&relay["rate_limited"]) > 0, "{relay}");
    assert!(n(&relay["malformed"]) as f64 <= allowance, "{relay}");
    // The world flew no replayed setpoint.
    let record: Value = serde_json::from_str(
        &std::fs::read_to_string(report.join("record-06-gdofcr.json")).unwrap(),
    )
    .unwrap();
    let refused = &record["refused_setpoints"];
    eprintln!("under attack: relay {relay}; setpoints refused {refused}");
    // What the flood cost the honest processes: CPU while the clock ran and peak memory.
    let cpu = &z["cpu"]["processes"];
    let rss = &z["peak_rss_kib"];
    for name in [
        "agent-0", "agent-1", "agent-2", "agent-3", "emulator", "world",
    ] {
        let kib = rss[name]
            .as_u64()
            .unwrap_or_else(|| panic!("{name}: {rss}"));
        eprintln!(
            "under attack: {name} clock cpu {} s, peak rss {} MiB",
            cpu[name]["clock_cpu_s"],
            kib / 1024
        );
        assert!(kib < 512 * 1024, "{name} grew to {kib} KiB under the flood");
    }
    assert!(
        n(&refused["stale"]) + n(&refused["replayed"]) > 0,
        "{record}"
    );
}

/// The fault scenario: a short flight, then the team holds its reference.
const FAULTS: &str = "configs/scenarios/faults.toml";

/// Every agent of `n` reports the same team of `n`.
fn all_one_team(m: &BTreeMap<u32, Telemetry>, n: usize) -> bool {
    let Some(first) = m.values().next() else {
        return false;
    };
    m.len() == n
        && m.values()
            .all(|t| t.team == first.team && t.members.len() == n)
}

/// `swarm fault ARGS` against the emulator at `endpoint`; panics unless it is applied.
fn fault(endpoint: &str, args: &[&str]) {
    let out = Command::new(swarm())
        .current_dir(repo())
        .arg("fault")
        .args(args)
        .args([
            "--connect",
            endpoint,
            "--swarm-id",
            &keys_of(FAULTS).0.to_string(),
        ])
        .output()
        .expect("swarm fault");
    assert!(
        out.status.success(),
        "swarm fault {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn keys_of(scenario: &str) -> (u32, Keys) {
    let text = std::fs::read_to_string(repo().join(scenario)).expect("scenario");
    let id = sim::Scenario::from_toml_str(&text)
        .expect("scenario parses")
        .swarm_id;
    (id, Keys::new(id))
}

#[test]
fn a_live_partition_splits_by_connectivity_and_heal_merges() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let report = tempdir("partition");
    let mut guard = Children::default();
    guard.spawn(&mut zenoh_cmd_of(FAULTS, 0, 1.0, &report));
    let procs = processes(&report, "00-gdofcr", Duration::from_secs(60));
    let endpoint = procs["endpoint"].as_str().unwrap().to_string();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = observer(&endpoint).await;
        let mut watch = Watch::new_on(&s, &keys_of(FAULTS).1).await;
        watch
            .until("one team of four", Duration::from_secs(60), |m| {
                all_one_team(m, 4) && m.values().all(|t| t.time >= 2.0)
            })
            .await;
        fault(&endpoint, &["partition", "0,1", "2,3"]);
        let split = watch
            .until("split into {0,1} and {2,3}", Duration::from_secs(30), |m| {
                m.len() == 4
                    && [0, 1].iter().all(|a| m[a].members == vec![0, 1])
                    && [2, 3].iter().all(|a| m[a].members == vec![2, 3])
                    && m[&0].team == m[&1].team
                    && m[&2].team == m[&3].team
                    && m[&0].team != m[&2].team
            })
            .await;
        // The heal is in force once the command returns: measure from the latest clock
        // time seen then, not from the split.
        fault(&endpoint, &["heal"]);
        let healed_at = watch.latest.values().map(|t| t.time).fold(0.0, f64::max);
        let merged = watch
            .until("merged again after heal", Duration::from_secs(30), |m| {
                all_one_team(m, 4)
            })
            .await;
        let took = merged.time - healed_at;
        eprintln!(
            "split seen at t = {:.2} s, healed by {healed_at:.2} s, merged at {:.2} s",
            split.time, merged.time
        );
        // A few iterations (f_f = 1 Hz): a merge is proposed in one iteration and takes
        // effect two later; 3 to 4 s here, and 6 s once in four runs on a loaded
        // machine, where a first handshake did not complete. Beyond 8 s the teams
        // would not be merging by design.
        assert!(took <= 8.0, "merge took {took:.2} s of simulated time");
        s.close().await.unwrap();
    });
    let m = assert_clean_finish(&mut guard, &report, Duration::from_secs(120));
    let run = &m["runs"][0];
    // The split by connectivity is reported as a separation of the team of four, the
    // heal as a merge.
    assert!(run["separations"].as_u64().unwrap() >= 1, "{run}");
    assert!(run["max_teams"].as_u64().unwrap() >= 2, "{run}");
    assert!(run["merges"].as_u64().unwrap() >= 1, "{run}");
    assert_eq!(run["final_teams"], 1, "{run}");
    assert_eq!(run["success"], true, "{run}");
    let relay = &m["zenoh"][0]["emulator"]["relay"];
    assert_eq!(relay["faults_applied"], 2, "{relay}");
    assert!(
        m["zenoh"][0]["emulator"]["radio"]["lost_partition"]
            .as_u64()
            .unwrap()
            > 0
    );
}

#[test]
fn a_killed_agent_is_dropped_and_rejoins_by_merging_when_restarted() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let report = tempdir("kill");
    let mut guard = Children::default();
    guard.spawn(&mut zenoh_cmd_of(FAULTS, 0, 1.0, &report));
    let procs = processes(&report, "00-gdofcr", Duration::from_secs(60));
    let endpoint = procs["endpoint"].as_str().unwrap().to_string();
    let victim = procs["pids"]["agent-3"].as_u64().unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = observer(&endpoint).await;
        let keys = keys_of(FAULTS).1;
        let alive = s
            .liveliness()
            .declare_subscriber(keys.alive(3))
            .await
            .expect("liveliness subscriber");
        let mut watch = Watch::new_on(&s, &keys).await;
        watch
            .until("one team of four in flight", Duration::from_secs(60), |m| {
                all_one_team(m, 4) && m.values().all(|t| t.time >= 1.0)
            })
            .await;
        let status = Command::new("kill")
            .args(["-KILL", &victim.to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let killed = Instant::now();
        let t_kill = watch.latest.values().map(|t| t.time).fold(0.0, f64::max);
        // The lease (1 s in loopback.json5) ends the token.
        tokio::time::timeout(Duration::from_secs(10), async {
            while alive.recv_async().await.expect("liveliness").kind()
                != zenoh::sample::SampleKind::Delete
            {}
        })
        .await
        .expect("the token of agent 3 disappears");
        let lease = killed.elapsed();
        eprintln!("token of agent 3 gone after {lease:?}");
        assert!(lease <= Duration::from_secs(3), "{lease:?}");
        let smaller = watch
            .until(
                "a team of three without agent 3",
                Duration::from_secs(30),
                |m| {
                    [0, 1, 2].iter().all(|a| m[a].members == vec![0, 1, 2])
                        && m[&0].team == m[&1].team
                        && m[&1].team == m[&2].team
                },
            )
            .await;
        eprintln!(
            "team of three at t = {:.2} s, {:.2} s after the kill",
            smaller.time,
            smaller.time - t_kill
        );
        // Within two iterations: the views drop the silent member at once, the team is
        // renamed at the next epoch boundary.
        assert!(smaller.time - t_kill <= 3.0, "{}", smaller.time - t_kill);
        let restarted = Command::new(peer_binary("swarm-agent"))
            .current_dir(repo())
            .args(["--id", "3", "--variant", "0", "--scenario", FAULTS])
            .args(["--zenoh-config", "configs/zenoh/loopback.json5"])
            .args(["--emulated", "--rejoin", "--connect", &endpoint])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("restart agent 3");
        guard.0.push(restarted);
        let rejoined = watch
            .until("agent 3 merged back", Duration::from_secs(40), |m| {
                all_one_team(m, 4) && m[&3].time > smaller.time && m[&0].team != smaller.team
            })
            .await;
        eprintln!("one team of four again at t = {:.2} s", rejoined.time);
        s.close().await.unwrap();
    });
    let m = assert_clean_finish(&mut guard, &report, Duration::from_secs(120));
    let run = &m["runs"][0];
    assert!(run["separations"].as_u64().unwrap() >= 1, "{run}");
    assert!(run["merges"].as_u64().unwrap() >= 1, "{run}");
    assert_eq!(run["final_teams"], 1, "{run}");
    let z = &m["zenoh"][0];
    assert_eq!(z["agents"]["3"]["incarnations"], 2, "{}", z["agents"]["3"]);
    assert!(
        z["exited_early"].get("agent-3").is_some(),
        "{}",
        z["exited_early"]
    );
}
