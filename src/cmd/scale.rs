//! `swarm scale [--scenarios DIR] [--drones 4,16,64,128] [--runs N] [--duration S]
//! [--report DIR]`: how the cost grows with the number of drones in the embedded
//! simulation. Each size's scenario runs `N` times, kinematic, one run at a time, each in
//! a child process of this binary (`swarm run FILE --no-plots`), so that its wall time
//! and peak memory are its own. Prints a Markdown table (median and min-max over the
//! runs) and writes `DIR/scale.md`, `DIR/scale.json` (every run's figures and the
//! medians) and `DIR/scale.svg` (the figures against the number of drones, log-log);
//! the runs' own reports go to `DIR/runs/<drones>-drones-<k>/`. Default `DIR`:
//! `reports/scale/`.

use std::fmt::Write as _;
use std::io::Read;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Instant;

use anyhow::{Context, bail};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

/// The arguments of `swarm scale`.
#[derive(Debug, clap::Args)]
pub struct ScaleArgs {
    /// The directory of the scenario files (thesis-static, thesis-sixteen, swarm-64,
    /// swarm-128).
    #[arg(long, default_value = "configs/scenarios")]
    pub scenarios: PathBuf,
    /// The swarm sizes to run, comma separated, from 4, 16, 32, 64 and 128.
    #[arg(long, value_delimiter = ',', default_values_t = [4, 16, 64, 128])]
    pub drones: Vec<usize>,
    /// Runs of every size; the table gives their median and min-max.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Simulated seconds of every run instead of each scenario's `duration`.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Output directory.
    #[arg(long, default_value = "reports/scale")]
    pub report: PathBuf,
}

/// A size of the sweep: the scenario that flies that many drones.
struct Row {
    drones: usize,
    file: &'static str,
    /// The variant of the scenario's sweep to run, if it has several.
    only: Option<usize>,
}

/// The sizes of BENCHMARKS.md's table "How the cost grows": a team of 4 (the frontal
/// start of the static sweep), a team of 16, and 64 and 128 drones in teams of 8 that
/// merge into teams of 16 (the default sweep); also 32 drones of the same kind, the
/// size the Zenoh benchmarks run as processes.
const ROWS: [Row; 5] = [
    Row {
        drones: 4,
        file: "thesis-static.toml",
        only: Some(6),
    },
    Row {
        drones: 16,
        file: "thesis-sixteen.toml",
        only: None,
    },
    Row {
        drones: 32,
        file: "swarm-32.toml",
        only: None,
    },
    Row {
        drones: 64,
        file: "swarm-64.toml",
        only: None,
    },
    Row {
        drones: 128,
        file: "swarm-128.toml",
        only: None,
    },
];

/// The targets for one agent's iteration (µs): a team of 4 and a team of 16.
const ITERATION_TARGETS_US: [(usize, f64); 2] = [(4, 500.0), (16, 3000.0)];

/// Bytes of a child's standard error kept to explain its failure.
const STDERR_TAIL_BYTES: usize = 4096;
/// Lines of that tail shown in the error.
const STDERR_TAIL_LINES: usize = 15;

/// What `scale.json` holds: the sweep's settings and every size's runs and summary.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ScaleReport {
    pub scenarios: PathBuf,
    pub motion: String,
    /// Simulated seconds of every run, if not each scenario's own.
    pub duration_s: Option<f64>,
    pub runs_per_row: usize,
    pub rows: Vec<RowResult>,
}

/// One size: its scenario, every run's figures and their median and spread.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RowResult {
    pub drones: usize,
    pub scenario: PathBuf,
    pub only: Option<usize>,
    pub runs: Vec<RunFigures>,
    pub summary: RowSummary,
}

/// What one child run measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunFigures {
    /// The run's report directory (its `metrics.json`).
    pub report: PathBuf,
    /// From start to exit of the child process.
    pub wall_s: f64,
    /// The child's own peak resident memory (`wait4`'s `ru_maxrss`).
    pub peak_rss_bytes: u64,
    /// Simulated seconds the run covered.
    pub simulated_s: f64,
    pub agent_iterations: u64,
    pub iteration_median_us: f64,
    pub iteration_p99_us: f64,
    pub messages_per_agent_iteration: f64,
    pub bytes_per_agent_iteration: f64,
    pub wall_ms_per_simulated_s: f64,
}

