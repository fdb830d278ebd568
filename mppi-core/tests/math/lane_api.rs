//! The one weighting's public pieces against direct computations: `Weights` (exponent, clamp,
//! cutoff, the caller's exponential), `LogSumExp`, the lane API `Accumulator::add_reduced`, and
//! the reference engine's `Sampler`.

use crate::common::Drift;
use mppi_core::rollout::{RolloutBuffers, simulate};
use mppi_core::update::{Accumulator, LogSumExp, Reduced, Weights, weight_cutoff};
use mppi_core::{Mppi, MppiParams, Plan, ReferenceEngine, RolloutEngine, Sampler};
use mppi_core::{UpdateStatus, Weighting};
use nalgebra::SVector;

type V = SVector<f64, 2>;
const N: usize = 3;

#[test]
fn weights_follow_the_formula_with_its_clamp_and_cutoff() {
    let w = Weights::new(0.5f64);
    assert_eq!(w.inv_lambda(), 2.0);
    assert_eq!(w.cutoff(), weight_cutoff::<f64>());
    assert!((w.cutoff() - (24.0 - f64::EPSILON.ln())).abs() < 1e-12);
    assert_eq!(w.exponent(4.0, 1.5), 5.0);
    assert!(w.is_usable() && w.accepts(3.0));
    assert!(!w.accepts(f64::NAN) && !w.accepts(f64::INFINITY) && !w.accepts(-f64::INFINITY));
    // The caller's exponential sees the clamped, negated exponent: the identity shows it.
    let id = |x: f64| x;
    assert_eq!(w.relative_with(4.0, 1.5, id), -5.0);
    assert_eq!(w.relative_with(1.0, 1.5, id), 0.0); // exponent -1 clamps to 0 (then -0)
    let edge = 1.5 + w.cutoff() / 2.0; // exponent exactly the cutoff: kept
    assert_eq!(w.relative_with(edge, 1.5, id), -w.cutoff());
    let beyond = 1.5 + w.cutoff() * (1.0 + 1e-12) / 2.0;
    assert_eq!(w.relative_with(beyond, 1.5, id), 0.0);
    // In f64 the core's exponential is `exp`.
    for i in 0..200 {
        let c = 1.5 + i as f64 * 0.17;
        let want = if (c - 1.5) * 2.0 > w.cutoff() {
            0.0
        } else {
            (-(c - 1.5) * 2.0).exp()
        };
        assert_eq!(w.relative(c, 1.5), want, "cost {c}");
        assert_eq!(w.relative_with(c, 1.5, f64::exp), want);
        assert_eq!(w.relative_or_skip(c, 1.5), want);
    }
}

#[test]
fn log_sum_exp_sums_report_what_they_hold() {
    let s = LogSumExp::from_sums(2.0f64, 1.5, 1.25);
    assert!(!s.is_empty());
    assert_eq!((s.min(), s.sum(), s.sum_sq()), (2.0, 1.5, 1.25));
    assert_eq!(s.effective_samples(), 1.5 * 1.5 / 1.25);
    let e = LogSumExp::from_sums(2.0f64, 0.0, 3.0);
    assert!(e.is_empty());
    assert_eq!(e, LogSumExp::empty());
    assert_eq!(e.effective_samples(), 0.0);
}

/// Costs (cost-to-go) and perturbations of rollout `k`; rollout 3's total is NaN.
fn rollout(k: usize) -> ([f64; N], [V; N]) {
    let f = k as f64;
    let mut ctg = [4.0 + (1.3 * f).sin(), 2.0 + (0.7 * f).cos(), 1.0 + 0.1 * f];
    if k == 3 {
        ctg[0] = f64::NAN;
    }
    let du = core::array::from_fn(|i| V::new((f + i as f64).sin(), (0.5 * f).cos()));
    (ctg, du)
}

/// `Reduced` of rollouts `ks` computed the way a SIMD engine does: weights against the block's
/// own minimum per slot, plain sums.
fn reduce(weighting: Weighting, weights: &Weights<f64>, ks: &[usize]) -> Reduced<f64, 2, N> {
    let mut r = Reduced::<f64, 2, N>::empty();
    r.rollouts = ks.len() as u32;
    let live: Vec<_> = ks
        .iter()
        .map(|&k| rollout(k))
        .filter(|(c, _)| c[0].is_finite())
        .collect();
    r.non_finite = (ks.len() - live.len()) as u32;
    r.mean_cost = live.iter().map(|(c, _)| c[0]).sum::<f64>() / live.len().max(1) as f64;
    let slot = |i: usize| {
        let min = live.iter().map(|(c, _)| c[i]).fold(f64::INFINITY, f64::min);
        let w: Vec<f64> = live
            .iter()
            .map(|(c, _)| weights.relative(c[i], min))
            .collect();
        let sums = LogSumExp::from_sums(min, w.iter().sum(), w.iter().map(|x| x * x).sum());
        (sums, w)
    };
    let (total, w0) = slot(0);
    r.total = total;
    for i in 0..N {
        let (s, w) = match weighting {
            Weighting::Total => (total, w0.clone()),
            Weighting::CostToGo => slot(i),
        };
        r.steps[i] = s;
        r.weighted[i] = live.iter().zip(&w).map(|((_, du), w)| du[i] * *w).sum();
    }
    r
}

