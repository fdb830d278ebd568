//! Time per standard normal of the seeded noise: the core's scalar stream and the CPU engine's
//! 16-lane streams compiled for each instruction-set level the processor has.
//!
//! `cargo run --release -p mppi-host-gpu --example noise_cost`. Each figure is the minimum and
//! the median of 21 repetitions of `2^22` normals (the minimum is the least disturbed by other
//! load on the machine). Written to compare noise contracts across commits: it uses only
//! `NormalStream` and `LaneNormals`.
#![allow(unsafe_code)] // the instruction-set wrappers below, called after detection

use std::hint::black_box;
use std::time::Instant;

use mppi_core::noise::NormalStream;
use mppi_host_gpu::cpu::LaneNormals;
use mppi_host_gpu::cpu::lanes::{Arith, Fused, Unfused};

const TOTAL: usize = 1 << 22;
const L: usize = 16;

fn scalar() -> f32 {
    let mut s = NormalStream::<f32>::new(1, 2, 3);
    let mut acc = 0.0;
    for _ in 0..TOTAL {
        acc += s.next_normal();
    }
    acc
}

#[inline(always)]
fn lanes<A: Arith>() -> f32 {
    let mut s = LaneNormals::<L>::new(1, 2, 0);
    let mut acc = [0.0f32; L];
    for _ in 0..TOTAL / L {
        for (a, z) in acc.iter_mut().zip(s.next_normal::<A>()) {
            *a += z;
        }
    }
    acc.iter().sum()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn lanes_avx2() -> f32 {
    lanes::<Fused>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
fn lanes_avx512() -> f32 {
    lanes::<Fused>()
}

fn time(name: &str, f: &dyn Fn() -> f32) {
    let mut ns: Vec<f64> = (0..21)
        .map(|_| {
            let t = Instant::now();
            black_box(f());
            t.elapsed().as_secs_f64() * 1e9 / TOTAL as f64
        })
        .collect();
    ns.sort_by(f64::total_cmp);
    println!(
        "{name:<28} min {:.3} ns/normal, median {:.3} ns/normal",
        ns[0], ns[10]
    );
}

fn main() {
    time("core NormalStream<f32>", &scalar);
    time("LaneNormals<16>, baseline", &lanes::<Unfused>);
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: the features were detected just above.
            time("LaneNormals<16>, avx2", &|| unsafe { lanes_avx2() });
        }
        if is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512vl")
            && is_x86_feature_detected!("avx512dq")
            && is_x86_feature_detected!("avx512bw")
        {
            // SAFETY: as above.
            time("LaneNormals<16>, avx512", &|| unsafe { lanes_avx512() });
        }
    }
}
