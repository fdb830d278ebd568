#!/usr/bin/env bash
# The runner end to end with reduced sizes: the README's main job, the CI smoke sweep (run twice:
# the second run must resume and add nothing), the reduced MPC-DDP comparisons of Figs. 3-10,
# and the Fig. 11 timing harness on whatever adapter is present (lavapipe in CI: a functional
# run, not a speed figure).
set -euo pipefail
cd "$(dirname "$0")/.."
out=target/ci-experiments
rm -rf "$out"
mkdir -p "$out"

echo "main job: mppi-sim cartpole"
cargo run --release -q -p mppi-sim -- cartpole --out "$out/cartpole" | tee "$out/cartpole.txt"
grep -q "^success *true" "$out/cartpole.txt" || { echo "the cart-pole main job did not swing up" >&2; exit 1; }

echo "smoke sweep (and resume)"
cargo run --release -q -p mppi-sim -- sweep mppi-sim/experiments/ci-smoke.toml --out "$out/smoke"
rows=$(wc -l < "$out/smoke/results.csv")
cargo run --release -q -p mppi-sim -- sweep mppi-sim/experiments/ci-smoke.toml --out "$out/smoke"
rows2=$(wc -l < "$out/smoke/results.csv")
[ "$rows" = "$rows2" ] || { echo "a resumed sweep changed its rows ($rows -> $rows2)" >&2; exit 1; }

for f in fig3 fig4-5 fig7-8 fig9-10; do
  echo "reduced comparison: $f"
  cargo run --release -q -p mppi-sim --bin mppi-compare -- \
    "mppi-sim/experiments/compare/$f-ci.toml" "$out/$f" > "$out/$f.txt"
  tail -3 "$out/$f.txt"
done

echo "Fig. 11 harness (functional on a software adapter)"
cargo run --release -q -p mppi-host-gpu --bin gpu-bench -- --quick --out "$out/gpu-bench"
ls "$out/gpu-bench"
