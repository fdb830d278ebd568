//! Shared helpers of the GPU tests: the adapter (a missing one fails under `CI`, is a printed
//! skip elsewhere) and the Rust mirrors of the GPU models.

#![allow(dead_code, missing_docs)]

use mppi_host_gpu::gpu::{AdapterPolicy, GpuContext};

/// The test adapter: `WGPU_BACKEND=vulkan` selects lavapipe in CI.
/// Returns `None` (after printing that the test skipped) when there is none and `CI` is unset.
pub fn context(test: &str) -> Option<GpuContext> {
    // lavapipe warns without a private runtime dir; give it one.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        let dir = std::env::temp_dir().join("mppi-gpu-tests-xdg");
        if std::fs::create_dir_all(&dir).is_ok() {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            }
            // SAFETY-free: tests set this before any wgpu call in this process.
            unsafe_env_set("XDG_RUNTIME_DIR", &dir);
        }
    }
    match GpuContext::new(AdapterPolicy::Any) {
        Ok(ctx) => {
            eprintln!("{test}: adapter {}", ctx.adapter_description());
            Some(ctx)
        }
        Err(e) if std::env::var_os("CI").is_some() => {
            panic!("{test}: CI is set and no GPU adapter is usable: {e}")
        }
        Err(e) => {
            eprintln!("{test}: SKIPPED (no GPU adapter: {e})");
            None
        }
    }
}

#[allow(unsafe_code)]
fn unsafe_env_set(key: &str, value: &std::path::Path) {
    // Only called at the start of a test, before wgpu reads the environment. Tests in one
    // binary may race here, but they all write the same value.
    unsafe { std::env::set_var(key, value) }
}

pub mod agree;
