//! What the gateway's tests against third-party implementations share: where the
//! workspace is, the Python interpreter that has the pinned oracles, and wall time.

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
