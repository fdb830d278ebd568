//! The diff-drive benchmark robot on the GPU (WGSL generated from the plant
//! `mppi_sim::models::diff_drive::DiffDriveToGoal`, the costmap's query in its WGSL) against a
//! Rust twin written from the protocol's equations, both weightings, and against the plant on
//! the CPU engines.

mod gpu_common;

use gpu_common::agree::{Tolerances, check_rollouts, check_update};
use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::plant::PlantModel;
use mppi_core::{Cost, Dynamics, MppiParams, Plan, Weighting};
use mppi_host_gpu::gpu::{GpuEngineOptions, GpuModel, WgslPlant};
use mppi_sim::models::diff_drive::DiffDriveToGoal;

const N: usize = 40;

struct DiffDriveRef(DiffDriveToGoal);

impl Dynamics<f32, 3, 2> for DiffDriveRef {
    fn drift(&self, _x: &SVector<f32, 3>, _t: f32) -> SVector<f32, 3> {
        SVector::<f32, 3>::zeros()
    }
    fn control_matrix(&self, x: &SVector<f32, 3>, _t: f32) -> SMatrix<f32, 3, 2> {
        SMatrix::<f32, 3, 2>::new(x[2].cos(), 0.0, x[2].sin(), 0.0, 0.0, 1.0)
    }
}

impl Cost<f32, 3> for DiffDriveRef {
    fn running(&self, x: &SVector<f32, 3>, _step: usize) -> f32 {
        let p = &self.0.params;
        let (ex, ey, ea) = (
            x[0] - p.goal_x as f32,
            x[1] - p.goal_y as f32,
            x[2] - p.goal_yaw as f32,
        );
        p.w_position as f32 * (ex * ex + ey * ey)
            + p.w_yaw as f32 * ea * ea
            + p.w_obstacle as f32 * self.0.map.at(x[0], x[1])
    }
}

#[test]
fn diffdrive_with_costmap_matches_the_rust_twin() {
    let Some(ctx) = gpu_common::context("diffdrive_with_costmap_matches_the_rust_twin") else {
        return;
    };
    let model = WgslPlant::new(DiffDriveToGoal::benchmark()).unwrap();
    // The map is read through the query's one WGSL function, called on the state's position.
    let src = model.wgsl_source();
    assert!(src.contains("fn costmap_at(x: f32, y: f32) -> f32"));
    assert!(src.contains("let e6 = (*x)[0];") && src.contains("costmap_at(e6, e7)"));
    assert_eq!(GpuModel::<3, 2>::grid(&model).len(), 8 + 110 * 110);
    let reference = DiffDriveRef(DiffDriveToGoal::benchmark());
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        let mut p = MppiParams::<f32, 2>::isotropic(1.0, 1.0, 0.02, 256, 0.2);
        p.u_min = SVector::<f32, 2>::new(-0.35, -0.5);
        p.u_max = SVector::<f32, 2>::new(0.5, 0.5);
        p.weighting = weighting;
        p.seed = 3;
        let cfg = p.validate(N).unwrap();
        let x0 = SVector::<f32, 3>::new(0.9, 0.6, 0.7);
        let plan = Plan::<f32, 2, N>::filled(SVector::<f32, 2>::new(0.3, 0.1));
        let tol = Tolerances {
            du_rel: 2e-5,
            cost_rel: 2e-5,
        };
        let (worst, mut engine) = check_rollouts(
            &ctx,
            model.clone(),
            &reference,
            &reference,
            &cfg,
            GpuEngineOptions::default(),
            x0,
            plan,
            tol,
        );
        eprintln!(
            "diff-drive {weighting:?}: worst du {:e}, cost {:e}",
            worst.du, worst.cost
        );
        let err = check_update(&mut engine, &cfg, x0, plan, 1e-4);
        eprintln!("diff-drive {weighting:?}: worst update error {err:e}");
    }
}

#[test]
fn diffdrive_matches_the_plant_on_the_cpu_engines() {
    let Some(ctx) = gpu_common::context("diffdrive_matches_the_plant_on_the_cpu_engines") else {
        return;
    };
    let task = DiffDriveToGoal::benchmark();
    let cpu = PlantModel(task.clone());
    let p = DiffDriveToGoal::benchmark_params(128);
    let cfg = p.validate(N).unwrap();
    let x0 = DiffDriveToGoal::benchmark_start();
    let plan = Plan::<f32, 2, N>::filled(SVector::<f32, 2>::new(0.3, 0.1));
    let tol = Tolerances {
        du_rel: 2e-5,
        cost_rel: 2e-5,
    };
    let (worst, _) = check_rollouts(
        &ctx,
        WgslPlant::new(task).unwrap(),
        &cpu,
        &cpu,
        &cfg,
        GpuEngineOptions::default(),
        x0,
        plan,
        tol,
    );
    eprintln!(
        "diff-drive vs the plant on the CPU: worst du {:e}, cost {:e}",
        worst.du, worst.cost
    );
}
