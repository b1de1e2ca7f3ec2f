//! `swarm run --zenoh SCENARIO [--only N] [--report DIR] [--seed N] [--time-scale S]
//! [--radio-latency S]`: every selected variant as a swarm of processes talking over Zenoh
//! on loopback.
//!
//! Per variant: a free loopback port; the world (`swarm-sim`, listening on it, recording,
//! holding its clock until every agent is alive), the radio emulator (`net-emulator`) and
//! one `swarm-agent` per drone, all connecting to it; this process is a Zenoh peer too
//! and subscribes to every agent's telemetry and to the radio keys. When the world
//! reaches the scenario's duration it writes its record and exits; the emulator's
//! counters are queried, every child is stopped (SIGTERM, then SIGKILL after a grace
//! period; also on error and on Ctrl-C/SIGTERM, through [`Children`]'s `Drop`), and the
//! measures are computed as the embedded run computes them ([`compute_metrics`]):
//! positions, collisions and the goal from the world's record, teams, splits, merges,
//! formation broken, compute and message costs from the telemetry.
//!
//! `DIR/metrics.json` holds the same `runs` and `summary` as the embedded mode, plus
//! `zenoh`: per run the wall time, the relay latency of the radio (from an agent's
//! `radio/<a>/out` to a receiver's `radio/<b>/in`, as seen by this peer: both stamped on
//! arrival in Zenoh's receiving thread, `HopTimer`), each agent's
//! bytes and messages per iteration and drop counters, the emulator's counters, how late
//! the world's steps were against their wall schedule (`world_lateness_ms`; the run kept
//! real time when the 99th percentile stays below one motion step) and the CPU time of
//! every process (`cpu`, [`CpuReport`]): read from `/proc/<pid>/stat` of each child when
//! the world's clock starts and when it has finished, right before the children are
//! stopped; the world, which exits by itself, reports its own in its record.
//! `DIR/processes-<variant>.json` (written once everything is started) names the
//! endpoint and the children's pids, `DIR/logs-<variant>/` their standard error.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::hash::{DefaultHasher, Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use geom::Vec3;
use protocol::AgentId;
use serde::{Deserialize, Serialize};
use sim::metrics::{Collisions, DistanceAccumulator, Percentiles, RunMetrics};
use sim::{Scenario, TeamEvents, Variant};
use swarm_sim::cpu::{self, CpuTimes};
use transport::SessionOverrides;
use transport::keys::Keys;
use transport::messages::{self, Telemetry};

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
}

/// Time a child gets between SIGTERM and SIGKILL.
const GRACE: Duration = Duration::from_secs(3);
/// Wall time allowed for the processes to start and meet.
const STARTUP: Duration = Duration::from_secs(60);

/// The `zenoh` part of one run in metrics.json.
#[derive(Debug, Clone, Serialize)]
pub struct ZenohRun {
    pub variant: usize,
    pub label: String,
    pub endpoint: String,
    pub time_scale: f64,
    /// Wall seconds from the first process started to the last one stopped.
    pub wall_s: f64,
    /// Wall seconds the world's clock ran.
    pub world_wall_s: f64,
    /// The fixed radio latency (s) the emulator modelled instead of the scenario's.
    pub radio_latency_override_s: Option<f64>,
    /// Relay latency of the radio (ms of wall time): `radio/<a>/out` to `radio/<b>/in`.
    pub radio_hop_latency_ms: LatencyStats,
    /// How late the world's steps were against their wall schedule.
    pub world_lateness_ms: WorldLateness,
    /// Whether the world kept real time: its 99th percentile of lateness below one
    /// motion step.
    pub real_time: bool,
    /// CPU time of every process of the run.
    pub cpu: CpuReport,
    /// Per agent id, over all its incarnations.
    pub agents: BTreeMap<AgentId, AgentCost>,
    pub telemetry_received: u64,
    pub telemetry_malformed: u64,
    pub setpoints: u64,
    pub malformed_setpoints: u64,
    /// The emulator's `emulator/counters` answer at the end of the run.
    pub emulator: Option<serde_json::Value>,
    /// Children that were not running any more when the run ended, with their status.
    pub exited_early: BTreeMap<String, String>,
}

#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LatencyStats {
    pub median: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
    pub samples: u64,
}

/// The world's lateness against its wall schedule (ms of wall time), from its record.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct WorldLateness {
    pub median: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
    /// One motion step in wall time.
    pub motion_step: f64,
    /// Steps measured.
    pub steps: u64,
    /// Steps more than one motion step late.
    pub late_steps: u64,
}

/// CPU time of the processes of one run (`zenoh[i].cpu`): lifetime seconds of each
/// process and their share of the run's wall time (first start to the last reading),
/// and the seconds used while the world's clock ran and their share of that wall time.
/// Shares are in cores: 1.0 is one core busy for the whole time.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CpuReport {
    /// Cores of this machine.
    pub cores: usize,
    /// Wall seconds from the first process started to the last reading.
    pub wall_s: f64,
    /// Wall seconds from the world's first clock sample to the last reading.
    pub clock_wall_s: f64,
    /// Per process: `world`, `emulator`, `agent-<id>` and `swarm` (this process).
    pub processes: BTreeMap<String, ProcessCpu>,
    /// Per kind: `world`, `emulator`, `agents` (all of them), `swarm`.
    pub kinds: BTreeMap<String, KindCpu>,
    /// Sums over the processes read.
    pub total_cpu_s: f64,
    pub total_cores: f64,
    pub clock_cpu_s: f64,
    pub clock_cores: f64,
    /// Processes whose CPU time could not be read (not in the sums).
    pub unread: Vec<String>,
}

