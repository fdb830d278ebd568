//! The documented edge behaviour of the update, the noise sources, the controller and
//! Theorem 1's checks: unusable temperatures, the weight cutoff, empty or non-finite inputs,
//! short noise sources, and the split API's bookkeeping.

use mppi_core::noise::{NoiseSource, NoiseTensor};
use mppi_core::rollout::{RolloutBuffers, simulate_with};
use mppi_core::theorem1::{ImportanceTerms, substitution_matrix};
use mppi_core::update::{Accumulator, softmin_weights};
use mppi_core::{
    Cost, Dynamics, FeedError, LikelihoodError, Mppi, MppiParams, NoiseError, Plan,
    ReferenceEngine, RolloutEngine, Weighting,
};
use nalgebra::{SMatrix, SVector};

type V = SVector<f64, 1>;

#[test]
fn an_unusable_temperature_rejects_every_cost() {
    for lambda in [0.0, -1.0, f64::INFINITY, f64::NAN, 1e-320] {
        for weighting in [Weighting::Total, Weighting::CostToGo] {
            let mut acc = Accumulator::<f64, 1, 2>::new(weighting, lambda);
            acc.add_total(1.0, [V::new(1.0); 2]);
            acc.add_cost_to_go(&[2.0, 1.0], [V::new(1.0); 2]);
            let st = acc.status();
            assert!(st.degenerate, "lambda {lambda}");
            assert_eq!((st.rollouts, st.non_finite), (2, 2), "lambda {lambda}");
            assert_eq!(acc.mean_perturbation(0), None);
        }
        let mut w = [7.0; 2];
        assert_eq!(
            softmin_weights(&[1.0, 2.0], lambda, &mut w),
            0,
            "lambda {lambda}"
        );
        assert_eq!(w, [0.0; 2]);
    }
}

/// A weight is exactly zero beyond `exp(-(24 - ln eps))` of the minimum's, and kept at it.
#[test]
fn the_weight_cutoff_keeps_its_edge_and_drops_beyond() {
    let cutoff = 24.0 - f64::EPSILON.ln();
    let mut at = Accumulator::<f64, 1, 1>::new(Weighting::Total, 1.0);
    at.add_total(0.0, [V::new(0.0)]);
    at.add_total(cutoff, [V::new(1.0)]);
    let kept = at.mean_perturbation(0).unwrap()[0];
    assert!(
        kept > 0.0 && (kept - (-cutoff).exp()).abs() < 1e-40,
        "{kept}"
    );
    let mut beyond = Accumulator::<f64, 1, 1>::new(Weighting::Total, 1.0);
    beyond.add_total(0.0, [V::new(0.0)]);
    beyond.add_total(cutoff * (1.0 + 1e-12), [V::new(1.0)]);
    assert_eq!(beyond.mean_perturbation(0).unwrap()[0], 0.0);
    // The same edge when the new rollout is the new minimum (the old sums are rescaled), and in
    // the two-pass weights.
    let mut first = Accumulator::<f64, 1, 1>::new(Weighting::Total, 1.0);
    first.add_total(cutoff, [V::new(1.0)]);
    first.add_total(0.0, [V::new(0.0)]);
    assert_eq!(first.mean_perturbation(0), at.mean_perturbation(0));
    let mut w = [0.0; 2];
    softmin_weights(&[0.0, cutoff], 1.0, &mut w);
    assert!(w[1] > 0.0 && (w[1] - (-cutoff).exp()).abs() < 1e-40);
    softmin_weights(&[0.0, cutoff * (1.0 + 1e-12)], 1.0, &mut w);
    assert_eq!(w, [1.0, 0.0]);
}

