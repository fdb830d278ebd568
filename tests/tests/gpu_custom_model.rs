//! The "Adding a model" example of docs/gpu.md, as written there, runs and agrees with its
//! Rust twin.

mod gpu_common;

use gpu_common::agree::{Tolerances, check_rollouts, check_update};
use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics, MppiParams, Plan};
use mppi_host_gpu::gpu::{GpuEngineOptions, GpuModel};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct SpringParams {
    k: f32,
    goal: f32,
}

struct Spring(SpringParams);

impl GpuModel<2, 1> for Spring {
    type Params = SpringParams;
    fn name(&self) -> &str {
        "spring"
    }
    fn wgsl(&self) -> String {
        include_str!("gpu_common/spring.wgsl").into()
    }
    fn params(&self) -> SpringParams {
        self.0
    }
}

/// The Rust twin: `x = (p, v)`, `p_dot = v`, `v_dot = -k p + u`, `q = (p - goal)^2`.
struct SpringRef(SpringParams);

impl Dynamics<f32, 2, 1> for SpringRef {
    fn drift(&self, x: &SVector<f32, 2>, _t: f32) -> SVector<f32, 2> {
        SVector::<f32, 2>::new(x[1], -self.0.k * x[0])
    }
    fn control_matrix(&self, _x: &SVector<f32, 2>, _t: f32) -> SMatrix<f32, 2, 1> {
        SMatrix::<f32, 2, 1>::new(0.0, 1.0)
    }
}

impl Cost<f32, 2> for SpringRef {
    fn running(&self, x: &SVector<f32, 2>, _step: usize) -> f32 {
        (x[0] - self.0.goal).powi(2)
    }
}

#[test]
fn the_guides_spring_model_matches_its_rust_twin() {
    let Some(ctx) = gpu_common::context("the_guides_spring_model") else {
        return;
    };
    let p = SpringParams { k: 4.0, goal: 1.0 };
    let cfg = MppiParams::<f32, 1>::isotropic(0.5, 1.0, 0.05, 64, 0.5)
        .validate(20)
        .unwrap();
    let tol = Tolerances {
        du_rel: 2e-5,
        cost_rel: 1e-5,
    };
    let x0 = SVector::<f32, 2>::new(0.0, 0.5);
    let plan = Plan::<f32, 1, 20>::filled(SVector::<f32, 1>::new(0.2));
    let (_, mut engine) = check_rollouts(
        &ctx,
        Spring(p),
        &SpringRef(p),
        &SpringRef(p),
        &cfg,
        GpuEngineOptions::default(),
        x0,
        plan,
        tol,
    );
    check_update(&mut engine, &cfg, x0, plan, 1e-4);
}
