//! The weights' own temperature: the effective-sample-size fit against a direct computation,
//! its validation, and the adaptive iteration of the reference engine, the stored-costs path
//! and the split API against the same update written out by hand.

use crate::common::Drift;
use mppi_core::engine::{StoredCosts, improve_from_stored, update_from_costs};
use mppi_core::rollout::{RolloutBuffers, simulate};
use mppi_core::update::{
    CostRange, ESS_TOLERANCE, EssTarget, MAX_SEARCH_STEPS, Temperature, effective_samples_at,
    fit_temperature, fit_temperature_with,
};
use mppi_core::{
    Accumulator, FeedError, Mppi, MppiParams, ParamError, Plan, ReferenceEngine, RolloutEngine,
    SeededNoise, Weighting,
};
use nalgebra::SVector;
use proptest::prelude::*;

use super::common::config;

/// `(sum w)^2 / sum w^2` with `w = exp(-(c - min)/tau)` in plain f64, no cutoff.
fn direct_ess(costs: &[f64], tau: f64) -> f64 {
    let finite: Vec<f64> = costs.iter().copied().filter(|c| c.is_finite()).collect();
    let min = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let w: Vec<f64> = finite.iter().map(|c| (-(c - min) / tau).exp()).collect();
    let s: f64 = w.iter().sum();
    s * s / w.iter().map(|x| x * x).sum::<f64>()
}

fn spread_costs(k: usize, scale: f64) -> Vec<f64> {
    (0..k)
        .map(|i| 100.0 + scale * (1.0 + ((i as f64) * 0.61).sin()) * (1.0 + (i % 7) as f64))
        .collect()
}

#[test]
fn effective_samples_at_is_the_direct_sum() {
    let costs = spread_costs(300, 3.0);
    let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
    for tau in [0.01, 0.3, 2.0, 40.0, 1e4] {
        let got = effective_samples_at(costs.iter().copied(), min, tau);
        let want = direct_ess(&costs, tau);
        assert!(
            (got - want).abs() <= 1e-9 * want,
            "tau {tau}: {got} vs {want}"
        );
    }
    // Non-finite costs weigh nothing; an unusable temperature gives 0.
    let mut with_nan = costs.clone();
    with_nan.extend([f64::NAN, f64::INFINITY]);
    assert_eq!(
        effective_samples_at(with_nan.iter().copied(), min, 2.0),
        effective_samples_at(costs.iter().copied(), min, 2.0)
    );
    assert_eq!(effective_samples_at(costs.iter().copied(), min, 0.0), 0.0);
    assert_eq!(effective_samples_at([f64::NAN].into_iter(), min, 1.0), 0.0);
}

#[test]
fn the_fit_reaches_the_target_within_its_tolerance() {
    for (k, scale) in [(1000, 5.0), (64, 0.01), (4096, 300.0), (10, 1.0)] {
        let costs = spread_costs(k, scale);
        for frac in [0.001, 0.02, 0.1, 0.5, 0.9, 0.99] {
            let target = (frac * k as f64).max(1.2);
            let fit = fit_temperature(&costs, target).unwrap();
            let ess = direct_ess(&costs, fit.temperature);
            assert!(fit.converged, "k {k} target {target}");
            assert!(
                (ess - target).abs() <= ESS_TOLERANCE * target * (1.0 + 1e-9),
                "k {k} target {target}: ESS {ess} at {}",
                fit.temperature
            );
            assert!((fit.effective_samples - ess).abs() <= 1e-9 * ess);
            assert!(fit.steps >= 2 && fit.steps <= MAX_SEARCH_STEPS);
        }
    }
}

