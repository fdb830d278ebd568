//! Weights per vehicle on the GPU engine: the per-vehicle launch's shares of each rollout's
//! cost against the threaded CPU engine's (the core's reference rollout of the same
//! `TeamFlight` plant), the device's update per vehicle against the core's update on the
//! device's own shares, and against the threaded engine's.

mod gpu_common;

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::update::groups::{group_temperatures, update_from_group_costs};
use mppi_core::update::{EssTarget, Temperature};
use mppi_core::{MppiParams, Plan, SeededNoise, Weighting};
use mppi_host_gpu::cpu::ThreadedTeamEngine;
use mppi_host_gpu::gpu::models::{IndexedField, ObstacleField};
use mppi_host_gpu::gpu::{GpuEngine, GpuEngineOptions, GpuError, Launch, WgslPlant};
use mppi_sim::env::forest::{Forest, ForestConfig};
use mppi_sim::env::obstacles::GridLayout;
use mppi_sim::models::forest_flight::ForestFlightParams;
use mppi_sim::models::quadrotor::Quadrotor;
use mppi_sim::models::team::Team;
use mppi_sim::models::team_flight::{TeamFlight, TeamFlightParams};

const N: usize = 30;
type Three = TeamFlight<IndexedField, 3, 48, 12>;

fn plant(forest: &Forest) -> Three {
    let a = forest.config.area;
    let layout = GridLayout::<f64>::covering(&a, forest.config.spacing);
    let field = ObstacleField {
        origin: [a.x_min as f32, a.y_min as f32],
        cell: forest.config.spacing as f32,
        cells: [layout.nx as u32, layout.ny as u32],
        cylinders: forest
            .trunks
            .iter()
            .map(|c| [c.x as f32, c.y as f32, c.radius as f32])
            .collect(),
        ..ObstacleField::default()
    };
    let params = TeamFlightParams::formation(ForestFlightParams::default().hover_relative(), 3);
    Three::new(params, IndexedField::new(&field).unwrap()).unwrap()
}

/// The hover-relative 3-team at 3 m/s into the default forest, `rate` the control-rate weight,
/// `corr` the noise's time correlation, a collective part per vehicle.
fn setup(
    k: usize,
    rate: f32,
    corr: f32,
) -> (
    Forest,
    mppi_core::Config<f32, 12>,
    SVector<f32, 48>,
    Plan<f32, 12, N>,
) {
    let forest = Forest::generate(ForestConfig::default());
    let quad = Quadrotor::<f64>::default().hover_relative();
    let team = Team::<f64, 3, 48, 12>::new(quad).unwrap();
    let vehicles: [SVector<f64, 16>; 3] = std::array::from_fn(|j| {
        let mut s = quad.hover_state(-1.0, j as f64 * 2.0 - 2.0, 2.0);
        s[3] = 3.0;
        s
    });
    let mut p = MppiParams::<f32, 12>::isotropic(0.1, 1.0, 0.02, k, 20.0);
    p.noise_cov = SMatrix::<f32, 12, 12>::from_fn(|r, c| {
        400.0 * (f32::from(u8::from(r == c)) + if r / 4 == c / 4 { 1.0 } else { 0.0 })
    });
    p.control_rate_weight = rate;
    p.noise_correlation = corr;
    p.seed = 9;
    let config = p.validate(N).unwrap();
    let plan = Plan::<f32, 12, N>::from_steps(std::array::from_fn(|i| {
        SVector::from_fn(|c, _| 10.0 * ((i * 12 + c) as f32 * 0.7).sin())
    }));
    (forest, config, team.stack(&vehicles).cast::<f32>(), plan)
}

fn gpu_engine(
    ctx: &mppi_host_gpu::gpu::GpuContext,
    forest: &Forest,
    config: &mppi_core::Config<f32, 12>,
    launch: Launch,
) -> GpuEngine<WgslPlant<Three>, 48, 12, N> {
    let opts = GpuEngineOptions {
        launch,
        ..GpuEngineOptions::default()
    };
    GpuEngine::new(ctx, WgslPlant::team(plant(forest)).unwrap(), config, opts).unwrap()
}

