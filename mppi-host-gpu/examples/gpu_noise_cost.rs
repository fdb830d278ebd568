//! Time per standard normal of the device's noise shader (`wgsl/noise.wgsl`) on whatever adapter
//! is present (`WGPU_BACKEND=vulkan` picks lavapipe on a machine without a GPU).
//!
//! `cargo run --release -p mppi-host-gpu --example gpu_noise_cost`. The noise probe kernel is run
//! for 4096 rollouts with 2000 normals each and with none; the difference of the two times
//! (minimum of 7 runs each; both include the shader build and the readback of the words) divided
//! by the normals is the figure. Uses only `gpu::noise::probe`, to compare shaders across
//! commits.

use std::time::Instant;

use mppi_host_gpu::gpu::noise::probe;
use mppi_host_gpu::gpu::{AdapterPolicy, GpuContext};

fn main() {
    let ctx = match GpuContext::new(AdapterPolicy::Any) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("no adapter: {e}");
            return;
        }
    };
    let (k, n) = (4096u32, 2000u32);
    let best = |normals: u32| {
        (0..7)
            .map(|_| {
                let t = Instant::now();
                let p = probe(&ctx, 1, 2, k, 8, normals, 16).unwrap();
                std::hint::black_box(p);
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let (with, without) = (best(n), best(0));
    println!(
        "{}: {:.3} ns/normal ({} normals: {:.1} ms, none: {:.1} ms)",
        ctx.adapter_description(),
        (with - without) * 1e9 / f64::from(k * n),
        k * n,
        with * 1e3,
        without * 1e3
    );
}