#[test]
fn no_finite_cost_gives_zero_weights_and_a_degenerate_status() {
    let mut w = [7.0; 3];
    assert_eq!(
        softmin_weights(&[f64::NAN, f64::INFINITY, f64::NEG_INFINITY], 1.0, &mut w),
        0
    );
    assert_eq!(w, [0.0; 3]);
    // Only the first min(len) entries are touched.
    let mut w = [7.0; 3];
    softmin_weights(&[1.0], 1.0, &mut w);
    assert_eq!(w, [1.0, 7.0, 7.0]);
    let acc = Accumulator::<f64, 1, 2>::new(Weighting::Total, 1.0);
    assert_eq!(acc.mean_perturbation(0), None);
    assert_eq!(acc.mean_perturbation(5), None);
    let st = acc.status();
    assert!(st.degenerate);
    assert_eq!((st.min_cost, st.effective_samples), (f64::INFINITY, 0.0));
    // Nothing finite to average either: the documented `+inf`, not a number that reads as one.
    assert_eq!((st.mean_cost, st.temperature), (f64::INFINITY, 0.0));
}

/// Under cost-to-go weighting a total cost weighs every step alike: `add_total(c)` is
/// `add_cost_to_go([c; N])`.
#[test]
fn a_total_cost_under_cost_to_go_weighting_weighs_every_step() {
    let mut by_total = Accumulator::<f64, 1, 3>::new(Weighting::CostToGo, 0.5);
    let mut by_profile = by_total.clone();
    assert_eq!(by_total.weighting(), Weighting::CostToGo);
    for (c, d) in [(1.0, 0.5), (0.2, -1.0), (0.9, 2.0)] {
        by_total.add_total(c, [V::new(d), V::new(2.0 * d), V::new(-d)]);
        by_profile.add_cost_to_go(&[c; 3], [V::new(d), V::new(2.0 * d), V::new(-d)]);
    }
    for i in 0..3 {
        assert!(by_total.mean_perturbation(i).is_some());
        assert_eq!(
            by_total.mean_perturbation(i),
            by_profile.mean_perturbation(i)
        );
    }
    assert_eq!(by_total.status(), by_profile.status());
    assert_eq!(
        Accumulator::<f64, 1, 3>::new(Weighting::Total, 0.5).weighting(),
        Weighting::Total
    );
}

#[test]
fn a_non_finite_mean_never_overwrites_the_plan() {
    let cfg = MppiParams::<f64, 1>::isotropic(1.0, 2.0, 0.1, 2, 1.0)
        .validate(2)
        .unwrap();
    let mut acc = Accumulator::<f64, 1, 2>::new(Weighting::Total, 1.0);
    acc.add_total(0.0, [V::new(f64::NAN), V::new(0.5)]);
    let mut plan = Plan::<f64, 1, 2>::filled(V::new(0.25));
    let st = acc.apply(&mut plan, &cfg);
    assert!(!st.degenerate);
    assert_eq!(plan.steps()[0][0], 0.25);
    assert_eq!(plan.steps()[1][0], 0.75);
}

#[test]
fn merging_refuses_another_weighting_or_temperature() {
    let mut a = Accumulator::<f64, 1, 1>::new(Weighting::Total, 1.0);
    a.add_total(0.0, [V::new(1.0)]);
    let before = a.clone();
    let mut other = Accumulator::<f64, 1, 1>::new(Weighting::CostToGo, 1.0);
    other.add_cost_to_go(&[0.0], [V::new(-5.0)]);
    assert!(!a.merge(&other));
    let mut hotter = Accumulator::<f64, 1, 1>::new(Weighting::Total, 2.0);
    hotter.add_total(0.0, [V::new(-5.0)]);
    assert!(!a.merge(&hotter));
    assert_eq!(a, before);
    // An empty accumulator merges into either side without changing it.
    assert!(a.merge(&Accumulator::new(Weighting::Total, 1.0)));
    assert_eq!(a.mean_perturbation(0), before.mean_perturbation(0));
    let mut empty = Accumulator::<f64, 1, 1>::new(Weighting::Total, 1.0);
    assert!(empty.merge(&before));
    assert_eq!(empty.mean_perturbation(0), before.mean_perturbation(0));
    assert_eq!(empty.status(), before.status());
}

