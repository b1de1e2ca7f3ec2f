#!/usr/bin/env bash
# Runs every fuzz target of fuzz/ for SECONDS each (default 60), one after another on one
# core: scripts/fuzz.sh [seconds-per-target]
#
# Needs a nightly toolchain and cargo-fuzz (see FUZZING.md). New inputs go to a scratch
# corpus in fuzz/target/corpus/<target> (seeded from fuzz/corpus/<target>), crashes to
# fuzz/artifacts/<target>/. Sanitizers are off (-s none): the code is safe Rust and the
# hunt is for panics, aborts, timeouts and memory blow-ups, which libFuzzer catches
# without them.
set -euo pipefail

seconds="${1:-60}"
cd "$(dirname "$0")/.."

if ! cargo +nightly --version >/dev/null 2>&1; then
    echo "fuzz.sh: needs a nightly toolchain (rustup toolchain install nightly)" >&2
    exit 1
fi
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "fuzz.sh: needs cargo-fuzz (cargo install cargo-fuzz)" >&2
    exit 1
fi

# The longest input per target: beyond the largest seed, small enough to stay fast.
max_len() {
    case "$1" in
        wire_envelope | agent_message | scenario_file | natnet_datagram) echo 16384 ;;
        agent_file | gateway_file | gateway_mavlink) echo 8192 ;;
        *) echo 4096 ;;
    esac
}

status=0
for target in $(cargo +nightly fuzz list --fuzz-dir fuzz); do
    scratch="fuzz/target/corpus/$target"
    mkdir -p "$scratch" "fuzz/artifacts/$target"
    echo "== $target: $seconds s"
    if ! cargo +nightly fuzz run --fuzz-dir fuzz -s none "$target" "$scratch" "fuzz/corpus/$target" -- \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len="$(max_len "$target")" \
        -print_final_stats=1; then
        echo "== $target: FAILED, see fuzz/artifacts/$target/" >&2
        status=1
    fi
done
exit "$status"
