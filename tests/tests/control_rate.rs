//! The control-rate penalty on the CPU engines: the threaded engine's rollouts are the core's,
//! and the SIMD engine's lanes charge the same penalty within their rounding.

use mppi_core::nalgebra::SVector;
use mppi_core::{MppiParams, Plan, ReferenceEngine, Sampler, Weighting};
use mppi_host_gpu::cpu::{BatchEngine, ThreadedEngine};
use mppi_sim::batch::CartPole;

const N: usize = 40;
const K: usize = 200;

fn totals<S: Sampler<f32, 5, 1, N>>(sampler: &mut S, rate: f32) -> Vec<f32> {
    let mut p = MppiParams::<f32, 1>::isotropic(2.0, 1.0, 0.02, K, 3.0);
    p.weighting = Weighting::Total;
    p.seed = 3;
    p.control_rate_weight = rate;
    let cfg = p.validate(N).unwrap();
    let x0 = SVector::<f32, 5>::new(0.1, 0.0, 2.5, 0.3, 0.0);
    let mut plan = Plan::<f32, 1, N>::filled(SVector::<f32, 1>::zeros());
    for (i, u) in plan.iter_mut().enumerate() {
        u[0] = (i as f32 * 0.2).sin();
    }
    let mut costs = vec![f32::NAN; K];
    assert!(
        sampler
            .sample_totals(&cfg, &x0, 0.0, &plan, 1, 0, &mut costs)
            .is_ok()
    );
    costs
}

#[test]
fn every_cpu_engine_charges_the_cores_control_rate_penalty() {
    let mut reference =
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let plain = totals(&mut reference, 0.0);
    let want = totals(&mut reference, 0.01);
    // The penalty is a real part of the cost here.
    let added: f32 = want.iter().zip(&plain).map(|(w, p)| w - p).sum::<f32>() / K as f32;
    let mean: f32 = plain.iter().sum::<f32>() / K as f32;
    assert!(added > 0.05 * mean, "penalty {added} against cost {mean}");
    let mut threaded =
        ThreadedEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    assert_eq!(
        totals(&mut threaded, 0.01),
        want,
        "the core's rollouts, bit for bit"
    );
    let mut batch = BatchEngine::<_, 1, N>::new(CartPole::default());
    let got = totals(&mut batch, 0.01);
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-4 * (1.0 + w.abs()),
            "rollout {k}: {g} against {w}"
        );
    }
    // Without the penalty the batch engine is unchanged.
    let got0 = totals(&mut batch, 0.0);
    for (g, w) in got0.iter().zip(&plain) {
        assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()));
    }
}
