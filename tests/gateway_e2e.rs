//! The swarm flown through its hardware gateways, end to end: the world (`swarm-sim`)
//! plays one PX4 per drone over MAVLink 2 (`--mavlink-to`, its bodies the scenario's
//! motion model), one `swarm-gateway` per drone flies it from its agent's setpoints and
//! publishes its pose, and one `swarm-agent` per drone runs as on a companion computer
//! (`--direct`, `--clock system` on a shared epoch, configured from its own agent file).
//! Real processes, real Zenoh sessions and UDP on loopback. The team takes off,
//! crosses `thesis-static` from its frontal start (variant 6: it splits around the
//! central column and merges again) and must reach its reference with no contact.
//!
//! The peer binaries must be built next to `swarm` (`cargo build --release --workspace`).

mod common;

use common::{Children, peer_binary, repo};
use std::net::{TcpListener, UdpSocket};
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde_json::Value;

const SCENARIO: &str = "configs/scenarios/thesis-static.toml";
/// The frontal start (y = 8) with the splitting and merging method.
const VARIANT: usize = 6;
const AGENTS: u32 = 4;
/// Simulated (and wall) seconds: the embedded run arrives at about 20 s.
const DURATION_S: f64 = 34.0;
const REFERENCE: [f64; 3] = [14.0, 8.0, 6.0];

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free TCP port")
        .port()
}

/// The first of `n` consecutive free UDP ports (the gateways' `udpin:` ports).
fn free_udp_ports(n: u16) -> u16 {
    for _ in 0..50 {
        let base = UdpSocket::bind("127.0.0.1:0")
            .and_then(|s| s.local_addr())
            .expect("a free UDP port")
            .port();
        if base > u16::MAX - n {
            continue;
        }
        let held: Vec<_> = (0..n)
            .map_while(|i| UdpSocket::bind(("127.0.0.1", base + i)).ok())
            .collect();
        if held.len() == usize::from(n) {
            return base;
        }
    }
    panic!("no {n} consecutive free UDP ports");
}

/// Drone `id`'s agent file: `configs/agents/agent-0.toml` (the `thesis-static` team's
/// drone 0) with its id and the run's epoch.
fn agent_file(id: u32, epoch: u64) -> String {
    let text = std::fs::read_to_string(repo().join("configs/agents/agent-0.toml"))
        .expect("configs/agents/agent-0.toml");
    let mut doc: toml::Table = text.parse().expect("agent file parses");
    doc.insert("id".into(), toml::Value::Integer(i64::from(id)));
    doc.get_mut("clock")
        .and_then(|c| c.as_table_mut())
        .expect("[clock]")
        .insert("epoch".into(), toml::Value::Integer(epoch as i64));
    toml::to_string(&doc).expect("agent file serialises")
}

fn gateway_file(id: u32, port: u16) -> String {
    format!(
        r#"agent_file = "agent-{id}.toml"

[vehicle]
kind = "mavlink"
url = "udpin:127.0.0.1:{port}"
stack = "auto"
system_id = {system}
takeoff_height = 0.5
setpoint_rate = 20.0

[safety]
max_speed = 2.0
max_acceleration = 4.0

[geofence]
margin = 0.3
"#,
        system = id + 1,
    )
}

/// The smallest clearance between two drones' cylinders over the recorded samples (m),
/// computed here from the positions: the larger of the horizontal gap between the
/// circles and the vertical gap between the discs.
fn min_clearance(samples: &[Value], radius: f64, half_height: f64) -> f64 {
    let mut by_time: std::collections::BTreeMap<u64, Vec<[f64; 3]>> = Default::default();
    for s in samples {
        let p = &s["position"];
        let p = [0, 1, 2].map(|k| p[k].as_f64().expect("position"));
        let t = (s["time"].as_f64().expect("time") * 1e3).round() as u64;
        by_time.entry(t).or_default().push(p);
    }
    let mut min = f64::INFINITY;
    for ps in by_time.values() {
        for (i, a) in ps.iter().enumerate() {
            for b in &ps[i + 1..] {
                let horizontal = (a[0] - b[0]).hypot(a[1] - b[1]) - 2.0 * radius;
                let vertical = (a[2] - b[2]).abs() - 2.0 * half_height;
                min = min.min(horizontal.max(vertical));
            }
        }
    }
    min
}