#[test]
fn targets_out_of_reach_get_the_ends_of_the_interval() {
    // Three ties at the minimum: no temperature gives fewer than 3 samples.
    let mut costs = spread_costs(200, 2.0);
    let min = costs.iter().copied().fold(f64::INFINITY, f64::min) - 1.0;
    costs[5] = min;
    costs[50] = min;
    costs[150] = min;
    for target in [1.0, 2.0, 3.0] {
        let fit = fit_temperature(&costs, target).unwrap();
        assert!(fit.converged);
        assert_eq!(fit.steps, 1);
        assert!((fit.effective_samples - 3.0).abs() < 1e-12, "{fit:?}");
        let spread = costs.iter().copied().fold(f64::NEG_INFINITY, f64::max) - min;
        assert!((fit.temperature - spread * (-42.0f64).exp()).abs() <= 1e-12 * fit.temperature);
    }
    // At or above the finite count: the flattest weights, every sample counts.
    costs.push(f64::NAN);
    for target in [200.0, 201.0, 1e6] {
        let fit = fit_temperature(&costs, target).unwrap();
        assert!(fit.converged && fit.steps == 1);
        assert!((fit.effective_samples - 200.0).abs() < 1e-3, "{fit:?}");
    }
    // Equal costs: any temperature, every sample counts.
    let fit = fit_temperature(&[7.0; 9], 2.0).unwrap();
    assert_eq!((fit.temperature, fit.effective_samples), (1.0, 9.0));
    assert!(fit_temperature(&[f64::NAN, f64::INFINITY], 1.0).is_none());
    assert!(fit_temperature::<f64>(&[], 1.0).is_none());
}

#[test]
fn costs_spread_beyond_the_largest_float_still_get_a_finite_temperature() {
    let big = f32::MAX * 0.9;
    let costs = [-big, big, 0.0, 1e30, -1e30];
    let fit = fit_temperature(&costs, 1.5f32).unwrap();
    assert!(
        fit.temperature.is_finite() && fit.temperature > 0.0,
        "{fit:?}"
    );
    // Only -big and -1e30 are within reach of each other: an ESS of 1.5 is reachable.
    assert!(
        fit.converged && (fit.effective_samples - 1.5).abs() <= 2e-3,
        "{fit:?}"
    );
    assert!(fit.temperature > 1e36, "{fit:?}");
    let flat = fit_temperature(&costs, 5.0f32).unwrap();
    assert!(flat.temperature.is_finite(), "{flat:?}");
}

#[test]
fn a_search_that_runs_out_of_steps_says_so() {
    // An oracle whose ESS never comes within the tolerance: the search stops at its bound.
    let range = CostRange {
        min: 0.0,
        max: 1.0,
        finite: 100,
    };
    let mut calls = 0;
    let fit = fit_temperature_with(range, 50.0, |tau: f64| {
        calls += 1;
        if tau > 0.1 { 60.0 } else { 40.0 }
    });
    assert!(!fit.converged);
    assert_eq!(fit.steps, MAX_SEARCH_STEPS);
    assert_eq!(calls, MAX_SEARCH_STEPS);
    // Bisection on ln(spread / tau): the bracket closes on tau = 0.1.
    assert!((fit.temperature - 0.1).abs() < 1e-9, "{}", fit.temperature);
}

#[test]
fn the_target_counts_rollouts() {
    assert_eq!(EssTarget::Fraction(0.02f64).count(1000), 20.0);
    assert_eq!(EssTarget::Fraction(0.0001f64).count(1000), 1.0);
    assert_eq!(EssTarget::Count(37.0f64).count(1000), 37.0);
    assert_eq!(EssTarget::Count(0.25f64).count(1000), 1.0);
    let t = Temperature::Adaptive(EssTarget::Count(3.0f64)).map(|v| v as f32);
    assert_eq!(t, Temperature::Adaptive(EssTarget::Count(3.0f32)));
    assert_eq!(
        Temperature::Fixed(2.5f64).map(|v| v * 2.0),
        Temperature::Fixed(5.0)
    );
    assert_eq!(
        Temperature::<f64>::Coupled.map(|v| v as f32),
        Temperature::Coupled
    );
    assert_eq!(
        EssTarget::Fraction(0.5f64).map(|v| v + 0.25),
        EssTarget::Fraction(0.75)
    );
}

