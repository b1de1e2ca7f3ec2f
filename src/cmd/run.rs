//! `swarm run SCENARIO [--report DIR] [--only N] [--seed N] [--duration S] [--no-plots]`:
//! runs a scenario (every variant of its sweep, or one) in this process, prints a table
//! of the runs and their summary, and writes `DIR/metrics.json`, `DIR/scenario.toml` (a
//! copy), `DIR/trace-<variant>.csv`, `DIR/events-<variant>.json` and, unless
//! `--no-plots`, `DIR/snapshots-<variant>.json` and the report (`report`: figures and
//! `index.html`); default `DIR`: `reports/<scenario name>/`. Progress goes to stderr. A
//! run that breaks a membership invariant (`sim::invariants`) fails the command, naming
//! the variant and seed that replay it.

use std::fmt::Write as _;
use std::io::BufWriter;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use onboard::{Input, Output};
use protocol::AgentId;
use sim::metrics::{Aggregate, MetricsReport, RunMetrics};
use sim::snapshots::SnapshotRecorder;
use sim::{Probe, Scenario, run_variants_probed};

use super::progress::{Progress, RunProgress};

/// The arguments of `swarm run`.
pub struct RunArgs {
    pub scenario: PathBuf,
    pub report: Option<PathBuf>,
    pub only: Option<usize>,
    pub seed: Option<u64>,
    /// The motion model instead of the scenario's.
    pub motion: Option<scenario::Motion>,
    /// Simulated seconds instead of the scenario's `duration`.
    pub duration: Option<f64>,
    /// Neither record snapshots nor render the report.
    pub no_plots: bool,
}

/// `--motion`: the scenario's `simulation.motion` values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum MotionArg {
    Kinematic,
    Quadrotor,
}

impl From<MotionArg> for scenario::Motion {
    fn from(m: MotionArg) -> Self {
        match m {
            MotionArg::Kinematic => scenario::Motion::Kinematic,
            MotionArg::Quadrotor => scenario::Motion::Quadrotor,
        }
    }
}

/// What follows a run: its progress, and its snapshots when a report is wanted.
struct RunProbe {
    progress: RunProgress,
    snapshots: Option<SnapshotRecorder>,
}

impl Probe for RunProbe {
    fn input(&mut self, agent: AgentId, input: &Input<'_>) {
        self.progress.input(agent, input);
        if let Some(s) = self.snapshots.as_mut() {
            s.input(agent, input);
        }
    }

    fn output(&mut self, agent: AgentId, output: &Output) {
        if let Some(s) = self.snapshots.as_mut() {
            s.output(agent, output);
        }
    }

    fn finished(&mut self) {
        self.progress.done();
    }
}

/// Worker threads of a sweep: the machine's cores, at most two (the target machine).
const WORKERS: usize = 2;

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let path = &args.scenario;
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut scenario =
        Scenario::from_toml_str(&text).with_context(|| format!("{}", path.display()))?;
    let mut default_dir = scenario.name.clone();
    if let Some(motion) = args.motion {
        scenario = scenario
            .with_motion(motion)
            .with_context(|| format!("{}", path.display()))?;
        default_dir = format!("{}-{}", scenario.name, motion_name(motion));
    }
    if let Some(duration) = args.duration {
        let mut patch = toml::Table::new();
        patch.insert("duration".into(), toml::Value::Float(duration));
        scenario = scenario
            .patched(&patch)
            .with_context(|| format!("{}: --duration {duration}", path.display()))?;
    }
    let seed = args.seed.unwrap_or(scenario.seed);
    let count = scenario.variants().len();
    let variants: Vec<usize> = match args.only {
        Some(n) if n >= count => {
            bail!("--only {n}: the scenario has {count} variants (0..{count})")
        }
        Some(n) => vec![n],
        None => (0..count).collect(),
    };
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(WORKERS);

    let all_variants = scenario.variants();
    let progress = Progress::new(variants.len(), scenario.duration);
    let make = |v: usize| RunProbe {
        progress: progress.run(all_variants[v].label()),
        snapshots: (!args.no_plots)
            .then(|| SnapshotRecorder::new(scenario.swarm_id, scenario.method.tau)),
    };
    let started = Instant::now();
    let probed = run_variants_probed(&scenario, &variants, seed, workers, &make);
    progress.finish();
    let probed = probed.with_context(|| format!("{}: run failed", path.display()))?;
    let wall = started.elapsed().as_secs_f64();
    let mut results = Vec::with_capacity(probed.len());
    let mut snapshots = Vec::with_capacity(probed.len());
    for (result, probe) in probed {
        results.push(result);
        snapshots.push(probe.snapshots.map(SnapshotRecorder::finish));
    }

    let dir = args
        .report
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join(&default_dir));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // The scenario beside its results, so that the directory alone renders the report.
    let copy = dir.join(report::load::SCENARIO_FILE);
    std::fs::write(&copy, &text).with_context(|| format!("cannot write {}", copy.display()))?;
    for (r, snaps) in results.iter().zip(&snapshots) {
        let label = r.variant.label();
        let trace_path = dir.join(report::load::trace_file(&label));
        let file = std::fs::File::create(&trace_path)
            .with_context(|| format!("cannot create {}", trace_path.display()))?;
        let mut out = BufWriter::new(file);
        sim::trace::write_csv(&r.trace, &mut out)
            .and_then(|()| std::io::Write::flush(&mut out))
            .with_context(|| format!("cannot write {}", trace_path.display()))?;
        let events_path = dir.join(report::load::events_file(&label));
        std::fs::write(&events_path, serde_json::to_string_pretty(&r.events)?)
            .with_context(|| format!("cannot write {}", events_path.display()))?;
        if let Some(snaps) = snaps {
            let snaps_path = dir.join(report::load::snapshots_file(&label));
            std::fs::write(&snaps_path, serde_json::to_string(snaps)?)
                .with_context(|| format!("cannot write {}", snaps_path.display()))?;
        }
    }
    // A broken membership invariant is a defect of the protocol: name the run that
    // replays it, and fail after writing the report.
    let mut violated = Vec::new();
    for r in &results {
        for v in &r.violations {
            violated.push(format!(
                "variant {} at t = {:.3} s: {} (replay: swarm run {} --only {} --seed {seed})",
                r.variant.label(),
                v.time,
                v.what,
                path.display(),
                r.variant.index
            ));
        }
    }
    let report = MetricsReport::new(results.into_iter().map(|r| r.metrics).collect());
    let metrics_path = dir.join("metrics.json");
    std::fs::write(&metrics_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", metrics_path.display()))?;

    let mut table = table(&report, path)?;
    write!(
        table,
        "{} runs of {} s simulated in {wall:.2} s wall; report in {}",
        report.runs.len(),
        scenario.duration,
        dir.display()
    )?;
    if !args.no_plots {
        let started = Instant::now();
        let rendered = report::render(&dir).context("rendering the report")?;
        write!(
            table,
            "\nfigures rendered in {:.2} s: open {}",
            started.elapsed().as_secs_f64(),
            rendered.index.display()
        )?;
    }
    super::print_stdout(&table)?;
    if !violated.is_empty() {
        bail!("membership invariants broken:\n  {}", violated.join("\n  "));
    }
    Ok(())
}

