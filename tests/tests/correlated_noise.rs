//! Time-correlated exploration noise (`MppiParams::noise_correlation`) on the CPU engines: the
//! threaded engine's rollouts are the core's bit for bit, the SIMD engine's lanes colour the
//! same seeded normals and charge the same likelihood-ratio correction within their rounding,
//! with a non-diagonal covariance within a step.

use mppi_core::nalgebra::SVector;
use mppi_core::plant::PlantModel;
use mppi_core::{MppiParams, Plan, ReferenceEngine, RolloutEngine, Sampler, Weighting};
use mppi_host_gpu::cpu::{BatchEngine, ThreadedEngine};
use mppi_sim::batch::{CartPole, DiffDriveToGoal};

const N: usize = 40;
const K: usize = 200;

fn cartpole_params(corr: f32) -> MppiParams<f32, 1> {
    let mut p = MppiParams::<f32, 1>::isotropic(2.0, 1.5, 0.02, K, 3.0);
    p.weighting = Weighting::Total;
    p.seed = 3;
    p.noise_correlation = corr;
    p
}

fn totals<S, const NX: usize, const NU: usize>(
    sampler: &mut S,
    p: &MppiParams<f32, NU>,
    x0: &SVector<f32, NX>,
    plan: &Plan<f32, NU, N>,
) -> Vec<f32>
where
    S: Sampler<f32, NX, NU, N>,
{
    let cfg = p.validate(N).unwrap();
    let mut costs = vec![f32::NAN; p.rollouts];
    assert!(
        sampler
            .sample_totals(&cfg, x0, 0.0, plan, 1, 0, &mut costs)
            .is_ok()
    );
    costs
}

fn close(got: &[f32], want: &[f32], tol: f32, what: &str) {
    assert_eq!(got.len(), want.len());
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol * (1.0 + w.abs()),
            "{what}: rollout {k}: {g} against {w}"
        );
    }
}

fn cartpole_plan() -> Plan<f32, 1, N> {
    let mut plan = Plan::<f32, 1, N>::filled(SVector::<f32, 1>::zeros());
    for (i, u) in plan.iter_mut().enumerate() {
        u[0] = (i as f32 * 0.2).sin();
    }
    plan
}

#[test]
fn every_cpu_engine_samples_and_charges_the_cores_correlated_noise() {
    let x0 = SVector::<f32, 5>::new(0.1, 0.0, 2.5, 0.3, 0.0);
    let plan = cartpole_plan();
    let mut reference =
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let white = totals(&mut reference, &cartpole_params(0.0), &x0, &plan);
    let mut threaded =
        ThreadedEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let mut batch = BatchEngine::<_, 1, N>::new(CartPole::default());
    for corr in [0.5f32, 0.9] {
        let p = cartpole_params(corr);
        let want = totals(&mut reference, &p, &x0, &plan);
        // The correlation changes the rollouts: a real part of what is compared.
        let moved = want.iter().zip(&white).filter(|(w, c)| w != c).count();
        assert!(
            moved > K * 9 / 10,
            "a = {corr}: only {moved} rollouts changed"
        );
        assert_eq!(
            totals(&mut threaded, &p, &x0, &plan),
            want,
            "a = {corr}: the core's rollouts, bit for bit"
        );
        close(&totals(&mut batch, &p, &x0, &plan), &want, 1e-4, "batch");
    }
    // Without the correlation the batch engine is unchanged.
    close(
        &totals(&mut batch, &cartpole_params(0.0), &x0, &plan),
        &white,
        1e-4,
        "batch white",
    );
}

/// A non-diagonal `Sigma_u` (the two wheels' noise correlated at 0.6) with time correlation:
/// the diff-drive's lanes against the core's rollouts.
#[test]
fn the_simd_lanes_colour_a_non_diagonal_covariance_like_the_core() {
    let mut p = DiffDriveToGoal::benchmark_params(96);
    let (s0, s1) = (p.noise_cov[(0, 0)], p.noise_cov[(1, 1)]);
    p.noise_cov[(0, 1)] = 0.6 * (s0 * s1).sqrt();
    p.noise_cov[(1, 0)] = p.noise_cov[(0, 1)];
    p.weighting = Weighting::Total;
    let x0 = DiffDriveToGoal::benchmark_start();
    let plan = Plan::<f32, 2, N>::filled(p.u_init);
    let model = PlantModel(DiffDriveToGoal::benchmark());
    let mut reference = ReferenceEngine::<_, _, f32, 2, N>::new(model.clone(), model.clone());
    let mut batch = BatchEngine::<_, 2, N>::new(model.clone());
    let white = totals(&mut reference, &p, &x0, &plan);
    for corr in [0.6f32, 0.95] {
        p.noise_correlation = corr;
        let want = totals(&mut reference, &p, &x0, &plan);
        let moved = want.iter().zip(&white).filter(|(w, c)| w != c).count();
        assert!(moved > 90, "a = {corr}: only {moved} rollouts changed");
        close(
            &totals(&mut batch, &p, &x0, &plan),
            &want,
            1e-4,
            "diff-drive batch",
        );
    }
}

/// A whole iteration: the plans of the reference, threaded and SIMD engines after an update
/// under correlated noise agree (the threaded engine merges its chunks in another order).
#[test]
fn the_plans_agree_after_updates_under_correlated_noise() {
    let x0 = SVector::<f32, 5>::new(0.0, 0.0, 3.0, 0.0, 0.0);
    let mut p = cartpole_params(0.7);
    p.weighting = Weighting::CostToGo;
    p.lambda = 5.0;
    let cfg = p.validate(N).unwrap();
    let mut plans = Vec::new();
    let mut reference =
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let mut threaded =
        ThreadedEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let mut batch = BatchEngine::<_, 1, N>::new(CartPole::default());
    let mut plan = Plan::<f32, 1, N>::filled(SVector::zeros());
    for it in 0..1 {
        let _ = reference.improve(&cfg, &x0, 0.0, &mut plan, it);
    }
    plans.push(plan);
    let mut plan = Plan::<f32, 1, N>::filled(SVector::zeros());
    for it in 0..1 {
        let _ = threaded.improve(&cfg, &x0, 0.0, &mut plan, it);
    }
    let threaded_worst = plan
        .iter()
        .zip(plans[0].iter())
        .map(|(a, b)| (a - b).norm())
        .fold(0.0f32, f32::max);
    assert!(
        threaded_worst < 1e-3,
        "threaded plan differs by {threaded_worst}"
    );
    let mut plan = Plan::<f32, 1, N>::filled(SVector::zeros());
    for it in 0..1 {
        let _ = batch.improve(&cfg, &x0, 0.0, &mut plan, it);
    }
    let worst = plan
        .iter()
        .zip(plans[0].iter())
        .map(|(a, b)| (a - b).norm())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-3, "batch plan differs by {worst}");
    // The update moved the plan: the comparison is not of two untouched plans.
    assert!(plans[0].iter().any(|u| u[0].abs() > 0.1));
}