proptest! {
    #![proptest_config(config())]

    /// ESS grows with the temperature (Sec. "search" of the module docs).
    #[test]
    fn ess_grows_with_the_temperature(
        costs in prop::collection::vec(0.0f64..50.0, 2..60),
        a in -3.0f64..3.0,
        b in -3.0f64..3.0,
    ) {
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
        let e_lo = effective_samples_at(costs.iter().copied(), min, 10f64.powf(lo));
        let e_hi = effective_samples_at(costs.iter().copied(), min, 10f64.powf(hi));
        prop_assert!(e_lo <= e_hi * (1.0 + 1e-12), "{e_lo} > {e_hi}");
    }

    /// Any reachable target is met, against the direct ESS.
    #[test]
    fn every_reachable_target_is_met(
        costs in prop::collection::vec(0.0f64..1e4, 3..200),
        frac in 0.0f64..1.0,
    ) {
        let n = costs.len() as f64;
        let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
        let ties = costs.iter().filter(|c| **c == min).count() as f64;
        let target = ties + frac * (n - ties) * 0.98;
        prop_assume!(target > ties * (1.0 + 2.0 * ESS_TOLERANCE) && target < n * (1.0 - 1e-3));
        let fit = fit_temperature(&costs, target).unwrap();
        let ess = direct_ess(&costs, fit.temperature);
        prop_assert!(fit.converged);
        prop_assert!((ess - target).abs() <= ESS_TOLERANCE * target * (1.0 + 1e-9),
            "target {target}: {ess}");
    }

    /// In f32 the fit meets the target as well (the sums carry f32 rounding).
    #[test]
    fn the_fit_in_f32_meets_the_target(
        costs in prop::collection::vec(0.0f32..1e3, 20..300),
        frac in 0.05f64..0.9,
    ) {
        let c64: Vec<f64> = costs.iter().map(|&c| f64::from(c)).collect();
        let min = c64.iter().copied().fold(f64::INFINITY, f64::min);
        let ties = c64.iter().filter(|c| **c == min).count() as f64;
        let target = frac * costs.len() as f64;
        prop_assume!(target > 2.0 * ties);
        let fit = fit_temperature(&costs, target as f32).unwrap();
        let ess = direct_ess(&c64, f64::from(fit.temperature));
        prop_assert!(fit.converged);
        prop_assert!((ess - target).abs() <= 2.0 * ESS_TOLERANCE * target, "target {target}: {ess}");
    }
}

fn base() -> MppiParams<f64, 2> {
    MppiParams::isotropic(0.5, 2.0, 0.1, 50, 1.0)
}

fn field_of(e: ParamError) -> &'static str {
    match e {
        ParamError::OutOfRange { field, .. } => field,
        other => panic!("not a range error: {other:?}"),
    }
}

#[test]
fn a_bad_temperature_is_refused_by_name() {
    let with = |t: Temperature<f64>| {
        MppiParams {
            temperature: t,
            ..base()
        }
        .validate(4)
    };
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-320] {
        let e = with(Temperature::Fixed(bad)).unwrap_err();
        assert_eq!(field_of(e), "temperature", "{bad}");
    }
    for bad in [0.0, -0.1, 1.0 + 1e-12, f64::NAN] {
        let e = with(Temperature::Adaptive(EssTarget::Fraction(bad))).unwrap_err();
        assert_eq!(field_of(e), "temperature.ess_fraction", "{bad}");
    }
    for bad in [0.5, 51.0, f64::NAN, f64::INFINITY] {
        let e = with(Temperature::Adaptive(EssTarget::Count(bad))).unwrap_err();
        assert_eq!(field_of(e), "temperature.ess_count", "{bad}");
    }
    let text = format!(
        "{}",
        with(Temperature::Adaptive(EssTarget::Count(51.0))).unwrap_err()
    );
    assert!(text.contains("[1, rollouts]"), "{text}");
    // The edges are allowed.
    for ok in [
        Temperature::Coupled,
        Temperature::Fixed(1e-300),
        Temperature::Adaptive(EssTarget::Fraction(1.0)),
        Temperature::Adaptive(EssTarget::Count(1.0)),
        Temperature::Adaptive(EssTarget::Count(50.0)),
    ] {
        assert!(with(ok).is_ok(), "{ok:?}");
    }
}

