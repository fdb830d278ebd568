//! The weights per vehicle on the team plant: each engine's shares against the team's cost,
//! its update against the core's, and the engines against each other.

use super::{TeamFlight, TeamFlightParams};
use crate::models::forest_flight::ForestFlightParams;
use crate::models::forest_flight::tests::{Scan, state, trunks};
use crate::models::quadrotor::Quadrotor;
use crate::models::team::Team;
use mppi_core::plant::PlantModel;
use nalgebra::SVector;

type Three = TeamFlight<Scan, 3, 48, 12>;

/// The 3-team among the test trunks.
fn three() -> Three {
    let params = TeamFlightParams::formation(ForestFlightParams::default().hover_relative(), 3);
    Three::new(params, Scan(trunks())).unwrap()
}

/// The SIMD engine with a 3-team among the test trunks, and its `f32` settings: `rate` the
/// control-rate weight, `corr` the noise's time correlation, `collective` the rotors'
/// shared component per vehicle.
fn group_setup(
    rate: f32,
    corr: f32,
    collective: f32,
) -> (
    mppi_host_gpu::cpu::BatchEngine<PlantModel<Three>, 12, 20>,
    mppi_core::Config<f32, 12>,
    SVector<f32, 48>,
    mppi_core::Plan<f32, 12, 20>,
) {
    let plant = three();
    let team = Team::<f64, 3, 48, 12>::new(Quadrotor::default().hover_relative()).unwrap();
    let x: SVector<f64, 48> = team.stack(&[state(1.0), state(2.0), state(3.0)]);
    let mut mp = mppi_core::MppiParams::<f32, 12>::isotropic(0.1, 1.0, 0.02, 200, 20.0);
    mp.noise_cov = nalgebra::SMatrix::<f32, 12, 12>::from_fn(|r, c| {
        let same = r / 4 == c / 4;
        400.0 * (if r == c { 1.0 } else { 0.0 } + if same { collective } else { 0.0 })
    });
    mp.control_rate_weight = rate;
    mp.noise_correlation = corr;
    let config = mp.validate(20).unwrap();
    let plan = mppi_core::Plan::<f32, 12, 20>::from_steps(core::array::from_fn(|i| {
        SVector::from_fn(|c, _| 10.0 * ((i * 12 + c) as f32 * 0.7).sin())
    }));
    (
        mppi_host_gpu::cpu::BatchEngine::new(PlantModel(plant)),
        config,
        x.cast::<f32>(),
        plan,
    )
}

/// Each vehicle's share of a rollout's cost-to-go, recorded by the SIMD engine's rollout
/// loop, adds up to the team's (white and coloured noise, with and without the rate
/// penalty), and the shares are the vehicles' own: not one share repeated.
#[test]
fn the_vehicles_shares_of_the_rollouts_sum_to_the_teams_cost_to_go() {
    use mppi_core::Sampler;
    for (rate, corr, collective) in [(0.0, 0.0, 0.0), (0.5, 0.6, 1.0)] {
        let (mut engine, config, x, plan) = group_setup(rate, corr, collective);
        let mut rows = vec![[0.0f32; 20]; 200];
        engine
            .sample_cost_to_go(&config, &x, 0.0, &plan, 3, 7, &mut rows)
            .unwrap();
        let mut shares = vec![[[0.0f32; 20]; 3]; 200];
        engine
            .sample_group_cost_to_go::<48, 16, 4, 3>(&config, &x, 0.0, &plan, 3, 7, &mut shares)
            .unwrap();
        let (mut worst, mut spread) = (0.0f32, 0.0f32);
        for (r, s) in rows.iter().zip(&shares) {
            for i in 0..20 {
                let sum: f32 = s.iter().map(|g| g[i]).sum();
                worst = worst.max((sum - r[i]).abs() / r[i].abs().max(1.0));
                spread = spread.max((s[0][i] - s[1][i]).abs() / r[i].abs().max(1.0));
            }
        }
        assert!(
            worst <= 2e-6,
            "rate {rate}, corr {corr}: relative {worst:e}"
        );
        assert!(
            spread > 1e-3,
            "the shares are one share repeated ({spread:e})"
        );
    }
}

