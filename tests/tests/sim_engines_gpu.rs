//! The CLI's engine path on the GPU: `run(.., EngineKind::Gpu, ..)` (what `mppi-sim cartpole
//! --engine gpu` calls) on any adapter (lavapipe in CI: `WGPU_BACKEND=vulkan`) agrees with the
//! threaded CPU engine, for the cart-pole and for the quadrotor in a moving forest; the teams
//! run on it; and `auto` never takes a software adapter.

mod gpu_common;
mod sim_common;

use mppi_sim::engine::EngineKind;
use mppi_sim::experiment::{Overrides, run};
use sim_common::*;

#[test]
fn cartpole_episode_on_the_gpu_engine_agrees_with_the_cpu_engine() {
    if gpu_common::context("cartpole_episode_on_the_gpu_engine_agrees_with_the_cpu_engine")
        .is_none()
    {
        return;
    }
    cartpole_agrees(tiny(), "plain", EngineKind::Gpu, "gpu", "engine: gpu on ");
}

#[test]
fn the_averaging_cartpole_on_the_gpu_engine_agrees_with_the_cpu_engine() {
    if gpu_common::context("the_averaging_cartpole_on_the_gpu_engine_agrees_with_the_cpu_engine")
        .is_none()
    {
        return;
    }
    cartpole_agrees(
        tiny_averaging(),
        "averaging",
        EngineKind::Gpu,
        "gpu",
        "engine: gpu on ",
    );
}

#[test]
fn auto_never_takes_a_software_adapter() {
    // Runs everywhere: with no GPU, or only lavapipe, `auto` must be the CPU engine.
    let mut exp = tiny();
    exp.controller.rollouts = 16;
    exp.sim.duration = 0.02;
    let r = run(&exp, EngineKind::Auto, &Overrides::default(), None).unwrap();
    eprintln!("auto: {}", r.engine_detail);
    // `describe` marks a software adapter it took with "[software adapter"; the reason `auto`
    // gives for refusing one may mention software adapters, which is fine.
    assert!(
        !r.engine_detail.contains("[software adapter"),
        "{}",
        r.engine_detail
    );
    match r.engine {
        "gpu" => assert!(
            r.engine_detail.contains("hardware GPU"),
            "{}",
            r.engine_detail
        ),
        "cpu-threaded" => assert!(
            r.engine_detail.starts_with("engine: cpu (auto"),
            "{}",
            r.engine_detail
        ),
        other => panic!("auto took {other}"),
    }
    // The policy itself, without the scenario: a GPU selection is never a software adapter.
    if let mppi_host_gpu::select::Selection::Gpu(ctx) =
        mppi_host_gpu::select::select_engine(mppi_host_gpu::select::DeviceChoice::Auto).unwrap()
    {
        assert!(!ctx.is_software(), "{}", ctx.adapter_description());
    }
}

#[test]
fn the_adapter_revalidates_its_f32_config_when_the_f64_parameters_change() {
    use mppi_core::{MppiParams, Plan, RolloutEngine};
    use mppi_host_gpu::gpu::Launch;
    use mppi_host_gpu::gpu::WgslPlant;
    use mppi_sim::models::swing_up::CartPoleSwingUp;
    type CartPole = WgslPlant<CartPoleSwingUp>;
    use mppi_sim::costs::cartpole::CartPoleCost;
    use mppi_sim::engine::GpuAdapter;
    use nalgebra::SVector;
    let Some(ctx) = gpu_common::context(
        "the_adapter_revalidates_its_f32_config_when_the_f64_parameters_change",
    ) else {
        return;
    };
    const N: usize = 20;
    let a = MppiParams::<f64, 1>::isotropic(100.0, 1.0, 0.02, 64, 1.0);
    let mut b = a;
    b.nu = 4.0;
    b.seed = 3;
    let (ca, cb) = (a.validate(N).unwrap(), b.validate(N).unwrap());
    let build = || {
        GpuAdapter::<CartPole, CartPoleCost<f64>, 4, 1, N>::new(
            &ctx,
            WgslPlant::new(CartPoleSwingUp::default()).unwrap(),
            CartPoleCost::default(),
            |_, _| false,
            Launch::PerRollout,
            &a,
        )
        .unwrap()
    };
    let x0 = SVector::<f64, 4>::new(0.0, 0.3, 0.0, 0.0);
    let mut reused = build();
    let mut p = Plan::<f64, 1, N>::filled(SVector::zeros());
    reused.improve(&ca, &x0, 0.0, &mut p, 0).unwrap();
    let mut got = Plan::<f64, 1, N>::filled(SVector::zeros());
    reused.improve(&cb, &x0, 0.0, &mut got, 1).unwrap();
    // A fresh engine built for `a` and run on `b` alone: the same bits if `b` was revalidated.
    let mut fresh = build();
    let mut want = Plan::<f64, 1, N>::filled(SVector::zeros());
    fresh.improve(&cb, &x0, 0.0, &mut want, 1).unwrap();
    assert_eq!(got, want);
    // And `b` differs from `a` (else the check above proves nothing).
    let mut with_a = Plan::<f64, 1, N>::filled(SVector::zeros());
    build().improve(&ca, &x0, 0.0, &mut with_a, 1).unwrap();
    assert_ne!(got, with_a);
}

