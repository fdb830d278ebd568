//! The edges of parameter validation: each rule's boundary, and the exact error each bad value
//! gets (the field and the allowed range), so that a check that moves or vanishes is seen even
//! where a later check would still refuse the value.

use mppi_core::params::lambda_from_control_weight;
use mppi_core::{Mppi, MppiParams, ParamError, Plan};
use nalgebra::{SMatrix, SVector};

fn ok() -> MppiParams<f64, 2> {
    MppiParams::isotropic(0.5, 10.0, 0.02, 64, 0.1)
}

fn out_of_range(field: &str, allowed: &str, p: MppiParams<f64, 2>) {
    match p.validate(8) {
        Err(ParamError::OutOfRange {
            field: f,
            allowed: a,
            ..
        }) => {
            assert_eq!((f, a), (field, allowed));
        }
        other => panic!("{field}: {other:?}"),
    }
}

#[test]
fn zero_negative_and_nan_scalars_are_outside_the_open_range() {
    for v in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        out_of_range(
            "lambda",
            "(0, inf), finite",
            MppiParams { lambda: v, ..ok() },
        );
        out_of_range("nu", "(0, inf), finite", MppiParams { nu: v, ..ok() });
        out_of_range("dt", "(0, inf), finite", MppiParams { dt: v, ..ok() });
    }
}

#[test]
fn counts_have_inclusive_bounds() {
    assert!(
        MppiParams {
            rollouts: 1,
            ..ok()
        }
        .validate(1)
        .is_ok()
    );
    let max = u32::MAX as usize;
    let cfg = MppiParams {
        rollouts: max,
        ..ok()
    }
    .validate(7)
    .unwrap();
    assert_eq!((cfg.rollouts(), cfg.horizon()), (u32::MAX, 7));
    assert_eq!(
        MppiParams {
            rollouts: max + 1,
            ..ok()
        }
        .validate(7),
        Err(ParamError::CountOutOfRange {
            field: "rollouts",
            value: max as u64 + 1,
            min: 1,
            max: max as u64
        })
    );
    assert!(matches!(
        ok().validate(max + 1),
        Err(ParamError::CountOutOfRange {
            field: "horizon",
            ..
        })
    ));
}

#[test]
fn asymmetry_up_to_1e_minus_5_of_the_largest_entry_is_accepted() {
    let mut p = ok();
    p.noise_cov = SMatrix::<f64, 2, 2>::new(1.0, 0.0, 1e-5, 1.0);
    assert!(p.validate(4).is_ok());
    p.noise_cov[(1, 0)] = 1.1e-5;
    assert_eq!(
        p.validate(4),
        Err(ParamError::NotSpd { field: "noise_cov" })
    );
}

#[test]
fn a_bound_that_is_nan_on_either_side_is_refused() {
    for (lo, hi) in [(f64::NAN, 1.0), (-1.0, f64::NAN)] {
        let mut p = ok();
        p.u_min[0] = lo;
        p.u_max[0] = hi;
        assert_eq!(p.validate(4), Err(ParamError::BoundsOrder { channel: 0 }));
    }
}

#[test]
fn equal_bounds_and_u_init_on_a_bound_are_accepted() {
    let mut p = ok();
    p.u_min = SVector::<f64, 2>::new(0.5, -1.0);
    p.u_max = SVector::<f64, 2>::new(0.5, 1.0);
    p.u_init = SVector::<f64, 2>::new(0.5, 1.0);
    assert!(p.validate(4).is_ok());
    p.u_init[1] = -1.0;
    assert!(p.validate(4).is_ok());
    p.u_init[1] = 1.0 + 1e-12;
    assert_eq!(
        p.validate(4),
        Err(ParamError::OutsideBounds {
            field: "u_init",
            channel: 1
        })
    );
}

#[test]
fn lambda_from_a_full_control_weight_and_covariance() {
    // R = lambda Sigma^-1 with a full Sigma and lambda = 0.3.
    let sigma = SMatrix::<f64, 2, 2>::new(0.5, 0.2, 0.2, 0.4);
    let r = sigma.try_inverse().unwrap() * 0.3;
    assert!((lambda_from_control_weight(&r, &sigma).unwrap() - 0.3).abs() < 1e-12);
    // A relative deviation of exactly 1e-4 is accepted, 1e-3 is not, at any scale of lambda.
    let id = SMatrix::<f64, 2, 2>::identity();
    let edge = SMatrix::<f64, 2, 2>::new(1.0, 1e-4, 1e-4, 1.0);
    assert_eq!(lambda_from_control_weight(&edge, &id), Ok(1.0));
    let off = SMatrix::<f64, 2, 2>::new(1e-2, 1e-5, 1e-5, 1e-2);
    assert!(matches!(
        lambda_from_control_weight(&off, &id),
        Err(ParamError::Inconsistent { deviation }) if (deviation - 1e-3).abs() < 1e-12
    ));
}

#[test]
fn a_bad_control_weight_or_covariance_for_lambda_is_refused() {
    let id = SMatrix::<f64, 2, 2>::identity();
    let nan = SMatrix::<f64, 2, 2>::new(f64::NAN, 0.0, 0.0, 1.0);
    let infinite = SMatrix::<f64, 2, 2>::new(f64::INFINITY, 0.0, 0.0, 1.0);
    let indefinite = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 1.0);
    for r in [nan, infinite, indefinite] {
        assert_eq!(
            lambda_from_control_weight(&r, &id),
            Err(ParamError::NotSpd {
                field: "control_weight"
            })
        );
    }
    for sigma in [-id, nan] {
        assert!(matches!(
            lambda_from_control_weight(&id, &sigma),
            Err(ParamError::Inconsistent { deviation }) if deviation == f64::INFINITY
        ));
    }
}

#[test]
fn set_nu_changes_the_sampling_and_refuses_a_bad_value() {
    let mut mppi = Mppi::<f64, 2, 2, 4>::new(ok()).unwrap();
    mppi.set_nu(40.0).unwrap();
    let cfg = mppi.config();
    assert_eq!(cfg.params().nu, 40.0);
    assert!((cfg.sample_scale() - (40.0f64 / 0.02).sqrt()).abs() < 1e-12);
    assert!((cfg.exploration_coeff() - 0.5 * (1.0 - 1.0 / 40.0)).abs() < 1e-15);
    assert!(mppi.set_nu(-1.0).is_err());
    assert_eq!(mppi.config().params().nu, 40.0);
}

#[test]
fn plan_accessors_see_the_steps() {
    let v = |x: f64| SVector::<f64, 1>::new(x);
    let plan = Plan::<f64, 1, 3>::from_steps([v(1.0), v(2.0), v(3.0)]);
    assert_eq!(plan.first(), Some(&v(1.0)));
    assert_eq!(plan.get(2), Some(&v(3.0)));
    assert_eq!(plan.get(3), None);
    let seen: Vec<f64> = (&plan).into_iter().map(|u| u[0]).collect();
    assert_eq!(seen, [1.0, 2.0, 3.0]);
}
