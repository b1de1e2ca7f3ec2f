//! `net-emulator`: the radio model of a scenario as a Zenoh peer that relays every agent's
//! `radio/<id>/out` to the `radio/<id>/in` of the drones it reaches (see the library).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use net_emulator::Latency;
use net_emulator_peer::{Relay, RelayConfig};
use transport::SessionOverrides;

#[derive(Parser)]
#[command(
    name = "net-emulator",
    version,
    about = "The radio emulator of a scenario as a Zenoh peer"
)]
struct Cli {
    /// The scenario; its `[radio]` and `[[faults]]` tables are the radio model.
    #[arg(long)]
    scenario: PathBuf,
    /// Variant of the scenario's sweep (checked; the radio is the same for all).
    #[arg(long, default_value_t = 0)]
    variant: usize,
    /// Seed of the radio's random choices instead of the scenario's.
    #[arg(long)]
    seed: Option<u64>,
    /// Zenoh configuration (configs/zenoh/*.json5).
    #[arg(long)]
    zenoh_config: PathBuf,
    /// Endpoints to listen on instead of the configuration's.
    #[arg(long)]
    listen: Vec<String>,
    /// Endpoints to connect to instead of the configuration's (e.g. the simulator's).
    #[arg(long)]
    connect: Vec<String>,
    /// The credentials directory made by `swarm keys` (mutual TLS and the swarm's
    /// access-control list; needs a tls/ Zenoh config such as configs/zenoh/secure.json5).
    /// The peer is `emulator`.
    #[arg(long)]
    credentials: Option<PathBuf>,
    /// Swarm id of the keys instead of the scenario's.
    #[arg(long)]
    swarm_id: Option<u32>,
    /// A fixed latency of every frame (s) instead of the scenario's `radio.latency`, e.g.
    /// 0 to measure the relay's own delay.
    #[arg(long, allow_negative_numbers = true)]
    radio_latency: Option<f64>,
    /// Be the agents' clock in lockstep with the world (`swarm-sim --lockstep`, agents on
    /// `--clock lockstep`): windows of shared time no longer than the radio's smallest
    /// latency, which must be positive.
    #[arg(long)]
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
    let variants = scenario.variants().len();
    anyhow::ensure!(
        cli.variant < variants,
        "variant {} does not exist: the scenario has {variants}",
        cli.variant
    );
    let mut radio = scenario.radio.clone();
    if let Some(s) = cli.radio_latency {
        anyhow::ensure!(
            s.is_finite() && s >= 0.0,
            "--radio-latency {s} must be a finite number of seconds, at least 0"
        );
        radio.latency = Latency::Fixed { s };
    }
    let swarm = cli.swarm_id.unwrap_or(scenario.swarm_id);
    let mut relay = Relay::new(RelayConfig {
        swarm_id: swarm,
        radio,
        faults: scenario.faults.clone(),
        seed: cli.seed.unwrap_or(scenario.seed),
    })?;
    if let Some(dir) = &cli.credentials {
        // A closed swarm: only frames sealed by the agent of their key go on the air.
        let opener = transport::seals::opener(dir, swarm, seal::Channel::Radio)
            .with_context(|| format!("the radio opener from {}", dir.display()))?;
        relay = relay.with_opener(opener);
    }
    let overrides = SessionOverrides {
        listen: cli.listen.clone(),
        connect: cli.connect.clone(),
        credentials: cli
            .credentials
            .clone()
            .map(|dir| (dir, access::Identity::Emulator)),
    };
    if cli.lockstep {
        anyhow::ensure!(
            relay.min_latency() > 0.0,
            "--lockstep needs a radio latency with a positive smallest value (radio.latency \
             fixed, or uniform with lo > 0): a frame must not arrive in the window it was \
             sent in"
        );
        anyhow::ensure!(
            cli.credentials.is_none(),
            "--lockstep is for open swarms: its sync/ keys are not in the access-control list"
        );
    }
    let session = transport::session::open(&cli.zenoh_config, &overrides).await?;
    let report = if cli.lockstep {
        let agents = scenario.agents.iter().map(|a| a.id).collect();
        let (report, lockstep) = relay
            .run_lockstep(&session, agents, transport::shutdown_signal())
            .await?;
        eprintln!("{}", serde_json::to_string_pretty(&lockstep)?);
        report
    } else {
        relay.run(&session, transport::shutdown_signal()).await?
    };
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
    let json = serde_json::to_string_pretty(&report)?;
    eprintln!("{json}");
    Ok(())
}