/// Median and range of one figure over a size's runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    /// The spread of `values`; `None` if there are none.
    fn of(values: impl Iterator<Item = f64>) -> Option<Self> {
        let mut v: Vec<f64> = values.collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Some(Self {
            median,
            min: v[0],
            max: v[n - 1],
        })
    }
}

/// A size's figures over its runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RowSummary {
    pub iteration_median_us: Spread,
    pub iteration_p99_us: Spread,
    pub messages_per_agent_iteration: Spread,
    pub bytes_per_agent_iteration: Spread,
    pub wall_ms_per_simulated_s: Spread,
    pub peak_rss_mib: Spread,
    pub wall_s: Spread,
    pub simulated_s: Spread,
}

impl RowSummary {
    /// `None` without runs.
    fn of(runs: &[RunFigures]) -> Option<Self> {
        let spread = |f: fn(&RunFigures) -> f64| Spread::of(runs.iter().map(f));
        Some(Self {
            iteration_median_us: spread(|r| r.iteration_median_us)?,
            iteration_p99_us: spread(|r| r.iteration_p99_us)?,
            messages_per_agent_iteration: spread(|r| r.messages_per_agent_iteration)?,
            bytes_per_agent_iteration: spread(|r| r.bytes_per_agent_iteration)?,
            wall_ms_per_simulated_s: spread(|r| r.wall_ms_per_simulated_s)?,
            peak_rss_mib: spread(|r| r.peak_rss_bytes as f64 / MIB)?,
            wall_s: spread(|r| r.wall_s)?,
            simulated_s: spread(|r| r.simulated_s)?,
        })
    }
}

const MIB: f64 = 1024.0 * 1024.0;

/// The part of a run's `metrics.json` the sweep reads.
#[derive(Deserialize)]
struct MetricsFile {
    runs: Vec<RunMetricsView>,
}

#[derive(Deserialize)]
struct RunMetricsView {
    duration_s: f64,
    compute_us_per_agent_iteration: world::Percentiles,
    messages_per_agent_iteration: f64,
    bytes_per_agent_iteration: f64,
    agent_iterations: u64,
}

/// A size to run, checked before any run starts.
struct Planned {
    row: &'static Row,
    path: PathBuf,
}

pub fn run(args: &ScaleArgs) -> anyhow::Result<()> {
    let planned = plan(args)?;
    let dir = &args.report;
    let runs_dir = dir.join("runs");
    std::fs::create_dir_all(&runs_dir)
        .with_context(|| format!("cannot create {}", runs_dir.display()))?;
    let exe = std::env::current_exe().context("cannot find this program's executable")?;

    let mut rows = Vec::with_capacity(planned.len());
    for p in &planned {
        let mut runs = Vec::with_capacity(args.runs);
        for k in 1..=args.runs {
            let report = runs_dir.join(format!("{}-drones-{k}", p.row.drones));
            let figures = run_child(&exe, p, args.duration, &report)
                .with_context(|| format!("{} drones, run {k} of {}", p.row.drones, args.runs))?;
            eprintln!(
                "scale: {} drones, run {k}/{}: {:.2} s wall for {:.1} s simulated, {:.0} MiB",
                p.row.drones,
                args.runs,
                figures.wall_s,
                figures.simulated_s,
                figures.peak_rss_bytes as f64 / MIB
            );
            runs.push(figures);
        }
        let summary = RowSummary::of(&runs).context("no runs")?;
        rows.push(RowResult {
            drones: p.row.drones,
            scenario: p.path.clone(),
            only: p.row.only,
            runs,
            summary,
        });
    }
    let report = ScaleReport {
        scenarios: args.scenarios.clone(),
        motion: "kinematic".into(),
        duration_s: args.duration,
        runs_per_row: args.runs,
        rows,
    };

    let table = markdown(&report);
    let md_path = dir.join("scale.md");
    std::fs::write(&md_path, &table)
        .with_context(|| format!("cannot write {}", md_path.display()))?;
    let json_path = dir.join("scale.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    let svg_path = dir.join("scale.svg");
    plot(&svg_path, &report.rows)?;
    super::print_stdout(&format!(
        "{table}\nwritten: {}, {}, {}",
        md_path.display(),
        json_path.display(),
        svg_path.display()
    ))
}

/// The sizes to run, in increasing order, each scenario read and checked: it exists,
/// flies that many drones and has the variant the size runs.
fn plan(args: &ScaleArgs) -> anyhow::Result<Vec<Planned>> {
    if args.runs == 0 {
        bail!("--runs 0: every size needs at least one run");
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be a positive number of simulated seconds");
    }
    if args.drones.is_empty() {
        bail!("--drones: name at least one size");
    }
    let known: Vec<String> = ROWS.iter().map(|r| r.drones.to_string()).collect();
    let mut drones = args.drones.clone();
    drones.sort_unstable();
    drones.dedup();
    if !args.scenarios.is_dir() {
        bail!(
            "scenario directory {} not found (--scenarios)",
            args.scenarios.display()
        );
    }
    drones
        .into_iter()
        .map(|n| {
            let row = ROWS.iter().find(|r| r.drones == n).with_context(|| {
                format!(
                    "--drones {n}: no scenario of {n} drones; known sizes: {}",
                    known.join(", ")
                )
            })?;
            let path = args.scenarios.join(row.file);
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("cannot read scenario file {}", path.display()))?;
            let scenario = scenario::Scenario::from_toml_str(&text)
                .with_context(|| format!("{}", path.display()))?;
            if scenario.agents.len() != n {
                bail!(
                    "{}: {} drones, not the {n} of its size",
                    path.display(),
                    scenario.agents.len()
                );
            }
            let variants = scenario.variants().len();
            match row.only {
                Some(v) if v >= variants => bail!(
                    "{}: no variant {v} (it has {variants}) for the size of {n}",
                    path.display()
                ),
                None if variants != 1 => bail!(
                    "{}: {variants} variants, expected one for the size of {n}",
                    path.display()
                ),
                _ => {}
            }
            Ok(Planned { row, path })
        })
        .collect()
}

