//! The CLI's engine path on the SIMD CPU engine: `run(.., EngineKind::Batch, ..)` (what
//! `mppi-sim cartpole --engine batch` calls) agrees with the threaded `f64` CPU engine within the
//! tolerances of the `f32` engines (`sim_common`), for the cart-pole with and without the
//! averaging controller and for the quadrotor and team plants in a moving forest; it keeps a plan
//! saturated at a bound `f32` cannot hold. No GPU needed: this runs everywhere.

mod sim_common;

use mppi_sim::engine::EngineKind;
use sim_common::*;

const DETAIL: &str = "engine: batch (SIMD CPU, f32 lanes, ";

#[test]
fn cartpole_episode_on_the_simd_engine_agrees_with_the_cpu_engine() {
    cartpole_agrees(tiny(), "plain", EngineKind::Batch, "batch", DETAIL);
}

#[test]
fn the_averaging_cartpole_on_the_simd_engine_agrees_with_the_cpu_engine() {
    cartpole_agrees(
        tiny_averaging(),
        "averaging",
        EngineKind::Batch,
        "batch",
        DETAIL,
    );
}

#[test]
fn quadrotor_in_a_moving_forest_on_the_simd_engine_agrees_with_the_cpu_engine() {
    quadrotor_agrees(EngineKind::Batch, "batch");
}

#[test]
fn the_simd_engine_keeps_a_plan_saturated_at_a_bound_f32_cannot_hold() {
    use mppi_core::plant::PlantModel;
    use mppi_sim::engine::BatchAdapter;
    use mppi_sim::models::race_lap::RaceCarLap;
    let params = race_params_at_f32_bounds();
    let mut engine = BatchAdapter::<_, _, 8, 2, 100>::new(
        RaceCarLap::default(),
        PlantModel(RaceCarLap::default()),
        |_: &PlantModel<RaceCarLap>, _: &mut RaceCarLap| false,
        &params,
    )
    .unwrap();
    saturated_plan_is_kept(&mut engine, params);
}

#[test]
fn quadrotor_teams_in_a_moving_forest_on_the_simd_engine_agree_with_the_cpu_engine() {
    teams_agree(EngineKind::Batch, "batch");
}

/// The team of Figs. 9-10 as a plant on the SIMD engine (`TeamFlight`, what
/// `[controller] engine = "batch"` runs) against the scalar team and cost on the threaded
/// f64 engine: three ticks of a 3-vehicle team in a forest moving at 3 m/s, every rotor command
/// within 0.1% of the sampling standard deviation (measured: 3.6e-4 rpm against 0.035).
///
/// The noise is the engine tests' 5 rpm, not the experiments' 20: at 20 (141 rpm a step) some
/// rollouts tumble, and there `f32` and `f64` part ways by up to a factor of three in a
/// rollout's cost, on the scalar `f32` path as on the lanes; the comparison would measure the
/// chaos, not the engine.
#[test]
fn the_team_plant_on_the_simd_engine_agrees_with_the_scalar_team() {
    use mppi_core::{Mppi, MppiParams, Weighting};
    use mppi_host_gpu::cpu::ThreadedEngine;
    use mppi_sim::costs::quadrotor::ForestScene;
    use mppi_sim::costs::team::TeamForestCost;
    use mppi_sim::engine::gpu::forest::{sync_team_flight, team_flight};
    use mppi_sim::engine::{BatchAdapter, SimEngine};
    use mppi_sim::env::forest::{Forest, ForestConfig, OwnedGrid};
    use mppi_sim::models::quadrotor::Quadrotor;
    use mppi_sim::models::team::Team;
    use mppi_sim::models::team_flight::formation_slot;
    use nalgebra::{SMatrix, SVector, Vector3};

    let forest = Forest::generate(ForestConfig {
        speed: 3.0,
        keep_clear: 2.5,
        seed: 4,
        ..ForestConfig::default()
    });
    let mut scene = ForestScene::new(forest.grid::<f64>(0.0).unwrap());
    scene.dt = 0.02;
    let [gx, gy, gz] = forest.config.goal;
    let goals: [Vector3<f64>; 3] = core::array::from_fn(|i| {
        let (dx, dy) = formation_slot(i, 3);
        Vector3::new(gx + dx, gy + dy, gz)
    });
    let cost = TeamForestCost::<f64, OwnedGrid<f64>, 3, 48>::new(scene, goals).unwrap();
    let quad = Quadrotor::<f64>::default().hover_relative();
    let team = Team::<f64, 3, 48, 12>::new(quad).unwrap();
    let hover = SVector::<f64, 12>::repeat(quad.hover_rpm());
    let sigma = 5.0;
    let params = MppiParams {
        lambda: 100.0,
        nu: 1.0,
        dt: 0.02,
        rollouts: 256,
        noise_cov: SMatrix::<f64, 12, 12>::identity() * sigma * sigma,
        u_min: -hover,
        u_max: SVector::repeat(6000.0) - hover,
        u_init: SVector::zeros(),
        weighting: Weighting::CostToGo,
        temperature: Default::default(),
        control_rate_weight: 0.0,
        noise_correlation: 0.0,
        seed: 1,
    };
    let flight = team_flight::<_, 3, 48, 12>(&quad, &cost).unwrap();
    let mut simd = BatchAdapter::<_, _, 48, 12, 50>::new(
        flight,
        cost.clone(),
        sync_team_flight::<OwnedGrid<f64>, 3, 48, 12>,
        &params,
    )
    .unwrap();
    let mut scalar = ThreadedEngine::<_, _, f64, 12, 50>::new(team, cost);
    let (mut a, mut b) = (
        Mppi::<f64, 48, 12, 50>::new(params).unwrap(),
        Mppi::<f64, 48, 12, 50>::new(params).unwrap(),
    );
    let [sx, sy, sz] = forest.config.start;
    let x = team.stack(&core::array::from_fn(|i| {
        let (dx, dy) = formation_slot(i, 3);
        quad.hover_state(sx + dx, sy + dy, sz)
    }));
    let tol = 1e-3 * sigma * (1.0f64 / 0.02).sqrt();
    let mut worst = 0.0f64;
    for tick in 0..3 {
        let t = 0.02 * f64::from(tick);
        for c in [simd.cost_mut(), scalar.cost_mut()] {
            c.scene.start_time = t;
            c.scene.grid.rebuild(t).unwrap();
        }
        let (u, v) = (
            a.step(&mut simd, &x, t).unwrap(),
            b.step(&mut scalar, &x, t).unwrap(),
        );
        assert!(!u.status.degenerate && !v.status.degenerate);
        let d = (u.control - v.control).amax();
        worst = worst.max(d);
        assert!(d <= tol, "tick {tick}: |u_simd - u_cpu| = {d} rpm > {tol}");
    }
    eprintln!(
        "team of 3 on the SIMD engine: worst |u_simd - u_cpu| {worst:e} rpm (tolerance {tol:e})"
    );
}