/// One process's CPU time.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ProcessCpu {
    pub user_s: f64,
    pub system_s: f64,
    /// User plus system seconds over its lifetime.
    pub cpu_s: f64,
    /// `cpu_s` over the run's wall time.
    pub share: f64,
    /// Seconds used while the world's clock ran, and their share of that wall time.
    pub clock_cpu_s: Option<f64>,
    pub clock_share: Option<f64>,
}

/// The processes of one kind together.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct KindCpu {
    pub processes: usize,
    pub cpu_s: f64,
    pub share: f64,
    pub clock_cpu_s: f64,
    pub clock_share: f64,
}

/// The kind of a process of the run by its name: every `agent-<id>` is one of `agents`.
fn kind_of(name: &str) -> &str {
    if name.starts_with("agent-") {
        "agents"
    } else {
        name
    }
}

/// The CPU report of the processes `names` from their readings at the end of the run
/// (`end`, lifetime totals) and when the world's clock started (`at_clock`); `wall_s` and
/// `clock_wall_s` are the wall times the shares are taken of. A process without an end
/// reading is `unread`; one without a clock-start reading has no clock share.
pub fn cpu_report(
    cores: usize,
    wall_s: f64,
    clock_wall_s: f64,
    names: &[String],
    at_clock: &BTreeMap<String, CpuTimes>,
    end: &BTreeMap<String, CpuTimes>,
) -> CpuReport {
    let ratio = |x: f64, wall: f64| if wall > 0.0 { x / wall } else { 0.0 };
    let mut r = CpuReport {
        cores,
        wall_s,
        clock_wall_s,
        ..CpuReport::default()
    };
    for name in names {
        let Some(e) = end.get(name) else {
            r.unread.push(name.clone());
            continue;
        };
        let clock = at_clock.get(name).map(|c| e.since(c).total());
        let p = ProcessCpu {
            user_s: e.user_s,
            system_s: e.system_s,
            cpu_s: e.total(),
            share: ratio(e.total(), wall_s),
            clock_cpu_s: clock,
            clock_share: clock.map(|c| ratio(c, clock_wall_s)),
        };
        let k = r.kinds.entry(kind_of(name).to_string()).or_default();
        k.processes += 1;
        k.cpu_s += p.cpu_s;
        k.clock_cpu_s += clock.unwrap_or(0.0);
        r.total_cpu_s += p.cpu_s;
        r.clock_cpu_s += clock.unwrap_or(0.0);
        r.processes.insert(name.clone(), p);
    }
    for k in r.kinds.values_mut() {
        k.share = ratio(k.cpu_s, wall_s);
        k.clock_share = ratio(k.clock_cpu_s, clock_wall_s);
    }
    r.total_cores = ratio(r.total_cpu_s, wall_s);
    r.clock_cores = ratio(r.clock_cpu_s, clock_wall_s);
    r
}

/// One agent's costs (sums over its incarnations: a restart resets its counters).
#[derive(Debug, Clone, Default, Serialize)]
pub struct AgentCost {
    pub iterations: u64,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    pub messages_received: u64,
    pub bytes_per_iteration: f64,
    pub messages_per_iteration: f64,
    /// Incarnations seen (2 after one restart).
    pub incarnations: u64,
    /// The latest telemetry's drop counters of each incarnation, summed.
    pub dropped: BTreeMap<String, u64>,
}

/// metrics.json of the Zenoh mode.
#[derive(Debug, Serialize)]
struct Report {
    #[serde(flatten)]
    metrics: sim::MetricsReport,
    zenoh: Vec<ZenohRun>,
}

/// What this mode reads of the world's `--record` file.
#[derive(Debug, Clone, Deserialize)]
pub struct WorldRecord {
    pub end_time: f64,
    pub collisions: RecordCollisions,
    pub setpoints: u64,
    pub malformed_setpoints: u64,
    pub samples: Vec<RecordSample>,
    #[serde(default)]
    pub lateness: Option<RecordLateness>,
    /// The world's own CPU time when its clock started and when it wrote the record.
    #[serde(default)]
    pub cpu_at_clock_start: Option<CpuTimes>,
    #[serde(default)]
    pub cpu: Option<CpuTimes>,
}

/// The world's lateness statistics in its record (`swarm_sim::Lateness`).
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct RecordLateness {
    pub step_ms: f64,
    pub steps: u64,
    pub median_ms: Option<f64>,
    pub p99_ms: Option<f64>,
    pub max_ms: Option<f64>,
    pub late_steps: u64,
    pub real_time: bool,
}

#[derive(Debug, Clone, Copy, Deserialize)]
pub struct RecordCollisions {
    pub robot_robot: u64,
    pub robot_obstacle: u64,
}

#[derive(Debug, Clone, Copy, Deserialize)]
pub struct RecordSample {
    pub time: f64,
    pub agent: AgentId,
    pub position: [f64; 3],
}

/// `DIR/processes-<label>.json`.
#[derive(Debug, Serialize)]
struct Processes<'a> {
    endpoint: &'a str,
    swarm_id: u32,
    zenoh_config: &'a Path,
    pids: BTreeMap<String, u32>,
}

