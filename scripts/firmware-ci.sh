#!/usr/bin/env bash
# Firmware CI: builds the Cortex-M4F firmware, proves it panic-free at link time, runs both
# scenarios under QEMU (mps2-an386), the offload end-to-end and fault runs against the host
# process, the MCU/host parity check and the instruction-count benchmark; builds the
# STM32F4-Discovery board image and proves it panic-free too (it needs the board to run). Exits
# non-zero on any failure. Logs and figures go to target/firmware-ci/.
#
#   scripts/firmware-ci.sh            # everything (about 4 minutes on 2 cores)
#   FW_SKIP_BUILD=1 scripts/firmware-ci.sh   # reuse the last build
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
OUT="$TARGET_DIR/firmware-ci"
ELFS="$TARGET_DIR/thumbv7em-none-eabihf/release"
HOST="$TARGET_DIR/release/offload-host"
BOARD_DIR=tests/board-stm32f407-discovery
BOARD_ELF="${CARGO_TARGET_DIR:-$ROOT/$BOARD_DIR/target}/thumbv7em-none-eabihf/release/local-stm32f407"
mkdir -p "$OUT"
QEMU=(qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -display none -monitor none
      -semihosting-config enable=on,target=native)
FAILED=0
fail() { echo "FAIL: $*" >&2; FAILED=1; }
step() { echo; echo "=== $* ==="; }

step "tools"
if ! command -v qemu-system-arm >/dev/null; then
    apt-get update -qq && apt-get install -y -qq qemu-system-arm
fi
rustup target add thumbv7em-none-eabihf >/dev/null 2>&1 || true
if ! command -v defmt-print >/dev/null; then
    cargo install defmt-print --locked
fi
LLVM_SIZE="$(find "$(rustc --print sysroot)" -name llvm-size -type f | head -n1)"
qemu-system-arm --version | head -n1

# The firmware images on their own profile: their instruction counts are figures, so CI's
# lighter release builds of the workspace (scripts/test-all.sh) must not reach them.
fw_cargo() { env -u CARGO_PROFILE_RELEASE_DEBUG -u CARGO_PROFILE_RELEASE_OPT_LEVEL cargo "$@"; }

if [[ -z "${FW_SKIP_BUILD:-}" ]]; then
    step "no-panic link proof (the panic handler references an undefined symbol)"
    (cd tests/firmware && fw_cargo build --release --bins --features no-panic) \
        || fail "a panic path is reachable in the firmware (see the undefined symbol above)"
    (cd "$BOARD_DIR" && fw_cargo build --release --features no-panic) \
        || fail "a panic path is reachable in the STM32F4-Discovery image"
    step "build firmware, the STM32F4-Discovery image and host"
    (cd tests/firmware && fw_cargo build --release --bins)
    (cd "$BOARD_DIR" && fw_cargo build --release) || fail "the STM32F4-Discovery image does not build"
    # Built as part of the workspace's test build, with its features: a `-p mppi-tests` build
    # resolves other features for mppi-core, serde and wgpu's bitflags and rebuilds the host's
    # whole dependency tree (and a no-op after scripts/test-all.sh's `cargo test`).
    cargo test --release --workspace --no-run -q
fi

# run_fw NAME ELF APPEND [extra qemu args...]: runs the firmware, decodes its log to
# $OUT/NAME.log, returns QEMU's exit status.
run_fw() {
    local name=$1 elf=$ELFS/$2 append=$3
    shift 3
    local rc=0
    timeout 300 "${QEMU[@]}" "$@" -append "$append" -kernel "$elf" \
        | defmt-print -e "$elf" > "$OUT/$name.log" || rc=$?
    # PIPESTATUS is gone after `||`: take QEMU's status from the first element.
    return $rc
}
need() { # need NAME PATTERN: the decoded log of NAME contains PATTERN
    grep -q -- "$2" "$OUT/$1.log" || fail "$1: log lacks '$2'"
}
stat_at_least() { # stat_at_least NAME KEY MIN: LINK line field KEY >= MIN
    local v
    v=$(grep -o "$2=[0-9]*" "$OUT/$1.log" | tail -n1 | cut -d= -f2)
    [[ -n "$v" && "$v" -ge "$3" ]] || fail "$1: $2=${v:-missing}, expected >= $3"
}
stack_at_most() { # stack_at_most NAME MAX: the image's stack peak (last log line) <= MAX bytes
    local v
    v=$(grep -o "stack_peak=[0-9]*" "$OUT/$1.log" | tail -n1 | cut -d= -f2)
    [[ -n "$v" && "$v" -le "$2" ]] || fail "$1: stack_peak=${v:-missing} B, expected <= $2 B"
}
# The offload image's stack: the decoded frame (up to 900 B) is lent by the receiver, never
# copied by value (protocol v2 before that: 11,248 B).
OFFLOAD_STACK_MAX=6144
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

# offload NAME APPEND HOST_ARGS [RESTART_AFTER_SECS]: QEMU serves UART0 on a loopback socket,
# the host process connects to it; with RESTART, the host is started again after it exits.
offload() {
    local name=$1 append=$2 host_args=$3 restart=${4:-}
    local port; port=$(free_port)
    (
        "$HOST" --connect "127.0.0.1:$port" $host_args 2> "$OUT/$name.host1.log" || true
        if [[ -n "$restart" ]]; then
            sleep "$restart"
            "$HOST" --connect "127.0.0.1:$port" 2> "$OUT/$name.host2.log" || true
        fi
    ) &
    local hostpid=$!
    local rc=0
    # A fresh boot nonce per run (QEMU has no entropy source for the firmware to draw one).
    append="$append session=$((RANDOM * 32768 + RANDOM))"
    run_fw "$name" offload "$append" -serial "tcp:127.0.0.1:$port,server=on,wait=on" || rc=$?
    wait "$hostpid" || true
    return $rc
}

