//! `swarm-agent`: one drone's agent as a Zenoh peer, the binary a companion computer runs.
//!
//! It reads the scenario (the same TOML files the embedded simulator runs) for the
//! agent's configuration, its initial team and reference and the planner settings, opens
//! a Zenoh session from a JSON5 config, and runs the `transport` driver until SIGTERM or
//! SIGINT, then withdraws its liveliness token and closes the session.
//!
//! ```text
//! swarm-agent --id 1 --scenario configs/scenarios/quick.toml \
//!     --zenoh-config configs/zenoh/loopback.json5 --connect tcp/127.0.0.1:7447
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use tracing::info;
use transport::{ClockSource, Driver, DriverConfig, RadioMode, SessionOverrides};

#[derive(Debug, Parser)]
#[command(
    name = "swarm-agent",
    version,
    about = "One drone's formation agent as a Zenoh peer"
)]
struct Args {
    /// The agent's id (as in the scenario's `[[agents]]`).
    #[arg(long)]
    id: u32,
    /// The scenario file (TOML).
    #[arg(long)]
    scenario: PathBuf,
    /// The Zenoh configuration (JSON5), e.g. configs/zenoh/loopback.json5.
    #[arg(long)]
    zenoh_config: PathBuf,
    /// The scenario's variant (index into its sweep).
    #[arg(long, default_value_t = 0)]
    variant: usize,
    /// Receive radio messages from the emulator on `radio/<id>/in` (the default).
    #[arg(long, conflicts_with = "direct")]
    emulated: bool,
    /// Receive every other agent's `radio/*/out` directly (hardware, no emulator).
    #[arg(long)]
    direct: bool,
    /// Where time comes from: the simulator's `world/clock`, or system time (hardware).
    #[arg(long, value_enum, default_value_t = ClockArg::World)]
    clock: ClockArg,
    /// A restart: the agent has lost its memory and starts alone in its own team, as the
    /// embedded simulation restarts a crashed agent; it rejoins by merging.
    #[arg(long)]
    rejoin: bool,
    /// Listen endpoint (repeatable), replacing the config's.
    #[arg(long)]
    listen: Vec<String>,
    /// Endpoint to connect to (repeatable), replacing the config's.
    #[arg(long)]
    connect: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ClockArg {
    World,
    System,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> Result<()> {
    transport::init_logging();
    let args = Args::parse();

    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("reading {}", args.scenario.display()))?;
    let scenario = sim::Scenario::from_toml_str(&text)
        .with_context(|| format!("scenario {}", args.scenario.display()))?;
    let mut setup = transport::agent_setup(&scenario, args.variant, args.id)
        .with_context(|| format!("agent {} of {}", args.id, args.scenario.display()))?;
    if args.rejoin {
        setup.config.initial_team = vec![args.id];
    }
    let radio = if args.direct {
        RadioMode::Direct
    } else {
        RadioMode::Emulated
    };
    let clock = match args.clock {
        ClockArg::World => ClockSource::World,
        ClockArg::System => ClockSource::System,
    };
    let config = DriverConfig::from_setup(&setup, radio, clock);
    let agent = protocol::Agent::new(setup.config, setup.reference)
        .with_context(|| format!("agent {}", args.id))?;
    let driver = Driver::new(agent, config)?;

    let overrides = SessionOverrides {
        listen: args.listen,
        connect: args.connect,
    };
    let session = transport::session::open(&args.zenoh_config, &overrides).await?;
    info!(agent = args.id, scenario = %scenario.name, zid = %session.zid(), "session open");

    let stats = driver.run(&session, transport::shutdown_signal()).await;
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
    let stats = stats?;
    info!(
        iterations = stats.iterations,
        setpoints = stats.setpoints,
        messages_out = stats.messages_out,
        messages_in = stats.messages_in,
        dropped = ?stats.dropped,
        "stopped"
    );
    Ok(())
}