#[test]
fn the_config_says_which_temperature_weighs() {
    let cfg = |t| {
        MppiParams {
            temperature: t,
            ..base()
        }
        .validate(4)
        .unwrap()
    };
    let coupled = cfg(Temperature::Coupled);
    assert_eq!(
        (coupled.weight_temperature(), coupled.ess_target()),
        (0.5, None)
    );
    let fixed = cfg(Temperature::Fixed(3.0));
    assert_eq!(
        (fixed.weight_temperature(), fixed.ess_target()),
        (3.0, None)
    );
    // R stays lambda Sigma^-1 whatever the weights use.
    assert_eq!(fixed.control_weight(), coupled.control_weight());
    let adaptive = cfg(Temperature::Adaptive(EssTarget::Fraction(0.1)));
    assert_eq!(adaptive.weight_temperature(), 0.5);
    assert_eq!(adaptive.ess_target(), Some(5.0));
    let acc = Accumulator::<f64, 2, 4>::for_config(&fixed);
    assert_eq!(acc.weights().temperature(), 3.0);
}

const H: usize = 5;
type P = Plan<f64, 2, H>;

/// The adaptive update written out: every rollout simulated, the temperature fitted to the
/// totals, the weighted mean of the perturbations at that temperature added to the plan.
fn by_hand(cfg: &mppi_core::Config<f64, 2>, x0: &SVector<f64, 1>, plan: &P, it: u64) -> (P, f64) {
    let mut buf = RolloutBuffers::<f64, 2, H>::default();
    let mut rollouts = Vec::new();
    for k in 0..cfg.rollouts() {
        simulate(&Drift, &Drift, cfg, x0, 0.0, plan, it, k, &mut buf);
        rollouts.push((buf.cost_to_go, buf.perturbations));
    }
    let totals: Vec<f64> = rollouts.iter().map(|r| r.0[0]).collect();
    let tau = fit_temperature(&totals, cfg.ess_target().unwrap())
        .unwrap()
        .temperature;
    let mut out = *plan;
    for i in 0..H {
        let slot: Vec<f64> = match cfg.params().weighting {
            Weighting::Total => totals.clone(),
            Weighting::CostToGo => rollouts.iter().map(|r| r.0[i]).collect(),
        };
        let min = slot.iter().copied().fold(f64::INFINITY, f64::min);
        let w: Vec<f64> = slot.iter().map(|c| (-(c - min) / tau).exp()).collect();
        let s: f64 = w.iter().sum();
        let du: SVector<f64, 2> = rollouts.iter().zip(&w).map(|(r, w)| r.1[i] * *w).sum();
        let u = out.steps()[i];
        out.steps_mut()[i] = cfg.clamp(&(u + du / s));
    }
    (out, tau)
}

fn adaptive(weighting: Weighting, k: usize) -> mppi_core::Config<f64, 2> {
    let mut p = MppiParams::<f64, 2>::isotropic(0.05, 2.0, 0.1, k, 1.5);
    p.weighting = weighting;
    p.seed = 11;
    p.u_min = SVector::<f64, 2>::new(-3.0, -2.0);
    p.u_max = SVector::<f64, 2>::new(3.0, 2.0);
    p.temperature = Temperature::Adaptive(EssTarget::Fraction(0.2));
    p.validate(H).unwrap()
}