/// The engine's update per vehicle (threaded chunks, merged) is the core's
/// `update_from_group_costs` on the same shares at the same temperatures, fitted per
/// vehicle; and it is not the joint update.
#[test]
fn the_engines_update_per_vehicle_is_the_cores() {
    use mppi_core::update::groups::{group_temperatures, update_from_group_costs};
    use mppi_core::update::{EssTarget, Temperature};
    use mppi_core::{RolloutEngine, SeededNoise};
    use mppi_host_gpu::cpu::groups::GroupBuffers;
    for adaptive in [false, true] {
        let (mut engine, config, x, plan) = group_setup(0.0, 0.0, 1.0);
        let mut p = *config.params();
        if adaptive {
            p.temperature = Temperature::Adaptive(EssTarget::Fraction(0.05));
        }
        let config = p.validate(20).unwrap();
        let mut buffers = GroupBuffers::<20, 3>::default();
        let mut ours = plan;
        let st = engine
            .improve_groups::<48, 16, 4, 3>(&config, &x, 0.0, &mut ours, 3, &mut buffers)
            .unwrap();
        let rows = buffers.rows().to_vec();
        let mut scratch = vec![0.0f32; rows.len()];
        let temps = group_temperatures(&config, &rows, &mut scratch);
        let mut core_plan = plan;
        let want = update_from_group_costs::<_, _, 12, 4, 20, 3>(
            &config,
            &SeededNoise,
            &mut core_plan,
            3,
            &rows,
            temps,
        )
        .unwrap();
        let mut worst = 0.0f32;
        for (a, b) in ours.iter().zip(core_plan.iter()) {
            worst = worst.max((a - b).abs().max());
        }
        assert!(worst <= 1e-3, "adaptive {adaptive}: {worst:e} rpm");
        assert_eq!(st.rollouts, want.rollouts);
        assert!(
            (st.effective_samples - want.effective_samples).abs() <= 1e-3 * want.effective_samples
        );
        if adaptive {
            assert!(temps[0] != temps[1] && temps[1] != temps[2], "{temps:?}");
        }
        let mut joint = plan;
        engine.improve(&config, &x, 0.0, &mut joint, 3).unwrap();
        let apart = joint
            .iter()
            .zip(ours.iter())
            .map(|(a, b)| (a - b).abs().max())
            .fold(0.0f32, f32::max);
        assert!(
            apart > 1e-2,
            "the update per vehicle is the joint one ({apart:e})"
        );
    }
}

/// Weights per vehicle are refused, by field, where the noise couples two vehicles or the
/// team is not the engine's shape.
#[test]
fn weights_per_vehicle_refuse_noise_that_couples_vehicles() {
    let (mut engine, config, x, plan) = group_setup(0.0, 0.0, 0.0);
    let mut p = *config.params();
    p.noise_cov[(1, 5)] = 10.0;
    p.noise_cov[(5, 1)] = 10.0;
    let coupled = p.validate(20).unwrap();
    let mut shares = vec![[[0.0f32; 20]; 3]; 8];
    let e = engine
        .sample_group_cost_to_go::<48, 16, 4, 3>(&coupled, &x, 0.0, &plan, 0, 0, &mut shares)
        .unwrap_err();
    assert_eq!(
        e,
        mppi_core::ParamError::NotBlockDiagonal {
            field: "noise_cov",
            row: 1,
            col: 5
        }
    );
    let mut two = vec![[[0.0f32; 20]; 2]; 8];
    assert!(
        engine
            .sample_group_cost_to_go::<48, 16, 4, 2>(&config, &x, 0.0, &plan, 0, 0, &mut two)
            .is_err_and(|e| matches!(e, mppi_core::ParamError::GroupLayout { groups: 2, .. }))
    );
}

