//! The firmware's `f32`-only cart-pole (`mppi_firmware::cartpole`, with `fastmath` sin/cos) is
//! `mppi-sim`'s Sec. VI.A cart-pole and cost: the same equations, checked here against
//! `mppi-sim`'s model evaluated in `f64`.

use mppi_core::nalgebra::SVector;
use mppi_core::{Cost, Dynamics};
use mppi_firmware::cartpole::{CartPole, SwingUpCost};
use mppi_sim::costs::cartpole::CartPoleCost;
use mppi_sim::models::cartpole::CartPoleVelocity;
use proptest::prelude::*;

proptest! {
    #[test]
    fn step_and_cost_match_mppi_sim(
        p in -5.0f32..5.0, th in -20.0f32..20.0, pd in -10.0f32..10.0, thd in -30.0f32..30.0,
        u in -10.0f32..10.0,
    ) {
        let x = SVector::<f32, 4>::new(p, th, pd, thd);
        let xd = x.map(f64::from);
        let ud = SVector::<f64, 1>::new(f64::from(u));
        let dt = 0.02;
        let ours = CartPole.step(&x, &SVector::<f32, 1>::new(u), 0.0, dt as f32);
        let sim = CartPoleVelocity::<f64>::default().step(&xd, &ud, 0.0, dt);
        for i in 0..4 {
            let tol = 1e-5 * (1.0 + sim[i].abs());
            prop_assert!((f64::from(ours[i]) - sim[i]).abs() < tol, "x[{}]: {} vs {}", i, ours[i], sim[i]);
        }
        let c_ours = f64::from(SwingUpCost.running(&x, 0));
        let c_sim = CartPoleCost::<f64>::default().running(&xd, 0);
        prop_assert!((c_ours - c_sim).abs() < 1e-5 * (1.0 + c_sim.abs()), "{} vs {}", c_ours, c_sim);
        // The control matrix too (the likelihood terms of Theorem 1 use it).
        let g = CartPole.control_matrix(&x, 0.0);
        let gs = CartPoleVelocity::<f64>::default().control_matrix(&xd, 0.0);
        for i in 0..4 {
            prop_assert!((f64::from(g[i]) - gs[i]).abs() < 1e-5 * (1.0 + gs[i].abs()));
        }
    }
}
