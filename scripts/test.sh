#!/usr/bin/env bash
# Every test of the workspace, from a fresh clone: the Python venv with the pinned
# third-party reference solvers first, then the Rust tests in the release profile (the
# one profile of the project, so dependencies build once for tests and binaries).
# Ends with one line totalling every test binary's results.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-test-venv.sh
export SWARM_ORACLE_PYTHON="${SWARM_ORACLE_PYTHON:-$PWD/.venv/bin/python}"
# The multi-process tests start the peer binaries from target/release/.
cargo build --release --workspace --bins
log=$(mktemp)
trap 'rm -f "$log"' EXIT
status=0
# --no-fail-fast: one failing test binary must not hide the results of the others.
cargo test --release --workspace --no-fail-fast "$@" 2>&1 | tee "$log" || status=$?
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "%d passed, %d failed\n", p, f }' "$log"
exit "$status"
