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
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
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
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let text = std::fs::read_to_string(&cli.scenario)
        .with_context(|| format!("reading {}", cli.scenario.display()))?;
    let scenario = sim::Scenario::from_toml_str(&text)
        .with_context(|| format!("scenario {}", cli.scenario.display()))?;
    let seed = cli.seed.unwrap_or(scenario.seed);
    let world = WorldPeer::new(
        scenario,
        WorldConfig {
            variant: cli.variant,
            seed,
            time_scale: cli.time_scale,
            duration: cli.duration,
            swarm_id: cli.swarm_id,
        },
    )?;
    let overrides = SessionOverrides {
        listen: cli.listen.clone(),
        connect: cli.connect.clone(),
    };
    let session = transport::session::open(&cli.zenoh_config, &overrides).await?;
    let record = world.run(&session, shutdown_signal()).await?;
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

/// Resolves on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