/// Runs one size once in a child process and reads what it measured.
fn run_child(
    exe: &Path,
    planned: &Planned,
    duration: Option<f64>,
    report: &Path,
) -> anyhow::Result<RunFigures> {
    let mut command = Command::new(exe);
    command.arg("run").arg(&planned.path);
    if let Some(v) = planned.row.only {
        command.arg("--only").arg(v.to_string());
    }
    command.args(["--no-plots", "--motion", "kinematic", "--report"]);
    command.arg(report);
    if let Some(d) = duration {
        command.arg("--duration").arg(d.to_string());
    }
    let shown = shown_command(&command);
    command
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());

    let started = Instant::now();
    let mut child = command
        .spawn()
        .with_context(|| format!("cannot start `{shown}`"))?;
    let stderr = child.stderr.take().context("the child's stderr")?;
    let tail = std::thread::spawn(move || read_tail(stderr, STDERR_TAIL_BYTES));
    let waited = wait_with_peak_rss(&child);
    let wall_s = started.elapsed().as_secs_f64();
    let tail = tail.join().unwrap_or_default();
    let (status, peak_rss_bytes) = waited.with_context(|| format!("waiting for `{shown}`"))?;
    if !status.success() {
        bail!(
            "`{shown}` failed ({status}); its stderr ends:\n{}",
            last_lines(&tail, STDERR_TAIL_LINES)
        );
    }

    let metrics_path = report.join("metrics.json");
    let text = std::fs::read_to_string(&metrics_path)
        .with_context(|| format!("cannot read {}", metrics_path.display()))?;
    let metrics: MetricsFile = serde_json::from_str(&text)
        .with_context(|| format!("{}: not the metrics of a run", metrics_path.display()))?;
    let [m] = metrics.runs.as_slice() else {
        bail!(
            "{}: {} runs, expected one",
            metrics_path.display(),
            metrics.runs.len()
        );
    };
    let compute = m.compute_us_per_agent_iteration;
    let (Some(median), Some(p99)) = (compute.median, compute.p99) else {
        bail!(
            "{}: no agent iteration measured (is the duration too short?)",
            metrics_path.display()
        );
    };
    if !m.duration_s.is_finite() || m.duration_s <= 0.0 {
        bail!("{}: no simulated time", metrics_path.display());
    }
    Ok(RunFigures {
        report: report.to_path_buf(),
        wall_s,
        peak_rss_bytes,
        simulated_s: m.duration_s,
        agent_iterations: m.agent_iterations,
        iteration_median_us: median,
        iteration_p99_us: p99,
        messages_per_agent_iteration: m.messages_per_agent_iteration,
        bytes_per_agent_iteration: m.bytes_per_agent_iteration,
        wall_ms_per_simulated_s: 1e3 * wall_s / m.duration_s,
    })
}

/// `swarm run FILE ...` as a shell would show it, for messages.
fn shown_command(command: &Command) -> String {
    let mut words = vec!["swarm".to_string()];
    words.extend(command.get_args().map(|a| a.to_string_lossy().into_owned()));
    words.join(" ")
}

