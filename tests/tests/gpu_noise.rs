//! The device's noise streams equal the core's: integer words bit for bit (also through the
//! jump-ahead the block mode uses), normals within the stated bound (the shader evaluates the
//! contract's f32 operations, but WGSL lets a compiler fuse `a * b + c` and round `sqrt`
//! within a few ulp, so bit equality is reported, not required).

mod gpu_common;

use mppi_core::noise::{NormalStream, rollout_rng};
use mppi_host_gpu::gpu::noise::probe;
use rand_core::Rng;

/// Normals: `|z_gpu - z_cpu| <= NORMAL_TOL * (1 + |z_cpu|)`, `2^-20` (docs/noise.md, docs/gpu.md):
/// about 16 ulp at `|z| = 1`, room for a fused polynomial and a 3-ulp device `sqrt`.
const NORMAL_TOL: f32 = 1.0 / 1_048_576.0;

#[test]
fn device_noise_equals_the_cores_for_the_same_seed() {
    let Some(ctx) = gpu_common::context("device_noise_equals_the_cores") else {
        return;
    };
    let (k_count, n_words, n_normals, advance) = (96u32, 40u32, 41u32, 1000u32);
    for (seed, iteration) in [(0u64, 0u64), (42, 7), (u64::MAX, 1 << 40)] {
        let got = probe(&ctx, seed, iteration, k_count, n_words, n_normals, advance).unwrap();
        let mut worst = 0.0f32;
        let mut identical = 0u32;
        for k in 0..k_count {
            let mut rng = rollout_rng(seed, iteration, k);
            for i in 0..n_words {
                let want = rng.next_u32();
                assert_eq!(
                    got.words[(k * n_words + i) as usize],
                    want,
                    "word {i} k {k}"
                );
            }
            let mut far = rollout_rng(seed, iteration, k);
            for _ in 0..advance {
                far.next_u32();
            }
            assert_eq!(got.advanced[k as usize], far.next_u32(), "jump-ahead k {k}");
            let mut normals = NormalStream::<f32>::new(seed, iteration, k);
            for i in 0..n_normals {
                let want = normals.next_normal();
                let g = got.normals[(k * n_normals + i) as usize];
                let err = (g - want).abs() / (1.0 + want.abs());
                worst = worst.max(err);
                identical += u32::from(g.to_bits() == want.to_bits());
                assert!(err <= NORMAL_TOL, "normal {i} of k {k}: gpu {g} cpu {want}");
            }
        }
        eprintln!(
            "seed {seed} it {iteration}: worst normal error {worst:e} (relative to 1+|z|), {identical} of {} bit-identical",
            k_count * n_normals
        );
    }
}
