//! `swarm run` writes a report and `swarm report` renders it again: the figures are
//! well-formed SVG with what they must show, checked against the run's own files.

mod common;

use common::{read, svg_texts as texts};

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use report::projection::{Plane, region_polygon};
use sim::snapshots::{Snapshot, SnapshotKind};

const SCENARIO: &str = "configs/scenarios/thesis-static.toml";
/// The frontal start that splits and merges again (thesis Figures 5-2 to 5-4).
const FRONTAL: &str = "6";
const LABEL: &str = "06-gdofcr";

fn swarm(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_swarm"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .arg(dir)
        .output()
        .expect("swarm runs")
}

fn tempdir(name: &str) -> PathBuf {
    common::tempdir("report", name)
}

/// A run of the frontal start into a fresh directory.
fn frontal_run(name: &str) -> PathBuf {
    let dir = tempdir(name);
    let out = swarm(&["run", SCENARIO, "--only", FRONTAL, "--report"], &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir
}

/// Every agent's trace rows, `(x, y, z)` in time order, from the run's CSV.
fn trace(dir: &Path) -> BTreeMap<u32, Vec<[f64; 3]>> {
    let file = std::fs::File::open(dir.join(format!("trace-{LABEL}.csv"))).expect("trace");
    let mut out: BTreeMap<u32, Vec<[f64; 3]>> = BTreeMap::new();
    for r in sim::trace::read_csv(file).expect("trace parses") {
        out.entry(r.agent)
            .or_default()
            .push([r.position.x, r.position.y, r.position.z]);
    }
    out
}

/// The points of every `<polyline>` with more than two points (axes, ticks and grid
/// lines are two-point lines).
fn paths(svg: &str) -> Vec<Vec<(f64, f64)>> {
    let doc = roxmltree::Document::parse(svg).expect("well-formed SVG");
    doc.descendants()
        .filter(|n| n.has_tag_name("polyline"))
        .map(|n| {
            n.attribute("points")
                .unwrap_or("")
                .split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').expect("x,y");
                    (x.parse().expect("x"), y.parse().expect("y"))
                })
                .collect::<Vec<(f64, f64)>>()
        })
        .filter(|p| p.len() > 2)
        .collect()
}

#[test]
fn every_figure_is_well_formed_svg_and_the_page_links_them_all() {
    let dir = frontal_run("wellformed");
    let index = read(&dir.join("index.html"));
    let mut svgs = 0;
    for entry in std::fs::read_dir(&dir).expect("dir") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "svg") {
            let text = read(&path);
            let doc = roxmltree::Document::parse(&text)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(doc.root_element().tag_name().name(), "svg");
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            assert!(
                index.contains(&format!("src=\"{name}\"")),
                "{name} not on the page"
            );
            svgs += 1;
        }
    }
    // Top, side, timeline, distances, and one snapshot per distinct split and merge.
    let metrics: serde_json::Value =
        serde_json::from_str(&read(&dir.join("metrics.json"))).unwrap();
    let run = &metrics["runs"][0];
    let events = run["splits"].as_u64().unwrap() + run["merges"].as_u64().unwrap();
    assert!(events >= 2, "the frontal start splits and merges: {run}");
    assert_eq!(svgs as u64, 4 + events);
    for linked in [
        "metrics.json",
        "events-06-gdofcr.json",
        "trace-06-gdofcr.csv",
    ] {
        assert!(index.contains(&format!("href=\"{linked}\"")), "{linked}");
    }
}

#[test]
fn the_trajectory_views_draw_one_path_per_robot_through_all_its_samples() {
    let dir = frontal_run("paths");
    let trace = trace(&dir);
    for (view, plane) in [("top", Plane::Xy), ("side", Plane::Xz)] {
        let svg = read(&dir.join(format!("{view}-{LABEL}.svg")));
        let drawn = paths(&svg);
        assert_eq!(drawn.len(), trace.len(), "{view}: one path per robot");
        // Each path has one point per sample of its robot, and the pixels are an
        // affine image of the metres with one scale on both axes (y flipped).
        let mut scales = Vec::new();
        for (path, rows) in drawn.iter().zip(trace.values()) {
            assert_eq!(path.len(), rows.len(), "{view}");
            let project = |p: &[f64; 3]| {
                let v = geom::Vec3::new(p[0], p[1], p[2]);
                plane.project(&v)
            };
            let (a, b) = (project(&rows[0]), project(rows.last().unwrap()));
            let (pa, pb) = (path[0], *path.last().unwrap());
            if (b.0 - a.0).abs() > 1.0 {
                scales.push((pb.0 - pa.0) / (b.0 - a.0));
            }
            if (b.1 - a.1).abs() > 1.0 {
                scales.push(-(pb.1 - pa.1) / (b.1 - a.1));
            }
        }
        let (lo, hi) = scales.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), s| {
            (lo.min(*s), hi.max(*s))
        });
        assert!(lo > 0.0 && hi / lo < 1.03, "{view}: px per m {scales:?}");
    }
}

