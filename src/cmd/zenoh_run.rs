//! `swarm run --zenoh SCENARIO [--only N] [--report DIR] [--seed N] [--time-scale S]
//! [--radio-latency S] [--pose-rate HZ]`: every selected variant as a swarm of processes
//! talking over Zenoh on loopback, launched by the `launch` crate (its crate doc tells
//! the steps and what is measured).
//!
//! `DIR/metrics.json` holds the same `runs` and `summary` as the embedded mode, plus
//! `zenoh` ([`launch::ZenohRun`]) per run; `DIR/processes-<variant>.json`,
//! `DIR/record-<variant>.json` and `DIR/logs-<variant>/` are the launcher's. Ctrl-C or
//! SIGTERM stops every child before this process ends.

use std::path::PathBuf;
use std::pin::pin;
use std::time::Instant;

use anyhow::{Context, bail};
use launch::{Binaries, LaunchError, Launcher, Options, Report, ZenohRun};
use sim::{Scenario, Variant};

/// The arguments of `swarm run --zenoh`.
pub struct ZenohRunArgs {
    pub scenario: PathBuf,
    pub report: Option<PathBuf>,
    pub only: Option<usize>,
    pub seed: Option<u64>,
    pub time_scale: f64,
    pub zenoh_config: PathBuf,
    /// A fixed radio latency (s) for the emulator instead of the scenario's.
    pub radio_latency: Option<f64>,
    /// Poses per second of the world instead of every motion step.
    pub pose_rate: Option<f64>,
    /// A closed swarm: with credentials from this directory, or from new ones made for
    /// the run (`Some(None)`).
    pub secure: Option<Option<PathBuf>>,
    /// World, emulator and agents in lockstep instead of real time.
    pub lockstep: bool,
}

pub fn run(args: &ZenohRunArgs) -> anyhow::Result<()> {
    let path = &args.scenario;
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let scenario = Scenario::from_toml_str(&text).with_context(|| format!("{}", path.display()))?;
    let dir = args
        .report
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join(&scenario.name));
    // New credentials live as long as the run and are removed after it.
    let temporary = match &args.secure {
        Some(None) => Some(
            access::TempCredentials::for_scenario(&scenario)
                .context("making the closed swarm's credentials")?,
        ),
        _ => None,
    };
    let credentials = match &args.secure {
        Some(Some(dir)) => Some(dir.clone()),
        Some(None) => temporary.as_ref().map(|t| t.path().to_path_buf()),
        None => None,
    };
    let options = Options {
        scenario: path.clone(),
        zenoh_config: args.zenoh_config.clone(),
        dir: dir.clone(),
        seed: args.seed.unwrap_or(scenario.seed),
        time_scale: args.time_scale,
        radio_latency: args.radio_latency,
        pose_rate: args.pose_rate,
        credentials,
        lockstep: args.lockstep,
    };
    options.validate().map_err(with_flag)?;
    let variants = scenario.variants();
    let count = variants.len();
    let selected: Vec<Variant> = match args.only {
        Some(n) if n >= count => {
            bail!("--only {n}: the scenario has {count} variants (0..{count})")
        }
        Some(n) => vec![variants[n]],
        None => variants,
    };
    let bins = Binaries::next_to_current_exe()?;
    let launcher = Launcher::new(&scenario, options, bins)?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let started = Instant::now();
    let runs = runtime.block_on(async {
        // One watch for the whole sweep: the run in progress stops its children when it
        // resolves.
        let mut shutdown = pin!(transport::shutdown_signal());
        let mut runs = Vec::new();
        for v in selected {
            let run = launcher
                .run(v, &mut shutdown)
                .await
                .with_context(|| format!("{}: variant {}", path.display(), v.label()))?;
            runs.push(run);
        }
        anyhow::Ok(runs)
    })?;
    let wall = started.elapsed().as_secs_f64();
    let report = Report::new(runs);
    let metrics_path = dir.join("metrics.json");
    std::fs::write(&metrics_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", metrics_path.display()))?;

    let mut table = super::run::table(&report.metrics, path)?;
    for z in &report.zenoh {
        let l = &z.radio_hop_latency_ms;
        let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2}"));
        let modelled = z
            .radio_latency_override_s
            .map_or(String::new(), |s| format!(" ({} ms modelled)", s * 1e3));
        table.push_str(&format!(
            "{}: world {:.1} s wall at time scale {}, radio hop latency median {} ms p99 {} ms ({} hops){modelled}\n",
            z.label,
            z.world_wall_s,
            z.time_scale,
            f(l.median),
            f(l.p99),
            l.samples
        ));
        table.push_str(&cpu_line(z));
        table.push('\n');
    }
    table.push_str(&format!(
        "{} runs of {} s simulated over Zenoh in {wall:.2} s wall; report in {}",
        report.metrics.runs.len(),
        scenario.duration,
        dir.display()
    ));
    super::print_stdout(&table)
}

/// An option's error, named by its flag.
fn with_flag(e: LaunchError) -> anyhow::Error {
    let flag = match e {
        LaunchError::TimeScale(_) => "--time-scale",
        LaunchError::RadioLatency(_) => "--radio-latency",
        LaunchError::PoseRate(_) => "--pose-rate",
        LaunchError::ZenohConfig(_) => "--zenoh-config",
        e => return e.into(),
    };
    anyhow::Error::new(e).context(flag)
}

/// One line on the CPU time and real-time keeping of a run, e.g. `00-gdofcr: CPU 1.31 of
/// 2 cores while the clock ran (world 0.05, emulator 0.21, agents 0.98 for 16, swarm
/// 0.07), 1.20 over the 21.6 s run; world steps late median 0.1 ms, p99 2.3 ms, max 31.0
/// ms, 9 of 2001 more than a motion step (10 ms): real time`.
fn cpu_line(z: &ZenohRun) -> String {
    let c = &z.cpu;
    let kinds: Vec<String> = c
        .kinds
        .iter()
        .map(|(k, v)| {
            if v.processes > 1 {
                format!("{k} {:.2} for {}", v.clock_share, v.processes)
            } else {
                format!("{k} {:.2}", v.clock_share)
            }
        })
        .collect();
    let unread = if c.unread.is_empty() {
        String::new()
    } else {
        format!(", not read: {}", c.unread.join(" "))
    };
    let w = &z.world_lateness_ms;
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.1}"));
    format!(
        "{}: CPU {:.2} of {} cores while the clock ran ({}), {:.2} over the {:.1} s run{unread}; \
         world steps late median {} ms, p99 {} ms, max {} ms, {} of {} more than a motion step \
         ({} ms): {}",
        z.label,
        c.clock_cores,
        c.cores,
        kinds.join(", "),
        c.total_cores,
        c.wall_s,
        f(w.median),
        f(w.p99),
        f(w.max),
        w.late_steps,
        w.steps,
        w.motion_step,
        if z.real_time {
            "real time"
        } else {
            "NOT real time"
        }
    )
}