/// The threaded engine's shares are the core's reference rollout's: each rollout
/// [`simulate_shares`](mppi_core::plant::simulate_shares) itself, summing to the reference
/// rollout's cost-to-go; and the SIMD engine's shares agree with them to `f32` rounding.
#[test]
fn the_threaded_shares_are_the_cores_and_the_simd_engines() {
    use mppi_core::SeededNoise;
    use mppi_core::plant::simulate_shares;
    use mppi_core::rollout::{RolloutBuffers, simulate};
    use mppi_host_gpu::cpu::ThreadedTeamEngine;
    for (rate, corr, collective) in [(0.0, 0.0, 0.0), (0.5, 0.6, 1.0)] {
        let (mut batch, config, x, plan) = group_setup(rate, corr, collective);
        let threaded = ThreadedTeamEngine::<Three, f32, 20, 3>::new(three());
        let mut ours = vec![[[0.0f32; 20]; 3]; 100];
        threaded
            .sample_group_cost_to_go::<48, 12, 16, 4>(&config, &x, 0.0, &plan, 3, 7, &mut ours)
            .unwrap();
        let mut simd = vec![[[0.0f32; 20]; 3]; 100];
        batch
            .sample_group_cost_to_go::<48, 16, 4, 3>(&config, &x, 0.0, &plan, 3, 7, &mut simd)
            .unwrap();
        let model = PlantModel(three());
        let (mut worst_sum, mut worst_simd, mut off) = (0.0f32, 0.0f32, 0usize);
        for (j, (row, lanes)) in ours.iter().zip(&simd).enumerate() {
            let k = 7 + j as u32;
            let mut reference = [[0.0f32; 20]; 3];
            let mut du = [SVector::<f32, 12>::zeros(); 20];
            simulate_shares::<Three, f32, _, 48, 12, 16, 4, 3, 20>(
                &model,
                &config,
                &SeededNoise,
                &x,
                0.0,
                &plan,
                3,
                k,
                &mut du,
                &mut reference,
            )
            .unwrap();
            assert_eq!(row, &reference, "rollout {k}");
            let mut buf = RolloutBuffers::<f32, 12, 20>::default();
            simulate(&model, &model, &config, &x, 0.0, &plan, 3, k, &mut buf);
            for i in 0..20 {
                let team = buf.cost_to_go[i];
                let sum: f32 = row.iter().map(|g| g[i]).sum();
                worst_sum = worst_sum.max((sum - team).abs() / team.abs().max(1.0));
                for (a, b) in row.iter().zip(lanes) {
                    let e = (a[i] - b[i]).abs() / team.abs().max(1.0);
                    off += usize::from(e > 1e-4);
                    worst_simd = worst_simd.max(e);
                }
            }
        }
        assert!(
            worst_sum <= 2e-6,
            "rate {rate}: the sum, relative {worst_sum:e}"
        );
        // The lanes round differently (FMA, their own sin/cos): within 1e-4 of the team's
        // cost-to-go, but for a rollout that grazes a trunk, where the steep penalty amplifies
        // the rounding (two such rollouts of the 100 here, at their last steps).
        assert!(
            worst_simd <= 5e-3 && off <= 60,
            "rate {rate}: SIMD, relative {worst_simd:e}, {off} entries beyond 1e-4"
        );
    }
}

/// The threaded update per vehicle is the core's sequential one: bit for bit within one chunk
/// of rollouts, to the merge's rounding beyond; and its first command agrees with the SIMD
/// engine's, each vehicle at its own adaptive temperature.
#[test]
fn the_threaded_update_per_vehicle_is_the_cores_and_agrees_with_the_simd_engines() {
    use mppi_core::plant::improve_groups;
    use mppi_core::update::{EssTarget, Temperature};
    use mppi_host_gpu::cpu::ThreadedTeamEngine;
    use mppi_host_gpu::cpu::groups::GroupBuffers;
    for k in [60usize, 200] {
        let (mut batch, config, x, plan) = group_setup(0.0, 0.0, 1.0);
        let mut p = *config.params();
        p.rollouts = k;
        p.temperature = Temperature::Adaptive(EssTarget::Fraction(0.05));
        let config = p.validate(20).unwrap();
        let mut threaded = ThreadedTeamEngine::<Three, f32, 20, 3>::new(three());
        let mut ours = plan;
        let st = threaded
            .improve_groups::<48, 12, 16, 4>(&config, &x, 0.0, &mut ours, 3)
            .unwrap();
        let model = PlantModel(three());
        let (mut rows, mut scratch) = (vec![[[0.0f32; 20]; 3]; k], vec![0.0f32; k]);
        let mut core_plan = plan;
        let want = improve_groups::<Three, f32, 48, 12, 16, 4, 3, 20>(
            &model,
            &config,
            &x,
            0.0,
            &mut core_plan,
            3,
            &mut rows,
            &mut scratch,
        )
        .unwrap();
        assert_eq!(threaded.rows(), &rows[..]);
        let apart = |a: &mppi_core::Plan<f32, 12, 20>, b: &mppi_core::Plan<f32, 12, 20>| {
            a.iter()
                .zip(b.iter())
                .map(|(u, v)| (u - v).abs().max())
                .fold(0.0f32, f32::max)
        };
        if k <= mppi_host_gpu::cpu::CHUNK {
            assert_eq!(ours, core_plan, "K = {k}");
            assert_eq!(st, want, "K = {k}");
        } else {
            let d = apart(&ours, &core_plan);
            assert!(d <= 1e-3, "K = {k}: {d:e} rpm");
            assert_eq!(st.rollouts, want.rollouts);
        }
        // The SIMD engine: the same rollouts on lanes (FMA, its own sin/cos), so the first
        // commands within 0.5 rpm (2.5% of the 20 rpm noise) of a move of over 1 rpm.
        let mut buffers = GroupBuffers::<20, 3>::default();
        let mut simd = plan;
        batch
            .improve_groups::<48, 16, 4, 3>(&config, &x, 0.0, &mut simd, 3, &mut buffers)
            .unwrap();
        let first = (ours.steps()[0] - simd.steps()[0]).abs().max();
        let moved = (ours.steps()[0] - plan.steps()[0]).abs().max();
        assert!(
            first <= 0.5 && moved > 1.0,
            "K = {k}: the first commands {first:e} rpm apart, moved {moved} rpm"
        );
    }
}