#[test]
fn a_part_beyond_the_cutoff_is_not_blended_whichever_side_it_is_on() {
    // lambda = 0.3: a part 30 above the other is e^-100 lighter, beyond the f64 cutoff 60.04:
    // exactly ignored (factor 0, no subnormal arithmetic), and the counts still add.
    for weighting in [Weighting::Total, Weighting::CostToGo] {
        let mut low = Accumulator::<f64, 1, 2>::new(weighting, 0.3);
        low.add_cost_to_go(&[1.0, 1.0], [V::new(1.0), V::new(2.0)]);
        let mut high = Accumulator::<f64, 1, 2>::new(weighting, 0.3);
        high.add_cost_to_go(&[31.0, 31.0], [V::new(-1.0), V::new(-2.0)]);
        let mut a = low.clone();
        assert!(a.merge(&high));
        let mut b = high.clone();
        assert!(b.merge(&low));
        for m in [&a, &b] {
            for i in 0..2 {
                assert_eq!(
                    m.mean_perturbation(i),
                    low.mean_perturbation(i),
                    "{weighting:?}"
                );
            }
            let st = m.status();
            assert_eq!(
                (st.min_cost, st.rollouts, st.effective_samples),
                (1.0, 2, 1.0)
            );
        }
        // Just inside the cutoff the lighter part still counts.
        let mut near = Accumulator::<f64, 1, 2>::new(weighting, 0.3);
        near.add_cost_to_go(&[18.0, 18.0], [V::new(-1.0), V::new(-2.0)]);
        let mut c = low.clone();
        assert!(c.merge(&near));
        let w = (-17.0f64 / 0.3).exp();
        let want = (1.0 - w) / (1.0 + w);
        assert!((c.mean_perturbation(0).unwrap()[0] - want).abs() < 1e-15);
    }
}

#[test]
fn a_tensor_of_the_wrong_shape_is_refused() {
    assert_eq!(
        NoiseTensor::<f64, 2, 3>::new(&[]),
        Err(NoiseError::Shape {
            len: 0,
            per_rollout: 6
        })
    );
    assert_eq!(
        NoiseTensor::<f64, 2, 3>::new(&[0.0; 7]),
        Err(NoiseError::Shape {
            len: 7,
            per_rollout: 6
        })
    );
    let data = [0.0; 12];
    let t = NoiseTensor::<f64, 2, 3>::new(&data).unwrap();
    assert_eq!(t.rollouts(), 2);
    assert_eq!(t.normals(0, 0, 1).unwrap().count(), 3);
    assert_eq!(
        t.normals(0, 0, 2).err(),
        Some(NoiseError::MissingRollout {
            index: 2,
            rollouts: 2
        })
    );
}

/// A source that runs out after two steps.
struct Short;

impl NoiseSource<f64, 1> for Short {
    type Error = core::convert::Infallible;
    type Normals<'a> = std::iter::RepeatN<V>;
    fn normals(&self, _seed: u64, _it: u64, _k: u32) -> Result<Self::Normals<'_>, Self::Error> {
        Ok(std::iter::repeat_n(V::new(0.5), 2))
    }
}

struct Drift;

impl Dynamics<f64, 1, 1> for Drift {
    fn drift(&self, _x: &SVector<f64, 1>, _t: f64) -> SVector<f64, 1> {
        SVector::zeros()
    }
    fn control_matrix(&self, _x: &SVector<f64, 1>, _t: f64) -> SMatrix<f64, 1, 1> {
        SMatrix::identity()
    }
}

impl Cost<f64, 1> for Drift {
    fn running(&self, x: &SVector<f64, 1>, _step: usize) -> f64 {
        x[0] * x[0]
    }
}

