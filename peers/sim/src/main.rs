//! `swarm-sim`: the simulated world of a scenario as a Zenoh peer (see the library).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use swarm_sim::{WorldConfig, WorldPeer};
use transport::SessionOverrides;

#[derive(Parser)]
#[command(
    name = "swarm-sim",
    version,
    about = "The simulated world of a scenario as a Zenoh peer"
)]
struct Cli {
    /// The scenario (configs/scenarios/*.toml).
    #[arg(long)]
    scenario: PathBuf,
    /// Variant of the scenario's sweep (its start offset applies).
    #[arg(long, default_value_t = 0)]
    variant: usize,
    /// Seed instead of the scenario's (recorded; the world itself draws no random numbers).
    #[arg(long)]
    seed: Option<u64>,
    /// Zenoh configuration (configs/zenoh/*.json5).
    #[arg(long)]
    zenoh_config: PathBuf,
    /// Endpoints to listen on instead of the configuration's (the known endpoint, e.g.
    /// tcp/127.0.0.1:7447).
    #[arg(long)]
    listen: Vec<String>,
    /// Endpoints to connect to instead of the configuration's.
    #[arg(long)]
    connect: Vec<String>,
    /// The credentials directory made by `swarm keys` (mutual TLS and the swarm's
    /// access-control list; needs a tls/ Zenoh config such as configs/zenoh/secure.json5).
    /// The peer is `world`.
    #[arg(long)]
    credentials: Option<PathBuf>,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Poses per second (simulated time); every motion step by default. The planner
    /// rate suffices for the agents and saves most of a large swarm's traffic.
    #[arg(long)]
    pose_rate: Option<f64>,
    /// Simulated time to run (s) instead of the scenario's duration.
    #[arg(long)]
    duration: Option<f64>,
    /// Writes the samples of every drone and the collisions as JSON here at the end (also
    /// on SIGTERM or Ctrl-C).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Swarm id of the keys instead of the scenario's.
    #[arg(long)]
    swarm_id: Option<u32>,
    /// Flies the drones with this motion model instead of the scenario's
    /// `simulation.motion` (as `swarm run --motion` does).
    #[arg(long, value_parser = ["kinematic", "quadrotor"])]
    motion: Option<String>,
    /// The swarm's epoch (whole Unix seconds): the world's time 0 is that second, so its
    /// time is the swarm time of agents on `--clock system` and of gateways: it waits
    /// for an epoch to come, and after it starts at the swarm time of its start.
    #[arg(long)]
    epoch: Option<u64>,
    /// Flies every drone through a simulated PX4 talking MAVLink 2 over UDP to
    /// HOST:PORT+id, where the drone's `swarm-gateway` listens (`udpin:`), as PX4 SITL
    /// instances do: the gateways publish the poses and fly the setpoints.
    #[arg(long, value_name = "HOST:PORT")]
    mavlink_to: Option<std::net::SocketAddr>,
    /// Holds the clock at 0 until this many agents hold their liveliness token
    /// `alive/<id>`, so that a swarm started as separate processes starts together.
    #[arg(long)]
    wait_agents: Option<usize>,
    /// Wall seconds to wait for them (`--wait-agents`) before giving up.
    #[arg(long, default_value_t = 60.0)]
    wait_timeout: f64,
    /// Wall seconds to let the mesh settle once every agent is alive (gossip connects the
    /// agents to each other after they reach the world), before the clock starts.
    #[arg(long, default_value_t = 1.0)]
    settle: f64,
    /// Lockstep with the emulator (`swarm-emulator --lockstep`) and the agents
    /// (`--clock lockstep`): every step waits until they have run it, so that the run
    /// decides the same whatever the host's load; `--time-scale` is then not kept.
    #[arg(long, conflicts_with_all = ["mavlink_to", "epoch"])]
    lockstep: bool,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    transport::init_logging();
    let cli = Cli::parse();
    let text = std::fs::read_to_string(&cli.scenario)
        .with_context(|| format!("reading {}", cli.scenario.display()))?;
    let scenario = scenario::Scenario::from_toml_str(&text)
        .with_context(|| format!("scenario {}", cli.scenario.display()))?;
    let scenario = match cli.motion.as_deref() {
        Some("quadrotor") => scenario.with_motion(scenario::Motion::Quadrotor)?,
        Some(_) => scenario.with_motion(scenario::Motion::Kinematic)?,
        None => scenario,
    };
    let seed = cli.seed.unwrap_or(scenario.seed);
    let swarm = cli.swarm_id.unwrap_or(scenario.swarm_id);
    let mut world = WorldPeer::new(
        scenario,
        WorldConfig {
            variant: cli.variant,
            seed,
            time_scale: cli.time_scale,
            duration: cli.duration,
            pose_rate: cli.pose_rate,
            swarm_id: cli.swarm_id,
            epoch_unix_s: cli.epoch,
            mavlink_to: cli.mavlink_to,
            lockstep: cli.lockstep,
        },
    )?;
    if let Some(dir) = &cli.credentials {
        // A closed swarm: drones fly only by their own agents' sealed setpoints.
        let opener = transport::seals::opener(dir, swarm, seal::Channel::Setpoint)
            .with_context(|| format!("the setpoint opener from {}", dir.display()))?;
        world = world.with_setpoint_opener(opener);
    }
    let overrides = SessionOverrides {
        listen: cli.listen.clone(),
        connect: cli.connect.clone(),
        credentials: cli
            .credentials
            .clone()
            .map(|dir| (dir, access::Identity::World)),
    };
    let session = transport::session::open(&cli.zenoh_config, &overrides).await?;
    let shutdown = transport::shutdown_signal();
    tokio::pin!(shutdown);
    if let Some(n) = cli.wait_agents {
        let alive_all = world.keys().alive_all();
        tokio::select! {
            r = wait_for_agents(&session, &alive_all, n, cli.wait_timeout) => r?,
            () = &mut shutdown => {
                let _ = session.close().await;
                return Ok(());
            }
        }
        anyhow::ensure!(
            cli.settle.is_finite() && cli.settle >= 0.0,
            "--settle must be >= 0"
        );
        tokio::time::sleep(std::time::Duration::from_secs_f64(cli.settle)).await;
    }
    let record = world.run(&session, shutdown).await?;
    if let Some(path) = &cli.record {
        let json = serde_json::to_string(&record)?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
    }
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
    Ok(())
}

/// Waits until `n` distinct agents hold a liveliness token under `alive_all`.
async fn wait_for_agents(
    session: &zenoh::Session,
    alive_all: &str,
    n: usize,
    timeout: f64,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        timeout.is_finite() && timeout > 0.0,
        "--wait-timeout {timeout} must be a positive number of seconds"
    );
    let sub = session
        .liveliness()
        .declare_subscriber(alive_all)
        .history(true)
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {alive_all}: {e}"))?;
    let mut alive = std::collections::BTreeSet::new();
    let wait = async {
        while alive.len() < n {
            let sample = sub
                .recv_async()
                .await
                .map_err(|e| anyhow::anyhow!("liveliness subscription closed: {e}"))?;
            let key = sample.key_expr().as_str().to_string();
            match sample.kind() {
                zenoh::sample::SampleKind::Put => alive.insert(key),
                zenoh::sample::SampleKind::Delete => alive.remove(&key),
            };
        }
        anyhow::Ok(())
    };
    tokio::time::timeout(std::time::Duration::from_secs_f64(timeout), wait)
        .await
        .map_err(|_| anyhow::anyhow!("fewer than {n} agents alive after {timeout} s"))??;
    tracing::info!(agents = n, "every agent alive: starting the clock");
    Ok(())
}
