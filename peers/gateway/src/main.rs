//! `swarm-gateway`: one real vehicle behind one agent, as a Zenoh peer (see the library).
//!
//! ```text
//! swarm-gateway run --config configs/deploy/px4-sitl.toml --zenoh-config configs/zenoh/lan.json5
//! swarm-gateway run --config configs/deploy/bebop-mocap.toml --zenoh-config configs/zenoh/lan.json5
//! swarm-gateway emergency land-all --swarm-id 1 --zenoh-config configs/zenoh/lan.json5
//! swarm-gateway emergency cut --agent 2 --swarm-id 1 --zenoh-config configs/zenoh/lan.json5
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use swarm_gateway::config::VehicleSetup;
use swarm_gateway::safety::Emergency;
use transport::SessionOverrides;
use transport::keys::Keys;

#[derive(Debug, Parser)]
#[command(
    name = "swarm-gateway",
    version,
    about = "A real vehicle (PX4 or ArduPilot over MAVLink, a Parrot Bebop 2 over ARSDK3) behind one agent, as a Zenoh peer"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Fly the vehicle of a gateway file until SIGTERM or Ctrl-C (then land it).
    Run {
        /// The gateway file (configs/deploy/*.toml).
        #[arg(long)]
        config: PathBuf,
        /// Checks the gateway file, its agent file and its geofence, prints them, exits.
        #[arg(long)]
        check: bool,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// An operator's emergency command.
    Emergency {
        #[command(subcommand)]
        what: EmergencyCmd,
        /// The swarm's id (the agent files' `swarm_id`).
        #[arg(long, default_value_t = 1, global = true)]
        swarm_id: u32,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
}

#[derive(Debug, Subcommand)]
enum EmergencyCmd {
    /// Land one drone.
    Land {
        #[arg(long)]
        agent: u32,
    },
    /// Stop one drone's motors (it falls).
    Cut {
        #[arg(long)]
        agent: u32,
    },
    /// Land every drone of the swarm.
    LandAll,
}

#[derive(Debug, clap::Args)]
struct ZenohArgs {
    /// The Zenoh configuration (configs/zenoh/*.json5).
    #[arg(long, global = true)]
    zenoh_config: Option<PathBuf>,
    /// Listen endpoint (repeatable), replacing the config's.
    #[arg(long, global = true)]
    listen: Vec<String>,
    /// Endpoint to connect to (repeatable), replacing the config's.
    #[arg(long, global = true)]
    connect: Vec<String>,
    /// The credentials directory made by `swarm keys` (mutual TLS and the swarm's
    /// access-control list; needs a tls/ Zenoh config such as configs/zenoh/secure.json5).
    /// The peer is `gateway-<agent> for `run`, operator for `emergency``.
    #[arg(long, global = true)]
    credentials: Option<PathBuf>,
}

impl ZenohArgs {
    /// Opens the session as `who` (with `--credentials`).
    async fn open(self, who: access::Identity) -> Result<zenoh::Session> {
        let path = self.zenoh_config.context("--zenoh-config FILE is needed")?;
        let overrides = SessionOverrides {
            listen: self.listen,
            connect: self.connect,
            credentials: self.credentials.map(|dir| (dir, who)),
        };
        Ok(transport::session::open(&path, &overrides).await?)
    }
}

/// A Setpoint opener from `--credentials`: in a closed swarm the vehicle flies only by
/// its agent's sealed setpoints.
fn setpoint_opener(zenoh: &ZenohArgs, swarm_id: u32) -> Result<Option<seal::Opener>> {
    match &zenoh.credentials {
        Some(dir) => Ok(Some(
            transport::seals::opener(dir, swarm_id, seal::Channel::Setpoint)
                .with_context(|| format!("the setpoint opener from {}", dir.display()))?,
        )),
        None => Ok(None),
    }
}

/// What `run --check` prints of a resolved gateway file.
fn describe(setup: &VehicleSetup) -> String {
    match setup {
        VehicleSetup::Mavlink(setup) => format!(
            "agent {} of swarm {}: {} ({:?}), take-off to {} m, setpoints at {} Hz, geofence {:?}..{:?}, watchdog hold {} s / land {} s, signing {}",
            setup.agent,
            setup.swarm_id,
            setup.mavlink.url,
            setup.mavlink.stack,
            setup.mavlink.takeoff_height,
            setup.mavlink.setpoint_rate,
            setup.fence.min.as_slice(),
            setup.fence.max.as_slice(),
            setup.safety.hold_after,
            setup.safety.land_after,
            if setup.signing_key.is_some() {
                "on"
            } else {
                "off"
            },
        ),
        VehicleSetup::Bebop(setup) => {
            let b = &setup.bebop;
            format!(
                "agent {} of swarm {}: bebop at {}:{} (d2c port {}), take-off to {} m, PCMD at {} Hz (max tilt {} deg, vertical {} m/s, yaw {} deg/s), geofence {:?}..{:?}, watchdog hold {} s / land {} s, mocap {:?}",
                setup.agent,
                setup.swarm_id,
                b.address,
                b.discovery_port,
                b.d2c_port,
                b.takeoff_height,
                b.pcmd_rate,
                b.max_tilt_deg,
                b.max_vertical_speed,
                b.max_yaw_rate_deg,
                setup.fence.min.as_slice(),
                setup.fence.max.as_slice(),
                setup.safety.hold_after,
                setup.safety.land_after,
                setup.mocap.source,
            )
        }
    }
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> Result<()> {
    transport::init_logging();
    match Cli::parse().command {
        Cmd::Run {
            config,
            check,
            zenoh,
        } => {
            let setup = VehicleSetup::load(&config)
                .with_context(|| format!("gateway file {}", config.display()))?;
            if check {
                println!("{}", describe(&setup));
                return Ok(());
            }
            let opener = setpoint_opener(&zenoh, setup.swarm_id())?;
            let session = zenoh.open(access::Identity::Gateway(setup.agent())).await?;
            let state = swarm_gateway::run::run_vehicle_sealed(
                setup,
                &session,
                opener,
                transport::shutdown_signal(),
            )
            .await;
            session
                .close()
                .await
                .map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
            let state = state?;
            tracing::info!(phase = %state.phase, counters = ?state.counters, "stopped");
            Ok(())
        }
        Cmd::Emergency {
            what,
            swarm_id,
            zenoh,
        } => {
            let keys = Keys::new(swarm_id);
            let (key, command) = match what {
                EmergencyCmd::Land { agent } => (keys.emergency(agent), Emergency::Land),
                EmergencyCmd::Cut { agent } => (keys.emergency(agent), Emergency::MotorCut),
                EmergencyCmd::LandAll => (keys.emergency_all(), Emergency::Land),
            };
            let session = zenoh.open(access::Identity::Operator).await?;
            // Repeated for a second, so that a gateway the mesh reaches late still hears it.
            for _ in 0..10 {
                session
                    .put(&key, transport::messages::encode(&command))
                    .await
                    .map_err(|e| anyhow::anyhow!("publishing on {key}: {e}"))?;
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            }
            println!("{command:?} sent on {key}");
            session
                .close()
                .await
                .map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
            Ok(())
        }
    }
}
