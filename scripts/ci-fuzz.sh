#!/usr/bin/env bash
# Short fuzz runs of every cargo-fuzz target (nightly), FUZZ_SECONDS each (default 30). A crash
# fails the run; its input lands in fuzz/artifacts/<target>/ and becomes a regression test.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds="${FUZZ_SECONDS:-30}"
command -v cargo-fuzz >/dev/null || { echo "cargo-fuzz is missing (cargo install --locked cargo-fuzz)" >&2; exit 1; }
targets=$(cargo +nightly fuzz list)
[ -n "$targets" ] || { echo "no fuzz targets found" >&2; exit 1; }
for t in $targets; do
  mkdir -p "corpus/$t"
  # A private copy of the committed seeds: new inputs found in CI are not written back.
  work=$(mktemp -d)
  cp -r "corpus/$t/." "$work/" 2>/dev/null || true
  echo "fuzz $t for ${seconds}s"
  out=$(cargo +nightly fuzz run "$t" "$work" -- -max_total_time="$seconds" -print_final_stats=1 2>&1) \
    || { echo "$out" | tail -40; echo "fuzz target $t failed" >&2; exit 1; }
  echo "$out" | grep -E "stat::number_of_executed_units|stat::new_units_added" | sed "s/^/  $t: /"
  rm -rf "$work"
done
