//! The quadrotor in the forest and the quadrotor teams on the GPU engine against mppi-sim's
//! `Quadrotor`, `ForestCost`, `Team` and `TeamForestCost`, in both launch modes.

mod gpu_common;

use gpu_common::agree::{Tolerances, check_rollouts, check_update};
use mppi_core::nalgebra::{SMatrix, SVector, Vector3};
use mppi_core::{MppiParams, Plan, Weighting};
use mppi_host_gpu::gpu::models::{ObstacleField, QuadParams, QuadTeam, Quadrotor};
use mppi_host_gpu::gpu::{GpuEngineOptions, Launch};
use mppi_sim::costs::quadrotor::{ForestCost, ForestScene};
use mppi_sim::costs::team::TeamForestCost;
use mppi_sim::env::forest::{Forest, ForestConfig};
use mppi_sim::env::obstacles::GridLayout;
use mppi_sim::models::quadrotor::Quadrotor as SimQuad;
use mppi_sim::models::team::Team;

const N: usize = 30;

/// The crash indicator makes the cost discontinuous: rollouts that graze a trunk within f32
/// rounding may crash on one side only. The scenario keeps clear of that; the tolerance is for
/// 30 steps of a stiff 16-state model in f32 (sin/cos/exp of the device vs libm).
const TOL: Tolerances = Tolerances {
    du_rel: 2e-5,
    cost_rel: 1e-3,
};

fn field(forest: &Forest) -> ObstacleField {
    let a = forest.config.area;
    let layout = GridLayout::<f64>::covering(&a, forest.config.spacing);
    ObstacleField {
        origin: [a.x_min as f32, a.y_min as f32],
        cell: forest.config.spacing as f32,
        cells: [layout.nx as u32, layout.ny as u32],
        cylinders: forest
            .trunks
            .iter()
            .map(|c| [c.x as f32, c.y as f32, c.radius as f32])
            .collect(),
    }
}

fn params<const NU: usize>(k: usize, weighting: Weighting) -> MppiParams<f32, NU> {
    let mut p = MppiParams::<f32, NU>::isotropic(1.0, 2.0, 0.02, k, 10.0);
    p.weighting = weighting;
    p.seed = 5;
    p.u_min = SVector::<f32, NU>::repeat(0.0);
    p.u_max = SVector::<f32, NU>::repeat(6000.0);
    p
}

#[test]
fn quadrotor_in_the_forest_matches_mppi_sim() {
    let Some(ctx) = gpu_common::context("quadrotor_in_the_forest_matches_mppi_sim") else {
        return;
    };
    let forest = Forest::generate(ForestConfig::default());
    let grid = forest.grid::<f32>(0.0).unwrap();
    let quad = SimQuad::<f32>::default();
    let cost = ForestCost {
        scene: ForestScene::new(grid.view()),
        goal: Vector3::new(43.0, 0.0, 2.0),
    };
    let model = Quadrotor {
        params: QuadParams::default(),
        forest: field(&forest),
    };
    // Flying into the forest at 4 m/s, 1.5 m above the ground.
    let mut x0 = quad.hover_state(-1.0, 0.3, 1.5);
    x0[3] = 4.0;
    let plan = Plan::<f32, 4, N>::filled(quad.hover_control());
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        let cfg = params::<4>(128, weighting).validate(N).unwrap();
        let (worst, mut engine) = check_rollouts(
            &ctx,
            model.clone(),
            &quad,
            &cost,
            &cfg,
            GpuEngineOptions::default(),
            x0,
            plan,
            TOL,
        );
        eprintln!(
            "quadrotor {weighting:?}: worst du {:e}, cost {:e}",
            worst.du, worst.cost
        );
        let err = check_update(&mut engine, &cfg, x0, plan, 1e-4);
        eprintln!("quadrotor {weighting:?}: worst update error {err:e}");
    }
}