#[test]
fn the_per_vehicle_launchs_shares_agree_with_the_threaded_engines() {
    let Some(ctx) = gpu_common::context("the_per_vehicle_launchs_shares_agree") else {
        return;
    };
    for (rate, corr) in [(0.0, 0.0), (0.5, 0.6)] {
        let (forest, config, x0, plan) = setup(96, rate, corr);
        let mut gpu = gpu_engine(&ctx, &forest, &config, Launch::PerVehicle);
        let threaded = ThreadedTeamEngine::<Three, f32, N, 3>::new(plant(&forest));
        let (mut ours, mut theirs) = (vec![[[0.0f32; N]; 3]; 90], vec![[[0.0f32; N]; 3]; 90]);
        gpu.sample_group_cost_to_go::<4, 3>(&config, &x0, 0.0, &plan, 4, 6, &mut ours)
            .unwrap();
        threaded
            .sample_group_cost_to_go::<48, 12, 16, 4>(&config, &x0, 0.0, &plan, 4, 6, &mut theirs)
            .unwrap();
        let (mut worst, mut spread) = (0.0f32, 0.0f32);
        for (a, b) in ours.iter().zip(&theirs) {
            let team = b.iter().map(|g| g[0]).sum::<f32>().abs().max(1.0);
            for (ga, gb) in a.iter().zip(b) {
                for (x, y) in ga.iter().zip(gb) {
                    worst = worst.max((x - y).abs() / team);
                }
            }
            spread = spread.max((a[0][0] - a[1][0]).abs() / team);
        }
        eprintln!("rate {rate}, a {corr}: worst share |gpu - threaded| / team total {worst:e}");
        // The device's sin/cos/exp against the core's, over 30 steps of a stiff model
        // (lavapipe: 2.7e-8 white, 6.9e-7 with the rate and correlation terms).
        assert!(worst <= 1e-5, "rate {rate}, a {corr}: {worst:e}");
        assert!(
            spread > 1e-3,
            "the shares are one share repeated ({spread:e})"
        );
    }
}

#[test]
fn the_gpu_update_per_vehicle_agrees_with_the_threaded_engines() {
    let Some(ctx) = gpu_common::context("the_gpu_update_per_vehicle_agrees") else {
        return;
    };
    let (forest, config, x0, plan) = setup(300, 0.0, 0.0);
    let mut p = *config.params();
    p.temperature = Temperature::Adaptive(EssTarget::Fraction(0.05));
    let config = p.validate(N).unwrap();
    let mut gpu = gpu_engine(&ctx, &forest, &config, Launch::PerVehicle);
    let mut threaded = ThreadedTeamEngine::<Three, f32, N, 3>::new(plant(&forest));
    let (mut ours, mut theirs) = (plan, plan);
    let st = gpu
        .improve_groups::<4, 3>(&config, &x0, 0.0, &mut ours, 4)
        .unwrap();
    let want = threaded
        .improve_groups::<48, 12, 16, 4>(&config, &x0, 0.0, &mut theirs, 4)
        .unwrap();
    let first = (ours.steps()[0] - theirs.steps()[0]).abs().max();
    let moved = (ours.steps()[0] - plan.steps()[0]).abs().max();
    eprintln!("first command |gpu - threaded| {first:e} rpm of a {moved} rpm move");
    assert!(
        first <= 0.5 && moved > 1.0,
        "{first:e} rpm apart, moved {moved}"
    );
    assert_eq!(st.rollouts, want.rollouts);
    assert!((st.effective_samples - want.effective_samples).abs() <= 0.05 * want.effective_samples);
    assert!(
        (st.temperature - want.temperature).abs() <= 0.05 * want.temperature,
        "temperature {} against {}",
        st.temperature,
        want.temperature
    );
}

