//! Sampling apart from the update: every engine's `Sampler` gives the totals of its own
//! rollouts, for any range, and under total weighting `improve` is those totals followed by the
//! core's update (the split API's `feed_total`, which regenerates the perturbations from the
//! seed, as the MCU does with an offload host's costs). The offload host serves through any of
//! them.

use mppi_core::link::{Request, ResponseMode};
use mppi_core::nalgebra::SVector;
use mppi_core::{
    Mppi, MppiParams, Plan, ReferenceEngine, RolloutEngine, Sampler, UpdateStatus, Weighting,
};
use mppi_host_gpu::cpu::{BatchEngine, ThreadedEngine, Workers};
use mppi_host_gpu::offload::OffloadServer;
use mppi_sim::batch::CartPole;

const N: usize = 40;
const K: usize = 300;

fn params() -> MppiParams<f32, 1> {
    let mut p = MppiParams::<f32, 1>::isotropic(2.0, 1.0, 0.02, K, 3.0);
    p.weighting = Weighting::Total;
    p.seed = 9;
    p
}

fn x0() -> SVector<f32, 5> {
    SVector::<f32, 5>::new(0.1, 0.0, 2.5, 0.3, 0.0)
}

/// The totals of all `K` rollouts of iteration 0 around `plan`, asked for in three ranges.
fn totals<S: Sampler<f32, 5, 1, N>>(sampler: &mut S, plan: &Plan<f32, 1, N>) -> Vec<f32> {
    let cfg = params().validate(N).unwrap();
    let mut costs = vec![f32::NAN; K];
    let (a, rest) = costs.split_at_mut(7);
    let (b, c) = rest.split_at_mut(150);
    for (first, part) in [(0u32, a), (7, b), (157, c)] {
        assert!(
            sampler
                .sample_totals(&cfg, &x0(), 0.0, plan, 0, first, part)
                .is_ok()
        );
    }
    costs
}

/// A plan that is not all zeros, so the rollouts depend on it.
fn plan() -> Plan<f32, 1, N> {
    let mut p = Plan::<f32, 1, N>::filled(SVector::<f32, 1>::zeros());
    for (i, u) in p.iter_mut().enumerate() {
        u[0] = (i as f32 * 0.2).sin();
    }
    p
}

/// The split API's update of `plan()` at iteration 0 from `costs`.
fn split_update(costs: &[f32]) -> (Plan<f32, 1, N>, UpdateStatus<f32>) {
    let mut mppi = Mppi::<f32, 5, 1, N>::new(params()).unwrap();
    mppi.set_plan(plan());
    let ticket = mppi.begin();
    for (k, c) in costs.iter().enumerate() {
        assert!(mppi.feed_total(ticket.iteration, k as u32, *c).is_ok());
    }
    let status = mppi.finish();
    (*mppi.plan(), status)
}

/// `engine.improve` of `plan()` at iteration 0.
fn improved<E: RolloutEngine<f32, 5, 1, N>>(
    engine: &mut E,
) -> (Plan<f32, 1, N>, UpdateStatus<f32>) {
    let cfg = params().validate(N).unwrap();
    let mut p = plan();
    let status = engine.improve(&cfg, &x0(), 0.0, &mut p, 0).ok().unwrap();
    (p, status)
}

fn max_diff(a: &Plan<f32, 1, N>, b: &Plan<f32, 1, N>) -> f32 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x[0] - y[0]).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_reference_engine_improves_by_its_sampler_then_the_update_bit_for_bit() {
    let mut engine =
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let costs = totals(&mut engine, &plan());
    assert!(costs.iter().all(|c| c.is_finite()));
    let (a, sa) = improved(&mut engine);
    let (b, sb) = split_update(&costs);
    assert_eq!(sa, sb);
    assert_eq!(a, b);
    assert_ne!(a, plan(), "the update moved the plan");
}

#[test]
fn the_threaded_engines_totals_are_the_references_bit_for_bit_on_any_thread_count() {
    let mut reference =
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let want = totals(&mut reference, &plan());
    for threads in [1, 3] {
        let mut engine = ThreadedEngine::<_, _, f32, 1, N>::with_workers(
            CartPole::default(),
            CartPole::default(),
            Workers::with_threads(threads).unwrap(),
        );
        let got = totals(&mut engine, &plan());
        assert_eq!(
            got.iter().map(|c| c.to_bits()).collect::<Vec<_>>(),
            want.iter().map(|c| c.to_bits()).collect::<Vec<_>>(),
            "{threads} threads"
        );
        // Its improve is the same update, up to the rounding of the chunk merge.
        let (a, sa) = improved(&mut engine);
        let (b, sb) = split_update(&got);
        assert!(
            max_diff(&a, &b) < 1e-5,
            "{threads} threads: {}",
            max_diff(&a, &b)
        );
        assert_eq!(sa.min_cost, sb.min_cost);
    }
}

#[test]
fn the_batched_engines_totals_and_update_agree_with_the_reference() {
    let mut reference =
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    let want = totals(&mut reference, &plan());
    let mut engine = BatchEngine::<_, 1, N>::new(CartPole::default());
    let got = totals(&mut engine, &plan());
    // The batch model's lane code rounds differently from its scalar code (`cpu_batch`).
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-4 * (1.0 + w.abs()),
            "rollout {k}: {g} against {w}"
        );
    }
    // Its improve is the core's update of its own totals, within rounding.
    let (a, sa) = improved(&mut engine);
    let (b, sb) = split_update(&got);
    assert!(max_diff(&a, &b) < 1e-4, "{}", max_diff(&a, &b));
    assert!((sa.effective_samples - sb.effective_samples).abs() < 1e-3 * sb.effective_samples);
    assert_eq!((sa.rollouts, sa.non_finite), (sb.rollouts, sb.non_finite));
}

/// An offload request for all `K` costs around `plan()` from `x0()` at iteration 0, with the
/// server's configuration hash.
fn request<S>(server: &OffloadServer<S, 5, 1, N>) -> Request
where
    S: Sampler<f32, 5, 1, N>,
    S::Error: std::error::Error + Send + Sync + 'static,
{
    let mut flat = [0.0f32; N];
    let n = plan().write_flat(&mut flat);
    let p = params();
    let mut r = Request::new(
        0,
        p.seed,
        K as u32,
        ResponseMode::AllCosts,
        0.0,
        x0().as_slice(),
        &flat[..n],
    )
    .unwrap();
    r.config_hash = server.config_hash(K as u32).unwrap();
    r
}

#[test]
fn the_offload_host_serves_through_any_engine() {
    let mut reference = OffloadServer::<_, 5, 1, N>::new(
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default()),
        params(),
    )
    .unwrap();
    let req = request(&reference);
    let want = reference.costs(&req).unwrap().to_vec();
    let mut direct =
        ReferenceEngine::<_, _, f32, 1, N>::new(CartPole::default(), CartPole::default());
    assert_eq!(
        want,
        totals(&mut direct, &plan()),
        "the server asks its engine, nothing else"
    );

    let mut batched = OffloadServer::<_, 5, 1, N>::new(
        BatchEngine::<_, 1, N>::new(CartPole::default()),
        params(),
    )
    .unwrap();
    let got = batched.costs(&req).unwrap();
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-4 * (1.0 + w.abs()),
            "rollout {k}: {g} against {w}"
        );
    }
    // The whole answer goes out: ceil(K / CHUNK_COSTS) cost frames.
    let bytes = batched.answer(1, 1, &req).unwrap();
    assert!(bytes.len() > K * 4);
}