fn team_check<const M: usize, const NX: usize, const NU: usize>(launch: Launch) {
    let Some(ctx) = gpu_common::context("quadrotor_team_matches_mppi_sim") else {
        return;
    };
    let forest = Forest::generate(ForestConfig::default());
    let grid = forest.grid::<f32>(0.0).unwrap();
    let quad = SimQuad::<f32>::default();
    let team = Team::<f32, M, NX, NU>::new(quad).unwrap();
    let goals: [Vector3<f32>; M] =
        std::array::from_fn(|j| Vector3::new(43.0, j as f32 * 1.2 - 1.0, 2.0));
    let cost = TeamForestCost::<f32, _, M, NX>::new(ForestScene::new(grid.view()), goals).unwrap();
    let mut p = QuadParams::default();
    for (j, g) in goals.iter().enumerate() {
        p.goals[3 * j..3 * j + 3].copy_from_slice(g.as_slice());
    }
    let model = QuadTeam {
        params: p,
        forest: field(&forest),
    };
    // The vehicles 1.1 m apart (inside the 1 m separation band after a few steps of drift).
    let vehicles: [SVector<f32, 16>; M] = std::array::from_fn(|j| {
        let mut s = quad.hover_state(-1.0, j as f32 * 1.1 - 1.0, 1.5 + 0.1 * j as f32);
        s[3] = 3.0;
        s
    });
    let x0 = team.stack(&vehicles);
    let plan = Plan::<f32, NU, N>::filled(team.hover_control());
    let opts = GpuEngineOptions {
        launch,
        ..GpuEngineOptions::default()
    };
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        let cfg = params::<NU>(64, weighting).validate(N).unwrap();
        let (worst, mut engine) =
            check_rollouts(&ctx, model.clone(), &team, &cost, &cfg, opts, x0, plan, TOL);
        eprintln!(
            "team of {M} {launch:?} {weighting:?}: worst du {:e}, cost {:e}",
            worst.du, worst.cost
        );
        let err = check_update(&mut engine, &cfg, x0, plan, 1e-4);
        eprintln!("team of {M} {launch:?} {weighting:?}: worst update error {err:e}");
    }
}

#[test]
fn team_of_three_per_rollout_matches_mppi_sim() {
    team_check::<3, 48, 12>(Launch::PerRollout);
}

#[test]
fn team_of_three_per_vehicle_matches_mppi_sim() {
    team_check::<3, 48, 12>(Launch::PerVehicle);
}

#[test]
fn team_of_nine_per_vehicle_matches_mppi_sim() {
    team_check::<9, 144, 36>(Launch::PerVehicle);
}

#[test]
fn per_vehicle_mode_refuses_a_coupled_noise_covariance() {
    let Some(ctx) = gpu_common::context("per_vehicle_mode_refuses_coupled_noise") else {
        return;
    };
    let mut p = params::<12>(16, Weighting::Total);
    p.noise_cov = SMatrix::<f32, 12, 12>::identity() * 100.0;
    p.noise_cov[(0, 4)] = 1.0;
    p.noise_cov[(4, 0)] = 1.0;
    let cfg = p.validate(N).unwrap();
    let opts = GpuEngineOptions {
        launch: Launch::PerVehicle,
        ..GpuEngineOptions::default()
    };
    let mut engine = mppi_host_gpu::gpu::GpuEngine::<QuadTeam, 48, 12, N>::new(
        &ctx,
        QuadTeam::default(),
        &cfg,
        opts,
    )
    .unwrap();
    let mut plan = Plan::<f32, 12, N>::filled(SVector::<f32, 12>::repeat(3000.0));
    let err = mppi_core::RolloutEngine::improve(
        &mut engine,
        &cfg,
        &SVector::<f32, 48>::zeros(),
        0.0,
        &mut plan,
        0,
    )
    .unwrap_err();
    assert!(err.to_string().contains("block-diagonal"), "{err}");
}
