//! A desktop control loop: the program owns its simulation of the Sec. VI.A cart-pole, and each
//! 20 ms tick asks the MPPI controller for a command, applies it for one tick (RK4) and prints
//! the state now and then.
//!
//! `cargo run --release -p mppi-sim --example desktop_loop`

use mppi_core::{Mppi, MppiParams, ReferenceEngine};
use mppi_sim::costs::cartpole::CartPoleCost;
use mppi_sim::integrate::rk4;
use mppi_sim::models::cartpole::CartPoleVelocity;
use nalgebra::Vector4;

/// 1 s horizon at 50 Hz (Sec. VI.A).
const N: usize = 50;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = CartPoleVelocity::<f64>::default();
    let cost = CartPoleCost::<f64>::default();
    // Sec. VI.A: 1/sqrt(rho) = 0.01 (Sigma_u = 1e-4), R = 1, so lambda = R Sigma_u = 1e-4.
    let mut params = MppiParams::<f64, 1>::isotropic(1e-4, 1000.0, 0.02, 1000, 0.01);
    params.seed = 7;
    let mut mppi = Mppi::<f64, 4, 1, N>::new(params)?;
    let mut engine = ReferenceEngine::new(model, cost);

    let dt = 0.02;
    let mut x: Vector4<f64> = CartPoleVelocity::hanging();
    let mut total = 0.0;
    for tick in 0..500 {
        let t = f64::from(tick) * dt;
        let out = mppi.step(&mut engine, &x, t)?;
        x = rk4(&model, &x, &out.control, t, dt, 10);
        let q = cost.q(x.x, x.y, x.z, x.w);
        total += q * dt;
        if tick % 25 == 0 {
            println!(
                "t = {:5.2} s  p = {:+6.3} m  theta = {:6.3} rad  u = {:+7.3} m/s  q = {:8.2}  ess = {:6.1}",
                t + dt,
                x.x,
                x.y,
                out.control[0],
                q,
                out.status.effective_samples
            );
        }
    }
    println!("mean running cost over 10 s: {:.1}", total / 10.0);
    Ok(())
}
