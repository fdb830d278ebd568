//! The cart-pole on the GPU engine: rollouts equal the core's reference rollout on the Rust
//! twin (mppi-sim's `CartPoleVelocity` and `CartPoleCost`), the device update equals the core's
//! streaming update, the device's sampler gives the reference totals (and serves the offload
//! host), and a closed-loop swing-up.

mod gpu_common;

use gpu_common::agree::{Tolerances, check_rollouts, check_update};
use mppi_core::link::{Request, ResponseMode};
use mppi_core::nalgebra::SVector;
use mppi_core::{Dynamics, Mppi, MppiParams, Plan, ReferenceEngine, Sampler, Weighting};
use mppi_host_gpu::gpu::{GpuEngine, GpuEngineOptions, WgslPlant};
use mppi_host_gpu::offload::OffloadServer;
use mppi_sim::costs::cartpole::CartPoleCost;
use mppi_sim::models::cartpole::{CartPoleForce as SimCartPoleForce, CartPoleVelocity};
use mppi_sim::models::swing_up::{CartPoleForceSwingUp, CartPoleSwingUp};

const N: usize = 50;

/// The swing-up plant on the GPU: its WGSL generated from the Rust definition.
type CartPole = WgslPlant<CartPoleSwingUp>;

fn gpu_cartpole() -> CartPole {
    WgslPlant::new(CartPoleSwingUp::default()).unwrap()
}

/// The paper's swing-up parameters (Sec. VI.A): 1/sqrt(rho) = 0.01, R = 1 => lambda = 1e-4.
fn params(k: usize, weighting: Weighting) -> MppiParams<f32, 1> {
    let mut p = MppiParams::<f32, 1>::isotropic(1e-4, 1000.0, 0.02, k, 0.01);
    p.weighting = weighting;
    p.u_min = SVector::<f32, 1>::new(-10.0);
    p.u_max = SVector::<f32, 1>::new(10.0);
    p.seed = 11;
    p
}

fn plan() -> Plan<f32, 1, N> {
    Plan::from_steps(std::array::from_fn(|i| {
        SVector::<f32, 1>::new((i as f32 * 0.3).sin())
    }))
}

const TOL: Tolerances = Tolerances {
    du_rel: 2e-5,
    cost_rel: 2e-4,
};

#[test]
fn cartpole_rollouts_and_update_match_the_core() {
    let Some(ctx) = gpu_common::context("cartpole_rollouts_and_update_match_the_core") else {
        return;
    };
    let model = gpu_cartpole();
    let (dynamics, cost) = (
        CartPoleVelocity::<f32>::default(),
        CartPoleCost::<f32>::default(),
    );
    let x0 = SVector::<f32, 4>::new(0.1, -0.2, 0.3, 0.5);
    for (weighting, rate, corr) in [
        (Weighting::CostToGo, 0.0, 0.0),
        (Weighting::Total, 0.0, 0.0),
        (Weighting::CostToGo, 0.05, 0.0),
        (Weighting::CostToGo, 0.0, 0.8),
    ] {
        let mut p = params(200, weighting);
        // The third case adds the control-rate penalty, the last time-correlated noise.
        p.control_rate_weight = rate;
        p.noise_correlation = corr;
        let cfg = p.validate(N).unwrap();
        let (worst, mut engine) = check_rollouts(
            &ctx,
            model.clone(),
            &dynamics,
            &cost,
            &cfg,
            GpuEngineOptions::default(),
            x0,
            plan(),
            TOL,
        );
        eprintln!(
            "cartpole {weighting:?} rate {rate} a {corr}: worst du {:e}, worst cost {:e}",
            worst.du, worst.cost
        );
        let err = check_update(&mut engine, &cfg, x0, plan(), 1e-4);
        eprintln!("cartpole {weighting:?}: worst update error {err:e}");
        // A temperature where many rollouts share the weight exercises the sums, not just
        // the arg-min.
        let mut warm = params(200, weighting);
        warm.lambda = 50.0;
        warm.noise_cov *= 5e5;
        let cfg = warm.validate(N).unwrap();
        let err = check_update(&mut engine, &cfg, x0, plan(), 1e-4);
        eprintln!("cartpole {weighting:?} lambda 50: worst update error {err:e}");
    }
}

