#!/usr/bin/env bash
# Creates (or updates) the Python virtual environment used by the oracle tests at
# <workspace>/.venv from tests/oracles/requirements.txt. Idempotent: rerunning only
# installs what is missing or differs from the pinned versions.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${PYTHON:-python3}"
if [ ! -x "$root/.venv/bin/python" ]; then
    "$python" -m venv "$root/.venv"
fi
"$root/.venv/bin/python" -m pip install --no-input --disable-pip-version-check -q \
    -r "$root/tests/oracles/requirements.txt"
echo "oracle venv ready: $root/.venv/bin/python"