#[test]
fn every_adaptive_path_is_the_update_written_out() {
    let x0 = SVector::<f64, 1>::new(0.3);
    let start = P::filled(SVector::<f64, 2>::new(0.2, -0.1));
    // White noise, and time-correlated noise, whose perturbations every path regenerates
    // coloured (the rollouts' stream and the updates' from the seed).
    for (weighting, corr) in [
        (Weighting::Total, 0.0),
        (Weighting::CostToGo, 0.0),
        (Weighting::Total, 0.7),
        (Weighting::CostToGo, 0.7),
    ] {
        let mut p = *adaptive(weighting, 40).params();
        p.noise_correlation = corr;
        let cfg = p.validate(H).unwrap();
        let (want, tau) = by_hand(&cfg, &x0, &start, 3);
        // The reference engine, which recomputes its rollouts for the search.
        let mut engine = ReferenceEngine::<_, _, f64, 2, H>::new(Drift, Drift);
        let mut plan = start;
        let st = engine.improve(&cfg, &x0, 0.0, &mut plan, 3).unwrap();
        assert!((st.temperature - tau).abs() <= 1e-12 * tau, "{weighting:?}");
        assert!((st.effective_samples - 8.0).abs() <= ESS_TOLERANCE * 8.0 + 1e-9);
        for i in 0..H {
            assert!(
                (plan.steps()[i] - want.steps()[i]).norm() < 1e-10,
                "{weighting:?} step {i}"
            );
        }
        // The stored-costs path over the same engine's sampler: the same plan, bit for bit.
        let mut stored = start;
        let (mut totals, mut rows) = (vec![0.0; 40], vec![[0.0; H]; 40]);
        let st2 = improve_from_stored(
            &mut engine,
            &SeededNoise,
            &cfg,
            &x0,
            0.0,
            &mut stored,
            3,
            &mut totals,
            &mut rows,
        )
        .unwrap();
        assert_eq!(stored, plan, "{weighting:?}");
        assert_eq!(st2, st);
        // The split API: all costs, the fit, then each rollout fed.
        let mut mppi = Mppi::<f64, 1, 2, H>::new(*cfg.params()).unwrap();
        mppi.set_plan(start);
        for _ in 0..3 {
            mppi.advance();
        }
        mppi.set_plan(start);
        let ticket = mppi.begin();
        assert_eq!(ticket.iteration, 3);
        let fit = mppi.temper(&totals).unwrap().unwrap();
        assert_eq!(fit.temperature, st.temperature);
        for k in 0..40u32 {
            match weighting {
                Weighting::Total => mppi.feed_total(3, k, totals[k as usize]).unwrap(),
                Weighting::CostToGo => mppi.feed_cost_to_go(3, k, &rows[k as usize]).unwrap(),
            }
        }
        let st3 = mppi.finish();
        assert_eq!(*mppi.plan(), plan, "{weighting:?}");
        assert_eq!(st3.temperature, st.temperature);
        // Tempering once rollouts are in is refused; the next `begin` is at lambda again.
        assert_eq!(mppi.temper(&totals), Ok(Some(fit)));
        mppi.feed_total(3, 0, 1.0).ok();
        mppi.feed_cost_to_go(3, 0, &[1.0; H]).ok();
        assert_eq!(
            mppi.temper(&totals),
            Err(FeedError::TemperAfterFeed { fed: 1 })
        );
        mppi.begin();
        assert_eq!(mppi.pending_status().rollouts, 0);
        mppi.feed_total(3, 0, 1.0).ok();
        mppi.feed_cost_to_go(3, 0, &[1.0; H]).ok();
        mppi.feed_total(3, 1, 1.0 + 0.05 * 2f64.ln()).ok();
        mppi.feed_cost_to_go(3, 1, &[1.0 + 0.05 * 2f64.ln(); H])
            .ok();
        let st4 = mppi.finish();
        assert_eq!(st4.temperature, 0.05);
        assert!((st4.effective_samples - 1.8).abs() < 1e-9, "{st4:?}");
    }
}

