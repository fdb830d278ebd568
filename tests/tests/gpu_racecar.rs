//! The race car on the GPU (the `RaceCarLap` plant's generated WGSL) against mppi-sim's
//! `RaceCar` and `RaceTrackCost` on the reference engine.

mod gpu_common;

use gpu_common::agree::{Tolerances, check_rollouts, check_update};
use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{MppiParams, Plan, Weighting};
use mppi_host_gpu::gpu::GpuEngineOptions;
use mppi_host_gpu::gpu::WgslPlant;
use mppi_sim::costs::racecar::RaceTrackCost;
use mppi_sim::models::race_lap::RaceCarLap;
use mppi_sim::models::racecar::RaceCar as SimRaceCar;

const N: usize = 50;

#[test]
fn racecar_on_the_track_matches_mppi_sim() {
    let Some(ctx) = gpu_common::context("racecar_on_the_track_matches_mppi_sim") else {
        return;
    };
    let (car, cost) = (
        SimRaceCar::<f32>::default(),
        RaceTrackCost::<f32>::default(),
    );
    // On the track's east end, heading north at 5 m/s, already sliding a little.
    let x0 = SVector::<f32, 8>::from([
        13.0,
        0.0,
        std::f32::consts::FRAC_PI_2,
        5.0,
        0.3,
        0.4,
        0.05,
        10.0,
    ]);
    let plan = Plan::<f32, 2, N>::filled(SVector::<f32, 2>::new(0.2, 20.0));
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        let mut p = MppiParams::<f32, 2>::isotropic(5.0, 2.0, 0.02, 256, 1.0);
        p.noise_cov = SMatrix::<f32, 2, 2>::new(0.05 * 0.05, 0.0, 0.0, 4.0 * 4.0);
        p.u_min = SVector::<f32, 2>::new(-0.6, -60.0);
        p.u_max = SVector::<f32, 2>::new(0.6, 60.0);
        p.weighting = weighting;
        p.seed = 21;
        let cfg = p.validate(N).unwrap();
        let tol = Tolerances {
            du_rel: 2e-5,
            cost_rel: 1e-3,
        };
        let (worst, mut engine) = check_rollouts(
            &ctx,
            WgslPlant::new(RaceCarLap::default()).unwrap(),
            &car,
            &cost,
            &cfg,
            GpuEngineOptions::default(),
            x0,
            plan,
            tol,
        );
        eprintln!(
            "race car {weighting:?}: worst du {:e}, cost {:e}",
            worst.du, worst.cost
        );
        let err = check_update(&mut engine, &cfg, x0, plan, 1e-4);
        eprintln!("race car {weighting:?}: worst update error {err:e}");
    }
}
