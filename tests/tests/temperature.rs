//! The adaptive temperature on the CPU engines: each fits the temperature to its own
//! iteration's costs and updates from them, and agrees with the core's reference engine (which
//! recomputes its rollouts for the search) and with the core's update from stored costs.

use mppi_core::engine::{StoredCosts, update_from_costs};
use mppi_core::nalgebra::SVector;
use mppi_core::update::{EssTarget, Temperature, fit_temperature};
use mppi_core::{
    MppiParams, Plan, ReferenceEngine, RolloutEngine, Sampler, SeededNoise, UpdateStatus, Weighting,
};
use mppi_host_gpu::cpu::{BatchEngine, ThreadedEngine, Workers};
use mppi_sim::batch::CartPole;

const N: usize = 40;

fn params(k: usize, weighting: Weighting) -> MppiParams<f32, 1> {
    let mut p = MppiParams::<f32, 1>::isotropic(0.05, 1.0, 0.02, k, 3.0);
    p.weighting = weighting;
    p.seed = 5;
    p.u_min[0] = -8.0;
    p.u_max[0] = 8.0;
    p.temperature = Temperature::Adaptive(EssTarget::Fraction(0.05));
    p
}

fn x0() -> SVector<f32, 5> {
    SVector::<f32, 5>::new(0.1, 0.0, 2.5, 0.3, 0.0)
}

fn plan() -> Plan<f32, 1, N> {
    let mut p = Plan::<f32, 1, N>::filled(SVector::<f32, 1>::zeros());
    for (i, u) in p.iter_mut().enumerate() {
        u[0] = (i as f32 * 0.2).sin();
    }
    p
}

fn improved<E: RolloutEngine<f32, 5, 1, N>>(
    engine: &mut E,
    p: MppiParams<f32, 1>,
) -> (Plan<f32, 1, N>, UpdateStatus<f32>) {
    let cfg = p.validate(N).unwrap();
    let mut out = plan();
    let status = engine.improve(&cfg, &x0(), 0.0, &mut out, 2).ok().unwrap();
    (out, status)
}

/// The core's update from `engine`'s own costs at the temperature fitted to them.
fn from_own_costs<E: Sampler<f32, 5, 1, N>>(
    engine: &mut E,
    p: MppiParams<f32, 1>,
) -> (Plan<f32, 1, N>, UpdateStatus<f32>) {
    let cfg = p.validate(N).unwrap();
    let k = p.rollouts;
    let mut rows = vec![[0.0f32; N]; k];
    assert!(
        engine
            .sample_cost_to_go(&cfg, &x0(), 0.0, &plan(), 2, 0, &mut rows)
            .is_ok()
    );
    let totals: Vec<f32> = rows.iter().map(|r| r[0]).collect();
    let tau = fit_temperature(&totals, cfg.ess_target().unwrap())
        .unwrap()
        .temperature;
    let costs = match p.weighting {
        Weighting::Total => StoredCosts::Totals(&totals),
        Weighting::CostToGo => StoredCosts::CostToGo(&rows),
    };
    let mut out = plan();
    let status = update_from_costs(&cfg, &SeededNoise, &mut out, 2, costs, tau).unwrap();
    (out, status)
}

fn max_diff(a: &Plan<f32, 1, N>, b: &Plan<f32, 1, N>) -> f32 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x[0] - y[0]).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_threaded_engine_fits_and_updates_as_the_reference_does() {
    for weighting in [Weighting::Total, Weighting::CostToGo] {
        for (k, exact) in [(60, true), (500, false)] {
            let p = params(k, weighting);
            let mut reference =
                ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
            let (want, ws) = improved(&mut reference, p);
            assert!(!ws.degenerate);
            // The target: 5 % of K, to the search's tolerance.
            let target = 0.05 * k as f32;
            assert!(
                (ws.effective_samples - target).abs() <= 2e-3 * target,
                "{ws:?}"
            );
            assert_ne!(want, plan(), "the update moved the plan");
            for threads in [1, 3] {
                let mut engine = ThreadedEngine::<_, _, f32, 1, N>::with_workers(
                    CartPole::default(),
                    CartPole::default(),
                    Workers::with_threads(threads).unwrap(),
                );
                let (got, gs) = improved(&mut engine, p);
                // The same totals bit for bit, so the same fitted temperature.
                assert_eq!(gs.temperature, ws.temperature, "{weighting:?} K {k}");
                assert_eq!(gs.min_cost, ws.min_cost);
                if exact {
                    // One chunk: no merge, the reference's plan bit for bit.
                    assert_eq!(got, want, "{weighting:?} K {k} {threads} threads");
                } else {
                    let d = max_diff(&got, &want);
                    assert!(d < 1e-5, "{weighting:?} K {k} {threads} threads: {d}");
                }
            }
        }
    }
}

#[test]
fn the_batched_engine_updates_from_its_own_costs_at_their_temperature() {
    for weighting in [Weighting::Total, Weighting::CostToGo] {
        let p = params(700, weighting);
        let mut engine = BatchEngine::<_, 1, N>::new(CartPole::default());
        let (got, gs) = improved(&mut engine, p);
        let (want, ws) = from_own_costs(&mut engine, p);
        assert_eq!(gs.temperature, ws.temperature, "{weighting:?}");
        let d = max_diff(&got, &want);
        assert!(d < 1e-5, "{weighting:?}: {d}");
        // Its costs are the reference's within the lane rounding (`cpu_batch`), and so is the
        // temperature fitted to them, to the ESS tolerance.
        let mut reference =
            ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
        let (_, rs) = improved(&mut reference, p);
        let rel = (gs.temperature - rs.temperature).abs() / rs.temperature;
        assert!(
            rel < 2e-2,
            "{weighting:?}: temperature {} vs {}",
            gs.temperature,
            rs.temperature
        );
        let target = 0.05 * 700.0;
        assert!(
            (gs.effective_samples - target).abs() <= 2e-3 * target,
            "{gs:?}"
        );
    }
}

#[test]
fn a_fixed_temperature_reaches_every_cpu_engine() {
    let mut p = params(200, Weighting::CostToGo);
    p.temperature = Temperature::Fixed(30.0);
    let mut reference =
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let (want, ws) = improved(&mut reference, p);
    let mut threaded =
        ThreadedEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let (got, gs) = improved(&mut threaded, p);
    let mut batch = BatchEngine::<_, 1, N>::new(CartPole::default());
    let (bat, bs) = improved(&mut batch, p);
    for s in [ws, gs, bs] {
        assert_eq!(s.temperature, 30.0);
    }
    assert!(max_diff(&got, &want) < 1e-5);
    assert!(max_diff(&bat, &want) < 1e-3, "{}", max_diff(&bat, &want));
    // Far more than one rollout carries weight at this temperature.
    assert!(ws.effective_samples > 5.0, "{ws:?}");
    assert!((bs.effective_samples - ws.effective_samples).abs() < 1e-2 * ws.effective_samples);
}
