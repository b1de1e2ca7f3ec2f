//! `swarm fault ...`: one live fault for the radio emulator of a running swarm, sent as a
//! query to `swarm/<id>/emulator/fault` by a one-shot Zenoh peer; prints the reply.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use clap::{Args, Subcommand};
use transport::SessionOverrides;
use transport::keys::Keys;
use transport::messages::{self, FaultCommand};

#[derive(Args)]
pub struct FaultArgs {
    #[command(subcommand)]
    action: FaultAction,
    /// Zenoh configuration of the one-shot peer.
    #[arg(long, global = true, default_value = "configs/zenoh/loopback.json5")]
    zenoh_config: PathBuf,
    /// Swarm id of the keys (the scenario's `swarm_id`).
    #[arg(long, global = true, default_value_t = 1)]
    swarm_id: u32,
    /// Endpoint of a peer of the swarm (the simulator's known endpoint).
    #[arg(long, global = true, default_value = "tcp/127.0.0.1:7447")]
    connect: Vec<String>,
    /// Seconds to wait for the emulator's reply.
    #[arg(long, global = true, default_value_t = 5.0)]
    timeout: f64,
    /// The credentials directory of a closed swarm (`swarm keys`); the peer is the
    /// `operator`, the only identity the emulator answers.
    #[arg(long, global = true)]
    credentials: Option<PathBuf>,
}

#[derive(Subcommand)]
enum FaultAction {
    /// Only agents of the same group talk; unlisted agents form one more group.
    /// Example: `swarm fault partition 0,1 2,3`.
    Partition {
        /// Groups of agent ids, each comma-separated.
        #[arg(required = true)]
        groups: Vec<String>,
    },
    /// Removes the partition.
    Heal,
    /// Replaces the random loss by Bernoulli loss with probability P.
    Loss { p: f64 },
    /// The agent's radio neither sends nor receives until restarted.
    Crash { agent: u32 },
    /// A crashed agent's radio works again.
    Restart { agent: u32 },
}

fn command(action: &FaultAction) -> anyhow::Result<FaultCommand> {
    Ok(match action {
        FaultAction::Partition { groups } => FaultCommand::Partition {
            groups: groups
                .iter()
                .map(|g| {
                    g.split(',')
                        .filter(|s| !s.trim().is_empty())
                        .map(|s| {
                            s.trim().parse().with_context(|| {
                                format!("partition group {g:?}: {s:?} is not an agent id")
                            })
                        })
                        .collect::<anyhow::Result<Vec<u32>>>()
                })
                .collect::<anyhow::Result<_>>()?,
        },
        FaultAction::Heal => FaultCommand::Heal,
        FaultAction::Loss { p } => {
            if !(0.0..=1.0).contains(p) {
                bail!("loss probability {p} is not in [0, 1]");
            }
            FaultCommand::Loss { p: *p }
        }
        FaultAction::Crash { agent } => FaultCommand::Crash { agent: *agent },
        FaultAction::Restart { agent } => FaultCommand::Restart { agent: *agent },
    })
}

pub fn run(args: &FaultArgs) -> anyhow::Result<()> {
    let command = command(&args.action)?;
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        bail!(
            "--timeout {} must be a positive number of seconds",
            args.timeout
        );
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let reply = runtime.block_on(send(args, &command))?;
    super::print_stdout(&reply)
}

/// Sends the query until the emulator answers (its queryable may not be known to a
/// fresh peer at once) or the timeout passes.
async fn send(args: &FaultArgs, command: &FaultCommand) -> anyhow::Result<String> {
    let overrides = SessionOverrides {
        listen: Vec::new(),
        connect: args.connect.clone(),
        credentials: args
            .credentials
            .clone()
            .map(|dir| (dir, access::Identity::Operator)),
    };
    let session = transport::session::open(&args.zenoh_config, &overrides).await?;
    let key = Keys::new(args.swarm_id).emulator_fault();
    let payload = messages::encode(command);
    let until = Instant::now() + Duration::from_secs_f64(args.timeout);
    let result = loop {
        let left = until.saturating_duration_since(Instant::now());
        let replies = session
            .get(&key)
            .payload(payload.clone())
            .timeout(
                left.min(Duration::from_secs(1))
                    .max(Duration::from_millis(100)),
            )
            .await
            .map_err(|e| anyhow!("querying {key}: {e}"))?;
        if let Ok(reply) = replies.recv_async().await {
            break match reply.into_result() {
                Ok(sample) => {
                    Ok(String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned())
                }
                Err(e) => Err(anyhow!(
                    "the emulator refused: {}",
                    String::from_utf8_lossy(&e.payload().to_bytes())
                )),
            };
        }
        if Instant::now() >= until {
            break Err(anyhow!(
                "no emulator answered on {key} within {} s (is it running, with swarm id {} and reachable through {}?)",
                args.timeout,
                args.swarm_id,
                args.connect.join(", ")
            ));
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let _ = session.close().await;
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_groups_parse_and_bad_ids_are_named() {
        let ok = command(&FaultAction::Partition {
            groups: vec!["0,1".into(), "2, 3".into()],
        })
        .unwrap();
        assert_eq!(
            ok,
            FaultCommand::Partition {
                groups: vec![vec![0, 1], vec![2, 3]]
            }
        );
        let bad = command(&FaultAction::Partition {
            groups: vec!["0,x".into()],
        })
        .unwrap_err();
        assert!(
            format!("{bad:#}").contains("\"x\" is not an agent id"),
            "{bad:#}"
        );
        assert!(command(&FaultAction::Loss { p: 1.5 }).is_err());
    }
}
