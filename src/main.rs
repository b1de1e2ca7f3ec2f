//! `swarm`: the command-line front end of the formation swarm.
//!
//! Thin by design: it parses arguments, reads inputs, calls the library crates and
//! prints. Every computation lives in `crates/`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(
    name = "swarm",
    version,
    about = "Formation control of quadrotor teams that split and merge"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One agent's goal-directed obstacle-free convex region (thesis 4-2), as JSON.
    Region {
        /// The agent's problem as JSON (see configs/examples/region-*.json).
        #[arg(long)]
        input: PathBuf,
    },
    /// A team's optimal formation and slot assignment (thesis 4-4, 4-5-1), as JSON.
    Formation {
        /// The team's problem as JSON (see configs/examples/formation-*.json).
        #[arg(long)]
        input: PathBuf,
    },
    /// Runs a scenario (every variant of its sweep) and writes metrics and traces.
    Run {
        /// The scenario (see configs/scenarios/).
        scenario: PathBuf,
        /// Report directory; default reports/<scenario name>/.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Run only this variant of the sweep.
        #[arg(long)]
        only: Option<usize>,
        /// Seed instead of the scenario's.
        #[arg(long)]
        seed: Option<u64>,
        /// The drones' motion model instead of the scenario's `simulation.motion`
        /// (default report directory: reports/<scenario name>-<motion>/).
        #[arg(long, value_enum, conflicts_with = "zenoh")]
        motion: Option<cmd::run::MotionArg>,
        /// Simulated seconds instead of the scenario's `duration`.
        #[arg(long, conflicts_with = "zenoh")]
        duration: Option<f64>,
        /// Neither record the snapshots at splits and merges nor render the figures
        /// and index.html (metrics, traces and events are still written).
        #[arg(long, conflicts_with = "zenoh")]
        no_plots: bool,
        /// Run every drone's agent, the world and the radio emulator as Zenoh peers in
        /// separate processes on loopback, in real time (scaled by --time-scale).
        #[arg(long)]
        zenoh: bool,
        /// With --zenoh: simulated seconds per wall second.
        #[arg(long, default_value_t = 1.0, requires = "zenoh")]
        time_scale: f64,
        /// With --zenoh: the Zenoh configuration of every peer (default
        /// configs/zenoh/loopback.json5, or configs/zenoh/secure.json5 with --secure).
        #[arg(long, requires = "zenoh")]
        zenoh_config: Option<PathBuf>,
        /// With --zenoh: a closed swarm. Every peer joins over mutual TLS with its own
        /// certificate, under access control generated from the scenario, and seals its
        /// radio broadcasts and setpoints; credentials are made for the run unless
        /// --credentials names a directory made by `swarm keys`.
        #[arg(long, requires = "zenoh")]
        secure: bool,
        /// With --secure: the credentials directory (`swarm keys`) instead of new ones.
        #[arg(long, requires = "secure")]
        credentials: Option<PathBuf>,
        /// With --zenoh: a fixed radio latency (s) instead of the scenario's, e.g. 0 to
        /// measure the overlay's own hop latency.
        #[arg(long, requires = "zenoh", allow_negative_numbers = true)]
        radio_latency: Option<f64>,
        /// With --zenoh: poses per second instead of every motion step; the planner rate
        /// suffices for the agents and saves most of a large swarm's traffic.
        #[arg(long, requires = "zenoh", allow_negative_numbers = true)]
        pose_rate: Option<f64>,
        /// With --zenoh: world, emulator and agents in lockstep instead of real time;
        /// every instant waits until every process has finished it, so the run decides
        /// the same whatever the host's load (--time-scale is then not kept).
        #[arg(long, requires = "zenoh", conflicts_with_all = ["secure", "time_scale"])]
        lockstep: bool,
    },
    /// The thesis's whole evaluation beside its published tables (5-1 to 5-4, 5-1-2,
    /// 5-2-2), printed and written as Markdown.
    Tables {
        /// Report directory; default reports/tables/.
        #[arg(long)]
        report: Option<PathBuf>,
        /// The directory of the thesis's scenario files.
        #[arg(long, default_value = "configs/scenarios")]
        scenarios: PathBuf,
        /// Randomised worlds of 5-2-2 (default: the file's, 30).
        #[arg(long)]
        random: Option<usize>,
        /// Seed of every run instead of each scenario's.
        #[arg(long)]
        seed: Option<u64>,
        /// Only this motion model for every scenario; default: both, side by side.
        #[arg(long, value_enum)]
        motion: Option<cmd::run::MotionArg>,
    },
    /// Renders a run's directory again (figures and index.html) from what `swarm run`
    /// wrote there.
    Report {
        /// The run's directory, e.g. reports/thesis-static.
        dir: PathBuf,
    },
    /// One live fault for the radio emulator of a running swarm (partition, heal, loss, crash, restart).
    Fault(cmd::fault::FaultArgs),
    /// Credentials of a closed swarm: a CA, a certificate and a signing key for every
    /// agent, the world, the emulator, the gateways and the operator, and the
    /// access-control list (README "A closed swarm").
    Keys(cmd::keys::KeysArgs),
    /// How the cost grows with the number of drones (4 to 128): runs each size's
    /// scenario in a child process and writes a table, JSON and a log-log plot.
    Scale(cmd::scale::ScaleArgs),
    /// Medians of the hot paths in microseconds, measured in-process.
    Bench {
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Region { input } => cmd::region::run(&input),
        Command::Formation { input } => cmd::formation::run(&input),
        Command::Bench { json } => cmd::bench::run(json),
        Command::Tables {
            report,
            scenarios,
            random,
            seed,
            motion,
        } => cmd::tables::run(&cmd::tables::TablesArgs {
            scenarios,
            report,
            random,
            seed,
            motion: motion.map(Into::into),
        }),
        Command::Fault(args) => cmd::fault::run(&args),
        Command::Keys(args) => cmd::keys::run(&args),
        Command::Scale(args) => cmd::scale::run(&args),
        Command::Report { dir } => cmd::report::run(&dir),
        Command::Run {
            scenario,
            report,
            only,
            seed,
            zenoh: true,
            time_scale,
            zenoh_config,
            radio_latency,
            pose_rate,
            secure,
            credentials,
            lockstep,
            ..
        } => cmd::zenoh_run::run(&cmd::zenoh_run::ZenohRunArgs {
            scenario,
            report,
            only,
            seed,
            time_scale,
            zenoh_config: zenoh_config.unwrap_or_else(|| {
                PathBuf::from(if secure {
                    "configs/zenoh/secure.json5"
                } else {
                    "configs/zenoh/loopback.json5"
                })
            }),
            radio_latency,
            pose_rate,
            secure: secure.then_some(credentials),
            lockstep,
        }),
        Command::Run {
            scenario,
            report,
            only,
            seed,
            motion,
            duration,
            no_plots,
            ..
        } => cmd::run::run(&cmd::run::RunArgs {
            scenario,
            report,
            only,
            seed,
            motion: motion.map(Into::into),
            duration,
            no_plots,
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line naming the problem: the chain of contexts, outermost first.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