#[test]
fn add_reduced_is_the_streaming_update_of_the_same_rollouts() {
    for weighting in [Weighting::Total, Weighting::CostToGo] {
        for lambda in [0.05, 0.7, 9.0] {
            let mut stream = Accumulator::<f64, 2, N>::new(weighting, lambda);
            for k in 0..12 {
                let (ctg, du) = rollout(k);
                match weighting {
                    Weighting::Total => stream.add_total(ctg[0], du),
                    Weighting::CostToGo => stream.add_cost_to_go(&ctg, du),
                }
            }
            let weights = *stream.weights();
            let mut lanes = Accumulator::<f64, 2, N>::new(weighting, lambda);
            // Two blocks, the second one first: the order of blocks does not matter.
            lanes.add_reduced(&reduce(weighting, &weights, &[5, 6, 7, 8, 9, 10, 11]));
            lanes.add_reduced(&reduce(weighting, &weights, &[0, 1, 2, 3, 4]));
            let (a, b) = (stream.status(), lanes.status());
            assert_eq!((a.rollouts, a.non_finite), (12, 1));
            assert_eq!((b.rollouts, b.non_finite), (12, 1));
            assert_eq!(a.min_cost, b.min_cost);
            assert!((a.mean_cost - b.mean_cost).abs() < 1e-12);
            let finite: Vec<f64> = (0..12)
                .map(|k| rollout(k).0[0])
                .filter(|c| c.is_finite())
                .collect();
            let want = finite.iter().sum::<f64>() / finite.len() as f64;
            assert!(
                (a.mean_cost - want).abs() < 1e-12,
                "{} vs {want}",
                a.mean_cost
            );
            assert!((a.effective_samples - b.effective_samples).abs() < 1e-12);
            for i in 0..N {
                let (x, y) = (stream.mean_perturbation(i), lanes.mean_perturbation(i));
                assert!(
                    (x.unwrap() - y.unwrap()).norm() < 1e-12,
                    "{weighting:?} lambda {lambda} step {i}"
                );
            }
        }
    }
}

#[test]
fn an_empty_reduced_block_only_adds_its_counts() {
    let mut acc = Accumulator::<f64, 2, N>::new(Weighting::CostToGo, 1.0);
    let (ctg, du) = rollout(1);
    acc.add_cost_to_go(&ctg, du);
    let before = acc.clone();
    let mut r = Reduced::<f64, 2, N>::empty();
    r.rollouts = 4;
    r.non_finite = 4;
    acc.add_reduced(&r);
    let (a, b) = (before.status(), acc.status());
    assert_eq!((b.rollouts, b.non_finite), (5, 4));
    assert_eq!(
        (a.min_cost, a.mean_cost, a.effective_samples),
        (b.min_cost, b.mean_cost, b.effective_samples)
    );
    for i in 0..N {
        assert_eq!(before.mean_perturbation(i), acc.mean_perturbation(i));
    }
    let mut fresh = Accumulator::<f64, 2, N>::new(Weighting::Total, 1.0);
    fresh.add_reduced(&r);
    assert_eq!(
        fresh.status(),
        UpdateStatus::degenerate(4, 4),
        "nothing finite: degenerate"
    );
}

#[test]
fn the_reference_sampler_is_its_rollouts_and_improve_is_sampler_then_update() {
    let mut p = MppiParams::<f64, 2>::isotropic(0.8, 2.0, 0.1, 20, 1.5);
    p.weighting = Weighting::Total;
    p.seed = 4;
    let cfg = p.validate(6).unwrap();
    let x0 = SVector::<f64, 1>::new(0.3);
    let plan = Plan::<f64, 2, 6>::filled(V::new(0.2, -0.1));
    let mut engine = ReferenceEngine::<_, _, f64, 2, 6>::new(Drift, Drift);
    // A range from 5: rollout indices 5..13.
    let mut part = [0.0; 8];
    engine
        .sample_totals(&cfg, &x0, 0.25, &plan, 7, 5, &mut part)
        .unwrap();
    let mut buf = RolloutBuffers::<f64, 2, 6>::default();
    for (i, c) in part.iter().enumerate() {
        let want = simulate(
            &Drift,
            &Drift,
            &cfg,
            &x0,
            0.25,
            &plan,
            7,
            5 + i as u32,
            &mut buf,
        );
        assert_eq!(*c, want, "rollout {}", 5 + i);
    }
    // Through a mutable reference: the same.
    let mut again = [0.0; 8];
    Sampler::<f64, 1, 2, 6>::sample_totals(
        &mut &mut engine,
        &cfg,
        &x0,
        0.25,
        &plan,
        7,
        5,
        &mut again,
    )
    .unwrap();
    assert_eq!(part, again);
    // improve = all totals, then the split API's update (which regenerates the perturbations).
    let mut mppi = Mppi::<f64, 1, 2, 6>::new(p).unwrap();
    mppi.set_plan(plan);
    let mut totals = [0.0; 20];
    engine
        .sample_totals(
            &cfg,
            &x0,
            0.0,
            mppi.plan(),
            mppi.iteration(),
            0,
            &mut totals,
        )
        .unwrap();
    let ticket = mppi.begin();
    for (k, c) in totals.iter().enumerate() {
        mppi.feed_total(ticket.iteration, k as u32, *c).unwrap();
    }
    let split = mppi.finish();
    let mut improved = plan;
    let direct = engine.improve(&cfg, &x0, 0.0, &mut improved, 0).unwrap();
    assert_eq!(split, direct);
    assert_eq!(mppi.plan(), &improved);
    assert_ne!(improved, plan);
}
