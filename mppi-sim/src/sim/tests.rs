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
        &mut MppiController::new(&mut mppi, &mut engine),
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
            &mut MppiController::new(&mut mppi, &mut engine),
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

fn swing_setup() -> (
    Mppi<f64, 4, 1, 10>,
    ReferenceEngine<CartPoleVelocity<f64>, CartPoleCost<f64>, f64, 1, 10>,
) {
    let params = MppiParams::<f64, 1>::isotropic(1e-4, 10.0, 0.02, 16, 0.01);
    let mppi = Mppi::new(params).unwrap();
    let engine = ReferenceEngine::new(CartPoleVelocity::default(), CartPoleCost::default());
    (mppi, engine)
}

#[test]
fn an_mppi_tick_is_its_passes_the_smoothing_then_the_shift() {
    let x = SVector::<f64, 4>::new(0.1, 0.4, 0.0, -0.2);
    let smoother = PlanSmoother::new(5, 2).unwrap();
    let (mut mppi, mut engine) = swing_setup();
    let (mut direct, mut direct_engine) = swing_setup();
    let passes = Passes::new(3, Some(smoother.clone())).unwrap();
    let mut controller = MppiController::new(&mut mppi, &mut engine).with_passes(&passes);
    assert_eq!(controller.passes(), 3);
    assert_eq!(controller.period(), 0.02);
    for k in 0..4 {
        let t = k as f64 * 0.02;
        let tick = controller.tick(&x, t).unwrap();
        direct.improve(&mut direct_engine, &x, t).unwrap();
        direct.improve_pass(&mut direct_engine, &x, t, 1).unwrap();
        let last = direct.improve_pass(&mut direct_engine, &x, t, 2).unwrap();
        let mut plan = *direct.plan();
        assert!(smoother.apply(&mut plan));
        direct.set_plan(plan);
        assert_eq!(tick.status, Some(last), "tick {k}: the last pass's report");
        assert_eq!(tick.control, direct.advance(), "tick {k}");
        assert_eq!(
            controller.mppi.plan(),
            direct.plan(),
            "tick {k}: the shifted plan"
        );
    }
}

#[test]
fn passes_outside_their_range_are_refused_naming_the_field() {
    for passes in [0, MAX_ITERATIONS + 1] {
        let err = Passes::new(passes, None).unwrap_err();
        assert_eq!(err.field, "iterations");
        assert!(err.message.contains("1..=64"), "{err}");
    }
    assert_eq!(Passes::new(MAX_ITERATIONS, None).unwrap().iterations(), 64);
    assert_eq!(Passes::default(), Passes::new(1, None).unwrap());
}

#[test]
fn the_hook_sees_each_measured_state_before_its_tick() {
    let (mut mppi, mut engine) = swing_setup();
    let settings = SimSettings {
        duration: 0.1,
        substeps: 2,
        warmup_iterations: 2,
        ..SimSettings::default()
    };
    let mut seen = Vec::new();
    let x0 = SVector::<f64, 4>::new(0.0, 0.5, 0.0, 0.0);
    let ep = run_episode(
        &CartPoleVelocity::<f64>::default(),
        &mut MppiController::new(&mut mppi, &mut engine),
        &Swing(CartPoleCost::default()),
        &x0,
        &settings,
        |c, t, x| seen.push((t, *x, c.mppi.iteration())),
    )
    .unwrap();
    // Once before the warm-up, then before every period with the state it starts from.
    assert_eq!(seen.len(), 1 + ep.metrics.steps);
    assert_eq!((seen[0].0, seen[0].1, seen[0].2), (0.0, x0, 0));
    for (k, (t, x, iteration)) in seen.iter().skip(1).enumerate() {
        assert_eq!((*t, *x), (ep.times[k], ep.states[k]), "period {k}");
        assert_eq!(
            *iteration, k as u64,
            "one shift per period; the warm-up shifts nothing"
        );
    }
}
