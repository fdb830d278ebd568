//! The diff-drive benchmark robot on the GPU against a Rust twin written from the same
//! equations (mppi-sim has no diff-drive), both weightings.

mod gpu_common;

use gpu_common::agree::{Tolerances, check_rollouts, check_update};
use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics, MppiParams, Plan, Weighting};
use mppi_host_gpu::gpu::GpuEngineOptions;
use mppi_host_gpu::gpu::models::DiffDrive;

const N: usize = 40;

struct DiffDriveRef(DiffDrive);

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
        let (ex, ey, ea) = (x[0] - p.goal_x, x[1] - p.goal_y, x[2] - p.goal_yaw);
        p.w_pos * (ex * ex + ey * ey)
            + p.w_yaw * ea * ea
            + p.w_obstacle * self.0.costmap.at(x[0], x[1])
    }
}

#[test]
fn diffdrive_with_costmap_matches_the_rust_twin() {
    let Some(ctx) = gpu_common::context("diffdrive_with_costmap_matches_the_rust_twin") else {
        return;
    };
    let model = DiffDrive::default();
    let reference = DiffDriveRef(model.clone());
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
fn diffdrive_matches_the_cpu_engines_benchmark_robot() {
    // The CPU engine's diff-drive (mppi-sim `batch::diffdrive`) is the same robot, map and
    // lookup, so the two engines' benchmark figures describe the same problem.
    let cpu = mppi_sim::batch::DiffDrive::benchmark();
    let gpu = DiffDrive::default();
    assert_eq!(gpu.costmap.values, cpu.map.values);
    assert_eq!(gpu.costmap.origin, cpu.map.origin);
    assert_eq!(gpu.costmap.cells, [cpu.map.cells as u32; 2]);
    assert_eq!(
        [gpu.params.goal_x, gpu.params.goal_y, gpu.params.goal_yaw],
        cpu.goal
    );
    for i in 0..400 {
        let (x, y) = (-6.0 + 0.031 * i as f32, 5.8 - 0.029 * i as f32);
        assert_eq!(gpu.costmap.at(x, y), cpu.map.lookup(x, y), "at ({x}, {y})");
    }
    let Some(ctx) = gpu_common::context("diffdrive_matches_the_cpu_engines_benchmark_robot") else {
        return;
    };
    let p = mppi_sim::batch::DiffDrive::benchmark_params(128);
    let cfg = p.validate(N).unwrap();
    let x0 = mppi_sim::batch::DiffDrive::benchmark_start();
    let plan = Plan::<f32, 2, N>::filled(SVector::<f32, 2>::new(0.3, 0.1));
    let tol = Tolerances {
        du_rel: 2e-5,
        cost_rel: 2e-5,
    };
    let (worst, _) = check_rollouts(
        &ctx,
        gpu,
        &cpu,
        &cpu,
        &cfg,
        GpuEngineOptions::default(),
        x0,
        plan,
        tol,
    );
    eprintln!(
        "diff-drive vs the CPU engine's robot: worst du {:e}, cost {:e}",
        worst.du, worst.cost
    );
}
