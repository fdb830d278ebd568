//! The control-rate penalty of the rollout cost against a direct computation from the same
//! rollout's sampled controls, and its validation.

use crate::common::Drift;
use mppi_core::rollout::{RolloutBuffers, simulate};
use mppi_core::{MppiParams, ParamError, Plan};
use nalgebra::SVector;

const H: usize = 6;

#[test]
fn each_step_after_the_first_pays_for_the_change_of_its_sampled_control() {
    let mut p = MppiParams::<f64, 2>::isotropic(0.5, 2.0, 0.05, 8, 1.5);
    p.u_min = SVector::<f64, 2>::new(-2.0, -1.0);
    p.u_max = SVector::<f64, 2>::new(2.0, 1.0);
    let plain = p.validate(H).unwrap();
    p.control_rate_weight = 0.3;
    let rated = p.validate(H).unwrap();
    assert_eq!(rated.rate_coeff(), 0.3 / 0.05);
    let mut plan = Plan::<f64, 2, H>::filled(SVector::zeros());
    for (i, u) in plan.iter_mut().enumerate() {
        *u = SVector::<f64, 2>::new((i as f64 * 0.7).sin(), 0.2 * i as f64 - 0.4);
    }
    let x0 = SVector::<f64, 1>::new(0.3);
    for k in 0..8 {
        let (mut a, mut b) = (RolloutBuffers::default(), RolloutBuffers::default());
        let s0 = simulate(&Drift, &Drift, &plain, &x0, 0.0, &plan, 2, k, &mut a);
        let s1 = simulate(&Drift, &Drift, &rated, &x0, 0.0, &plan, 2, k, &mut b);
        // The same noise and trajectory: only the costs differ.
        assert_eq!(a.perturbations, b.perturbations);
        let v: Vec<SVector<f64, 2>> = plan
            .iter()
            .zip(&a.perturbations)
            .map(|(u, du)| u + du)
            .collect();
        let mut want_ctg = [0.0; H];
        let mut acc = 0.0;
        for i in (0..H).rev() {
            let step = if i == 0 {
                0.0
            } else {
                let d = v[i] - v[i - 1];
                (0.3 / 0.05) * (d[0] * d[0] + d[1] * d[1])
            };
            acc += step;
            want_ctg[i] = acc;
        }
        for i in 0..H {
            let got = b.cost_to_go[i] - a.cost_to_go[i];
            assert!(
                (got - want_ctg[i]).abs() <= 1e-9 * (1.0 + want_ctg[i]),
                "rollout {k} step {i}: {got} vs {}",
                want_ctg[i]
            );
        }
        assert!((s1 - s0 - want_ctg[0]).abs() <= 1e-9 * (1.0 + want_ctg[0]));
        assert!(
            want_ctg[1] > 0.0,
            "the plan changes, so the penalty is not zero"
        );
    }
}

#[test]
fn a_negative_or_non_finite_rate_weight_is_refused_by_name() {
    for bad in [-1e-9, f64::NAN, f64::INFINITY] {
        let mut p = MppiParams::<f64, 2>::isotropic(0.5, 2.0, 0.05, 8, 1.5);
        p.control_rate_weight = bad;
        match p.validate(H) {
            Err(ParamError::OutOfRange { field, allowed, .. }) => {
                assert_eq!(field, "control_rate_weight");
                assert_eq!(allowed, "[0, inf), finite");
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    let mut p = MppiParams::<f64, 2>::isotropic(0.5, 2.0, 0.05, 8, 1.5);
    p.control_rate_weight = 0.0;
    assert!(p.validate(H).is_ok());
    // A weight whose `w / dt` overflows (found by the `params` fuzz target).
    let mut q = MppiParams::<f32, 2>::isotropic(0.5, 2.0, 0.01, 8, 1.5);
    q.control_rate_weight = f32::MAX;
    match q.validate(H) {
        Err(ParamError::OutOfRange { field, allowed, .. }) => {
            assert_eq!(field, "control_rate_weight");
            assert!(allowed.contains("/ dt finite"), "{allowed}");
        }
        other => panic!("{other:?}"),
    }
    q.control_rate_weight = f32::MAX * 0.01;
    assert!(q.validate(H).unwrap().rate_coeff().is_finite());
}