#[test]
fn every_split_and_merge_has_a_snapshot_whose_targets_lie_in_their_region() {
    let dir = frontal_run("snapshots");
    let events: serde_json::Value =
        serde_json::from_str(&read(&dir.join(format!("events-{LABEL}.json")))).expect("events");
    let mut expected = BTreeSet::new();
    for e in events.as_array().expect("a list") {
        let time = e["time"].as_f64().expect("time");
        if let Some(s) = e["event"].get("Split") {
            let mut into: Vec<u64> = serde_json::from_value(s["into"].clone()).unwrap();
            into.sort_unstable();
            expected.insert(("split", (time * 1e6).round() as i64, into));
        }
        if let Some(m) = e["event"].get("Merged") {
            expected.insert((
                "merge",
                (time * 1e6).round() as i64,
                vec![m["into"].as_u64().unwrap()],
            ));
        }
    }
    assert!(
        expected.iter().any(|e| e.0 == "split"),
        "the frontal start splits"
    );
    assert!(expected.iter().any(|e| e.0 == "merge"), "and merges again");

    let snapshots: Vec<Snapshot> =
        serde_json::from_str(&read(&dir.join(format!("snapshots-{LABEL}.json")))).expect("parses");
    let got: BTreeSet<_> = snapshots
        .iter()
        .map(|s| {
            let kind = match s.kind {
                SnapshotKind::Split => "split",
                SnapshotKind::Merge => "merge",
            };
            (kind, (s.time * 1e6).round() as i64, s.into.clone())
        })
        .collect();
    assert_eq!(got, expected);
    let scenario = read(&dir.join("scenario.toml"));
    let scenario = scenario::Scenario::from_toml_str(&scenario).expect("scenario copy");
    let w = scenario.workspace.expect("thesis-static has a workspace");
    for (i, s) in snapshots.iter().enumerate() {
        assert!(dir.join(format!("snapshot-{LABEL}-{i:02}.svg")).exists());
        for team in s.teams.iter().filter(|t| !t.before) {
            assert_eq!(team.regions.len(), team.members.len(), "every member's P_i");
            let polygon = region_polygon(
                team.regions.iter().flat_map(|r| &r.rows),
                s.tau,
                w.min,
                w.max,
                Plane::Xy,
            );
            for m in &team.members {
                let robot = s.robots.iter().find(|r| r.agent == *m).expect("robot");
                let t = robot.target.expect("a target");
                assert!(
                    inside(&polygon, (t[0], t[1])),
                    "target of {m} at {t:?} outside P^k"
                );
            }
        }
    }
}

/// Whether `p` is in the counter-clockwise convex polygon (1 mm tolerance).
fn inside(polygon: &[(f64, f64)], p: (f64, f64)) -> bool {
    let n = polygon.len();
    n >= 3
        && (0..n).all(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            let cross = (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0);
            cross / ((b.0 - a.0).hypot(b.1 - a.1)) >= -1e-3
        })
}

#[test]
fn the_timeline_names_every_agent() {
    let dir = frontal_run("timeline");
    let labels = texts(&read(&dir.join(format!("timeline-{LABEL}.svg"))));
    for agent in trace(&dir).keys() {
        assert!(
            labels.contains(&format!("agent {agent}")),
            "agent {agent}: {labels:?}"
        );
    }
}

#[test]
fn swarm_report_renders_the_same_files_again() {
    let dir = frontal_run("again");
    let rendered = |dir: &Path| -> BTreeMap<String, String> {
        std::fs::read_dir(dir)
            .expect("dir")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|e| e == "svg" || e == "html"))
            .map(|p| {
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    read(&p),
                )
            })
            .collect()
    };
    let first = rendered(&dir);
    for name in first.keys() {
        std::fs::remove_file(dir.join(name)).expect("remove");
    }
    let out = swarm(&["report"], &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(rendered(&dir), first);
}

#[test]
fn a_missing_or_corrupt_trace_is_an_error_that_names_the_file() {
    let dir = frontal_run("corrupt");
    let trace = dir.join(format!("trace-{LABEL}.csv"));
    let text = read(&trace);
    // A row cut short in the middle of the file.
    let cut: String = text.lines().take(20).collect::<Vec<_>>().join("\n") + "\n0.5,1,2\n";
    std::fs::write(&trace, cut).expect("write");
    let out = swarm(&["report"], &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("trace-06-gdofcr.csv") && err.contains("row 20"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    std::fs::remove_file(&trace).expect("remove");
    let out = swarm(&["report"], &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("cannot read") && err.contains("trace-06-gdofcr.csv"),
        "{err}"
    );

    let out = swarm(&["report"], &dir.join("nothing-here"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("scenario.toml"), "{err}");
}
