//! What the gateway's tests against third-party implementations share: where the
//! workspace is, the Python interpreter that has the pinned oracles, wall time, and the
//! stand-ins' logs.

// Each test binary compiles this module and uses part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `SWARM_ORACLE_PYTHON`, by default `<workspace>/.venv/bin/python` as
/// `scripts/setup-test-venv.sh` creates it; a panic saying how to get it otherwise.
pub fn python() -> PathBuf {
    let python = std::env::var_os("SWARM_ORACLE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    assert!(
        python.exists(),
        "oracle interpreter {} not found: run scripts/setup-test-venv.sh (or set \
         SWARM_ORACLE_PYTHON to a Python with tests/oracles/requirements.txt installed)",
        python.display()
    );
    python
}

/// Seconds since the Unix epoch: the clock the stand-ins' logs use.
pub fn wall() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// A stand-in's log: one JSON value per line, the last one `{"summary": ...}`. The
/// entries and the summary (`Null` when the stand-in ended without writing it); lines
/// that are not JSON are skipped.
pub fn read_log(path: &Path) -> (Vec<serde_json::Value>, serde_json::Value) {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut log: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let summary = match log.last().and_then(|v| v.get("summary")) {
        Some(s) => {
            let s = s.clone();
            log.pop();
            s
        }
        None => serde_json::Value::Null,
    };
    (log, summary)
}