pub fn run(args: &ZenohRunArgs) -> anyhow::Result<()> {
    let path = &args.scenario;
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let scenario = Scenario::from_toml_str(&text).with_context(|| format!("{}", path.display()))?;
    if !(args.time_scale.is_finite() && args.time_scale > 0.0) {
        bail!("--time-scale {} must be a positive number", args.time_scale);
    }
    if let Some(s) = args.radio_latency
        && !(s.is_finite() && s >= 0.0)
    {
        bail!("--radio-latency {s} must be a finite number of seconds, at least 0");
    }
    if let Some(r) = args.pose_rate
        && !(r.is_finite() && r > 0.0)
    {
        bail!("--pose-rate {r} must be a positive number of poses per second");
    }
    if !args.zenoh_config.is_file() {
        bail!(
            "zenoh config {} not found (--zenoh-config)",
            args.zenoh_config.display()
        );
    }
    let seed = args.seed.unwrap_or(scenario.seed);
    let variants = scenario.variants();
    let count = variants.len();
    let selected: Vec<Variant> = match args.only {
        Some(n) if n >= count => {
            bail!("--only {n}: the scenario has {count} variants (0..{count})")
        }
        Some(n) => vec![variants[n]],
        None => variants,
    };
    let bins = Binaries::locate()?;
    let dir = args
        .report
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join(&scenario.name));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let started = Instant::now();
    let mut runs = Vec::new();
    let mut extras = Vec::new();
    for v in selected {
        let ctx = VariantRun {
            args,
            scenario: &scenario,
            variant: v,
            seed,
            bins: &bins,
            dir: &dir,
        };
        let (metrics, zenoh) = runtime
            .block_on(async {
                tokio::select! {
                    r = ctx.run() => r,
                    () = transport::shutdown_signal() => Err(anyhow!("interrupted")),
                }
            })
            .with_context(|| format!("{}: variant {}", path.display(), v.label()))?;
        runs.push(metrics);
        extras.push(zenoh);
    }
    let wall = started.elapsed().as_secs_f64();
    let report = Report {
        metrics: sim::MetricsReport::new(runs),
        zenoh: extras,
    };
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

/// The sibling binaries of this executable.
struct Binaries {
    world: PathBuf,
    emulator: PathBuf,
    agent: PathBuf,
}

impl Binaries {
    fn locate() -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("locating the swarm executable")?;
        let dir = exe
            .parent()
            .ok_or_else(|| anyhow!("{} has no parent directory", exe.display()))?;
        let find = |name: &str| {
            let p = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
            if p.is_file() {
                Ok(p)
            } else {
                Err(anyhow!(
                    "{} not found next to {} (build the workspace: cargo build --release --workspace)",
                    p.display(),
                    exe.display()
                ))
            }
        };
        Ok(Self {
            world: find("swarm-sim")?,
            emulator: find("net-emulator")?,
            agent: find("swarm-agent")?,
        })
    }
}

/// Child processes, stopped when dropped: SIGTERM to all, SIGKILL after [`GRACE`].
#[derive(Default)]
pub struct Children {
    procs: Vec<(String, Child, Option<ExitStatus>)>,
}

impl Children {
    fn spawn(&mut self, name: &str, cmd: &mut Command) -> anyhow::Result<u32> {
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {name} ({cmd:?})"))?;
        let pid = child.id();
        self.procs.push((name.to_string(), child, None));
        Ok(pid)
    }

    /// The exit status of `name` if it has exited.
    fn exited(&mut self, name: &str) -> Option<ExitStatus> {
        let (_, child, status) = self.procs.iter_mut().find(|(n, _, _)| n == name)?;
        if status.is_none() {
            *status = child.try_wait().ok().flatten();
        }
        *status
    }

    /// Names and statuses of the children that have exited.
    fn exited_all(&mut self) -> BTreeMap<String, String> {
        let names: Vec<String> = self.procs.iter().map(|(n, _, _)| n.clone()).collect();
        names
            .into_iter()
            .filter_map(|n| self.exited(&n).map(|s| (n, s.to_string())))
            .collect()
    }

    /// The CPU time of every child not reaped yet (one that has exited but was not
    /// reaped reads as its final time).
    fn cpu_readings(&self) -> BTreeMap<String, CpuTimes> {
        self.procs
            .iter()
            .filter(|(_, _, status)| status.is_none())
            .filter_map(|(n, child, _)| Some((n.clone(), cpu::of_pid(child.id())?)))
            .collect()
    }

    fn stop_all(&mut self) {
        for (_, child, status) in &mut self.procs {
            if status.is_none() && child.try_wait().ok().flatten().is_none() {
                terminate(child);
            }
        }
        let until = Instant::now() + GRACE;
        for (_, child, status) in &mut self.procs {
            if status.is_some() {
                continue;
            }
            loop {
                match child.try_wait() {
                    Ok(Some(s)) => {
                        *status = Some(s);
                        break;
                    }
                    Ok(None) if Instant::now() < until => {
                        std::thread::sleep(Duration::from_millis(20));
                    }
                    _ => {
                        let _ = child.kill();
                        *status = child.wait().ok();
                        break;
                    }
                }
            }
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.stop_all();
    }
}

fn terminate(child: &Child) {
    #[cfg(unix)]
    {
        if let Ok(pid) = libc::pid_t::try_from(child.id()) {
            // SAFETY: kill(2) with a pid of our own unreaped child has no memory effects.
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = child;
    }
}

/// Makes the child die with this process (Linux), so that not even a SIGKILL of this
/// process leaves the swarm running.
fn die_with_parent(cmd: &mut Command) -> &mut Command {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
    }
    cmd
}

fn free_port() -> anyhow::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?;
    Ok(l.local_addr().context("finding a free port")?.port())
}

