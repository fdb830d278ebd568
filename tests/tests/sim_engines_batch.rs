//! The CLI's engine path on the SIMD CPU engine: `run(.., EngineKind::Batch, ..)` (what
//! `mppi-sim cartpole --engine batch` calls) agrees with the threaded `f64` CPU engine within the
//! tolerances of the `f32` engines (`sim_common`), for the cart-pole with and without the
//! averaging controller and for the quadrotor plant in a moving forest; it keeps a plan saturated
//! at a bound `f32` cannot hold; and a scenario whose model is not a plant (the teams) is refused
//! with the reason. No GPU needed: this runs everywhere.

mod sim_common;

use mppi_sim::engine::EngineKind;
use mppi_sim::experiment::{Overrides, Scenario, run};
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
    use mppi_host_gpu::gpu::WgslPlant;
    use mppi_sim::engine::BatchAdapter;
    use mppi_sim::models::race_lap::RaceCarLap;
    let params = race_params_at_f32_bounds();
    let mut engine = BatchAdapter::<_, _, 8, 2, 100>::new(
        WgslPlant::new(RaceCarLap::default()).unwrap(),
        PlantModel(RaceCarLap::default()),
        |_, _| false,
        &params,
    )
    .unwrap();
    saturated_plan_is_kept(&mut engine, params);
}

#[test]
fn a_team_is_not_a_plant_yet_and_is_refused_by_name() {
    let exp = tiny_forest(Scenario::Team, 16, 1);
    let Err(err) = run(&exp, EngineKind::Batch, &Overrides::default(), None) else {
        panic!("the team has no plant for the SIMD engine");
    };
    let msg = err.to_string();
    assert!(
        msg.contains("--engine batch") && msg.contains("not one yet"),
        "{msg}"
    );
}
