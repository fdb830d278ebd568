//! Fixed-input computations whose results the firmware prints and the host recomputes, to check
//! that the MCU and the host build of the core agree bit for bit.

use mppi_core::nalgebra::SVector;
use mppi_core::noise::NormalStream;
use mppi_core::{Mppi, ReferenceEngine};

use crate::scenario::{self, CartPoleMppi, HORIZON};

/// How many values each check produces.
pub const LEN: usize = HORIZON;

/// The names of the checks, in the order [`run`] fills them.
pub const NAMES: [&str; 4] = ["normals", "dynamics", "update", "iteration"];

/// The first `LEN` standard normals of rollout 5, iteration 3, seed 7.
fn normals(out: &mut [u32; LEN]) {
    let mut s = NormalStream::<f32>::new(7, 3, 5);
    for o in out.iter_mut() {
        *o = s.next_normal().to_bits();
    }
}

/// The plant's angle over `LEN` periods under a fixed control sequence.
fn dynamics(out: &mut [u32; LEN]) {
    let mut x = SVector::<f32, 4>::new(0.1, 0.5, -0.2, 1.0);
    for (i, o) in out.iter_mut().enumerate() {
        let u = libm::sinf(i as f32 * 0.3) * 5.0;
        x = scenario::plant_step(&x, u, 0.0);
        *o = x.y.to_bits();
    }
}

fn plan_bits<const NX: usize>(m: &Mppi<f32, NX, 1, HORIZON>, out: &mut [u32; LEN]) {
    for (o, u) in out.iter_mut().zip(m.plan().iter()) {
        *o = u[0].to_bits();
    }
}

/// The split-API update for fixed costs: K = 64, costs spread over a few lambda.
fn update(out: &mut [u32; LEN]) -> bool {
    let Ok(mut m) = CartPoleMppi::new(scenario::params(64, 11)) else {
        return false;
    };
    let ticket = m.begin();
    for k in 0..ticket.rollouts {
        let cost = 1000.0 + 1e-4 * ((k * 37) % 64) as f32;
        if m.feed_total(ticket.iteration, k, cost).is_err() {
            return false;
        }
    }
    m.finish();
    plan_bits(&m, out);
    true
}

/// One reference iteration (64 rollouts of the cart-pole, then the update) from a fixed state.
fn iteration(out: &mut [u32; LEN]) -> bool {
    let Ok(mut m) = CartPoleMppi::new(scenario::params(64, 5)) else {
        return false;
    };
    let mut engine =
        ReferenceEngine::<_, _, f32, 1, HORIZON>::new(scenario::model(), scenario::cost());
    let x = SVector::<f32, 4>::new(0.1, 0.2, 0.0, 0.0);
    let Ok(_) = m.improve(&mut engine, &x, 0.0);
    plan_bits(&m, out);
    true
}

/// Runs every check; `false` if a setup failed.
pub fn run(out: &mut [[u32; LEN]; 4]) -> bool {
    let [a, b, c, d] = out;
    normals(a);
    dynamics(b);
    update(c) && iteration(d)
}