struct VariantRun<'a> {
    args: &'a ZenohRunArgs,
    scenario: &'a Scenario,
    variant: Variant,
    seed: u64,
    bins: &'a Binaries,
    dir: &'a Path,
}

/// What [`VariantRun::drive`] brings back.
struct Driven {
    collected: Collected,
    /// Wall seconds the world's clock ran (as seen here).
    world_wall: f64,
    /// The emulator's counters.
    emulator: Option<serde_json::Value>,
    /// CPU times of the children and of this process (`swarm`) when the first clock
    /// sample arrived, and when the world had exited, right before the others are
    /// stopped; when that was.
    cpu_at_clock: BTreeMap<String, CpuTimes>,
    cpu_at_end: BTreeMap<String, CpuTimes>,
    end: Instant,
}

/// What this peer collected during a run.
#[derive(Default)]
struct Collected {
    telemetry: Vec<Telemetry>,
    telemetry_malformed: u64,
    hop_latency_ms: Vec<f64>,
}

/// The radio's hop latency as this peer sees it: every `radio/<a>/out` and `radio/<b>/in`
/// sample is stamped on arrival, in Zenoh's receiving thread (a callback subscriber), so
/// that a burst queued behind this peer's own work does not count as latency.
#[derive(Default)]
struct HopTimer {
    /// Hash of the payload (the envelope names its sender) of recent `out` samples and
    /// when they arrived.
    outs: HashMap<u64, Instant>,
    latency_ms: Vec<f64>,
}

impl HopTimer {
    fn on_out(&mut self, payload: &[u8], at: Instant) {
        self.outs.insert(payload_hash(payload), at);
    }

    fn on_in(&mut self, payload: &[u8], at: Instant) {
        if let Some(sent) = self.outs.get(&payload_hash(payload)) {
            self.latency_ms
                .push(at.saturating_duration_since(*sent).as_secs_f64() * 1e3);
        }
    }

    /// Forgets the `out` samples that arrived before `before`.
    fn prune(&mut self, before: Instant) {
        self.outs.retain(|_, at| *at >= before);
    }
}

/// Locks the hop timer, also after a panic in a callback (its data stays usable).
fn lock(timer: &Mutex<HopTimer>) -> std::sync::MutexGuard<'_, HopTimer> {
    timer.lock().unwrap_or_else(|e| e.into_inner())
}

fn payload_hash(bytes: &[u8]) -> u64 {
    let mut h = DefaultHasher::new();
    bytes.hash(&mut h);
    h.finish()
}