#[test]
fn a_source_that_runs_out_makes_the_rollout_non_finite() {
    let cfg = MppiParams::<f64, 1>::isotropic(1.0, 2.0, 0.1, 3, 1.0)
        .validate(4)
        .unwrap();
    let mut buf = RolloutBuffers::<f64, 1, 4>::default();
    let plan = Plan::<f64, 1, 4>::filled(V::new(0.0));
    let total = simulate_with(
        &Drift,
        &Drift,
        &cfg,
        &Short,
        &SVector::zeros(),
        0.0,
        &plan,
        0,
        0,
        &mut buf,
    )
    .unwrap();
    assert!(total.is_nan());
    assert!(buf.perturbations[1][0].is_finite() && buf.perturbations[2][0].is_nan());
    // Bounded controls too: a missing normal is never clamped into a finite perturbation.
    let mut bounded = MppiParams::<f64, 1>::isotropic(1.0, 2.0, 0.1, 3, 1.0);
    bounded.u_min = V::new(-1.0);
    bounded.u_max = V::new(1.0);
    let bounded = bounded.validate(4).unwrap();
    let total = simulate_with(
        &Drift,
        &Drift,
        &bounded,
        &Short,
        &SVector::zeros(),
        0.0,
        &plan,
        0,
        0,
        &mut buf,
    )
    .unwrap();
    assert!(total.is_nan() && buf.perturbations[3][0].is_nan());
    let mut engine = ReferenceEngine::<_, _, f64, 1, 4, _>::with_noise(Drift, Drift, Short);
    let mut plan = Plan::<f64, 1, 4>::filled(V::new(0.1));
    let st = engine
        .improve(&cfg, &SVector::zeros(), 0.0, &mut plan, 0)
        .unwrap();
    assert!(st.degenerate);
    assert_eq!(st.non_finite, 3);
    assert_eq!(plan, Plan::filled(V::new(0.1)));
}

#[test]
fn the_split_api_keeps_its_books() {
    let mut params = MppiParams::<f64, 1>::isotropic(1.0, 2.0, 0.1, 3, 1.0);
    params.seed = 42;
    params.weighting = Weighting::Total;
    params.u_min = V::new(-1.0);
    params.u_max = V::new(1.0);
    params.u_init = V::new(0.5);
    let mut mppi = Mppi::<f64, 1, 1, 4>::new(params).unwrap();
    assert_eq!(mppi.plan(), &Plan::filled(V::new(0.5)));
    // set_plan clamps, and replaces a non-finite entry with u_init.
    mppi.set_plan(Plan::from_steps([
        V::new(3.0),
        V::new(f64::NAN),
        V::new(-0.25),
        V::new(-9.0),
    ]));
    assert_eq!(
        mppi.plan(),
        &Plan::from_steps([V::new(1.0), V::new(0.5), V::new(-0.25), V::new(-1.0)])
    );
    let t = mppi.begin();
    assert_eq!((t.seed, t.iteration, t.rollouts), (42, 0, 3));
    assert_eq!(
        mppi.feed_total(1, 0, 1.0),
        Err(FeedError::StaleIteration {
            got: 1,
            expected: 0
        })
    );
    assert_eq!(
        mppi.feed_total(0, 3, 1.0),
        Err(FeedError::RolloutIndex {
            index: 3,
            rollouts: 3
        })
    );
    assert_eq!(
        mppi.feed_cost_to_go(0, 0, &[1.0; 4]),
        Err(FeedError::WrongWeighting)
    );
    assert!(mppi.pending_status().degenerate);
    mppi.feed_total(0, 1, 2.0).unwrap();
    let pending = mppi.pending_status();
    assert_eq!((pending.rollouts, pending.min_cost), (1, 2.0));
    let before = *mppi.plan();
    let st = mppi.finish();
    assert_eq!(st, pending);
    assert_ne!(mppi.plan(), &before);
    // finish empties the accumulator: a second finish changes nothing.
    let after = *mppi.plan();
    assert!(mppi.finish().degenerate);
    assert_eq!(mppi.plan(), &after);
    // advance executes u_0, shifts in u_init and moves to the next iteration.
    let u0 = mppi.advance();
    assert_eq!(u0, after.steps()[0]);
    assert_eq!(mppi.plan().steps()[3], V::new(0.5));
    assert_eq!(mppi.iteration(), 1);
    assert_eq!(mppi.begin().iteration, 1);
}

