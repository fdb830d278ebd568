#!/usr/bin/env bash
# Runs the peer MPPI libraries on the diff-drive protocol and writes
#   docs/perf/peers/peers.csv        timings per peer and K (plus goal distance of that closed loop)
#   docs/perf/peers/closed_loop.csv  long closed loops (does the controller reach the goal?),
#                                    with this project's controller on the same protocol
#   docs/perf/peers/run_log.txt          everything printed, with `uptime` before each run
# Not part of CI (minutes of CPU, a multi-GB venv). Usage: bash bench/peers/run.sh
# Env: PEERS_VENV (default /work/peers-venv, outside the repo), PEERS_QUICK=1 (smoke run),
# PEERS_OUT (output folder, default docs/perf/peers).
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$ROOT"
VENV="${PEERS_VENV:-/work/peers-venv}"
OUT="${PEERS_OUT:-docs/perf/peers}"
mkdir -p "$OUT"

# Versions measured in docs/perf/peers/. jax-mppi needs Python >= 3.12.
PKGS=(torch==2.15.0 pytorch-mppi==0.9.1 jax==0.12.1 jaxlib==0.12.1 jax-mppi==0.3.0)

if [ ! -x "$VENV/bin/python" ]; then
    PY=""
    for cand in python3.13 python3.12 python3; do
        if command -v "$cand" >/dev/null &&
            "$cand" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)'; then
            PY="$cand"
            break
        fi
    done
    if [ -z "$PY" ]; then
        echo "run.sh: need Python >= 3.12 (jax-mppi requires it)" >&2
        exit 1
    fi
    "$PY" -m venv "$VENV"
    "$VENV/bin/pip" install --upgrade pip
    # torch from the default index brings its CUDA wheels (a few GB); only the CPU is used.
    "$VENV/bin/pip" install "${PKGS[@]}"
fi
PYV="$VENV/bin/python"

if [ "${PEERS_QUICK:-0}" = 1 ]; then
    KS=(128)
    STEPS=20
    REACH=50
    LOOP_S=5
else
    KS=(128 2048 16384)
    STEPS=200
    REACH=2000
    LOOP_S=30
fi
REACH_K=256

LOG="$OUT/run_log.txt"
: >"$LOG"
rm -f "$OUT/peers.csv" "$OUT/closed_loop.csv"
note() { echo "== $* ($(date -u +%FT%TZ); uptime:$(uptime))" | tee -a "$LOG"; }

note "jax_mppi"
"$PYV" bench/peers/jax_mppi_diffdrive.py --ks "${KS[@]}" --steps "$STEPS" \
    --max-loop-s "$LOOP_S" --csv "$OUT/peers.csv" \
    --reach-steps "$REACH" --reach-k "$REACH_K" --reach-csv "$OUT/closed_loop.csv" 2>&1 |
    tee -a "$LOG"

note "pytorch_mppi, 2 threads"
"$PYV" bench/peers/pytorch_mppi_diffdrive.py --threads 2 --ks "${KS[@]}" --steps "$STEPS" \
    --max-loop-s "$LOOP_S" --csv "$OUT/peers.csv" 2>&1 | tee -a "$LOG"

# On a loaded 2-core machine two intra-op threads are slower than one; the 1-thread rows
# show what the library does when it is not waiting for a preempted worker. The long closed
# loop runs here too (it checks the controller, not the speed).
note "pytorch_mppi, 1 thread"
"$PYV" bench/peers/pytorch_mppi_diffdrive.py --threads 1 --ks "${KS[@]}" --steps "$STEPS" \
    --max-loop-s "$LOOP_S" --csv "$OUT/peers.csv" \
    --reach-steps "$REACH" --reach-k "$REACH_K" --reach-csv "$OUT/closed_loop.csv" 2>&1 |
    tee -a "$LOG"

# This project's controller (mppi_core::Mppi, ReferenceEngine) on the same protocol.
note "this project's controller (closed loop only)"
cargo build --release --quiet -p mppi-sim --example peers_reference
REF="${CARGO_TARGET_DIR:-target}/release/examples/peers_reference"
REV="$(git rev-parse --short HEAD)"
# The Python costmap must be the Rust one (checksums and lookups, printed identically).
if diff <("$PYV" bench/peers/check_models.py --map) <("$REF" map) >/dev/null; then
    echo "costmap: python == rust (checksum and lookups)" | tee -a "$LOG"
else
    echo "costmap: python and rust DIFFER" | tee -a "$LOG"
    exit 1
fi
for spec in "$REACH_K $REACH cost-to-go" "$REACH_K $REACH total" "2048 $STEPS cost-to-go"; do
    # shellcheck disable=SC2086
    line="$($REF $spec)"
    echo "mppi-rs reference: $line" | tee -a "$LOG"
    # peer,version,K,steps,weighting,final_goal_distance,final_heading,first_step_within_0.2m,
    # max_map_value,distance_at_200,load_1m
    echo "mppi-rs (this project; ReferenceEngine),$REV,$line,$(cut -d' ' -f1 /proc/loadavg)" \
        >>"$OUT/closed_loop.csv"
done
note "done"
