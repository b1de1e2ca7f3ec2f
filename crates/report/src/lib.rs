//! Renders a run's directory into figures and a page: what `swarm run` wrote (the
//! scenario copy, `metrics.json`, and per variant the trace, the events and the
//! snapshots at splits and merges) becomes, per variant, the top and side views of the
//! trajectories, a snapshot figure per split and merge, the team timeline and the
//! distances, all SVG (plotters), and `index.html` linking them.
//!
//! Everything is read from the directory alone, so `swarm report DIR` renders a run
//! again without running it. It runs nothing and changes none of the run's files.

mod distances;
mod error;
pub mod load;
mod page;
pub mod projection;
mod style;
mod timeline;
mod views;

/// The font and colours of every figure, for other plots of the project.
pub use style::{FONT, PALETTE};

use std::path::{Path, PathBuf};

pub use distances::{min_distances, tracking_errors};
pub use error::ReportError;
pub use load::RunDir;
pub use timeline::team_events;

use crate::page::VariantFigures;
use crate::projection::Plane;
use crate::style::Teams;

/// The page of a report.
pub const INDEX_FILE: &str = "index.html";

/// What a rendering wrote, every path inside the run's directory.
#[derive(Debug, Clone)]
pub struct Rendered {
    pub index: PathBuf,
    pub figures: Vec<PathBuf>,
}

/// Reads `dir` and renders it (module doc).
pub fn render(dir: &Path) -> Result<Rendered, ReportError> {
    render_run(&RunDir::read(dir)?)
}

/// Renders a run's directory that has been read.
pub fn render_run(run: &RunDir) -> Result<Rendered, ReportError> {
    let mut figures = Vec::new();
    let mut pages = Vec::new();
    for v in &run.runs {
        let label = &v.label;
        let teams = Teams::of_trace(&v.trace);
        let file = |kind: &str| format!("{kind}-{label}.svg");
        let f = VariantFigures {
            label: label.clone(),
            top: file("top"),
            side: file("side"),
            timeline: file("timeline"),
            distances: file("distances"),
            snapshots: Vec::new(),
            recorded_snapshots: v.snapshots.is_some(),
        };
        let name = &run.scenario.name;
        let path = run.dir.join(&f.top);
        views::trajectories(
            &path,
            run,
            &v.trace,
            &teams,
            &format!("{name} {label}: top view"),
            Plane::Xy,
        )?;
        figures.push(path);
        let path = run.dir.join(&f.side);
        views::trajectories(
            &path,
            run,
            &v.trace,
            &teams,
            &format!("{name} {label}: side view"),
            Plane::Xz,
        )?;
        figures.push(path);
        let path = run.dir.join(&f.timeline);
        timeline::timeline(
            &path,
            &v.trace,
            &v.events,
            &teams,
            &format!("{name} {label}: teams over time"),
        )?;
        figures.push(path);
        let path = run.dir.join(&f.distances);
        distances::distances(
            &path,
            &v.trace,
            &run.scenario,
            &teams,
            &format!("{name} {label}: distances"),
        )?;
        figures.push(path);
        let mut f = f;
        for (i, snap) in v.snapshots.iter().flatten().enumerate() {
            let name = format!("snapshot-{label}-{i:02}.svg");
            let path = run.dir.join(&name);
            views::snapshot(&path, run, snap, &teams, run.scenario.robot.radius)?;
            figures.push(path);
            f.snapshots.push((name, snap.clone()));
        }
        pages.push(f);
    }
    let index = run.dir.join(INDEX_FILE);
    std::fs::write(&index, page::index(run, &pages)).map_err(|source| ReportError::Write {
        path: index.clone(),
        source,
    })?;
    Ok(Rendered { index, figures })
}