#[test]
fn improve_updates_without_executing_or_shifting() {
    let params = MppiParams::<f64, 1>::isotropic(1.0, 2.0, 0.1, 8, 1.0);
    let mut a = Mppi::<f64, 1, 1, 4>::new(params).unwrap();
    let mut engine = ReferenceEngine::<_, _, f64, 1, 4>::new(Drift, Drift);
    let x0 = SVector::<f64, 1>::new(1.0);
    let st = a.improve(&mut engine, &x0, 0.0).unwrap();
    assert!(!st.degenerate);
    assert_eq!(a.iteration(), 0);
    let mut plan = Plan::<f64, 1, 4>::filled(V::new(0.0));
    engine.improve(a.config(), &x0, 0.0, &mut plan, 0).unwrap();
    assert_eq!(a.plan(), &plan);
    // Through a mutable reference, the same engine.
    let mut by_ref = &mut engine;
    let mut again = Plan::<f64, 1, 4>::filled(V::new(0.0));
    RolloutEngine::<f64, 1, 1, 4>::improve(&mut by_ref, a.config(), &x0, 0.0, &mut again, 0)
        .unwrap();
    assert_eq!(again, plan);
}

#[test]
fn theorem1_refuses_non_finite_or_overflowing_matrices() {
    let id = SMatrix::<f64, 2, 2>::identity();
    let mut nan = id;
    nan[(1, 0)] = f64::NAN;
    assert_eq!(
        ImportanceTerms::new(&nan, &id),
        Err(LikelihoodError::SigmaNotSpd)
    );
    assert_eq!(
        ImportanceTerms::new(&id, &nan),
        Err(LikelihoodError::SingularA)
    );
    assert_eq!(
        ImportanceTerms::new(&id, &(id * f64::INFINITY)),
        Err(LikelihoodError::SingularA)
    );
    // A Sigma so small that its inverse overflows; an A so large that Lambda does.
    assert!(ImportanceTerms::new(&(id * 1e-320), &id).is_err());
    assert!(ImportanceTerms::new(&id, &(id * 1e200)).is_err());
    // |det A| of a tiny but invertible A is finite and negative in log.
    let t = ImportanceTerms::new(&id, &(id * 1e-3)).unwrap();
    assert!((t.log_det_a() - 2.0 * 1e-3f64.ln()).abs() < 1e-12);
    assert!(
        t.sigma_inv()
            .iter()
            .chain(t.lambda_inv().iter())
            .all(|v| v.is_finite())
    );
    // Gcal with an R so large that the product overflows.
    // Gcal whose (G R^-1 G^T)^-1 overflows: G_c R^-1 G_c^T is subnormal.
    let g = SMatrix::<f64, 1, 2>::new(1e-160, 0.0);
    assert_eq!(
        substitution_matrix(&g, &SMatrix::<f64, 2, 2>::identity()),
        Err(LikelihoodError::SingularGcal)
    );
}

/// An engine that writes a given plan and reports a given status, like a device whose answer
/// went wrong.
struct Forged {
    plan: Plan<f64, 1, 2>,
    degenerate: bool,
    fail: bool,
}

impl RolloutEngine<f64, 1, 1, 2> for Forged {
    type Error = &'static str;
    fn improve(
        &mut self,
        _config: &mppi_core::Config<f64, 1>,
        _x0: &SVector<f64, 1>,
        _t0: f64,
        plan: &mut Plan<f64, 1, 2>,
        _iteration: u64,
    ) -> Result<mppi_core::UpdateStatus<f64>, &'static str> {
        *plan = self.plan;
        if self.fail {
            return Err("device lost");
        }
        let mut st = mppi_core::UpdateStatus::degenerate(4, 0);
        if !self.degenerate {
            st.degenerate = false;
            st.min_cost = 1.0;
            st.effective_samples = 2.0;
        }
        Ok(st)
    }
}