impl VariantRun<'_> {
    async fn run(&self) -> anyhow::Result<(RunMetrics, ZenohRun)> {
        let started = Instant::now();
        let label = self.variant.label();
        let scenario_path = &self.args.scenario;
        let zcfg = &self.args.zenoh_config;
        let logs = self.dir.join(format!("logs-{label}"));
        std::fs::create_dir_all(&logs)
            .with_context(|| format!("cannot create {}", logs.display()))?;
        let record_path = self.dir.join(format!("record-{label}.json"));
        let _ = std::fs::remove_file(&record_path);
        let port = free_port()?;
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let keys = Keys::new(self.scenario.swarm_id);
        let mut agent_ids: Vec<AgentId> = self.scenario.agents.iter().map(|a| a.id).collect();
        agent_ids.sort_unstable();
        let log = |name: &str| -> anyhow::Result<Stdio> {
            let p = logs.join(format!("{name}.log"));
            let f = std::fs::File::create(&p)
                .with_context(|| format!("cannot create {}", p.display()))?;
            Ok(Stdio::from(f))
        };

        let mut children = Children::default();
        let mut pids = BTreeMap::new();
        let variant = self.variant.index.to_string();
        let seed = self.seed.to_string();
        let time_scale = self.args.time_scale.to_string();
        let pid = children.spawn(
            "world",
            die_with_parent(
                Command::new(&self.bins.world)
                    .arg("--scenario")
                    .arg(scenario_path)
                    .args(["--variant", &variant, "--seed", &seed])
                    .arg("--zenoh-config")
                    .arg(zcfg)
                    .args(["--listen", &endpoint, "--time-scale", &time_scale])
                    .arg("--record")
                    .arg(&record_path)
                    .args(["--wait-agents", &agent_ids.len().to_string()])
                    .args(["--wait-timeout", &STARTUP.as_secs().to_string()])
                    .args(
                        self.args
                            .pose_rate
                            .map(|r| ["--pose-rate".to_string(), r.to_string()])
                            .into_iter()
                            .flatten(),
                    )
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .stderr(log("world")?),
            ),
        )?;
        pids.insert("world".to_string(), pid);

        // This peer: connects to the world (retrying until it listens).
        let overrides = SessionOverrides {
            listen: Vec::new(),
            connect: vec![endpoint.clone()],
        };
        let session = tokio::time::timeout(STARTUP, transport::session::open(zcfg, &overrides))
            .await
            .map_err(|_| anyhow!("no Zenoh session to the world at {endpoint}"))??;
        let result = self
            .drive(
                &session,
                &keys,
                &endpoint,
                &agent_ids,
                &mut children,
                &mut pids,
                &log,
            )
            .await;
        let exited_early = children.exited_all();
        children.stop_all();
        let _ = session.close().await;
        let Driven {
            mut collected,
            world_wall,
            emulator,
            mut cpu_at_clock,
            mut cpu_at_end,
            end,
        } = result?;
        let text = std::fs::read_to_string(&record_path)
            .with_context(|| format!("the world wrote no record {}", record_path.display()))?;
        let record: WorldRecord = serde_json::from_str(&text)
            .with_context(|| format!("reading {}", record_path.display()))?;
        let radio = emulator
            .as_ref()
            .and_then(|e| e.get("radio"))
            .and_then(|r| serde_json::from_value::<net_emulator::Counters>(r.clone()).ok())
            .unwrap_or_default();
        collected
            .telemetry
            .sort_by(|a, b| a.time.total_cmp(&b.time));
        let metrics = compute_metrics(
            self.scenario,
            self.variant,
            self.seed,
            &record,
            &collected.telemetry,
            radio,
        );
        let mut lat = collected.hop_latency_ms.clone();
        lat.sort_by(f64::total_cmp);
        let p = Percentiles::of(&lat);
        // The world has exited: its own readings.
        cpu_at_clock.remove("world");
        cpu_at_end.remove("world");
        if let Some(c) = record.cpu_at_clock_start {
            cpu_at_clock.insert("world".into(), c);
        }
        if let Some(c) = record.cpu {
            cpu_at_end.insert("world".into(), c);
        }
        let mut names: Vec<String> = pids.keys().cloned().collect();
        names.push("swarm".into());
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let cpu = cpu_report(
            cores,
            (end - started).as_secs_f64(),
            world_wall,
            &names,
            &cpu_at_clock,
            &cpu_at_end,
        );
        let lateness = record.lateness;
        let world_lateness = lateness.map_or_else(WorldLateness::default, |l| WorldLateness {
            median: l.median_ms,
            p99: l.p99_ms,
            max: l.max_ms,
            motion_step: l.step_ms,
            steps: l.steps,
            late_steps: l.late_steps,
        });
        let zenoh = ZenohRun {
            variant: self.variant.index,
            label,
            endpoint,
            time_scale: self.args.time_scale,
            wall_s: started.elapsed().as_secs_f64(),
            world_wall_s: world_wall,
            radio_latency_override_s: self.args.radio_latency,
            radio_hop_latency_ms: LatencyStats {
                median: p.median,
                p99: p.p99,
                max: lat.last().copied(),
                samples: lat.len() as u64,
            },
            world_lateness_ms: world_lateness,
            real_time: lateness.is_some_and(|l| l.real_time),
            cpu,
            agents: agent_costs(&collected.telemetry),
            telemetry_received: collected.telemetry.len() as u64,
            telemetry_malformed: collected.telemetry_malformed,
            setpoints: record.setpoints,
            malformed_setpoints: record.malformed_setpoints,
            emulator,
            exited_early: exited_early
                .into_iter()
                .filter(|(n, _)| n != "world")
                .collect(),
        };
        Ok((metrics, zenoh))
    }

    /// Starts the emulator and the agents, collects until the world exits; returns what
    /// was collected, the wall time the world's clock ran, the emulator's counters and
    /// the CPU readings ([`Driven`]).
    #[allow(clippy::too_many_arguments)]
    async fn drive(
        &self,
        session: &zenoh::Session,
        keys: &Keys,
        endpoint: &str,
        agent_ids: &[AgentId],
        children: &mut Children,
        pids: &mut BTreeMap<String, u32>,
        log: &dyn Fn(&str) -> anyhow::Result<Stdio>,
    ) -> anyhow::Result<Driven> {
        let zerr = |what: String| move |e: zenoh::Error| anyhow!("{what}: {e}");
        let telemetry = session
            .declare_subscriber(keys.telemetry_all())
            .await
            .map_err(zerr(keys.telemetry_all()))?;
        let hops = Arc::new(Mutex::new(HopTimer::default()));
        let timer = Arc::clone(&hops);
        let _outs = session
            .declare_subscriber(keys.radio_out_all())
            .callback(move |s| lock(&timer).on_out(&s.payload().to_bytes(), Instant::now()))
            .await
            .map_err(zerr(keys.radio_out_all()))?;
        let timer = Arc::clone(&hops);
        let _ins = session
            .declare_subscriber(keys.radio_in_all())
            .callback(move |s| lock(&timer).on_in(&s.payload().to_bytes(), Instant::now()))
            .await
            .map_err(zerr(keys.radio_in_all()))?;
        let clock = session
            .declare_subscriber(keys.clock())
            .await
            .map_err(zerr(keys.clock()))?;
        let scenario_path = &self.args.scenario;
        let zcfg = &self.args.zenoh_config;
        let variant = self.variant.index.to_string();
        let seed = self.seed.to_string();

        let mut emulator = Command::new(&self.bins.emulator);
        emulator
            .arg("--scenario")
            .arg(scenario_path)
            .args(["--variant", &variant, "--seed", &seed])
            .arg("--zenoh-config")
            .arg(zcfg)
            .args(["--connect", endpoint])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log("emulator")?);
        if let Some(s) = self.args.radio_latency {
            emulator.args(["--radio-latency", &s.to_string()]);
        }
        let pid = children.spawn("emulator", die_with_parent(&mut emulator))?;
        pids.insert("emulator".to_string(), pid);
        // The emulator is up when it answers; agents start after it, so that it hears
        // their first broadcasts.
        let until = Instant::now() + STARTUP;
        while query_counters(session, keys).await.is_none() {
            if let Some(s) = children.exited("emulator") {
                bail!("the emulator exited at start ({s})");
            }
            if Instant::now() > until {
                bail!("the emulator did not answer within {STARTUP:?}");
            }
        }
        for &id in agent_ids {
            let name = format!("agent-{id}");
            let pid = children.spawn(
                &name,
                die_with_parent(
                    Command::new(&self.bins.agent)
                        .args(["--id", &id.to_string(), "--variant", &variant])
                        .arg("--scenario")
                        .arg(scenario_path)
                        .arg("--zenoh-config")
                        .arg(zcfg)
                        .args(["--emulated", "--connect", endpoint])
                        .env(
                            "RUST_LOG",
                            std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
                        )
                        .stdin(Stdio::null())
                        .stdout(Stdio::null())
                        .stderr(log(&name)?),
                ),
            )?;
            pids.insert(name, pid);
        }
        let label = self.variant.label();
        let processes = Processes {
            endpoint,
            swarm_id: self.scenario.swarm_id,
            zenoh_config: zcfg,
            pids: pids.clone(),
        };
        let path = self.dir.join(format!("processes-{label}.json"));
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&processes)?)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .with_context(|| format!("cannot write {}", path.display()))?;

        let sim_wall = self.scenario.duration / self.args.time_scale;
        let deadline = Instant::now() + STARTUP + Duration::from_secs_f64(sim_wall * 2.0 + 30.0);
        let mut collected = Collected::default();
        let mut first_clock: Option<Instant> = None;
        let mut cpu_at_clock = BTreeMap::new();
        let readings = |children: &Children| {
            let mut r = children.cpu_readings();
            if let Some(c) = cpu::own() {
                r.insert("swarm".to_string(), c);
            }
            r
        };
        let mut poll = tokio::time::interval(Duration::from_millis(50));
        let status = loop {
            tokio::select! {
                Ok(s) = telemetry.recv_async() => {
                    match messages::decode::<Telemetry>(&s.payload().to_bytes()) {
                        Ok(t) => collected.telemetry.push(t),
                        Err(_) => collected.telemetry_malformed += 1,
                    }
                }
                Ok(_) = clock.recv_async(), if first_clock.is_none() => {
                    first_clock = Some(Instant::now());
                    cpu_at_clock = readings(children);
                }
                _ = poll.tick() => {
                    if let Some(s) = children.exited("world") {
                        break s;
                    }
                    if Instant::now() > deadline {
                        bail!("the world did not finish within {:?}", deadline - Instant::now());
                    }
                    lock(&hops).prune(Instant::now() - Duration::from_secs(5));
                }
            }
        };
        if !status.success() {
            bail!(
                "the world exited with {status}; see {}",
                self.dir.join(format!("logs-{label}/world.log")).display()
            );
        }
        let end = Instant::now();
        let cpu_at_end = readings(children);
        let world_wall = first_clock.map_or(0.0, |t| (end - t).as_secs_f64());
        // Telemetry still queued.
        while let Ok(Some(s)) = telemetry.try_recv() {
            if let Ok(t) = messages::decode::<Telemetry>(&s.payload().to_bytes()) {
                collected.telemetry.push(t);
            }
        }
        collected.hop_latency_ms = std::mem::take(&mut lock(&hops).latency_ms);
        let emulator = query_counters(session, keys).await;
        Ok(Driven {
            collected,
            world_wall,
            emulator,
            cpu_at_clock,
            cpu_at_end,
            end,
        })
    }
}

