//! Regression tests from fuzzing: each input that once broke an invariant, replayed through the
//! public API with the invariant that failed. The raw fuzzer inputs are kept in the fuzz seed
//! corpus (`fuzz/corpus/<target>/`), so every short fuzz run replays them too.

use mppi_core::{MppiParams, ParamError};

/// `fuzz/fuzz_targets/params.rs`: a subnormal `nu` (1.8e-40) passed validation while `1/nu`
/// overflowed f32, so the exploration coefficient `(1 - 1/nu)/2` was `-inf`.
#[test]
fn subnormal_nu_is_refused_with_the_field_named() {
    let mut p = MppiParams::<f32, 2>::isotropic(1.1754944e-38, 1.83671e-40, 1.78e-43, 16, 1.0);
    p.lambda = 1.0;
    let err = p.validate(8).unwrap_err();
    assert!(
        matches!(err, ParamError::OutOfRange { field: "nu", .. }),
        "{err}"
    );
    // And through set_nu on a valid configuration.
    let mut cfg = MppiParams::<f32, 2>::isotropic(1.0, 2.0, 0.02, 16, 1.0)
        .validate(8)
        .unwrap();
    assert!(cfg.set_nu(1.83671e-40).is_err());
    assert_eq!(
        cfg.params().nu,
        2.0,
        "a refused nu leaves the configuration unchanged"
    );
}

/// A tiny `dt` with a normal `nu` makes `sqrt(nu/dt)` overflow: refused, naming `dt`.
#[test]
fn overflowing_sample_scale_is_refused() {
    let p = MppiParams::<f32, 1>::isotropic(1.0, 1e30, 1e-30, 4, 1.0);
    let err = p.validate(8).unwrap_err();
    assert!(
        matches!(err, ParamError::OutOfRange { field: "dt", .. }),
        "{err}"
    );
}

/// `fuzz/fuzz_targets/update.rs`: a subnormal `lambda` (1e-45) has an infinite inverse; the
/// exponent `(c - min) / lambda` of the minimum itself became `0 * inf = NaN`, and so did the
/// effective sample size.
#[test]
fn subnormal_lambda_is_refused_and_never_yields_nan_weights() {
    use mppi_core::update::Accumulator;
    use mppi_core::{Plan, Weighting};
    use nalgebra::SVector;
    let p = MppiParams::<f32, 1>::isotropic(1e-45, 2.0, 0.05, 4, 1.0);
    assert!(matches!(
        p.validate(4),
        Err(ParamError::OutOfRange {
            field: "lambda",
            ..
        })
    ));
    // Built directly with that temperature, the accumulator refuses every rollout.
    let mut acc = Accumulator::<f32, 1, 4>::new(Weighting::Total, 1e-45);
    acc.add_total(7.4e28, [SVector::<f32, 1>::new(1.0); 4]);
    let status = acc.status();
    assert!(status.degenerate);
    assert_eq!(status.non_finite, 1);
    let cfg = MppiParams::<f32, 1>::isotropic(1.0, 2.0, 0.05, 4, 1.0)
        .validate(4)
        .unwrap();
    let mut plan = Plan::<f32, 1, 4>::filled(SVector::<f32, 1>::new(0.5));
    acc.apply(&mut plan, &cfg);
    assert_eq!(plan, Plan::filled(SVector::<f32, 1>::new(0.5)));
}

/// Cost-to-go weighting: a rollout whose total `S~_0` is NaN is counted non-finite once and
/// takes no part at any step, even where its later cost-to-go entries are finite.
#[test]
fn a_rollout_with_a_nan_total_has_no_weight_at_any_step() {
    use mppi_core::Weighting;
    use mppi_core::update::Accumulator;
    use nalgebra::SVector;
    let v = |x: f64| SVector::<f64, 1>::new(x);
    let mut with_bad = Accumulator::<f64, 1, 3>::new(Weighting::CostToGo, 1.0);
    let mut without = with_bad.clone();
    for acc in [&mut with_bad, &mut without] {
        acc.add_cost_to_go(&[3.0, 2.0, 1.0], [v(1.0), v(2.0), v(3.0)]);
        acc.add_cost_to_go(&[4.0, 2.5, 0.5], [v(-1.0), v(0.5), v(-2.0)]);
    }
    // Finite, and far cheaper than the others, from step 1 on: it would dominate those steps.
    with_bad.add_cost_to_go(&[f64::NAN, -50.0, -50.0], [v(100.0); 3]);
    for i in 0..3 {
        assert_eq!(
            with_bad.mean_perturbation(i),
            without.mean_perturbation(i),
            "step {i}"
        );
    }
    let st = with_bad.status();
    assert_eq!((st.rollouts, st.non_finite), (3, 1));
}

/// Total weighting: a perturbation iterator shorter than the horizon still rescales every
/// step when its cost is a new minimum; a rollout of relative weight e^-100 keeps that weight
/// (it once kept full weight at the steps the short iterator did not reach).
#[test]
fn a_short_perturbation_iterator_still_rescales_every_step() {
    use mppi_core::Weighting;
    use mppi_core::update::Accumulator;
    use nalgebra::SVector;
    let v = |x: f64| SVector::<f64, 1>::new(x);
    let mut acc = Accumulator::<f64, 1, 3>::new(Weighting::Total, 1.0);
    acc.add_total(100.0, [v(1.0), v(1.0), v(1.0)]);
    acc.add_total(0.0, [v(2.0)]);
    let w_old = (-100.0f64).exp() / (1.0 + (-100.0f64).exp());
    assert!((acc.mean_perturbation(0).unwrap()[0] - (2.0 * (1.0 - w_old) + w_old)).abs() < 1e-12);
    for i in 1..3 {
        let m = acc.mean_perturbation(i).unwrap()[0];
        assert!((m - w_old).abs() < 1e-30, "step {i}: {m}");
    }
}

/// Cost-to-go weighting: a profile with a finite total but a NaN at one later step takes part
/// at every other step and none at that one.
#[test]
fn a_nan_inside_a_cost_to_go_profile_only_drops_that_step() {
    use mppi_core::Weighting;
    use mppi_core::update::Accumulator;
    use nalgebra::SVector;
    let v = |x: f64| SVector::<f64, 1>::new(x);
    let mut acc = Accumulator::<f64, 1, 3>::new(Weighting::CostToGo, 1.0);
    acc.add_cost_to_go(&[1.0, 1.0, 1.0], [v(1.0), v(1.0), v(1.0)]);
    acc.add_cost_to_go(&[1.0, f64::NAN, 1.0], [v(-1.0), v(-1.0), v(-1.0)]);
    assert_eq!(acc.mean_perturbation(0), Some(v(0.0)));
    assert_eq!(acc.mean_perturbation(1), Some(v(1.0)));
    assert_eq!(acc.mean_perturbation(2), Some(v(0.0)));
    assert_eq!(acc.status().non_finite, 0);
}