/// Waits for `child` to end: its exit status and its own peak resident memory in bytes.
/// `Child::wait` reports no resource usage, and `getrusage(RUSAGE_CHILDREN)` gives the
/// largest of all children waited for so far, so this asks `wait4`, for which neither
/// `nix` nor `rustix` has a safe wrapper.
fn wait_with_peak_rss(child: &Child) -> std::io::Result<(ExitStatus, u64)> {
    let pid = libc::pid_t::try_from(child.id())
        .map_err(|_| std::io::Error::other("process id out of range"))?;
    let mut status: libc::c_int = 0;
    // SAFETY: `rusage` is plain integers (and `timeval`s of integers): all zeros is valid.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        // SAFETY: both pointers are to live locals of the types `wait4` writes. `pid` is
        // our own child, not yet reaped: `Child::wait`/`try_wait` are never called on it.
        let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
        if r == pid {
            break;
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
    // Linux reports kibibytes, macOS bytes.
    let unit: u64 = if cfg!(target_os = "macos") { 1 } else { 1024 };
    let max_rss = u64::try_from(usage.ru_maxrss).unwrap_or(0);
    Ok((ExitStatus::from_raw(status), max_rss.saturating_mul(unit)))
}

/// Everything `r` yields, keeping only the last `keep` bytes.
fn read_tail(mut r: impl Read, keep: usize) -> Vec<u8> {
    let mut tail = Vec::with_capacity(2 * keep);
    let mut buf = [0u8; 4096];
    loop {
        match r.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                tail.extend_from_slice(&buf[..n]);
                if tail.len() > 2 * keep {
                    tail.drain(..tail.len() - keep);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    if tail.len() > keep {
        tail.drain(..tail.len() - keep);
    }
    tail
}

/// The last `n` lines of `bytes`, indented, or a note that there were none.
fn last_lines(bytes: &[u8], n: usize) -> String {
    let text = String::from_utf8_lossy(bytes);
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    if lines.is_empty() {
        return "  (nothing)".into();
    }
    let from = lines.len().saturating_sub(n);
    lines[from..]
        .iter()
        .map(|l| format!("  {l}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The table of BENCHMARKS.md's section "How the cost grows", with a line on how it
/// was measured.
fn markdown(report: &ScaleReport) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| drones | scenario | one agent's iteration, median / p99 (µs) | messages, bytes per \
         agent iteration | wall per simulated second | peak memory |"
    );
    let _ = writeln!(out, "| ---: | --- | ---: | ---: | ---: | ---: |");
    for row in &report.rows {
        let s = &row.summary;
        let name = row.scenario.file_stem().map_or_else(
            || row.scenario.display().to_string(),
            |f| f.to_string_lossy().into_owned(),
        );
        let scenario = match row.only {
            Some(v) => format!("`{name} --only {v}`"),
            None => format!("`{name}`"),
        };
        let wall_decimals = if s.wall_ms_per_simulated_s.median < 10.0 {
            1
        } else {
            0
        };
        let mib_decimals = if s.peak_rss_mib.median < 10.0 { 1 } else { 0 };
        let _ = writeln!(
            out,
            "| {} | {scenario} | {} / {} | {}, {} | {} ms | {} MiB |",
            row.drones,
            spread(&s.iteration_median_us, 0, false),
            spread(&s.iteration_p99_us, 0, false),
            spread(&s.messages_per_agent_iteration, 1, false),
            spread(&s.bytes_per_agent_iteration, 0, true),
            spread(&s.wall_ms_per_simulated_s, wall_decimals, false),
            spread(&s.peak_rss_mib, mib_decimals, false),
        );
    }
    let duration = report.duration_s.map_or_else(
        || "each scenario's duration".to_string(),
        |d| format!("{d} s simulated"),
    );
    let _ = writeln!(
        out,
        "\n{} run(s) per size, {}, {duration}, one at a time, each a child process \
         (`swarm run FILE --no-plots`); median (min-max) where the runs differ; wall time \
         and peak memory are the child's own.",
        report.runs_per_row, report.motion
    );
    out
}

/// `2154 (2125-2224)`: the median and, where the runs differ at this precision, the range.
fn spread(s: &Spread, decimals: usize, grouped: bool) -> String {
    let f = |v: f64| number(v, decimals, grouped);
    let (median, min, max) = (f(s.median), f(s.min), f(s.max));
    if min == max {
        median
    } else {
        format!("{median} ({min}-{max})")
    }
}

/// `v` with `decimals` decimals (trailing zeros dropped) and, if `grouped`, its
/// thousands set apart by spaces (`40 135`).
fn number(v: f64, decimals: usize, grouped: bool) -> String {
    let mut text = format!("{v:.decimals$}");
    if text.contains('.') {
        text = text.trim_end_matches('0').trim_end_matches('.').to_string();
    }
    if !grouped {
        return text;
    }
    let (int, frac) = text.split_once('.').unwrap_or((&text, ""));
    let (sign, digits) = int.strip_prefix('-').map_or(("", int), |d| ("-", d));
    let mut out = String::from(sign);
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(' ');
        }
        out.push(c);
    }
    if !frac.is_empty() {
        out.push('.');
        out.push_str(frac);
    }
    out
}

// The plot, in the report crate's style: its font and Tableau colours.
use report::{FONT, PALETTE};
const BLUE_T: RGBColor = PALETTE[0];
const ORANGE_T: RGBColor = PALETTE[1];
const GREEN_T: RGBColor = PALETTE[2];
const RED_T: RGBColor = PALETTE[3];
const GREY_T: RGBColor = PALETTE[7];
const PANEL_PX: (u32, u32) = (520, 470);
const TITLE_PX: u32 = 34;

/// A measured figure against the number of drones: medians joined, min-max as bars.
struct Series {
    label: String,
    colour: RGBColor,
    points: Vec<(f64, Spread)>,
}

/// A reference value at one size (a target), drawn as a short bar.
struct Mark {
    x: f64,
    y: f64,
    label: String,
}

/// A dashed reference line.
struct Guide {
    label: String,
    points: Vec<(f64, f64)>,
}

/// One chart of the figure, log-log against the number of drones.
struct Panel {
    caption: &'static str,
    y_desc: &'static str,
    series: Vec<Series>,
    marks: Vec<Mark>,
    marks_legend: String,
    guides: Vec<Guide>,
}

/// Writes the three panels side by side into one SVG.
fn plot(path: &Path, rows: &[RowResult]) -> anyhow::Result<()> {
    let drones: Vec<f64> = rows.iter().map(|r| r.drones as f64).collect();
    let (x0, x1) = x_range(&drones);
    let series = |label: &str, colour: RGBColor, f: fn(&RowSummary) -> Spread| Series {
        label: label.into(),
        colour,
        points: rows
            .iter()
            .map(|r| (r.drones as f64, f(&r.summary)))
            .collect(),
    };
    let iteration = Panel {
        caption: "one agent's iteration",
        y_desc: "iteration [µs]",
        series: vec![
            series("median", BLUE_T, |s| s.iteration_median_us),
            series("p99", ORANGE_T, |s| s.iteration_p99_us),
        ],
        marks: ITERATION_TARGETS_US
            .iter()
            .filter(|(n, _)| (x0..=x1).contains(&(*n as f64)))
            .map(|&(n, us)| Mark {
                x: n as f64,
                y: us,
                label: format!("{} ms", us / 1e3),
            })
            .collect(),
        marks_legend: "target of the median (team of 4, of 16)".into(),
        guides: Vec::new(),
    };
    // Linear growth: the smallest size's wall time scaled by the number of drones.
    let linear = rows.first().map(|r| {
        let (n, y) = (r.drones as f64, r.summary.wall_ms_per_simulated_s.median);
        Guide {
            label: format!("slope 1 through {} drones (linear)", r.drones),
            points: vec![(x0, y * x0 / n), (x1, y * x1 / n)],
        }
    });
    let wall = Panel {
        caption: "wall time per simulated second",
        y_desc: "wall per simulated second [ms]",
        series: vec![series("measured", GREEN_T, |s| s.wall_ms_per_simulated_s)],
        marks: Vec::new(),
        marks_legend: String::new(),
        guides: linear.into_iter().collect(),
    };
    let bytes = Panel {
        caption: "radio traffic of one agent",
        y_desc: "bytes per agent iteration [B]",
        series: vec![series("bytes sent", BLUE_T, |s| {
            s.bytes_per_agent_iteration
        })],
        marks: Vec::new(),
        marks_legend: String::new(),
        guides: Vec::new(),
    };
    let panels = [iteration, wall, bytes];

    let size = (PANEL_PX.0 * panels.len() as u32, PANEL_PX.1 + TITLE_PX);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        let drawn = (|| -> Result<(), String> {
            root.fill(&WHITE).map_err(err)?;
            let (top, rest) = root.split_vertically(TITLE_PX);
            top.titled(
                "Cost against the number of drones (kinematic; median of the runs, bars min-max)",
                (FONT, 17),
            )
            .map_err(err)?;
            for (area, panel) in rest.split_evenly((1, panels.len())).iter().zip(&panels) {
                draw_panel(area, panel, &drones, (x0, x1))?;
            }
            root.present().map_err(err)
        })();
        drawn.map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", path.display()))?;
    }
    std::fs::write(path, svg).with_context(|| format!("cannot write {}", path.display()))
}

fn draw_panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    panel: &Panel,
    drones: &[f64],
    (x0, x1): (f64, f64),
) -> Result<(), String> {
    let values = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().flat_map(|(_, p)| [p.min, p.max]))
        .chain(panel.marks.iter().map(|m| m.y))
        .chain(
            panel
                .guides
                .iter()
                .flat_map(|g| g.points.iter().map(|p| p.1)),
        );
    let (y0, y1) = y_range(values);
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .caption(panel.caption, (FONT, 15))
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (x0..x1).log_scale().with_key_points(drones.to_vec()),
            (y0..y1).log_scale().with_key_points(log_ticks(y0, y1)),
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("drones")
        .y_desc(panel.y_desc)
        .x_label_formatter(&|x| number(*x, 0, false))
        .y_label_formatter(&|y| number(*y, 2, false))
        .label_style((FONT, 13))
        .draw()
        .map_err(err)?;
    for s in &panel.series {
        let style = s.colour.stroke_width(2);
        chart
            .draw_series(LineSeries::new(
                s.points.iter().map(|(x, p)| (*x, p.median)),
                style,
            ))
            .map_err(err)?
            .label(s.label.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], style));
        chart
            .draw_series(
                s.points
                    .iter()
                    .map(|(x, p)| Circle::new((*x, p.median), 3, s.colour.filled())),
            )
            .map_err(err)?;
        chart
            .draw_series(
                s.points
                    .iter()
                    .filter(|(_, p)| p.max > p.min)
                    .map(|(x, p)| PathElement::new([(*x, p.min), (*x, p.max)], s.colour)),
            )
            .map_err(err)?;
    }
    for g in &panel.guides {
        let style = GREY_T.stroke_width(1);
        chart
            .draw_series(DashedLineSeries::new(g.points.iter().copied(), 6, 4, style))
            .map_err(err)?
            .label(g.label.as_str())
            .legend(move |(x, y)| DashedPathElement::new([(x, y), (x + 16, y)], 4, 3, style));
    }
    if !panel.marks.is_empty() {
        let style = RED_T.stroke_width(3);
        // A bar a quarter of an octave either side of its size.
        let half = 2f64.powf(0.25);
        chart
            .draw_series(
                panel
                    .marks
                    .iter()
                    .map(|m| PathElement::new([(m.x / half, m.y), (m.x * half, m.y)], style)),
            )
            .map_err(err)?
            .label(panel.marks_legend.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], style));
        chart
            .draw_series(panel.marks.iter().map(|m| {
                Text::new(
                    m.label.clone(),
                    (m.x * half, m.y),
                    (FONT, 12).into_font().color(&RED_T),
                )
            }))
            .map_err(err)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 12))
        .draw()
        .map_err(err)
}

/// The drones' axis: the sizes with room either side.
fn x_range(drones: &[f64]) -> (f64, f64) {
    let lo = drones.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = drones.iter().copied().fold(0.0, f64::max);
    if lo.is_finite() && hi > 0.0 {
        (lo / 1.5, hi * 1.5)
    } else {
        (1.0, 256.0)
    }
}

/// A log axis holding every positive value with room above for the legend.
fn y_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo.is_finite() && hi > 0.0 {
        (lo / 1.5, hi * 4.0)
    } else {
        (1.0, 10.0)
    }
}

/// Ticks 1, 2, 5 times the powers of ten within `[lo, hi]`.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let mut ticks = Vec::new();
    let mut decade = 10f64.powf(lo.log10().floor());
    while decade <= hi {
        for m in [1.0, 2.0, 5.0] {
            let t = m * decade;
            if (lo..=hi).contains(&t) {
                ticks.push(t);
            }
        }
        decade *= 10.0;
    }
    ticks
}

/// A drawing error as text (plotters' errors borrow the backend).
fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}
