#!/usr/bin/env bash
# The mutation check of the core's math in CI: one shard of the mutants that .cargo/mutants.toml
# scopes (the shard rotates with the commit count, so successive commits cover every mutant), and
# the run fails when a mutant survives. The full run and its figures: docs/mutation.md.
#
#   MUTANTS_SHARDS   number of shards (default 20)
#   MUTANTS_SHARD    shard to run (default: commit count modulo MUTANTS_SHARDS)
#   MUTANTS_SHARD=all runs every mutant.
set -euo pipefail
cd "$(dirname "$0")/.."

command -v cargo-mutants >/dev/null || cargo install --locked cargo-mutants \
  || { echo "ci-mutants: cargo install cargo-mutants failed" >&2; exit 1; }

shards="${MUTANTS_SHARDS:-20}"
count=$(git rev-list --count HEAD 2>/dev/null || echo 0)
shard="${MUTANTS_SHARD:-$((count % shards))}"
out="${CARGO_TARGET_DIR:-target}/mutants-report"
mkdir -p "$out"

args=(--jobs 1 --output "$out" --minimum-test-timeout 240)
if [ "$shard" != all ]; then
  args+=(--shard "$shard/$shards")
  echo "mutants: shard $shard of $shards"
fi
# Few proptest cases: a mutant is caught on the first failing case, and a survivor is rerun in
# full by the complete run.
status=0
PROPTEST_CASES="${MUTANTS_PROPTEST_CASES:-64}" cargo mutants "${args[@]}" || status=$?
case "$status" in
  0) echo "mutants: every mutant caught or unviable" ;;
  3) echo "mutants: every mutant caught or unviable (some by a timeout)" ;;
  *) echo "mutants: exit $status; survivors:" >&2
     cat "$out/mutants.out/missed.txt" >&2 || true
     exit 1 ;;
esac