#[test]
fn a_team_flies_thesis_static_through_gateways_and_simulated_px4s_without_contact() {
    let dir = std::env::temp_dir().join(format!("swarm-gateway-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let zenoh = repo().join("configs/zenoh/loopback.json5");
    let world_port = free_tcp_port();
    let endpoint = format!("tcp/127.0.0.1:{world_port}");
    let udp_base = free_udp_ports(AGENTS as u16);
    // A second ago: the agents refuse a clock before the epoch, and the world starts at
    // the swarm time of its start.
    let epoch = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .expect("clock after 1970")
        .as_secs()
        - 1;
    for id in 0..AGENTS {
        std::fs::write(dir.join(format!("agent-{id}.toml")), agent_file(id, epoch)).unwrap();
        std::fs::write(
            dir.join(format!("gateway-{id}.toml")),
            gateway_file(id, udp_base + id as u16),
        )
        .unwrap();
    }
    let record = dir.join("record.json");
    let log = |name: &str| std::fs::File::create(dir.join(name)).expect("log file");

    let mut children = Children::default();
    children.spawn(
        Command::new(peer_binary("swarm-sim"))
            .current_dir(repo())
            .args(["--scenario", SCENARIO, "--variant", &VARIANT.to_string()])
            .arg("--zenoh-config")
            .arg(&zenoh)
            .args(["--listen", &endpoint])
            .args(["--epoch", &epoch.to_string()])
            .args(["--mavlink-to", &format!("127.0.0.1:{udp_base}")])
            .args(["--duration", &DURATION_S.to_string()])
            .arg("--record")
            .arg(&record)
            .stdin(Stdio::null())
            .stdout(log("world.log"))
            .stderr(log("world.err")),
    );
    for id in 0..AGENTS {
        children.spawn(
            Command::new(peer_binary("swarm-gateway"))
                .current_dir(&dir)
                .args(["run", "--config", &format!("gateway-{id}.toml")])
                .arg("--zenoh-config")
                .arg(&zenoh)
                .args(["--connect", &endpoint])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(log(&format!("gateway-{id}.err"))),
        );
        children.spawn(
            Command::new(peer_binary("swarm-agent"))
                .current_dir(&dir)
                .args(["--config", &format!("agent-{id}.toml")])
                .args(["--direct", "--clock", "system"])
                .arg("--zenoh-config")
                .arg(&zenoh)
                .args(["--connect", &endpoint])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(log(&format!("agent-{id}.err"))),
        );
    }
    // The world ends at its duration and writes its record.
    let status = children.wait_first(Duration::from_secs_f64(DURATION_S + 60.0));
    children.terminate();
    assert!(
        status.success(),
        "swarm-sim failed: {}",
        std::fs::read_to_string(dir.join("world.err")).unwrap_or_default()
    );
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(&record).expect("record")).unwrap();

    // Every drone flew through its gateway: armed in offboard and streamed to.
    let autopilots = record["autopilots"].as_object().expect("autopilots");
    assert_eq!(autopilots.len(), AGENTS as usize);
    for (id, counters) in autopilots {
        let setpoints = counters["setpoints"].as_u64().unwrap();
        assert!(
            setpoints as f64 > 10.0 * (DURATION_S - 5.0),
            "drone {id}: {setpoints} setpoints in {DURATION_S} s (20 Hz expected)"
        );
        assert_eq!(counters["setpoints_refused"], 0, "drone {id}");
        assert_eq!(counters["commands_refused"], 0, "drone {id}: {counters}");
    }
    // No contact, and the clearance computed here from the flown positions.
    assert_eq!(record["collisions"]["robot_robot"], 0);
    assert_eq!(record["collisions"]["robot_obstacle"], 0);
    let samples = record["samples"].as_array().expect("samples");
    let clearance = min_clearance(samples, 0.25, 0.1);
    eprintln!(
        "through gateways: min clearance between drones {clearance:.3} m, lateness {}",
        record["lateness"]
    );
    assert!(clearance > 0.0, "drones touched: clearance {clearance}");
    // The team arrived: the centroid of the last sample at the reference.
    let end = samples
        .iter()
        .map(|s| s["time"].as_f64().unwrap())
        .fold(f64::NEG_INFINITY, f64::max);
    let last: Vec<[f64; 3]> = samples
        .iter()
        .filter(|s| (s["time"].as_f64().unwrap() - end).abs() < 0.05)
        .map(|s| [0, 1, 2].map(|k| s["position"][k].as_f64().unwrap()))
        .collect();
    assert_eq!(last.len(), AGENTS as usize, "one last sample per drone");
    let centroid = [0, 1, 2].map(|k| last.iter().map(|p| p[k]).sum::<f64>() / last.len() as f64);
    let miss = (0..3)
        .map(|k| (centroid[k] - REFERENCE[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        miss < 0.5,
        "the team ended {miss:.2} m from its reference (centroid {centroid:?}; logs in {})",
        dir.display()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
