#!/usr/bin/env bash
# Runs every test of the project on a fresh machine: the README's test command, and what CI runs.
# Installs what is missing (Mesa lavapipe, QEMU, the Cortex-M target, nightly + cargo-fuzz) and
# fails loudly if anything it needs cannot be had.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

# Each section prints the minutes since the start, so a slow stage shows in the CI log.
started=$SECONDS
section() { printf '\n==== %s (at %d min %02d s) ====\n' "$*" $(((SECONDS - started) / 60)) $(((SECONDS - started) % 60)); }
die() { printf 'test-all: %s\n' "$*" >&2; exit 1; }

# --- what the tests need ------------------------------------------------------------------
apt_updated=0
need_deb() {
  local pkg
  for pkg in "$@"; do
    if ! dpkg -s "$pkg" >/dev/null 2>&1; then
      if [ "$apt_updated" = 0 ]; then
        apt-get update -qq || die "apt-get update failed (needed for $pkg)"
        apt_updated=1
      fi
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$pkg" >/dev/null \
        || die "could not install the Debian package $pkg"
    fi
  done
}

section "toolchain and system packages"
command -v cargo >/dev/null || die "cargo is missing: install Rust with rustup"
need_deb mesa-vulkan-drivers libvulkan1 qemu-system-arm llvm
rustup target list --installed | grep -qx thumbv7em-none-eabihf \
  || rustup target add thumbv7em-none-eabihf || die "rustup target add thumbv7em-none-eabihf failed"
rustup component list --installed 2>/dev/null | grep -q '^llvm-tools' \
  || rustup component add llvm-tools || die "rustup component add llvm-tools failed"
rustup toolchain list | grep -q '^nightly' \
  || rustup toolchain install nightly --profile minimal || die "could not install nightly (cargo-fuzz needs it)"
command -v cargo-fuzz >/dev/null || cargo install --locked cargo-fuzz || die "cargo install cargo-fuzz failed"

# GPU tests run on lavapipe through Vulkan; in CI a missing adapter fails them.
export WGPU_BACKEND=vulkan
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
chmod 0700 "$XDG_RUNTIME_DIR"
export PROPTEST_CASES="${PROPTEST_CASES:-1000}"
export RUSTDOCFLAGS="-D warnings"

# --- style, lints, docs -------------------------------------------------------------------
section "cargo fmt --check"
cargo fmt --all -- --check
section "cargo clippy -D warnings"
cargo clippy --workspace --all-targets -- -D warnings
# The simulator as a library without the plots (no plotters in its tree; the fuzz targets' set).
cargo clippy -p mppi-sim --no-default-features --features std,ddp --all-targets -- -D warnings
section "cargo doc (warnings are errors)"
cargo doc --workspace --no-deps --quiet

# --- the core on the microcontroller target -----------------------------------------------
section "mppi-core for thumbv7em-none-eabihf, every feature combination"
cargo build -p mppi-core --target thumbv7em-none-eabihf --no-default-features
cargo build -p mppi-core --target thumbv7em-none-eabihf --no-default-features --features defmt
section "no-panic link proof (the link fails if any panic is reachable)"
for features in "" "defmt"; do
  (cd tests/no-panic && cargo build --release --quiet ${features:+--features "$features"}) \
    || die "a panic is reachable from mppi-core's public API (features: '${features}'); run tests/no-panic/find-panics.sh"
  echo "no panic reachable (features: '${features:-none}')"
done

# --- the test suites ----------------------------------------------------------------------
# From here on the workspace's release builds are optimised at level 1 without debug info. The
# tests run in about a minute at level 3 but took 24 minutes to compile on 2 cores; level 1
# compiles the simulator in 40% less time, and debug info (the profile's `debug = 1`, for
# profiling benchmarks) only lengthens the links. Results do not depend on the level (no fast
# math: every operation is IEEE whatever the optimiser does). The firmware images keep their own
# profile, since their instruction counts are figures (scripts/firmware-ci.sh); benchmarks and
# reproductions use the profile as written (docs/ci.md).
export CARGO_PROFILE_RELEASE_OPT_LEVEL="${CARGO_PROFILE_RELEASE_OPT_LEVEL:-1}"
export CARGO_PROFILE_RELEASE_DEBUG="${CARGO_PROFILE_RELEASE_DEBUG:-0}"
section "cargo test (workspace: unit, integration, property and doc tests)"
cargo test --workspace --release

section "mutation check of the core's math (one shard; docs/mutation.md)"
bash scripts/ci-mutants.sh

section "firmware under QEMU (both scenarios, faults, parity, no-panic proof)"
bash scripts/firmware-ci.sh

section "experiments end to end (reduced sizes)"
bash scripts/ci-experiments.sh

section "fuzzing (short runs of every target)"
FUZZ_SECONDS="${FUZZ_SECONDS:-20}" bash scripts/ci-fuzz.sh

section "all tests passed"
