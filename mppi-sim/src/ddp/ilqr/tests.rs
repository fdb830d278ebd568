//! Tests of the iLQR solver.

use super::*;
use crate::ddp::derivs::Generic;
use crate::ddp::derivs::tests::{Toy, ToyCost};
use mppi_core::Real;

/// A double integrator with a quadratic cost: one Newton step solves it exactly (LQR).
struct Di;
impl<T: Real> Dynamics<T, 2, 1> for Di {
    fn drift(&self, x: &SVector<T, 2>, _t: T) -> SVector<T, 2> {
        SVector::<T, 2>::new(x[1], T::zero())
    }
    fn control_matrix(&self, _x: &SVector<T, 2>, _t: T) -> SMatrix<T, 2, 1> {
        SMatrix::<T, 2, 1>::new(T::zero(), T::one())
    }
}
struct Quad;
impl<T: Real> Cost<T, 2> for Quad {
    fn running(&self, x: &SVector<T, 2>, _s: usize) -> T {
        (x[0] - T::one()).powi(2) * T::c(10.0) + x[1] * x[1]
    }
    fn terminal(&self, x: &SVector<T, 2>) -> T {
        (x[0] - T::one()).powi(2) * T::c(50.0)
    }
}

fn unbounded<const NU: usize>() -> (SVector<f64, NU>, SVector<f64, NU>) {
    (
        SVector::repeat(f64::NEG_INFINITY),
        SVector::repeat(f64::INFINITY),
    )
}

#[test]
fn lqr_problem_is_solved_in_one_newton_step_and_is_stationary() {
    let (lo, hi) = unbounded::<1>();
    let r = SMatrix::<f64, 1, 1>::new(0.1);
    // A negligible mu, so the one step is the exact Newton (LQR) step.
    let settings = DdpSettings {
        iterations: 1,
        mu_init: 1e-12,
        mu_min: 1e-12,
        ..DdpSettings::default()
    };
    let mut s = Ilqr::<2, 1>::new(settings, 0.05, 30, r, lo, hi).unwrap();
    let x0 = SVector::<f64, 2>::new(0.0, 0.0);
    let mut us = vec![SVector::<f64, 1>::zeros(); 30];
    let rep = s
        .solve(&Generic(Di), &Generic(Quad), &x0, 0.0, &mut us)
        .unwrap();
    assert_eq!(rep.accepted, 1);
    // Stationarity: the gradient of J in every u_i vanishes (central differences).
    for i in [0, 7, 29] {
        let h = 1e-5;
        let mut up = us.clone();
        let mut um = us.clone();
        up[i][0] += h;
        um[i][0] -= h;
        let g = (s.cost(&Generic(Di), &Generic(Quad), &x0, 0.0, &up)
            - s.cost(&Generic(Di), &Generic(Quad), &x0, 0.0, &um))
            / (2.0 * h);
        assert!(g.abs() < 1e-6, "dJ/du_{i} = {g}");
    }
    assert!(rep.cost < 0.5 * rep.initial_cost);
}

#[test]
fn nonlinear_problem_decreases_monotonically_to_a_stationary_point() {
    let (lo, hi) = unbounded::<2>();
    let r = SMatrix::<f64, 2, 2>::identity() * 0.05;
    let settings = DdpSettings {
        iterations: 200,
        tolerance: 1e-12,
        ..DdpSettings::default()
    };
    let mut s = Ilqr::<4, 2>::new(settings, 0.02, 40, r, lo, hi).unwrap();
    let x0 = SVector::<f64, 4>::new(0.5, 0.3, 0.0, 0.0);
    let mut us = vec![SVector::<f64, 2>::zeros(); 40];
    let mut last = f64::INFINITY;
    for _ in 0..5 {
        let rep = s
            .solve(&Generic(Toy), &Generic(ToyCost), &x0, 0.0, &mut us)
            .unwrap();
        assert!(rep.cost <= rep.initial_cost && rep.cost <= last);
        last = rep.cost;
    }
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for i in 0..40 {
        for c in 0..2 {
            let mut up = us.clone();
            let mut um = us.clone();
            up[i][c] += h;
            um[i][c] -= h;
            let g = (s.cost(&Generic(Toy), &Generic(ToyCost), &x0, 0.0, &up)
                - s.cost(&Generic(Toy), &Generic(ToyCost), &x0, 0.0, &um))
                / (2.0 * h);
            worst = worst.max(g.abs());
        }
    }
    assert!(
        worst < 1e-4 * (1.0 + last),
        "largest |dJ/du| = {worst}, J = {last}"
    );
}