#[test]
fn no_engine_plan_replaces_the_old_one_unchecked() {
    let mut params = MppiParams::<f64, 1>::isotropic(1.0, 2.0, 0.1, 4, 1.0);
    params.u_min = V::new(-1.0);
    params.u_max = V::new(1.0);
    let start = Plan::from_steps([V::new(0.1), V::new(0.2)]);
    let cases = [
        (
            Plan::from_steps([V::new(0.5), V::new(f64::NAN)]),
            false,
            false,
        ),
        (Plan::from_steps([V::new(0.5), V::new(1.5)]), false, false),
        (
            Plan::from_steps([V::new(-1.0 - 1e-9), V::new(0.0)]),
            false,
            false,
        ),
        (Plan::from_steps([V::new(0.5), V::new(0.5)]), true, false),
        (Plan::from_steps([V::new(0.5), V::new(0.5)]), false, true),
    ];
    for (plan, degenerate, fail) in cases {
        let mut mppi = Mppi::<f64, 1, 1, 2>::new(params).unwrap();
        mppi.set_plan(start);
        let mut engine = Forged {
            plan,
            degenerate,
            fail,
        };
        match mppi.improve(&mut engine, &SVector::zeros(), 0.0) {
            Ok(st) => assert!(st.degenerate && st.effective_samples == 0.0, "{plan:?}"),
            Err(e) => assert_eq!(e, "device lost"),
        }
        assert_eq!(mppi.plan(), &start, "{plan:?}");
        // step executes the old plan's u_0 and shifts it.
        if !fail {
            let out = mppi.step(&mut engine, &SVector::zeros(), 0.0).unwrap();
            assert_eq!(out.control, V::new(0.1));
            assert_eq!(mppi.plan(), &Plan::from_steps([V::new(0.2), V::new(0.0)]));
        }
    }
    // A plan on the bounds, finite, with a good status, is taken.
    let mut mppi = Mppi::<f64, 1, 1, 2>::new(params).unwrap();
    let good = Plan::from_steps([V::new(-1.0), V::new(1.0)]);
    let mut engine = Forged {
        plan: good,
        degenerate: false,
        fail: false,
    };
    let st = mppi.improve(&mut engine, &SVector::zeros(), 0.0).unwrap();
    assert!(!st.degenerate && st.min_cost == 1.0);
    assert_eq!(mppi.plan(), &good);
}

#[test]
fn the_clamp_keeps_fmax_and_fmin_ties_down_to_the_sign_of_zero() {
    // `fmax(x, y)` is `y` only when `x < y`, `fmin(x, y)` is `x` only when `x < y`: at a tie of
    // signed zeros the clamp keeps the control below the lower bound's test and takes the upper
    // bound at the upper test.
    let mut p = MppiParams::<f64, 1>::isotropic(1.0, 2.0, 0.1, 4, 1.0);
    p.u_min = SVector::<f64, 1>::new(0.0);
    p.u_max = SVector::<f64, 1>::new(1.0);
    let cfg = p.validate(2).unwrap();
    let low = cfg.clamp(&SVector::<f64, 1>::new(-0.0))[0];
    assert_eq!(low.to_bits(), (-0.0f64).to_bits(), "fmax(-0, +0) is -0");
    p.u_min = SVector::<f64, 1>::new(-1.0);
    p.u_max = SVector::<f64, 1>::new(-0.0);
    p.u_init = SVector::<f64, 1>::new(-0.5);
    let cfg = p.validate(2).unwrap();
    let high = cfg.clamp(&SVector::<f64, 1>::new(0.0))[0];
    assert_eq!(high.to_bits(), (-0.0f64).to_bits(), "fmin(+0, -0) is -0");
}