step "scenario 1: local swing-up, K=64"
run_fw local64 local "k=64 steps=500" -nographic || fail "local K=64 exited with failure"
need local64 "SWINGUP OK"
grep -E "local:|done|SWINGUP" "$OUT/local64.log" || true

step "parity (MCU vs host build), in-process link faults, host swing-up"
run_fw parity parity "" -nographic || fail "parity firmware failed"
MPPI_FIRMWARE_PARITY_LOG="$OUT/parity.log" \
    cargo test --release --workspace --test firmware_parity --test link_faults \
        --test link_sessions --test firmware_swingup --test firmware_model \
        -q -- --include-ignored \
    || fail "parity, link fault or host swing-up tests"

step "scenario 2: offload, K=1024 host-side rollouts, top-32 answers"
offload off_top "k=1024 mode=top n=32 steps=400 timeout_ms=1000" "" || fail "offload top-32 failed"
need off_top "SWINGUP OK"
stack_at_most off_top "$OFFLOAD_STACK_MAX"
grep -E "LINK|done|SWINGUP" "$OUT/off_top.log" || true

step "scenario 2: offload, K=1024, all costs"
offload off_all "k=1024 mode=all steps=400 timeout_ms=3000" "" || fail "offload all-costs failed"
need off_all "SWINGUP OK"
stack_at_most off_all "$OFFLOAD_STACK_MAX"
grep -E "LINK|done|SWINGUP" "$OUT/off_all.log" || true

step "faults: bad CRC, stale and late answers"
offload off_faults "k=1024 mode=top n=32 steps=500 min_steps=150 timeout_ms=500" \
    "--corrupt-every 7 --stale-every 5 --delay-every 23 --delay-ms 1500" || fail "offload with faults failed"
need off_faults "SWINGUP OK"
need off_faults "no answer in time, executing the shifted plan"
stat_at_least off_faults bad_crc 1
stat_at_least off_faults stale 1
stat_at_least off_faults timeouts 1
grep -E "LINK|done|SWINGUP" "$OUT/off_faults.log" || true

step "faults: the host dies mid-run and restarts"
offload off_restart "k=1024 mode=top n=32 steps=600 min_steps=200 timeout_ms=500" \
    "--exit-after 60" 2 || fail "offload with a host restart failed"
need off_restart "SWINGUP OK"
need off_restart "no answer in time, executing the shifted plan"
stat_at_least off_restart timeouts 1
grep -E "LINK|done|SWINGUP" "$OUT/off_restart.log" || true

step "keyed link: an HMAC-SHA256 tag on every frame, top-32"
KEY_HEX=$(od -An -tx1 -N32 /dev/urandom | tr -d ' \n')
KEY_FILE="$OUT/link.key"
(umask 077; echo "$KEY_HEX" > "$KEY_FILE")
offload off_keyed "k=1024 mode=top n=32 steps=400 timeout_ms=1000 key=$KEY_HEX" \
    "--key-file $KEY_FILE" || fail "offload on a keyed link failed"
rm -f "$KEY_FILE"
need off_keyed "SWINGUP OK"
stack_at_most off_keyed "$OFFLOAD_STACK_MAX"
need off_keyed "keyed=true"
stat_at_least off_keyed updates 100
grep -E "LINK|done|SWINGUP" "$OUT/off_keyed.log" || true

step "instruction counts (qemu -icount shift=0: 1 instruction = 1 ns, SysTick 25 MHz = 40 instructions)"
run_fw bench bench "iters=3" -nographic -icount shift=0 || fail "bench failed"
grep BENCH "$OUT/bench.log" || true
check_budget() { # check_budget MODE: the offloaded update fits 3.36M instructions (20 ms at 168 MHz, 1 IPC)
    local ticks
    ticks=$(grep "BENCH offload mode=$1 " "$OUT/bench.log" | grep -o "update ticks mean=[0-9]*" | cut -d= -f2)
    [[ -n "$ticks" ]] || { fail "bench: no figure for mode $1"; return; }
    local instr=$((ticks * 40))
    echo "offloaded update, $1: $instr instructions = $(awk "BEGIN{printf \"%.2f\", $instr/168e3}") ms at 168 MHz (1 IPC)"
    [[ $instr -le 3360000 ]] || fail "offloaded update ($1) takes $instr instructions > 3.36M"
}
check_budget all
check_budget top32

step "flash and RAM (llvm-size)"
for b in local offload parity bench; do "$LLVM_SIZE" "$ELFS/$b"; done | awk 'NR==1 || !/text/' | tee "$OUT/sizes.txt"
"$LLVM_SIZE" "$BOARD_ELF" | tail -n1 | tee -a "$OUT/sizes.txt"

if [[ $FAILED -ne 0 ]]; then
    echo; echo "firmware CI: FAILED (logs in $OUT)"; exit 1
fi
echo; echo "firmware CI: all passed (logs in $OUT)"
