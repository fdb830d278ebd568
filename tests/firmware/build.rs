//! Puts `memory.x` on the linker search path (cortex-m-rt's `link.x` includes it) for the QEMU
//! board's images.
use std::{env, fs, path::PathBuf};

fn main() {
    // Without the QEMU board (a board crate using the portable library), the linker must find
    // that crate's memory.x, not this one.
    if env::var_os("CARGO_FEATURE_MPS2_AN386").is_none() {
        return;
    }
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::copy("memory.x", out.join("memory.x")).expect("memory.x is next to Cargo.toml");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
}
