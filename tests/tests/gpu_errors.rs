//! Failures of the GPU engine are typed errors, never panics: a model whose WGSL does not
//! validate, a configuration larger than the adapter allows, a horizon mismatch, a block
//! layout that does not stack.

mod gpu_common;

use mppi_core::nalgebra::SVector;
use mppi_core::{MppiParams, Plan, RolloutEngine};
use mppi_host_gpu::gpu::WgslPlant;
use mppi_sim::models::swing_up::CartPoleSwingUp;

/// The swing-up plant on the GPU (generated WGSL).
type CartPole = WgslPlant<CartPoleSwingUp>;

fn gpu_cartpole() -> CartPole {
    WgslPlant::new(CartPoleSwingUp::default()).unwrap()
}
use mppi_host_gpu::gpu::{GpuEngine, GpuEngineOptions, GpuError, GpuModel, Launch};

#[derive(Clone)]
struct Broken;

impl GpuModel<2, 1> for Broken {
    type Params = [f32; 4];
    fn name(&self) -> &str {
        "broken"
    }
    fn wgsl(&self) -> String {
        // model_step refers to an undefined name.
        "struct Params { a: f32, b: f32, c: f32, d: f32, }\n\
         fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32) \
         { (*x)[0] = undefined_name; }\n\
         fn model_running(x: ptr<function, array<f32, NX>>, s: u32) -> f32 { return 0.0; }\n\
         fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32 { return 0.0; }\n\
         fn model_terminated(x: ptr<function, array<f32, NX>>, steps: u32) -> bool { return false; }\n"
            .into()
    }
    fn params(&self) -> [f32; 4] {
        [0.0; 4]
    }
}

#[test]
fn bad_wgsl_is_a_shader_error() {
    let Some(ctx) = gpu_common::context("bad_wgsl_is_a_shader_error") else {
        return;
    };
    let cfg = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.1, 8, 1.0)
        .validate(4)
        .unwrap();
    let err = GpuEngine::<Broken, 2, 1, 4>::new(&ctx, Broken, &cfg, GpuEngineOptions::default())
        .unwrap_err();
    assert!(matches!(err, GpuError::Shader(_)), "{err}");
    assert!(err.to_string().contains("undefined_name"), "{err}");
}

#[test]
fn sizes_beyond_the_adapter_limits_are_refused_with_the_numbers() {
    let Some(ctx) = gpu_common::context("sizes_beyond_the_adapter_limits") else {
        return;
    };
    let max = ctx.limits().max_storage_buffer_binding_size;
    // K * N * NU * 4 bytes of perturbations just over the limit.
    let k = usize::try_from(max / (64 * 4) + 1)
        .unwrap_or(usize::MAX)
        .min(u32::MAX as usize);
    let cfg = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.02, k, 1.0)
        .validate(64)
        .unwrap();
    let err = GpuEngine::<CartPole, 4, 1, 64>::new(
        &ctx,
        gpu_cartpole(),
        &cfg,
        GpuEngineOptions::default(),
    )
    .unwrap_err();
    match &err {
        GpuError::TooLarge { needed, limit, .. } => assert!(needed > limit, "{err}"),
        other => panic!("expected TooLarge, got {other}"),
    }
    let wg = GpuEngineOptions {
        workgroup_size: 1 << 20,
        ..GpuEngineOptions::default()
    };
    let small = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.02, 8, 1.0)
        .validate(64)
        .unwrap();
    let err = GpuEngine::<CartPole, 4, 1, 64>::new(&ctx, gpu_cartpole(), &small, wg).unwrap_err();
    assert!(matches!(err, GpuError::TooLarge { .. }), "{err}");
}

#[test]
fn mismatched_horizon_and_missing_vehicle_layout_are_config_errors() {
    let Some(ctx) = gpu_common::context("mismatched_horizon") else {
        return;
    };
    let cfg = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.02, 8, 1.0)
        .validate(10)
        .unwrap();
    let err = GpuEngine::<CartPole, 4, 1, 64>::new(
        &ctx,
        gpu_cartpole(),
        &cfg,
        GpuEngineOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, GpuError::Config(_)), "{err}");
    let block = GpuEngineOptions {
        launch: Launch::PerVehicle,
        ..GpuEngineOptions::default()
    };
    let cfg = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.02, 8, 1.0)
        .validate(64)
        .unwrap();
    let err = GpuEngine::<CartPole, 4, 1, 64>::new(&ctx, gpu_cartpole(), &cfg, block).unwrap_err();
    assert!(err.to_string().contains("per-vehicle"), "{err}");
    // A configuration for another horizon at run time.
    let mut engine = GpuEngine::<CartPole, 4, 1, 64>::new(
        &ctx,
        gpu_cartpole(),
        &cfg,
        GpuEngineOptions::default(),
    )
    .unwrap();
    let other = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.02, 8, 1.0)
        .validate(32)
        .unwrap();
    let mut plan = Plan::<f32, 1, 64>::filled(SVector::<f32, 1>::zeros());
    let err = engine
        .improve(&other, &SVector::<f32, 4>::zeros(), 0.0, &mut plan, 0)
        .unwrap_err();
    assert!(matches!(err, GpuError::Config(_)), "{err}");
}

#[test]
fn growing_the_rollout_count_reallocates_and_keeps_working() {
    let Some(ctx) = gpu_common::context("growing_the_rollout_count") else {
        return;
    };
    let small = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.02, 16, 1.0)
        .validate(16)
        .unwrap();
    let big = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.02, 300, 1.0)
        .validate(16)
        .unwrap();
    let mut engine = GpuEngine::<CartPole, 4, 1, 16>::new(
        &ctx,
        gpu_cartpole(),
        &small,
        GpuEngineOptions::default(),
    )
    .unwrap();
    let mut plan = Plan::<f32, 1, 16>::filled(SVector::<f32, 1>::zeros());
    let x0 = SVector::<f32, 4>::zeros();
    let s = engine.improve(&small, &x0, 0.0, &mut plan, 0).unwrap();
    assert_eq!(s.rollouts, 16);
    let s = engine.improve(&big, &x0, 0.0, &mut plan, 1).unwrap();
    assert_eq!(s.rollouts, 300);
    assert!(!s.degenerate && s.effective_samples >= 1.0);
    assert_eq!(engine.read_rollouts().unwrap().rollouts, 300);
}

#[test]
fn a_lost_device_is_an_error_not_a_panic() {
    let Some(ctx) = gpu_common::context("a_lost_device_is_an_error_not_a_panic") else {
        return;
    };
    let cfg = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.02, 32, 1.0)
        .validate(16)
        .unwrap();
    let mut engine = GpuEngine::<CartPole, 4, 1, 16>::new(
        &ctx,
        gpu_cartpole(),
        &cfg,
        GpuEngineOptions::default(),
    )
    .unwrap();
    let mut plan = Plan::<f32, 1, 16>::filled(SVector::<f32, 1>::zeros());
    let x0 = SVector::<f32, 4>::zeros();
    engine.improve(&cfg, &x0, 0.0, &mut plan, 0).unwrap();
    ctx.destroy_device();
    let before = plan;
    for it in 1..3 {
        let err = engine.improve(&cfg, &x0, 0.0, &mut plan, it).unwrap_err();
        assert!(
            matches!(err, GpuError::DeviceLost(_) | GpuError::Device(_)),
            "{err}"
        );
    }
    assert_eq!(plan, before, "a failed step leaves the plan alone");
}
