#!/usr/bin/env bash
# The long fuzz campaign (docs/reliability.md, "Fuzz campaign"): every cargo-fuzz target for
# FUZZ_RUNS executions (default 10^7), starting from the committed corpus, then the grown corpus
# minimised back into fuzz/corpus/<target>/ with libFuzzer's -merge=1. A crash fails the run and
# leaves its input in fuzz/artifacts/<target>/. Statistics go to target/fuzz-campaign/<target>.log.
# Usage: scripts/fuzz-campaign.sh [target ...]    (all targets when none is named)
# FUZZ_SANITIZER=none builds without AddressSanitizer (cargo fuzz -s none): 2-3x the throughput
# for targets whose code path is safe Rust (sweep_resume, experiment_toml); the default is address.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
runs="${FUZZ_RUNS:-10000000}"
san="${FUZZ_SANITIZER:-address}"
logs="../target/fuzz-campaign"
mkdir -p "$logs"
targets="${*:-$(cargo +nightly fuzz list)}"
cargo +nightly fuzz build -s "$san" >/dev/null
for t in $targets; do
  grown=$(mktemp -d)
  minimised=$(mktemp -d)
  cp -r "corpus/$t/." "$grown/" 2>/dev/null || true
  start=$(date +%s)
  if ! cargo +nightly fuzz run -s "$san" "$t" "$grown" -- -runs="$runs" -print_final_stats=1 \
      >"$logs/$t.log" 2>&1; then
    tail -40 "$logs/$t.log"; echo "fuzz target $t failed" >&2; exit 1
  fi
  secs=$(( $(date +%s) - start ))
  cargo +nightly fuzz run -s "$san" "$t" "$minimised" "$grown" -- -merge=1 >"$logs/$t.merge.log" 2>&1
  rm -rf "corpus/$t"; mkdir -p "corpus/$t"; cp -r "$minimised/." "corpus/$t/"
  execs=$(grep -oE 'stat::number_of_executed_units:[[:space:]]*[0-9]+' "$logs/$t.log" | grep -oE '[0-9]+$' || true)
  cov=$(grep -oE 'DONE[[:space:]]+cov: [0-9]+ ft: [0-9]+' "$logs/$t.log" | tail -1 || true)
  printf '%s\t%s\t%s\t%s executions\t%s s\t%s\tcorpus %s files, %s\n' "$t" "$(git rev-parse --short HEAD)" "sanitizer $san" "$execs" "$secs" "$cov" \
    "$(ls "corpus/$t" | wc -l)" "$(du -sh "corpus/$t" | cut -f1)" | tee -a "$logs/summary.tsv"
  rm -rf "$grown" "$minimised"
done