#[test]
fn cartpole_swings_up_in_closed_loop_on_the_gpu_engine() {
    use mppi_core::update::{EssTarget, Temperature};
    let Some(ctx) = gpu_common::context("cartpole_swings_up_in_closed_loop") else {
        return;
    };
    let plant = CartPoleVelocity::<f32>::default();
    // The main job's temperature (ESS 1% of K). Upright steps of the last 100 on lavapipe with
    // the generated WGSL, seeds 1..8: 94 100 99 88 93 100 97 100; with the paper's coupled
    // temperature the seed decides (91 95 93 88 71 73 97 94), which no single-seed criterion
    // survives. Seeds 1..4, each at least 85 and 90 on average.
    let mut counts = Vec::new();
    for seed in 1..=4u64 {
        let mut p = params(256, Weighting::CostToGo);
        p.seed = seed;
        p.temperature = Temperature::Adaptive(EssTarget::Fraction(0.01));
        let cfg = p.validate(N).unwrap();
        let mut engine = GpuEngine::<CartPole, 4, 1, N>::new(
            &ctx,
            gpu_cartpole(),
            &cfg,
            GpuEngineOptions::default(),
        )
        .unwrap();
        let mut mppi = Mppi::<f32, 4, 1, N>::new(p).unwrap();
        let mut x = SVector::<f32, 4>::zeros();
        let dt = 0.02f32;
        let mut up_steps = 0;
        // 8 s at 50 Hz; the plant is the Rust twin, integrated with 10 Euler substeps.
        for step in 0..400 {
            let out = mppi.step(&mut engine, &x, step as f32 * dt).unwrap();
            assert!(!out.status.degenerate);
            for _ in 0..10 {
                x = Dynamics::<f32, 4, 1>::step(&plant, &x, &out.control, 0.0, dt / 10.0);
            }
            if step >= 300 && 1.0 + x[1].cos() < 0.05 {
                up_steps += 1;
            }
        }
        eprintln!("seed {seed}: final state {x:?}, upright in {up_steps} of the last 100 steps");
        counts.push(up_steps);
    }
    let mean = counts.iter().sum::<i32>() as f64 / counts.len() as f64;
    assert!(
        counts.iter().all(|&c| c >= 85) && mean >= 90.0,
        "upright steps of the last 100, seeds 1..4: {counts:?}"
    );
}

#[test]
fn force_controlled_cartpole_matches_mppi_sim() {
    let Some(ctx) = gpu_common::context("force_controlled_cartpole_matches_mppi_sim") else {
        return;
    };
    let (dynamics, cost) = (
        SimCartPoleForce::<f32>::default(),
        CartPoleCost::<f32>::default(),
    );
    let x0 = SVector::<f32, 5>::new(0.1, -0.2, 0.3, 0.5, 0.4);
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        let mut p = MppiParams::<f32, 1>::isotropic(1.0, 10.0, 0.02, 128, 1.0);
        p.weighting = weighting;
        p.seed = 4;
        let cfg = p.validate(N).unwrap();
        let (worst, mut engine) = check_rollouts(
            &ctx,
            WgslPlant::new(CartPoleForceSwingUp::default()).unwrap(),
            &dynamics,
            &cost,
            &cfg,
            GpuEngineOptions::default(),
            x0,
            plan(),
            TOL,
        );
        eprintln!(
            "force cartpole {weighting:?}: worst du {:e}, cost {:e}",
            worst.du, worst.cost
        );
        let err = check_update(&mut engine, &cfg, x0, plan(), 1e-4);
        eprintln!("force cartpole {weighting:?}: worst update error {err:e}");
    }
}

#[test]
fn the_gpu_sampler_gives_the_reference_totals_and_serves_the_offload_host() {
    let Some(ctx) = gpu_common::context("the_gpu_sampler_gives_the_reference_totals") else {
        return;
    };
    let (dynamics, cost) = (
        CartPoleVelocity::<f32>::default(),
        CartPoleCost::<f32>::default(),
    );
    let x0 = SVector::<f32, 4>::new(0.1, -0.2, 0.3, 0.5);
    let p = params(300, Weighting::Total);
    let cfg = p.validate(N).unwrap();
    let mut reference = ReferenceEngine::<_, _, f32, 1, N>::new(dynamics, cost);
    let mut want = vec![0.0f32; 300];
    assert!(
        reference
            .sample_totals(&cfg, &x0, 0.0, &plan(), 4, 0, &mut want)
            .is_ok()
    );
    let mut engine =
        GpuEngine::<CartPole, 4, 1, N>::new(&ctx, gpu_cartpole(), &cfg, Default::default())
            .unwrap();
    // A range that does not start at 0, then the whole iteration.
    let mut part = vec![0.0f32; 100];
    engine
        .sample_totals(&cfg, &x0, 0.0, &plan(), 4, 150, &mut part)
        .unwrap();
    let mut all = vec![0.0f32; 300];
    engine
        .sample_totals(&cfg, &x0, 0.0, &plan(), 4, 0, &mut all)
        .unwrap();
    assert_eq!(part, all[150..250].to_vec());
    for (k, (g, w)) in all.iter().zip(&want).enumerate() {
        assert!(
            (g - w).abs() <= TOL.cost_rel * (1.0 + w.abs()),
            "rollout {k}: {g} against {w}"
        );
    }
    // The offload host answers through the GPU engine.
    let mut server = OffloadServer::<_, 4, 1, N>::new(engine, p).unwrap();
    let mut flat = [0.0f32; N];
    let n = plan().write_flat(&mut flat);
    let mut req = Request::new(
        4,
        p.seed,
        300,
        ResponseMode::AllCosts,
        0.0,
        x0.as_slice(),
        &flat[..n],
    )
    .unwrap();
    req.config_hash = server.config_hash(300).unwrap();
    assert_eq!(server.costs(&req).unwrap(), &all[..]);
}

