//! The firmware's model is `mppi-sim`'s Sec. VI.A cart-pole and cost in `f32`, whose sin/cos are
//! `f32`-only (`Real::fast_sin_cos`): checked here against the same model evaluated in `f64`
//! (nalgebra's sin/cos), over the state space the swing-up visits and beyond.

use mppi_core::nalgebra::SVector;
use mppi_core::{Cost, Dynamics};
use mppi_firmware::scenario;
use mppi_sim::costs::cartpole::CartPoleCost;
use mppi_sim::models::cartpole::CartPoleVelocity;
use proptest::prelude::*;

proptest! {
    #[test]
    fn f32_step_and_cost_match_f64(
        p in -5.0f32..5.0, th in -20.0f32..20.0, pd in -10.0f32..10.0, thd in -30.0f32..30.0,
        u in -10.0f32..10.0,
    ) {
        let (model, cost) = (scenario::model(), scenario::cost());
        let (model64, cost64) = (CartPoleVelocity::<f64>::default(), CartPoleCost::<f64>::default());
        let x = SVector::<f32, 4>::new(p, th, pd, thd);
        let xd = x.map(f64::from);
        let u32_ = SVector::<f32, 1>::new(u);
        let ud = SVector::<f64, 1>::new(f64::from(u));
        let dt = 0.02;
        let ours = model.step(&x, &u32_, 0.0, dt as f32);
        let sim = model64.step(&xd, &ud, 0.0, dt);
        let field = model.vector_field(&x, &u32_, 0.0);
        let field64 = model64.vector_field(&xd, &ud, 0.0);
        for i in 0..4 {
            let tol = 1e-5 * (1.0 + sim[i].abs());
            prop_assert!((f64::from(ours[i]) - sim[i]).abs() < tol, "x[{}]: {} vs {}", i, ours[i], sim[i]);
            let tol = 1e-5 * (1.0 + field64[i].abs());
            prop_assert!((f64::from(field[i]) - field64[i]).abs() < tol, "f[{}]: {} vs {}", i, field[i], field64[i]);
        }
        let c_ours = f64::from(cost.running(&x, 0));
        let c_sim = cost64.running(&xd, 0);
        prop_assert!((c_ours - c_sim).abs() < 1e-5 * (1.0 + c_sim.abs()), "{} vs {}", c_ours, c_sim);
        // The control matrix too (the likelihood terms of Theorem 1 use it).
        let g = model.control_matrix(&x, 0.0);
        let gs = model64.control_matrix(&xd, 0.0);
        for i in 0..4 {
            prop_assert!((f64::from(g[i]) - gs[i]).abs() < 1e-5 * (1.0 + gs[i].abs()));
        }
    }
}

#[test]
fn the_scenario_simulates_mppi_sims_default_cart_pole() {
    assert_eq!(scenario::model(), CartPoleVelocity::<f32>::default());
    assert_eq!(scenario::cost(), CartPoleCost::<f32>::default());
}
