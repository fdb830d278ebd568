#!/usr/bin/env bash
# The runner end to end with reduced sizes: the README's main job against the paper's settings
# (chatter at least 5x lower, mean cost at most 41.6), the CI smoke sweep (run twice: the second
# run must resume and add nothing; then in two shards, merged), the reduced MPC-DDP comparisons
# of Figs. 3-10 (the team runs also in three shards, merged), and the Fig. 11 timing harness on whatever adapter is present (lavapipe in CI: a
# functional run, not a speed figure).
set -euo pipefail
cd "$(dirname "$0")/.."
out=target/ci-experiments
# The binary from the workspace's test build, with its features (a no-op after test-all.sh's
# `cargo test`): `cargo run -p mppi-sim` resolves other features for mppi-core, serde and wgpu's
# bitflags and would rebuild the simulator's whole dependency tree.
cargo test --release --workspace --no-run -q
sim="${CARGO_TARGET_DIR:-target}/release/mppi-sim"
# What .cargo/config.toml gives the processes cargo runs: 16 MiB thread stacks (a team's lanes
# on a worker's stack need more than std's 2 MiB in a build optimised below level 3).
export RUST_MIN_STACK="${RUST_MIN_STACK:-16777216}"
rm -rf "$out"
mkdir -p "$out"

echo "main job: mppi-sim cartpole"
"$sim" cartpole --out "$out/cartpole" | tee "$out/cartpole.txt"
grep -q "^success *true" "$out/cartpole.txt" || { echo "the cart-pole main job did not swing up" >&2; exit 1; }

echo "the paper's settings: the chatter the main job removes"
"$sim" run mppi-sim/experiments/cartpole-paper.toml \
  --out "$out/cartpole-paper" | tee "$out/cartpole-paper.txt"
awk '/^chatter/ { c[FILENAME] = $2 } /^mean cost/ { m[FILENAME] = $3 }
  END {
    main = ARGV[1]; paper = ARGV[2]
    ratio = c[paper] / c[main]
    printf "chatter %s -> %s (%.1fx lower), mean cost %s -> %s\n", c[paper], c[main], ratio, m[paper], m[main]
    if (ratio < 5 || m[main] > 41.6) { print "the main job must chatter 5x less than the paper settings at mean cost <= 41.6" > "/dev/stderr"; exit 1 }
  }' "$out/cartpole.txt" "$out/cartpole-paper.txt"

echo "smoke sweep (and resume)"
"$sim" sweep mppi-sim/experiments/ci-smoke.toml --out "$out/smoke"
rows=$(wc -l < "$out/smoke/results.csv")
"$sim" sweep mppi-sim/experiments/ci-smoke.toml --out "$out/smoke"
rows2=$(wc -l < "$out/smoke/results.csv")
[ "$rows" = "$rows2" ] || { echo "a resumed sweep changed its rows ($rows -> $rows2)" >&2; exit 1; }

echo "the smoke sweep in two shards, merged"
for i in 1 2; do
  "$sim" sweep mppi-sim/experiments/ci-smoke.toml --quiet \
    --shard "$i/2" --out "$out/shards/shard-$i-of-2" > /dev/null
done
"$sim" merge mppi-sim/experiments/ci-smoke.toml --complete \
  "$out/shards/shard-1-of-2" "$out/shards/shard-2-of-2" --out "$out/merged"
cut -d, -f1-3 "$out/smoke/results.csv" > "$out/whole.keys"
cut -d, -f1-3 "$out/merged/results.csv" > "$out/merged.keys"
cmp "$out/whole.keys" "$out/merged.keys" || { echo "the merged shards differ from the whole sweep" >&2; exit 1; }

for f in fig3 fig3-averaging fig4-5 fig7-8 fig7-8-averaging fig9-10 fig9-10-averaging fig9-10-per-vehicle fig9-10-per-vehicle-cpu; do
  echo "reduced comparison: $f"
  "$sim" compare \
    "mppi-sim/experiments/compare/$f-ci.toml" --out "$out/$f" > "$out/$f.txt"
  tail -3 "$out/$f.txt"
done

echo "the reduced team comparison in three shards, merged: the summary of the whole run"
team=mppi-sim/experiments/compare/fig9-10-averaging-ci.toml
for i in 1 2 3; do
  "$sim" compare "$team" --shard "$i/3" --out "$out/team-shards/shard-$i-of-3" > /dev/null
done
"$sim" merge "$team" --complete "$out"/team-shards/shard-*-of-3 --out "$out/team-merged"
cmp "$out/fig9-10-averaging/fig10_summary.csv" "$out/team-merged/fig10_summary.csv" \
  || { echo "the merged team shards differ from the whole run" >&2; exit 1; }

echo "Fig. 11 harness (functional on a software adapter)"
"$sim" gpu-bench --quick --out "$out/gpu-bench"
ls "$out/gpu-bench"
