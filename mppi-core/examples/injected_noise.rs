//! Running the controller on standard normals the caller supplies, so that an implementation
//! outside Rust (numpy, JAX, PyTorch) can be compared with the core sample for sample.
//!
//! `cargo run -p mppi-core --example injected_noise`

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::noise::NoiseTensor;
use mppi_core::rollout::{RolloutBuffers, simulate_with};
use mppi_core::{Cost, Dynamics, Mppi, MppiParams, ReferenceEngine, Weighting};

/// A double integrator `x = (p, v)`, `u = acceleration`.
struct DoubleIntegrator;

impl Dynamics<f64, 2, 1> for DoubleIntegrator {
    const ACTUATED_START: usize = 1;
    fn drift(&self, x: &SVector<f64, 2>, _t: f64) -> SVector<f64, 2> {
        SVector::<f64, 2>::new(x[1], 0.0)
    }
    fn control_matrix(&self, _x: &SVector<f64, 2>, _t: f64) -> SMatrix<f64, 2, 1> {
        SMatrix::<f64, 2, 1>::new(0.0, 1.0)
    }
}

impl Cost<f64, 2> for DoubleIntegrator {
    fn running(&self, x: &SVector<f64, 2>, _step: usize) -> f64 {
        (x[0] - 1.0).powi(2) + 0.1 * x[1] * x[1]
    }
}

const K: usize = 4;
const N: usize = 5;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // K x N x NU standard normals, rollout-major (as numpy's `rng.standard_normal((K, N, NU))`
    // flattened in C order).
    let eps: Vec<f64> = (0..K * N)
        .map(|i| ((i * 37 % 11) as f64 - 5.0) / 3.0)
        .collect();
    let tensor = NoiseTensor::<f64, 1, N>::new(&eps)?;

    let mut params = MppiParams::<f64, 1>::isotropic(0.5, 2.0, 0.1, K, 0.5);
    params.weighting = Weighting::Total;
    let config = params.validate(N)?;
    let x0 = SVector::<f64, 2>::zeros();

    // Each rollout's perturbations and costs, to print beside an external implementation's.
    let mut mppi = Mppi::<f64, 2, 1, N>::new(params)?;
    let mut buf = RolloutBuffers::<f64, 1, N>::default();
    for k in 0..K as u32 {
        let total = simulate_with(
            &DoubleIntegrator,
            &DoubleIntegrator,
            &config,
            &tensor,
            &x0,
            0.0,
            mppi.plan(),
            0,
            k,
            &mut buf,
        )?;
        let du: Vec<f64> = buf.perturbations.iter().map(|d| d[0]).collect();
        println!("rollout {k}: S~ = {total:.6}, du = {du:.4?}");
    }

    // The controller's step on the same normals.
    let mut engine = ReferenceEngine::<_, _, f64, 1, N, _>::with_noise(
        DoubleIntegrator,
        DoubleIntegrator,
        tensor,
    );
    let out = mppi.step(&mut engine, &x0, 0.0)?;
    println!(
        "u_0 = {:.6}, effective samples {:.3}",
        out.control[0], out.status.effective_samples
    );
    Ok(())
}