/// The device's update per vehicle is the core's on the same shares: the shares read back from
/// one launch ([`GpuEngine::sample_group_cost_to_go`]), updated on the host by the core
/// (`group_temperatures` and `update_from_group_costs`, the perturbations regenerated from the
/// seed), against the device's update of the same iteration, for both weightings and both temperatures. Every step and channel of the
/// plan is compared, and the status.
#[test]
fn the_device_update_per_vehicle_is_the_cores_on_the_devices_shares() {
    let Some(ctx) = gpu_common::context("the_device_update_per_vehicle_is_the_cores") else {
        return;
    };
    const K: usize = 200;
    let (forest, config, x0, plan) = setup(K, 0.5, 0.6);
    let temperatures = [
        Temperature::Coupled,
        Temperature::Adaptive(EssTarget::Fraction(0.05)),
    ];
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        for temperature in temperatures {
            let mut p = *config.params();
            p.weighting = weighting;
            p.temperature = temperature;
            let config = p.validate(N).unwrap();
            let mut gpu = gpu_engine(&ctx, &forest, &config, Launch::PerVehicle);
            let mut rows = vec![[[0.0f32; N]; 3]; K];
            gpu.sample_group_cost_to_go::<4, 3>(&config, &x0, 0.0, &plan, 7, 0, &mut rows)
                .unwrap();
            let temps = group_temperatures(&config, &rows, &mut vec![0.0; K]);
            let mut host = plan;
            let want = update_from_group_costs::<f32, _, 12, 4, N, 3>(
                &config,
                &SeededNoise,
                &mut host,
                7,
                &rows,
                temps,
            )
            .unwrap();
            let mut device = plan;
            let got = gpu
                .improve_groups::<4, 3>(&config, &x0, 0.0, &mut device, 7)
                .unwrap();
            let case = format!("{weighting:?}, {temperature:?}");
            let (mut worst, mut moved) = (0.0f32, 0.0f32);
            for ((d, h), u) in device.iter().zip(host.iter()).zip(plan.iter()) {
                worst = worst.max((d - h).abs().max());
                moved = moved.max((h - u).abs().max());
            }
            eprintln!("{case}: plan |device - core| {worst:e} rpm of a {moved} rpm move");
            // f32 sums in another order (tree reductions against the core's log-sum-exp).
            assert!(
                worst <= 1e-3 * moved.max(1.0),
                "{case}: {worst:e} of {moved}"
            );
            assert!(moved > 1.0, "{case}: the plan did not move ({moved})");
            assert_eq!(got.degenerate, want.degenerate, "{case}");
            assert_eq!(
                (got.rollouts, got.non_finite),
                (want.rollouts, want.non_finite),
                "{case}"
            );
            let close = |a: f32, b: f32, tol: f32| (a - b).abs() <= tol * b.abs().max(1.0);
            assert!(
                close(got.effective_samples, want.effective_samples, 2e-3),
                "{case}: ESS {} against {}",
                got.effective_samples,
                want.effective_samples
            );
            assert!(
                close(got.temperature, want.temperature, 2e-3),
                "{case}: temperature {} against {}",
                got.temperature,
                want.temperature
            );
            assert!(
                close(got.min_cost, want.min_cost, 1e-5),
                "{case}: min {} against {}",
                got.min_cost,
                want.min_cost
            );
            assert!(
                close(got.mean_cost, want.mean_cost, 1e-4),
                "{case}: mean {} against {}",
                got.mean_cost,
                want.mean_cost
            );
        }
    }
}

#[test]
fn weights_per_vehicle_need_the_per_vehicle_launch() {
    let Some(ctx) = gpu_common::context("weights_per_vehicle_need_the_per_vehicle_launch") else {
        return;
    };
    let (forest, config, x0, plan) = setup(16, 0.0, 0.0);
    let mut gpu = gpu_engine(&ctx, &forest, &config, Launch::PerRollout);
    let mut rows = vec![[[0.0f32; N]; 3]; 16];
    let e = gpu
        .sample_group_cost_to_go::<4, 3>(&config, &x0, 0.0, &plan, 0, 0, &mut rows)
        .unwrap_err();
    assert!(
        matches!(&e, GpuError::Config(m) if m.contains("per-vehicle launch")),
        "{e}"
    );
    let mut gpu = gpu_engine(&ctx, &forest, &config, Launch::PerVehicle);
    let mut two = vec![[[0.0f32; N]; 2]; 16];
    assert!(
        gpu.sample_group_cost_to_go::<6, 2>(&config, &x0, 0.0, &plan, 0, 0, &mut two)
            .is_err()
    );
}