/// The emulator's counters (JSON), if it answers within a second.
async fn query_counters(session: &zenoh::Session, keys: &Keys) -> Option<serde_json::Value> {
    let replies = session
        .get(keys.emulator_counters())
        .timeout(Duration::from_secs(1))
        .await
        .ok()?;
    let reply = tokio::time::timeout(Duration::from_secs(2), replies.recv_async())
        .await
        .ok()?
        .ok()?;
    let sample = reply.into_result().ok()?;
    serde_json::from_slice(&sample.payload().to_bytes()).ok()
}

/// Whether `next` comes from a new incarnation of `prev`'s agent: its counters went back.
fn restarted(prev: &Telemetry, next: &Telemetry) -> bool {
    next.iterations < prev.iterations
        || next.messages_sent < prev.messages_sent
        || next.messages_received < prev.messages_received
}

/// Per agent, the costs over its incarnations (a restarted agent's counters start at 0).
fn agent_costs(telemetry: &[Telemetry]) -> BTreeMap<AgentId, AgentCost> {
    let mut last: BTreeMap<AgentId, &Telemetry> = BTreeMap::new();
    let mut costs: BTreeMap<AgentId, AgentCost> = BTreeMap::new();
    let retire = |c: &mut AgentCost, t: &Telemetry| {
        c.iterations += t.iterations;
        c.messages_sent += t.messages_sent;
        c.bytes_sent += t.bytes_sent;
        c.messages_received += t.messages_received;
        c.incarnations += 1;
        for (k, n) in &t.dropped {
            *c.dropped.entry(k.clone()).or_default() += n;
        }
    };
    for t in telemetry {
        if let Some(prev) = last.get(&t.agent)
            && restarted(prev, t)
        {
            retire(costs.entry(t.agent).or_default(), prev);
        }
        last.insert(t.agent, t);
    }
    for (id, t) in last {
        let c = costs.entry(id).or_default();
        retire(c, t);
        if c.iterations > 0 {
            c.bytes_per_iteration = c.bytes_sent as f64 / c.iterations as f64;
            c.messages_per_iteration = c.messages_sent as f64 / c.iterations as f64;
        }
    }
    costs
}

/// An agent's telemetry older than this (simulated s) means it is down, as a crashed
/// agent of the embedded run.
fn stale_after(scenario: &Scenario) -> f64 {
    (3.0 / scenario.planner.rate).max(1.0)
}

