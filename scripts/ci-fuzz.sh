#!/usr/bin/env bash
# Short fuzz runs of every cargo-fuzz target (nightly), FUZZ_SECONDS each (default 30), FUZZ_JOBS
# targets at a time (default: one per core; each libFuzzer run is one process). A crash fails the
# run; its input lands in fuzz/artifacts/<target>/ and becomes a regression test.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds="${FUZZ_SECONDS:-30}"
at_once="${FUZZ_JOBS:-$(nproc)}"
# Without AddressSanitizer unless asked (FUZZ_SANITIZER=address): the targets' code is safe Rust
# (the workspace denies `unsafe_code`), where ASan has nothing to check, and its instrumented
# build of the whole dependency tree was the stage's longest part. The campaign keeps ASan
# (scripts/fuzz-campaign.sh).
san="${FUZZ_SANITIZER:-none}"
command -v cargo-fuzz >/dev/null || { echo "cargo-fuzz is missing (cargo install --locked cargo-fuzz)" >&2; exit 1; }
targets=$(cargo +nightly fuzz list)
[ -n "$targets" ] || { echo "no fuzz targets found" >&2; exit 1; }
cargo +nightly fuzz build -s "$san"

logs=$(mktemp -d)
fuzz_one() {
  local t=$1 work rc=0
  mkdir -p "corpus/$t"
  # A private copy of the committed seeds: new inputs found in CI are not written back.
  work=$(mktemp -d)
  cp -r "corpus/$t/." "$work/" 2>/dev/null || true
  cargo +nightly fuzz run -s "$san" "$t" "$work" -- -max_total_time="$seconds" \
    -print_final_stats=1 > "$logs/$t.log" 2>&1 || rc=$?
  echo "$rc" > "$logs/$t.rc"
  rm -rf "$work"
}
running=0
for t in $targets; do
  echo "fuzz $t for ${seconds}s"
  fuzz_one "$t" &
  running=$((running + 1))
  if [ "$running" -ge "$at_once" ]; then
    wait -n || true
    running=$((running - 1))
  fi
done
wait
failed=0
for t in $targets; do
  if [ "$(cat "$logs/$t.rc" 2>/dev/null || echo missing)" != 0 ]; then
    tail -40 "$logs/$t.log"
    echo "fuzz target $t failed" >&2
    failed=1
  else
    grep -E "stat::number_of_executed_units|stat::new_units_added" "$logs/$t.log" | sed "s/^/  $t: /"
  fi
done
rm -rf "$logs"
exit "$failed"
