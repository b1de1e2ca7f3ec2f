//! What every figure shares: team colours, the equal-aspect map frame, drawing errors.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use sim::trace::TraceRow;

use crate::ReportError;

/// Tableau 10: distinct on screen and in print.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of a robot no team claims (crashed, or unknown to a snapshot).
pub const NO_TEAM: RGBColor = RGBColor(160, 160, 160);
pub const OBSTACLE: RGBColor = RGBColor(90, 90, 90);
pub const FONT: &str = "sans-serif";

/// Teams of a run in the order they first appear in its trace, with their members:
/// the first team is `T1`, and has the first colour, in every figure of the run.
pub struct Teams {
    order: BTreeMap<u64, usize>,
    members: Vec<Vec<u32>>,
}

impl Teams {
    pub fn of_trace(trace: &[TraceRow]) -> Self {
        let mut order = BTreeMap::new();
        let mut members: Vec<Vec<u32>> = Vec::new();
        for r in trace.iter().filter(|r| !r.crashed) {
            let n = order.len();
            let i = *order.entry(r.team).or_insert(n);
            if i == members.len() {
                members.push(Vec::new());
            }
            if !members[i].contains(&r.agent) {
                members[i].push(r.agent);
                members[i].sort_unstable();
            }
        }
        Self { order, members }
    }

    /// The colour of team `team`; a team the trace never shows gets none of the palette.
    pub fn colour(&self, team: u64) -> RGBColor {
        self.order
            .get(&team)
            .map_or(NO_TEAM, |&i| PALETTE[i % PALETTE.len()])
    }

    /// `T3` for the third team to appear.
    pub fn name(&self, team: u64) -> String {
        self.order
            .get(&team)
            .map_or_else(|| format!("team {team:x}"), |i| format!("T{}", i + 1))
    }

    /// `T3 {0, 1}`: the name and every agent ever seen in the team.
    pub fn legend(&self, team: u64) -> String {
        let members = self.order.get(&team).map_or(&[][..], |&i| &self.members[i]);
        let list: Vec<String> = members.iter().map(u32::to_string).collect();
        format!("{} {{{}}}", self.name(team), list.join(", "))
    }

    /// Team ids in order of appearance.
    pub fn ids(&self) -> Vec<u64> {
        let mut ids: Vec<(usize, u64)> = self.order.iter().map(|(&t, &i)| (i, t)).collect();
        ids.sort_unstable();
        ids.into_iter().map(|(_, t)| t).collect()
    }
}

/// Pixels around a chart's plotting area.
pub const TITLE_PX: u32 = 34;
pub const MARGIN_PX: u32 = 12;
pub const X_LABELS_PX: u32 = 42;
pub const Y_LABELS_PX: u32 = 58;
/// The plotting area of a map is this wide.
const MAP_WIDTH_PX: u32 = 820;
const MAP_MIN_HEIGHT_PX: u32 = 220;
const MAP_MAX_HEIGHT_PX: u32 = 820;

/// A map's ranges grown so that a metre is as long on both axes, and the image size.
pub struct MapFrame {
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub size: (u32, u32),
}

impl MapFrame {
    /// The frame showing `[x.0, x.1] x [y.0, y.1]` (grown by `pad` m) at equal scale.
    pub fn new(x: (f64, f64), y: (f64, f64), pad: f64) -> Self {
        let (mut x, mut y) = ((x.0 - pad, x.1 + pad), (y.0 - pad, y.1 + pad));
        let (dx, dy) = ((x.1 - x.0).max(1e-3), (y.1 - y.0).max(1e-3));
        let w = f64::from(MAP_WIDTH_PX);
        let mut h = w * dy / dx;
        if h > f64::from(MAP_MAX_HEIGHT_PX) {
            h = f64::from(MAP_MAX_HEIGHT_PX);
            x = grown(x, dy * w / h);
        } else if h < f64::from(MAP_MIN_HEIGHT_PX) {
            h = f64::from(MAP_MIN_HEIGHT_PX);
            y = grown(y, dx * h / w);
        }
        let h = h.round() as u32;
        let size = (
            MAP_WIDTH_PX + Y_LABELS_PX + 2 * MARGIN_PX,
            h + TITLE_PX + X_LABELS_PX + 2 * MARGIN_PX,
        );
        Self { x, y, size }
    }
}

/// `range` grown about its middle to `length`.
fn grown(range: (f64, f64), length: f64) -> (f64, f64) {
    let mid = 0.5 * (range.0 + range.1);
    (mid - 0.5 * length, mid + 0.5 * length)
}

/// The bounds of some points, `None` if there are none.
pub fn bounds(points: impl IntoIterator<Item = (f64, f64)>) -> Option<((f64, f64), (f64, f64))> {
    points.into_iter().fold(None, |acc, (x, y)| {
        Some(match acc {
            None => ((x, x), (y, y)),
            Some(((x0, x1), (y0, y1))) => ((x0.min(x), x1.max(x)), (y0.min(y), y1.max(y))),
        })
    })
}

/// Writes a title above a chart and gives the area below it.
pub fn titled<'b>(
    root: &DrawingArea<SVGBackend<'b>, Shift>,
    title: &str,
) -> Result<DrawingArea<SVGBackend<'b>, Shift>, String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (top, rest) = root.split_vertically(TITLE_PX);
    top.titled(title, (FONT, 17)).map_err(|e| e.to_string())?;
    Ok(rest)
}

/// Renders `draw` into an SVG of `size` and writes it to `path`.
pub fn write_svg(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<(), ReportError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw(&root)
            .and_then(|()| root.present().map_err(|e| e.to_string()))
            .map_err(|message| ReportError::Draw {
                path: path.to_path_buf(),
                message,
            })?;
    }
    std::fs::write(path, svg).map_err(|source| ReportError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// A drawing error as text (plotters' errors borrow the backend).
pub fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}
