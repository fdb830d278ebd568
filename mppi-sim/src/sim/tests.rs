//! Tests of the closed loop (`run_episode`) and its metrics.

use super::*;
use crate::costs::cartpole::CartPoleCost;
use crate::models::cartpole::CartPoleVelocity;
use mppi_core::{MppiParams, ReferenceEngine};

struct Swing(CartPoleCost<f64>);
impl Monitor<4> for Swing {
    fn cost(&self, x: &SVector<f64, 4>, _t: f64) -> f64 {
        self.0.q(x.x, x.y, x.z, x.w)
    }
    fn reached(&self, x: &SVector<f64, 4>, _t: f64) -> bool {
        (x.y - std::f64::consts::PI).abs() < 0.3
    }
}

#[test]
fn hanging_pole_with_no_exploration_costs_about_2000_per_second() {
    // nu = 1 with the paper's natural noise does not swing up (Sec. VI.A): cost ~ 2000
    // (the pole rocks a little, hence the 10% band).
    let model = CartPoleVelocity::<f64>::default();
    let cost = CartPoleCost::<f64>::default();
    let params = MppiParams::<f64, 1>::isotropic(1e-4, 1.0, 0.02, 20, 0.01);
    let mut mppi = Mppi::<f64, 4, 1, 10>::new(params).unwrap();
    let mut engine = ReferenceEngine::new(model, cost);
    let settings = SimSettings {
        duration: 1.0,
        ..SimSettings::default()
    };
    let ep = run_episode(
        &model,
        &mut mppi,
        &mut engine,
        &Swing(cost),
        &SVector::zeros(),
        &settings,
        |_, _, _| {},
    )
    .unwrap();
    assert_eq!(ep.metrics.steps, 50);
    assert_eq!(ep.states.len(), 51);
    assert!(
        (ep.metrics.mean_cost - 2000.0).abs() < 200.0,
        "{}",
        ep.metrics.mean_cost
    );
    assert!(!ep.metrics.success);
    assert!((ep.metrics.total_cost - ep.running_costs.iter().sum::<f64>() * 0.02).abs() < 1e-9);
}

#[test]
fn periods_round_duration_over_dt_within_their_limits() {
    let s = |duration: f64, substeps: usize, warmup_iterations: usize| SimSettings {
        duration,
        substeps,
        warmup_iterations,
        ..SimSettings::default()
    };
    assert_eq!(s(1.0, 10, 0).periods(0.02), Ok(50));
    // Half a period rounds up to one; just under it is none.
    assert_eq!(s(0.01, 1, 0).periods(0.02), Ok(1));
    assert_eq!(s(0.0099, 1, 0).periods(0.02).unwrap_err().field, "duration");
    assert_eq!(s(20_000.0, 1, 0).periods(0.02), Ok(MAX_PERIODS));
    let err = s(20_000.1, 1, 0).periods(0.02).unwrap_err();
    assert!(err.message.contains("1.000005e6 control periods"), "{err}");
    assert!(s(1.0, 1, 0).periods(f64::NAN).is_err());
    assert!(s(f64::NAN, 1, 0).periods(0.02).is_err());
    assert_eq!(s(1.0, MAX_SUBSTEPS, 0).periods(0.02), Ok(50));
    let err = s(1.0, MAX_SUBSTEPS + 1, 0).periods(0.02).unwrap_err();
    assert_eq!(err.field, "substeps");
    assert_eq!(s(1.0, 0, 0).periods(0.02).unwrap_err().field, "substeps");
    assert_eq!(s(1.0, 1, MAX_WARMUP).periods(0.02), Ok(50));
    let err = s(1.0, 1, MAX_WARMUP + 1).periods(0.02).unwrap_err();
    assert_eq!(err.field, "warmup_iterations");
}

#[test]
fn process_noise_is_seeded_and_applied_per_state() {
    let model = CartPoleVelocity::<f64>::default();
    let cost = CartPoleCost::<f64>::default();
    let params = MppiParams::<f64, 1>::isotropic(1e-4, 1.0, 0.02, 4, 0.01);
    let settings = SimSettings {
        duration: 0.2,
        process_noise: vec![0.0, 0.0, 0.5, 0.0],
        noise_seed: 3,
        ..SimSettings::default()
    };
    let run = || {
        let mut mppi = Mppi::<f64, 4, 1, 5>::new(params).unwrap();
        let mut engine = ReferenceEngine::new(model, cost);
        run_episode(
            &model,
            &mut mppi,
            &mut engine,
            &Swing(cost),
            &SVector::zeros(),
            &settings,
            |_, _, _| {},
        )
        .unwrap()
    };
    let (a, b) = (run(), run());
    assert_eq!(a.states, b.states);
    let last = a.states.last().unwrap();
    assert!(last.z.abs() > 1e-4, "noise on p_dot should show");
}
