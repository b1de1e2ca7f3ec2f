#!/usr/bin/env bash
# Every test of the workspace, from a fresh clone: the Python venv with the pinned
# third-party reference solvers first, then the Rust tests in the release profile (the
# one profile of the project, so dependencies build once for tests and binaries).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-test-venv.sh
export SWARM_ORACLE_PYTHON="${SWARM_ORACLE_PYTHON:-$PWD/.venv/bin/python}"
cargo test --release --workspace "$@"