/// The table of the runs and their summary, one line per run and per group, and how to
/// rerun the runs that did not reach the goal.
pub(super) fn table(report: &MetricsReport, path: &std::path::Path) -> anyhow::Result<String> {
    let mut table = String::new();
    writeln!(
        table,
        "{:<18} {:>7} {:>10} {:>9} {:>9} {:>6} {:>6} {:>9} {:>9} {:>8}",
        "variant",
        "success",
        "t_goal[s]",
        "coll r/o",
        "clear[m]",
        "splits",
        "merges",
        "max_teams",
        "end_teams",
        "deadlock"
    )?;
    for r in &report.runs {
        writeln!(table, "{}", run_line(r))?;
    }
    writeln!(table)?;
    for g in &report.summary.groups {
        let cons = if g.obstacle_consensus {
            ""
        } else {
            ", no obstacle consensus"
        };
        writeln!(
            table,
            "{}",
            aggregate_line(&format!("{}{cons}", method_name(g.method)), &g.aggregate)
        )?;
    }
    writeln!(table, "{}", aggregate_line("all", &report.summary.all))?;
    let failed: Vec<&RunMetrics> = report.runs.iter().filter(|r| !r.success).collect();
    for r in failed {
        writeln!(
            table,
            "not reached: rerun with `swarm run {} --only {} --seed {}`",
            path.display(),
            r.variant,
            r.seed
        )?;
    }
    Ok(table)
}

/// The smallest clearances robot/robot and robot/obstacle (m), `-` where not measured.
fn clearance(c: &sim::metrics::Clearance) -> String {
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2}"));
    format!("{}/{}", f(c.robot_robot), f(c.robot_obstacle))
}

fn motion_name(m: scenario::Motion) -> &'static str {
    match m {
        scenario::Motion::Kinematic => "kinematic",
        scenario::Motion::Quadrotor => "quadrotor",
    }
}

fn method_name(m: sim::Method) -> &'static str {
    match m {
        sim::Method::Gdofcr => "gdofcr",
        sim::Method::Original => "original",
    }
}

fn run_line(r: &RunMetrics) -> String {
    format!(
        "{:<18} {:>7} {:>10} {:>9} {:>9} {:>6} {:>6} {:>9} {:>9} {:>8}",
        r.label,
        if r.success { "yes" } else { "no" },
        r.time_to_goal_s
            .map_or("-".to_string(), |t| format!("{t:.2}")),
        format!(
            "{}/{}",
            r.collisions.robot_robot, r.collisions.robot_obstacle
        ),
        clearance(&r.min_clearance_m),
        r.splits,
        r.merges,
        r.max_teams,
        r.final_teams,
        if r.deadlock { "yes" } else { "no" },
    )
}

fn aggregate_line(name: &str, a: &Aggregate) -> String {
    let d = &a.inter_agent_distance_m;
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2}"));
    format!(
        "{name}: {} runs, success {:.0} %, collisions {}/{} (min clearance {} m), \
         deadlocks {}, teams at the end {:.2}, time to goal {} s, \
         inter-agent distance mean {} max {} min {} std {} m,{} split {:.1} s, broken {:.1} s, \
         compute median {} us p99 {} us per agent iteration, decision {} ms after the \
         epoch start (p99 {} ms), separations {}",
        a.runs,
        100.0 * a.success_rate,
        a.collisions.robot_robot,
        a.collisions.robot_obstacle,
        clearance(&a.min_clearance_m),
        a.deadlocks,
        a.final_teams_mean,
        f(a.time_to_goal_s),
        f(d.mean),
        f(d.max),
        f(d.min),
        f(d.std),
        a.reference_tracking_m
            .as_ref()
            .map_or(String::new(), |t| format!(
                " reference tracking mean {} max {} m,",
                f(t.mean),
                f(t.max)
            )),
        a.time_split_s,
        a.time_broken_s,
        f(a.compute_us_per_agent_iteration.median),
        f(a.compute_us_per_agent_iteration.p99),
        f(a.decision_delay_ms.median),
        f(a.decision_delay_ms.p99),
        a.separations,
    )
}
