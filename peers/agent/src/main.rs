//! `swarm-agent`: one drone's agent as a Zenoh peer, the binary a companion computer runs.
//!
//! It configures itself from its own agent file (`--config`, see `configs/agents/`) or
//! from a scenario (the same TOML files the embedded simulator runs) for the agent's
//! configuration, its initial team and reference and the planner settings, opens a Zenoh
//! session from a JSON5 config, and runs the `transport` driver around the `onboard`
//! core until SIGTERM or SIGINT, then withdraws its liveliness token and closes the
//! session.
//!
//! ```text
//! swarm-agent --id 1 --scenario configs/scenarios/quick.toml \
//!     --zenoh-config configs/zenoh/loopback.json5 --connect tcp/127.0.0.1:7447
//! swarm-agent --config configs/agents/agent-0.toml --direct --clock system \
//!     --zenoh-config configs/zenoh/lan.json5
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use scenario::{AgentFile, Scenario};
use tracing::info;
use transport::{ClockSource, Driver, DriverConfig, RadioMode, SessionOverrides};

#[derive(Debug, Parser)]
#[command(
    name = "swarm-agent",
    version,
    about = "One drone's formation agent as a Zenoh peer"
)]
struct Args {
    /// The drone's own agent file (TOML): everything it needs, no scenario.
    #[arg(long, conflicts_with_all = ["scenario", "id", "variant"])]
    config: Option<PathBuf>,
    /// The agent's id (as in the scenario's `[[agents]]`).
    #[arg(long, required_unless_present = "config")]
    id: Option<u32>,
    /// The scenario file (TOML).
    #[arg(long, required_unless_present = "config")]
    scenario: Option<PathBuf>,
    /// The Zenoh configuration (JSON5), e.g. configs/zenoh/loopback.json5.
    #[arg(long)]
    zenoh_config: PathBuf,
    /// The scenario's variant (index into its sweep).
    #[arg(long)]
    variant: Option<usize>,
    /// Receive radio messages from the emulator on `radio/<id>/in` (the default).
    #[arg(long, conflicts_with = "direct")]
    emulated: bool,
    /// Receive every other agent's `radio/*/out` directly (hardware, no emulator).
    #[arg(long)]
    direct: bool,
    /// Where time comes from: the simulator's `world/clock`, system time (hardware), or
    /// the emulator's windows in lockstep with the world (`swarm run --zenoh --lockstep`).
    #[arg(long, value_enum, default_value_t = ClockArg::World)]
    clock: ClockArg,
    /// The swarm's epoch for `--clock system`: whole Unix seconds, the same on every drone
    /// and within about 24 days before the flight (default: the agent file's
    /// `[clock] epoch`).
    #[arg(long)]
    epoch: Option<u64>,
    /// In direct mode, take radio messages from any distance: no software filter at the
    /// method's `r_C` from the senders' last poses.
    #[arg(long)]
    no_range_filter: bool,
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
    /// The credentials directory made by `swarm keys` (mutual TLS and the swarm's
    /// access-control list; needs a tls/ Zenoh config such as configs/zenoh/secure.json5).
    /// The peer is `agent-<id>`.
    #[arg(long)]
    credentials: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ClockArg {
    World,
    System,
    Lockstep,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> Result<()> {
    transport::init_logging();
    let args = Args::parse();

    let (mut setup, name, file_epoch) = match (&args.config, &args.scenario, args.id) {
        (Some(path), _, _) => {
            let file = AgentFile::from_toml_str(&read(path)?)
                .with_context(|| format!("agent file {}", path.display()))?;
            let setup = file
                .setup()
                .with_context(|| format!("agent file {}", path.display()))?;
            (
                setup,
                path.display().to_string(),
                file.clock.map(|c| c.epoch),
            )
        }
        (None, Some(path), Some(id)) => {
            let scenario = Scenario::from_toml_str(&read(path)?)
                .with_context(|| format!("scenario {}", path.display()))?;
            let setup = scenario::agent_setup(&scenario, args.variant.unwrap_or(0), id)
                .with_context(|| format!("agent {id} of {}", path.display()))?;
            (setup, scenario.name.clone(), None)
        }
        // clap requires `--scenario` and `--id` without `--config`.
        _ => bail!("give --config FILE, or --scenario FILE and --id N"),
    };
    let id = setup.config.id;
    if args.rejoin {
        setup.config.initial_team = vec![id];
    }
    let radio = if args.direct {
        RadioMode::Direct
    } else {
        RadioMode::Emulated
    };
    let clock = match args.clock {
        ClockArg::World => ClockSource::World,
        ClockArg::Lockstep => ClockSource::Lockstep,
        ClockArg::System => ClockSource::System {
            epoch_unix_s: args.epoch.or(file_epoch).context(
                "--clock system needs the swarm's epoch: --epoch UNIX_SECONDS or the agent \
                 file's [clock] epoch (the same on every drone)",
            )?,
        },
    };
    let config = DriverConfig::from_setup(&setup, radio, clock, !args.no_range_filter);
    let swarm = setup.config.swarm_id;
    let agent = protocol::Agent::new(setup.config, setup.reference)
        .with_context(|| format!("agent {id}"))?;
    let mut driver = Driver::new(agent, config)?;
    if let Some(dir) = &args.credentials {
        // A closed swarm: every broadcast and setpoint sealed, only sealed radio believed.
        let seals = transport::seals::agent_seals(dir, swarm, id)
            .with_context(|| format!("the seals of agent {id} in {}", dir.display()))?;
        driver = driver.with_seals(seals);
    }

    let overrides = SessionOverrides {
        listen: args.listen,
        connect: args.connect,
        credentials: args
            .credentials
            .map(|dir| (dir, access::Identity::Agent(id))),
    };
    let session = transport::session::open(&args.zenoh_config, &overrides).await?;
    info!(agent = id, config = %name, zid = %session.zid(), "session open");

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

fn read(path: &std::path::Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}
