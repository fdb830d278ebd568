#!/usr/bin/env bash
# Short fuzz runs of every cargo-fuzz target (nightly), FUZZ_SECONDS each (default 30). A crash
# fails the run; its input lands in fuzz/artifacts/<target>/ and becomes a regression test.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds="${FUZZ_SECONDS:-30}"
# Without AddressSanitizer unless asked (FUZZ_SANITIZER=address): the targets' code is safe Rust
# (the workspace denies `unsafe_code`), where ASan has nothing to check, and its instrumented
# build of the whole dependency tree was the stage's longest part. The campaign keeps ASan
# (scripts/fuzz-campaign.sh).
san="${FUZZ_SANITIZER:-none}"
command -v cargo-fuzz >/dev/null || { echo "cargo-fuzz is missing (cargo install --locked cargo-fuzz)" >&2; exit 1; }
targets=$(cargo +nightly fuzz list)
[ -n "$targets" ] || { echo "no fuzz targets found" >&2; exit 1; }
cargo +nightly fuzz build -s "$san"
for t in $targets; do
  mkdir -p "corpus/$t"
  # A private copy of the committed seeds: new inputs found in CI are not written back.
  work=$(mktemp -d)
  cp -r "corpus/$t/." "$work/" 2>/dev/null || true
  echo "fuzz $t for ${seconds}s"
  out=$(cargo +nightly fuzz run -s "$san" "$t" "$work" -- -max_total_time="$seconds" -print_final_stats=1 2>&1) \
    || { echo "$out" | tail -40; echo "fuzz target $t failed" >&2; exit 1; }
  echo "$out" | grep -E "stat::number_of_executed_units|stat::new_units_added" | sed "s/^/  $t: /"
  rm -rf "$work"
done
