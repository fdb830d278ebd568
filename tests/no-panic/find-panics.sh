#!/usr/bin/env bash
# Lists every call site that still reaches a panic, with its inline stack (innermost first).
# Needs llvm-objdump (rustup component llvm-tools) and llvm-addr2line (Debian package llvm).
set -euo pipefail
cd "$(dirname "$0")"
cargo build --release --features find-panics "$@" >/dev/null 2>&1
elf="${CARGO_TARGET_DIR:-target}/thumbv7em-none-eabihf/release/mppi-no-panic"
objdump=$(ls ~/.rustup/toolchains/*/lib/rustlib/*/bin/llvm-objdump | head -1)
"$objdump" -d --demangle "$elf" | awk '
  /^[0-9a-f]+ <.*>:$/ { fn = $0 }
  /\tbl?(\.w)?\t.*<core::(panicking|slice::index|option::unwrap_failed|result::unwrap_failed)/ {
    if (fn !~ /core::|compiler_builtins/) { sub(":", "", $1); print $1 }
  }' | while read -r addr; do
  echo "== panic call at 0x$addr"
  llvm-addr2line -f -i -C -e "$elf" "0x$addr" | paste - - | grep -v '/rustc/' | awk '{print "   ", $NF, $1}' | cut -c1-160
done
