#!/usr/bin/env bash
# Mutation testing of the SIMD CPU engine's lane code (mppi-host-gpu/src/cpu): the lane weights
# and sums, the lane noise, the rollout block and the plant on lanes, each mutant against the
# crate's unit tests. Figures and the equivalent survivors: docs/mutation.md, "The SIMD engine's
# lane code". Not part of CI (a second baseline build of the host crate); run it by hand.
#
#   MUTANTS_SHARD=i/n   one shard (default: every mutant)
#   MUTANTS_RE=regex    only the mutants whose names match
set -euo pipefail
cd "$(dirname "$0")/.."

command -v cargo-mutants >/dev/null || cargo install --locked cargo-mutants \
  || { echo "mutants-lanes: cargo install cargo-mutants failed" >&2; exit 1; }

out="${CARGO_TARGET_DIR:-target}/mutants-lanes"
mkdir -p "$out"
args=(--no-config -p mppi-host-gpu --profile mutants --jobs 1 --minimum-test-timeout 240
  --output "$out")
for f in reduce noise block plant; do
  args+=(--file "mppi-host-gpu/src/cpu/$f.rs")
done
[ -n "${MUTANTS_SHARD:-}" ] && args+=(--shard "$MUTANTS_SHARD")
# Equivalent (docs/mutation.md): a lane minimum updated on equal costs keeps the same value;
# atan's reduction at exactly tan(pi/8) or tan(3 pi/8) takes either branch within its accuracy.
args+=(--exclude-re 'cpu/reduce\.rs:\d+:24: replace < with <= in mask_block')
args+=(--exclude-re 'cpu/plant\.rs:\d+:18: replace > with >= in atan')
[ -n "${MUTANTS_RE:-}" ] && args+=(--re "$MUTANTS_RE")
PROPTEST_CASES="${MUTANTS_PROPTEST_CASES:-64}" cargo mutants "${args[@]}" -- --lib