/// The measures of a run over Zenoh, as the embedded simulation computes them (module
/// doc of `sim::metrics`): positions, goal, deadlock, collisions from the world's
/// `record`; teams, splits, merges, formation broken, compute and message costs from the
/// agents' `telemetry` (sorted by time), an agent's team at `t` being that of its latest
/// telemetry if it is recent ([`stale_after`]); the radio's counters from the emulator.
pub fn compute_metrics(
    scenario: &Scenario,
    v: Variant,
    seed: u64,
    record: &WorldRecord,
    telemetry: &[Telemetry],
    radio: net_emulator::Counters,
) -> RunMetrics {
    let mut ids: Vec<AgentId> = scenario.agents.iter().map(|a| a.id).collect();
    ids.sort_unstable();
    let index_of: BTreeMap<AgentId, usize> = ids.iter().enumerate().map(|(i, &a)| (a, i)).collect();
    let team_members: Vec<Vec<usize>> = scenario
        .teams
        .iter()
        .map(|t| {
            t.members
                .iter()
                .filter_map(|a| index_of.get(a).copied())
                .collect()
        })
        .collect();
    let references: Vec<&protocol::Reference> =
        scenario.teams.iter().map(|t| &t.reference).collect();

    // Samples grouped by time, positions in id order.
    let mut frames: Vec<(f64, Vec<Vec3>)> = Vec::new();
    for s in &record.samples {
        let Some(&i) = index_of.get(&s.agent) else {
            continue;
        };
        if frames
            .last()
            .is_none_or(|(t, _)| (*t - s.time).abs() > 1e-9)
        {
            let start = frames.last().map_or_else(
                || ids.iter().map(|_| Vec3::zeros()).collect(),
                |(_, p)| p.clone(),
            );
            frames.push((s.time, start));
        }
        if let Some((_, p)) = frames.last_mut() {
            p[i] = Vec3::from(s.position);
        }
    }
    let goal = &scenario.goal;
    let at_goal = |k: usize, t: f64, p: &[Vec3]| {
        sim::team_at_goal(
            goal,
            references[k].position_at(t),
            team_members[k].iter().map(|&i| p[i]),
        )
    };
    let time_to_goal = frames
        .iter()
        .find(|(t, p)| (0..team_members.len()).all(|k| at_goal(k, *t, p)))
        .map(|(t, _)| *t);
    let history: Vec<(f64, Vec<Vec3>)> = frames
        .iter()
        .map(|(t, p)| {
            (
                *t,
                team_members
                    .iter()
                    .map(|m| sim::centroid(m.iter().map(|&i| p[i])))
                    .collect(),
            )
        })
        .collect();
    let success = time_to_goal.is_some();
    let end = record.end_time;
    let deadlock = !success
        && frames.last().is_some_and(|(t, p)| {
            sim::deadlocked(goal, *t, &history, team_members.len(), |k| {
                at_goal(k, *t, p)
            })
        });

    // Telemetry per agent in time order.
    let mut per_agent: Vec<Vec<&Telemetry>> = vec![Vec::new(); ids.len()];
    for t in telemetry {
        if let Some(&i) = index_of.get(&t.agent) {
            per_agent[i].push(t);
        }
    }
    let stale = stale_after(scenario);
    let view = |i: usize, t: f64| -> Option<&Telemetry> {
        let list = &per_agent[i];
        let k = list.partition_point(|x| x.time <= t + 1e-9);
        let latest = *list.get(k.checked_sub(1)?)?;
        (t - latest.time <= stale).then_some(latest)
    };

    let dt = scenario.simulation.motion_step;
    let steps = (end / dt).round() as u64;
    let (mut time_split, mut time_broken, mut max_teams) = (0.0, 0.0, 0usize);
    for k in 0..=steps {
        let t = k as f64 * dt;
        let step = if k == 0 { 0.0 } else { dt };
        let views: Vec<&Telemetry> = (0..ids.len()).filter_map(|i| view(i, t)).collect();
        let distinct: BTreeSet<u64> = views.iter().map(|x| x.team).collect();
        max_teams = max_teams.max(distinct.len());
        if distinct.len() > 1 {
            time_split += step;
        }
        if views.iter().any(|x| x.target.is_some() && !x.in_region) {
            time_broken += step;
        }
    }
    let mut distances = DistanceAccumulator::default();
    for (t, p) in &frames {
        let teams: Vec<Option<u64>> = (0..ids.len())
            .map(|i| view(i, *t).map(|x| x.team))
            .collect();
        for i in 0..ids.len() {
            for j in i + 1..ids.len() {
                if let (Some(a), Some(b)) = (teams[i], teams[j])
                    && a == b
                {
                    distances.push((p[i] - p[j]).norm());
                }
            }
        }
    }
    let mut events = TeamEvents::default();
    for t in telemetry.iter().filter(|t| t.time <= end + 1e-9) {
        for e in &t.events {
            events.record(e);
        }
    }
    // One compute sample per iteration (the driver reports the last complete one),
    // and one decision delay.
    let mut compute = Vec::new();
    let mut decision = Vec::new();
    for list in &per_agent {
        let mut seen = 0u64;
        let mut prev: Option<&Telemetry> = None;
        for t in list {
            if prev.is_some_and(|p| restarted(p, t)) {
                seen = 0;
            }
            prev = Some(t);
            if t.iterations > seen && t.iterations > 1 && t.compute_us > 0.0 {
                compute.push(t.compute_us);
            }
            if t.iterations > seen
                && let Some(d) = t.decision_delay
            {
                decision.push(d * 1e3);
            }
            seen = seen.max(t.iterations);
        }
    }
    let costs = agent_costs(telemetry);
    let iterations: u64 = costs.values().map(|c| c.iterations).sum();
    let per_iteration = |x: u64| {
        if iterations == 0 {
            0.0
        } else {
            x as f64 / iterations as f64
        }
    };
    let final_teams = (0..ids.len())
        .filter_map(|i| view(i, end).map(|x| x.team))
        .collect::<BTreeSet<_>>()
        .len();
    RunMetrics {
        scenario: scenario.name.clone(),
        variant: v.index,
        label: v.label(),
        method: v.method,
        obstacle_consensus: v.obstacle_consensus,
        start_offset: [v.start_offset.x, v.start_offset.y, v.start_offset.z],
        seed,
        duration_s: end,
        success,
        time_to_goal_s: time_to_goal,
        collisions: Collisions {
            robot_robot: record.collisions.robot_robot,
            robot_obstacle: record.collisions.robot_obstacle,
        },
        inter_agent_distance_m: distances.stats(),
        time_split_s: time_split,
        max_teams,
        time_broken_s: time_broken,
        splits: events.splits(),
        merges: events.merges(),
        separations: events.separations(),
        deadlock,
        compute_us_per_agent_iteration: Percentiles::of(&compute),
        decision_delay_ms: Percentiles::of(&decision),
        messages_per_agent_iteration: per_iteration(costs.values().map(|c| c.messages_sent).sum()),
        bytes_per_agent_iteration: per_iteration(costs.values().map(|c| c.bytes_sent).sum()),
        agent_iterations: iterations,
        final_teams,
        radio,
        compute_samples_us: compute,
        decision_samples_ms: decision,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(user_s: f64, system_s: f64) -> CpuTimes {
        CpuTimes { user_s, system_s }
    }

    #[test]
    fn cpu_report_sums_processes_and_kinds_over_their_wall_times() {
        let names: Vec<String> = ["world", "emulator", "agent-0", "agent-1", "swarm", "gone"]
            .map(String::from)
            .to_vec();
        let end: BTreeMap<String, CpuTimes> = [
            ("world", t(1.0, 1.0)),
            ("emulator", t(0.5, 0.5)),
            ("agent-0", t(2.0, 1.0)),
            ("agent-1", t(3.0, 1.0)),
            ("swarm", t(0.25, 0.25)),
        ]
        .map(|(n, c)| (n.to_string(), c))
        .into();
        // No clock-start reading of the emulator.
        let at_clock: BTreeMap<String, CpuTimes> = [
            ("world", t(0.0, 0.0)),
            ("agent-0", t(0.5, 0.5)),
            ("agent-1", t(1.0, 0.0)),
            ("swarm", t(0.25, 0.0)),
        ]
        .map(|(n, c)| (n.to_string(), c))
        .into();
        let r = cpu_report(2, 10.0, 8.0, &names, &at_clock, &end);
        assert_eq!(r.unread, vec!["gone".to_string()]);
        assert_eq!(r.processes.len(), 5);
        let a0 = r.processes["agent-0"];
        assert_eq!((a0.cpu_s, a0.share), (3.0, 0.3));
        assert_eq!((a0.clock_cpu_s, a0.clock_share), (Some(2.0), Some(0.25)));
        let e = r.processes["emulator"];
        assert_eq!((e.cpu_s, e.clock_cpu_s, e.clock_share), (1.0, None, None));
        let agents = r.kinds["agents"];
        assert_eq!(agents.processes, 2);
        assert_eq!((agents.cpu_s, agents.share), (7.0, 0.7));
        assert_eq!((agents.clock_cpu_s, agents.clock_share), (5.0, 0.625));
        assert_eq!(r.kinds.len(), 4);
        assert_eq!(r.total_cpu_s, 10.5);
        assert_eq!(r.total_cores, 1.05);
        // world 2, agents 5, swarm 0.25; the emulator has no clock-start reading.
        assert_eq!(r.clock_cpu_s, 7.25);
        assert_eq!(r.clock_cores, 7.25 / 8.0);
    }

    #[test]
    fn cpu_report_of_nothing_has_no_shares() {
        let r = cpu_report(2, 0.0, 0.0, &[], &BTreeMap::new(), &BTreeMap::new());
        assert_eq!((r.total_cores, r.clock_cores), (0.0, 0.0));
        assert!(r.processes.is_empty() && r.unread.is_empty());
    }

    #[test]
    fn hops_are_timed_from_the_out_sample_of_the_same_payload() {
        let t0 = Instant::now();
        let ms = |x: u64| t0 + Duration::from_millis(x);
        let mut h = HopTimer::default();
        h.on_out(b"a", ms(0));
        h.on_out(b"b", ms(1));
        h.on_in(b"a", ms(2));
        h.on_in(b"b", ms(4));
        h.on_in(b"a", ms(5));
        // Never seen going out: not a hop.
        h.on_in(b"c", ms(5));
        assert_eq!(h.latency_ms, vec![2.0, 3.0, 5.0]);
        h.prune(ms(1));
        h.on_in(b"a", ms(6));
        h.on_in(b"b", ms(6));
        assert_eq!(h.latency_ms, vec![2.0, 3.0, 5.0, 5.0]);
    }

    #[test]
    fn agents_are_one_kind() {
        assert_eq!(kind_of("agent-12"), "agents");
        assert_eq!(kind_of("world"), "world");
        assert_eq!(kind_of("emulator"), "emulator");
    }
}