/// The adaptive temperature on the device: the rollouts once, their totals read back and the
/// temperature fitted to them, the update's passes at that temperature. The plan is the core's
/// update of the device's own cost-to-go at the temperature fitted to its totals, and both are
/// near the reference engine's (whose costs differ by the device's rounding).
#[test]
fn the_gpu_engine_fits_the_temperature_to_its_own_costs() {
    use mppi_core::RolloutEngine;
    use mppi_core::engine::{StoredCosts, update_from_costs};
    use mppi_core::update::{EssTarget, Temperature, effective_samples_at, fit_temperature};
    let Some(ctx) = gpu_common::context("the_gpu_engine_fits_the_temperature") else {
        return;
    };
    let (dynamics, cost) = (
        CartPoleVelocity::<f32>::default(),
        CartPoleCost::<f32>::default(),
    );
    let x0 = SVector::<f32, 4>::new(0.1, -0.2, 0.3, 0.5);
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        let mut p = params(400, weighting);
        p.temperature = Temperature::Adaptive(EssTarget::Fraction(0.05));
        let cfg = p.validate(N).unwrap();
        let mut engine =
            GpuEngine::<CartPole, 4, 1, N>::new(&ctx, gpu_cartpole(), &cfg, Default::default())
                .unwrap();
        let mut got = plan();
        let status = engine.improve(&cfg, &x0, 0.0, &mut got, 3).unwrap();
        let mut rows = vec![[0.0f32; N]; 400];
        engine
            .sample_cost_to_go(&cfg, &x0, 0.0, &plan(), 3, 0, &mut rows)
            .unwrap();
        let totals: Vec<f32> = rows.iter().map(|r| r[0]).collect();
        // The device's own bisection: its temperature gives the target ESS on the host's
        // evaluation of the same totals within the search's tolerance (1e-3 of the target)
        // and their rounding, and is the host's fit within the interval that tolerance spans.
        let fit = fit_temperature(&totals, 20.0).unwrap();
        let min = totals.iter().copied().fold(f32::INFINITY, f32::min);
        let at_device = effective_samples_at(totals.iter().copied(), min, status.temperature);
        assert!(
            (at_device - 20.0).abs() < 0.03,
            "{weighting:?}: ESS {at_device}"
        );
        assert!((status.effective_samples - 20.0).abs() < 0.05, "{status:?}");
        let rel = (status.temperature - fit.temperature).abs() / fit.temperature;
        assert!(
            rel < 2e-3,
            "{weighting:?}: {} vs {}",
            status.temperature,
            fit.temperature
        );
        let costs = match weighting {
            Weighting::Total => StoredCosts::Totals(&totals),
            Weighting::CostToGo => StoredCosts::CostToGo(&rows),
        };
        let mut want = plan();
        update_from_costs(
            &cfg,
            &mppi_core::SeededNoise,
            &mut want,
            3,
            costs,
            status.temperature,
        )
        .unwrap();
        // The device's perturbations are the seeded ones within 2^-20 (1 + |z|).
        for (a, b) in got.iter().zip(want.iter()) {
            assert!(
                (a[0] - b[0]).abs() < 1e-3,
                "{weighting:?}: {} vs {}",
                a[0],
                b[0]
            );
        }
        // The reference engine: the same rollouts in f32 on the host.
        let mut reference = ReferenceEngine::<_, _, f32, 1, N>::new(dynamics, cost);
        let mut r = plan();
        let rs = reference.improve(&cfg, &x0, 0.0, &mut r, 3).unwrap();
        let rel = (rs.temperature - status.temperature).abs() / rs.temperature;
        assert!(
            rel < 2e-2,
            "{weighting:?}: {} vs {}",
            status.temperature,
            rs.temperature
        );
        for (a, b) in got.iter().zip(r.iter()) {
            assert!(
                (a[0] - b[0]).abs() < 5e-2,
                "{weighting:?}: {} vs {}",
                a[0],
                b[0]
            );
        }
        assert_ne!(got, plan(), "the update moved the plan");
    }
    // A target of every rollout, which no temperature reaches: the flattest weights of the
    // interval, `spread e^17`, as on the host.
    let mut p = params(400, Weighting::Total);
    p.temperature = Temperature::Adaptive(EssTarget::Fraction(1.0));
    let cfg = p.validate(N).unwrap();
    let mut engine =
        GpuEngine::<CartPole, 4, 1, N>::new(&ctx, gpu_cartpole(), &cfg, Default::default())
            .unwrap();
    let mut got = plan();
    let status = engine.improve(&cfg, &x0, 0.0, &mut got, 4).unwrap();
    let mut totals = vec![0.0f32; 400];
    engine
        .sample_totals(&cfg, &x0, 0.0, &plan(), 4, 0, &mut totals)
        .unwrap();
    let fit = fit_temperature(&totals, 400.0).unwrap();
    let rel = (status.temperature - fit.temperature).abs() / fit.temperature;
    assert!(rel < 1e-5, "{} vs {}", status.temperature, fit.temperature);
    assert!(status.effective_samples > 390.0, "{status:?}");
}