#[test]
fn quadrotor_in_a_moving_forest_on_the_gpu_engine_agrees_with_the_cpu_engine() {
    if gpu_common::context("quadrotor_in_a_moving_forest_on_the_gpu_engine").is_none() {
        return;
    }
    quadrotor_agrees(EngineKind::Gpu, "gpu");
}

#[test]
fn quadrotor_teams_in_a_moving_forest_run_on_the_gpu_engine() {
    if gpu_common::context("quadrotor_teams_in_a_moving_forest_run_on_the_gpu_engine").is_none() {
        return;
    }
    teams_agree(EngineKind::Gpu, "gpu");
}

/// Bounds that `f32` cannot hold: see [`saturated_plan_is_kept`].
#[test]
fn a_plan_saturated_at_a_bound_f32_cannot_hold_is_kept() {
    use mppi_core::plant::PlantModel;
    use mppi_host_gpu::gpu::{Launch, WgslPlant};
    use mppi_sim::engine::GpuAdapter;
    use mppi_sim::models::race_lap::RaceCarLap;
    let Some(ctx) = gpu_common::context("a_plan_saturated_at_a_bound_f32_cannot_hold_is_kept")
    else {
        return;
    };
    let params = race_params_at_f32_bounds();
    let mut engine = GpuAdapter::<_, _, 8, 2, 100>::new(
        &ctx,
        WgslPlant::new(RaceCarLap::default()).unwrap(),
        PlantModel(RaceCarLap::default()),
        |_, _| false,
        Launch::PerRollout,
        &params,
    )
    .unwrap();
    saturated_plan_is_kept(&mut engine, params);
}

/// Weights per vehicle on the GPU engine (each vehicle's share written by the per-vehicle
/// launch, the update per vehicle on the host) fly a 3-team as the SIMD CPU engine does: the
/// same `f32` controller on other rounding, so the first ticks' positions agree to 1e-5 m
/// (2.4e-8 m on lavapipe), and the flight is not the joint weights' one.
#[test]
fn per_vehicle_weights_on_the_gpu_engine_fly_as_on_the_simd_engine() {
    use mppi_sim::compare::controller::{ControllerSettings, Weights};
    use mppi_sim::compare::team::{TeamExperiment, fly_team};
    if gpu_common::context("per_vehicle_weights_on_the_gpu_engine").is_none() {
        return;
    }
    let exp = |engine: &str, weights: Weights| TeamExperiment {
        teams: vec![3],
        rollouts: vec![64],
        speeds: vec![3.0],
        seeds: 1,
        time_limit: 0.2,
        collective: 1.0,
        controller: ControllerSettings {
            ess_fraction: Some(0.1),
            engine: engine.into(),
            weights,
            ..ControllerSettings::default()
        },
        ..TeamExperiment::default()
    };
    let fly = |engine: &str, weights: Weights| {
        fly_team::<3, 48, 12>(&exp(engine, weights), 64, 3.0, 2).unwrap()
    };
    let gpu = fly("gpu", Weights::PerVehicle);
    let simd = fly("batch", Weights::PerVehicle);
    let joint = fly("gpu", Weights::Joint);
    assert_eq!(gpu.paths[0].len(), simd.paths[0].len());
    let mut worst = 0.0f64;
    for (a, b) in gpu.paths.iter().zip(&simd.paths) {
        for (p, q) in a.iter().zip(b).take(4) {
            worst = worst.max((p - q).norm());
        }
    }
    eprintln!("per-vehicle weights: worst |x_gpu - x_simd| over 3 ticks {worst:e} m");
    assert!(worst <= 1e-5, "{worst:e} m");
    assert_ne!(
        gpu.paths, joint.paths,
        "the weights per vehicle are not the joint ones"
    );
}
