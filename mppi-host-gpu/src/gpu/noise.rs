//! The core's noise streams on the device (`wgsl/noise.wgsl`), and a probe that reads them back.
//!
//! The per-iteration base `splitmix64(seed ^ splitmix64(iteration))` is computed on the host
//! ([`mppi_core::noise::iteration_base`]); the device derives each rollout's PCG state and stream
//! from it with 64-bit arithmetic emulated in 32-bit words, so the integer streams are the
//! core's bit for bit. The normals go through the device's `log`, `sqrt`, `cos` and `sin`, so
//! they agree with the core's `f32` normals within a tolerance (see `docs/gpu.md`).

use wgpu::util::DeviceExt;

use super::{GpuContext, GpuError};

/// The WGSL noise library every engine shader starts with.
pub const NOISE_WGSL: &str = include_str!("wgsl/noise.wgsl");

/// What [`probe`] read back: per rollout, its first words and normals, and one word reached by
/// jumping ahead.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseProbe {
    /// `words[k * n_words + i]`: the `i`-th 32-bit output of rollout `k`'s stream.
    pub words: Vec<u32>,
    /// `normals[k * n_normals + i]`: the `i`-th standard normal of rollout `k`.
    pub normals: Vec<f32>,
    /// `advanced[k]`: rollout `k`'s output number `advance` (0-based), via the jump-ahead.
    pub advanced: Vec<u32>,
}

fn storage(ctx: &GpuContext, bytes: u64) -> wgpu::Buffer {
    ctx.device().create_buffer(&wgpu::BufferDescriptor {
        label: Some("probe out"),
        size: bytes.max(4),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

/// Runs the noise streams of rollouts `0..rollouts` of `(seed, iteration)` on the device.
pub fn probe(
    ctx: &GpuContext,
    seed: u64,
    iteration: u64,
    rollouts: u32,
    n_words: u32,
    n_normals: u32,
    advance: u32,
) -> Result<NoiseProbe, GpuError> {
    let base = mppi_core::noise::iteration_base(seed, iteration);
    let input = [
        base as u32,
        (base >> 32) as u32,
        rollouts,
        n_words,
        n_normals,
        advance,
    ];
    let source = format!("{NOISE_WGSL}\n{}", include_str!("wgsl/noise_probe.wgsl"));
    let module = ctx.shader("noise probe", &source)?;
    let dev = ctx.device();
    let inb = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("probe in"),
        contents: bytemuck::cast_slice(&input),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let words_bytes = u64::from(rollouts) * u64::from(n_words) * 4;
    let normals_bytes = u64::from(rollouts) * u64::from(n_normals) * 4;
    let adv_bytes = u64::from(rollouts) * 4;
    let max = ctx.limits().max_storage_buffer_binding_size;
    for (what, b) in [
        ("probe words", words_bytes),
        ("probe normals", normals_bytes),
    ] {
        GpuContext::fits(what, b, max)?;
    }
    let (w, n, a) = (
        storage(ctx, words_bytes),
        storage(ctx, normals_bytes),
        storage(ctx, adv_bytes),
    );
    let entries = |b: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
        binding: b,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    };
    let bgl = dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: None,
        entries: &[
            entries(0, true),
            entries(1, false),
            entries(2, false),
            entries(3, false),
        ],
    });
    let layout = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: None,
        bind_group_layouts: &[Some(&bgl)],
        immediate_size: 0,
    });
    let pipeline = ctx.pipeline(&layout, &module, "probe")?;
    let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &bgl,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: inb.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: w.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: n.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 3,
                resource: a.as_entire_binding(),
            },
        ],
    });
    let groups = rollouts.div_ceil(64);
    GpuContext::fits(
        "noise probe workgroups",
        u64::from(groups),
        u64::from(ctx.limits().max_compute_workgroups_per_dimension),
    )?;
    let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(groups, 1, 1);
    }
    ctx.queue().submit([enc.finish()]);
    let words = bytemuck::pod_collect_to_vec(&ctx.read_buffer(&w, 0, words_bytes.max(4))?);
    let normals = bytemuck::pod_collect_to_vec(&ctx.read_buffer(&n, 0, normals_bytes.max(4))?);
    let advanced = bytemuck::pod_collect_to_vec(&ctx.read_buffer(&a, 0, adv_bytes.max(4))?);
    Ok(NoiseProbe {
        words,
        normals,
        advanced,
    })
}
