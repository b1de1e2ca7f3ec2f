//! `swarm scale` on the two small sizes, three simulated seconds each: the JSON, the
//! table and the plot it writes, checked against the runs' own `metrics.json`, and its
//! refusal of bad input.

mod common;

use common::{read, svg_texts as texts};

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn swarm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_swarm"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .expect("swarm runs")
}

fn tempdir(name: &str) -> PathBuf {
    common::tempdir("scale", name)
}

fn number(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

#[test]
fn scale_runs_the_small_sizes_and_writes_table_json_and_plot() {
    let dir = tempdir("small");
    let dir_arg = dir.to_str().expect("utf-8 temp dir");
    let out = swarm(&[
        "scale",
        "--drones",
        "16,4",
        "--runs",
        "1",
        "--duration",
        "3",
        "--report",
        dir_arg,
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let report: Value = serde_json::from_str(&read(&dir.join("scale.json"))).expect("JSON");
    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2, "{report}");
    // In increasing size, whatever the order asked.
    assert_eq!(rows[0]["drones"], 4);
    assert_eq!(rows[1]["drones"], 16);
    for row in rows {
        let runs = row["runs"].as_array().expect("runs");
        assert_eq!(runs.len(), 1);
        let run = &runs[0];
        for key in [
            "wall_s",
            "peak_rss_bytes",
            "simulated_s",
            "agent_iterations",
            "iteration_median_us",
            "iteration_p99_us",
            "messages_per_agent_iteration",
            "bytes_per_agent_iteration",
            "wall_ms_per_simulated_s",
        ] {
            let v = number(run, key);
            assert!(v.is_finite() && v > 0.0, "{key} = {v} in {run}");
        }
        assert!(number(run, "iteration_p99_us") >= number(run, "iteration_median_us"));
        assert!((number(run, "simulated_s") - 3.0).abs() < 1e-6, "{run}");
        let derived = 1e3 * number(run, "wall_s") / number(run, "simulated_s");
        assert!((number(run, "wall_ms_per_simulated_s") - derived).abs() < 1e-9 * derived);
        // A child of at least a few MiB: ru_maxrss read in the right unit.
        assert!(
            number(run, "peak_rss_bytes") > 4.0 * 1024.0 * 1024.0,
            "{run}"
        );

        // The figures are the child run's own metrics.
        let metrics_path =
            PathBuf::from(run["report"].as_str().expect("report dir")).join("metrics.json");
        let metrics: Value = serde_json::from_str(&read(&metrics_path)).expect("metrics");
        let m = &metrics["runs"][0];
        assert_eq!(m["duration_s"].as_f64(), Some(3.0));
        assert_eq!(
            run["bytes_per_agent_iteration"],
            m["bytes_per_agent_iteration"]
        );
        assert_eq!(
            run["iteration_median_us"],
            m["compute_us_per_agent_iteration"]["median"]
        );
        assert_eq!(
            run["iteration_p99_us"],
            m["compute_us_per_agent_iteration"]["p99"]
        );
        assert_eq!(run["agent_iterations"], m["agent_iterations"]);
        // One run: its median is itself.
        let s = &row["summary"]["bytes_per_agent_iteration"];
        assert_eq!(s["median"], run["bytes_per_agent_iteration"]);
        assert_eq!(s["min"], s["max"]);
    }
    // A team of sixteen floods every agent's rounds to more neighbours than a team of 4.
    let bytes = |i: usize| number(&rows[i]["runs"][0], "bytes_per_agent_iteration");
    assert!(bytes(1) > bytes(0), "{} vs {}", bytes(1), bytes(0));

    let table = read(&dir.join("scale.md"));
    assert!(
        table.contains(
            "| drones | scenario | one agent's iteration, median / p99 (µs) | messages, \
             bytes per agent iteration | wall per simulated second | peak memory |"
        ),
        "{table}"
    );
    let lines: Vec<&str> = table.lines().collect();
    let body: Vec<&str> = lines
        .iter()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .copied()
        .collect();
    assert_eq!(body.len(), 2, "{table}");
    assert!(
        body[0].starts_with("| 4 | `thesis-static --only 6` |"),
        "{table}"
    );
    assert!(body[1].starts_with("| 16 | `thesis-sixteen` |"), "{table}");
    assert!(stdout.contains(body[1]), "the table is printed: {stdout}");

    let svg = read(&dir.join("scale.svg"));
    assert!(
        svg.trim_start().starts_with("<svg"),
        "{}",
        &svg[..80.min(svg.len())]
    );
    let texts = texts(&svg);
    for label in [
        "drones",
        "iteration [µs]",
        "wall per simulated second [ms]",
        "bytes per agent iteration [B]",
        "median",
        "p99",
        "0.5 ms",
        "3 ms",
        "slope 1 through 4 drones (linear)",
    ] {
        assert!(texts.contains(label), "no {label:?} in the plot: {texts:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn scale_refuses_bad_input_naming_it() {
    let dir = tempdir("bad");
    let dir_arg = dir.to_str().expect("utf-8 temp dir");
    let empty = tempdir("empty-scenarios");
    let empty_arg = empty.to_str().expect("utf-8 temp dir");
    let missing_file = format!("{empty_arg}/thesis-static.toml");
    let cases: [(&[&str], &str); 4] = [
        (&["--runs", "0"], "--runs 0"),
        (
            &["--scenarios", "configs/no-such-dir"],
            "configs/no-such-dir",
        ),
        (&["--scenarios", empty_arg], &missing_file),
        (&["--drones", "5"], "--drones 5"),
    ];
    for (args, named) in cases {
        let mut all = vec!["scale", "--report", dir_arg, "--duration", "1"];
        all.extend_from_slice(args);
        let out = swarm(&all);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(named), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
    // Nothing ran.
    assert!(!dir.join("runs").exists());
    assert!(!dir.join("scale.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&empty);
}

#[test]
fn a_failing_run_is_reported_with_its_status_and_stderr() {
    let dir = tempdir("failing");
    // A file where the run's report directory must go: the child cannot create it.
    std::fs::create_dir_all(dir.join("runs")).expect("runs dir");
    std::fs::write(dir.join("runs/4-drones-1"), "in the way").expect("blocker");
    let dir_arg = dir.to_str().expect("utf-8 temp dir");
    let out = swarm(&[
        "scale",
        "--drones",
        "4",
        "--runs",
        "1",
        "--duration",
        "1",
        "--report",
        dir_arg,
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("4 drones, run 1 of 1"), "{stderr}");
    assert!(stderr.contains("exit status: 1"), "{stderr}");
    // The child's own message, from the tail of its stderr.
    assert!(stderr.contains("error: cannot create"), "{stderr}");
    assert!(!dir.join("scale.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