#[test]
fn a_fixed_temperature_weighs_and_reports_itself() {
    let x0 = SVector::<f64, 1>::new(0.3);
    let start = P::filled(SVector::<f64, 2>::new(0.2, -0.1));
    let mut p = *adaptive(Weighting::Total, 30).params();
    p.temperature = Temperature::Fixed(0.7);
    let cfg = p.validate(H).unwrap();
    let mut engine = ReferenceEngine::<_, _, f64, 2, H>::new(Drift, Drift);
    let mut plan = start;
    let st = engine.improve(&cfg, &x0, 0.0, &mut plan, 1).unwrap();
    assert_eq!(st.temperature, 0.7);
    // The same from stored costs at that temperature.
    let mut totals = vec![0.0; 30];
    mppi_core::Sampler::sample_totals(&mut engine, &cfg, &x0, 0.0, &start, 1, 0, &mut totals)
        .unwrap();
    let mut again = start;
    let st2 = update_from_costs(
        &cfg,
        &SeededNoise,
        &mut again,
        1,
        StoredCosts::<f64, H>::Totals(&totals),
        0.7,
    )
    .unwrap();
    assert_eq!((again, st2), (plan, st));
    let min = totals.iter().copied().fold(f64::INFINITY, f64::min);
    let ess = effective_samples_at(totals.iter().copied(), min, 0.7);
    assert!((st.effective_samples - ess).abs() < 1e-9 * ess);
    // The split API's temper under a fixed temperature: that temperature and its ESS.
    let mut mppi = Mppi::<f64, 1, 2, H>::new(p).unwrap();
    mppi.begin();
    let fit = mppi.temper(&totals).unwrap().unwrap();
    assert_eq!(fit.temperature, 0.7);
    assert_eq!(fit.effective_samples, ess);
    assert!(mppi.temper(&[f64::NAN; 3]).unwrap().is_none());
}

#[test]
fn the_sampler_gives_each_rollouts_cost_to_go() {
    let cfg = adaptive(Weighting::CostToGo, 12);
    let x0 = SVector::<f64, 1>::new(-0.4);
    let plan = P::filled(SVector::<f64, 2>::new(0.5, 0.1));
    let mut engine = ReferenceEngine::<_, _, f64, 2, H>::new(Drift, Drift);
    let mut rows = [[0.0; H]; 6];
    // Through the `&mut` forwarding impl, as a caller holding a borrowed engine samples.
    let mut borrowed = &mut engine;
    mppi_core::Sampler::sample_cost_to_go(&mut borrowed, &cfg, &x0, 0.2, &plan, 4, 3, &mut rows)
        .unwrap();
    let mut buf = RolloutBuffers::<f64, 2, H>::default();
    for (j, row) in rows.iter().enumerate() {
        simulate(
            &Drift,
            &Drift,
            &cfg,
            &x0,
            0.2,
            &plan,
            4,
            3 + j as u32,
            &mut buf,
        );
        assert_eq!(*row, buf.cost_to_go, "rollout {}", 3 + j);
    }
}

#[test]
fn a_later_pass_samples_the_noise_of_its_own_iteration() {
    let cfg = adaptive(Weighting::CostToGo, 16);
    let mut p = *cfg.params();
    p.temperature = Temperature::Fixed(0.3);
    let x0 = SVector::<f64, 1>::new(0.3);
    let start = P::filled(SVector::<f64, 2>::new(0.2, -0.1));
    let cfg = p.validate(H).unwrap();
    let mut engine = ReferenceEngine::<_, _, f64, 2, H>::new(Drift, Drift);
    let mut mppi = Mppi::<f64, 1, 2, H>::new(p).unwrap();
    for _ in 0..5 {
        mppi.advance();
    }
    // Pass 0 is `improve`: the noise of iteration 5.
    mppi.set_plan(start);
    let a = mppi.improve_pass(&mut engine, &x0, 0.0, 0).unwrap();
    let mut want = start;
    let wa = engine.improve(&cfg, &x0, 0.0, &mut want, 5).unwrap();
    assert_eq!((*mppi.plan(), a), (want, wa));
    // Pass 2 from the plan pass 0 left: iteration 5 + 2^49.
    let b = mppi.improve_pass(&mut engine, &x0, 0.0, 2).unwrap();
    let wb = engine
        .improve(&cfg, &x0, 0.0, &mut want, 5 + (2u64 << 48))
        .unwrap();
    assert_eq!((*mppi.plan(), b), (want, wb));
    assert_eq!(mppi.iteration(), 5, "a pass does not advance the iteration");
}