#[test]
fn bounds_hold_and_the_bounded_optimum_is_kkt() {
    let lo = SVector::<f64, 1>::new(-0.3);
    let hi = SVector::<f64, 1>::new(0.3);
    let r = SMatrix::<f64, 1, 1>::new(0.01);
    let settings = DdpSettings {
        iterations: 100,
        tolerance: 1e-12,
        ..DdpSettings::default()
    };
    let mut s = Ilqr::<2, 1>::new(settings, 0.05, 30, r, lo, hi).unwrap();
    let x0 = SVector::<f64, 2>::zeros();
    let mut us = vec![SVector::<f64, 1>::new(5.0); 30];
    s.solve(&Generic(Di), &Generic(Quad), &x0, 0.0, &mut us)
        .unwrap();
    assert!(us.iter().all(|u| u[0] >= -0.3 && u[0] <= 0.3));
    assert!(
        us.iter().any(|u| u[0] == 0.3),
        "the bound must be active early on"
    );
    // KKT: at an upper bound the cost must not decrease inward; inside, gradient ~ 0.
    for i in 0..30 {
        let h = 1e-6;
        let mut um = us.clone();
        um[i][0] -= h;
        let mut up = us.clone();
        up[i][0] += h;
        let jm = s.cost(&Generic(Di), &Generic(Quad), &x0, 0.0, &um);
        let jp = s.cost(&Generic(Di), &Generic(Quad), &x0, 0.0, &up);
        let g = (jp - jm) / (2.0 * h);
        if us[i][0] >= 0.3 - 1e-9 {
            assert!(g <= 1e-6, "step {i}: upper bound active but dJ/du = {g}");
        } else if us[i][0] <= -0.3 + 1e-9 {
            assert!(g >= -1e-6, "step {i}: lower bound active but dJ/du = {g}");
        } else {
            assert!(g.abs() < 1e-5, "step {i}: interior with dJ/du = {g}");
        }
    }
}

#[test]
fn bad_settings_and_inputs_are_typed_errors() {
    let (lo, hi) = unbounded::<1>();
    let r = SMatrix::<f64, 1, 1>::new(1.0);
    let bad = DdpSettings {
        armijo: 1.5,
        ..DdpSettings::default()
    };
    assert!(matches!(
        Ilqr::<2, 1>::new(bad, 0.02, 10, r, lo, hi),
        Err(DdpError::InvalidSetting {
            field: "armijo",
            ..
        })
    ));
    assert!(matches!(
        Ilqr::<2, 1>::new(DdpSettings::default(), 0.02, 10, -r, lo, hi),
        Err(DdpError::InvalidSetting { field: "r", .. })
    ));
    let mut s = Ilqr::<2, 1>::new(DdpSettings::default(), 0.02, 10, r, lo, hi).unwrap();
    let mut us = vec![SVector::<f64, 1>::zeros(); 9];
    let x0 = SVector::<f64, 2>::zeros();
    assert_eq!(
        s.solve(&Generic(Di), &Generic(Quad), &x0, 0.0, &mut us)
            .unwrap_err(),
        DdpError::HorizonMismatch {
            expected: 10,
            got: 9
        }
    );
    let mut us = vec![SVector::<f64, 1>::zeros(); 10];
    let nan = SVector::<f64, 2>::new(f64::NAN, 0.0);
    assert_eq!(
        s.solve(&Generic(Di), &Generic(Quad), &nan, 0.0, &mut us)
            .unwrap_err(),
        DdpError::NonFinite
    );
}
