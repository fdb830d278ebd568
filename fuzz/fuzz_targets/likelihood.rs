//! The special-case and Theorem 1 terms fed arbitrary matrices (singular, non-SPD, NaN).
//! Asserts: no panic; a constructor either returns a typed error or finite matrices; with
//! moderate vectors the terms are finite.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use mppi_core::likelihood::{control_terms, exploration_coeff};
use mppi_core::theorem1::{ImportanceTerms, general_update, substitution_matrix};
use nalgebra::{SMatrix, SVector};

#[derive(Arbitrary, Debug)]
struct Input {
    sigma: [f32; 9],
    a: [f32; 9],
    g: [f32; 6],
    r: [f32; 4],
    z: [f32; 3],
    mu: [f32; 3],
    u: [f32; 2],
    du: [f32; 2],
    nu: f32,
    dt: f32,
}

fn moderate(v: &[f32], bound: f32) -> bool {
    v.iter().all(|x| x.is_finite() && x.abs() <= bound)
}

fuzz_target!(|i: Input| {
    let sigma = SMatrix::<f32, 3, 3>::from_row_slice(&i.sigma);
    let a = SMatrix::<f32, 3, 3>::from_row_slice(&i.a);
    let z = SVector::<f32, 3>::from(i.z);
    let mu = SVector::<f32, 3>::from(i.mu);
    if let Ok(t) = ImportanceTerms::new(&sigma, &a) {
        for m in [t.sigma_inv(), t.lambda_inv(), t.gamma_inv()] {
            assert!(m.iter().all(|v| v.is_finite()), "non-finite matrix from Ok");
        }
        assert!(t.log_det_a().is_finite());
        let small = |m: &SMatrix<f32, 3, 3>| m.iter().all(|v| v.abs() <= 1e12);
        if moderate(&i.z, 1e3) && moderate(&i.mu, 1e3) && small(t.sigma_inv()) && small(t.gamma_inv())
            && i.dt.is_finite() && i.dt.abs() <= 1e3
        {
            assert!(t.q(&z, &mu).is_finite());
            assert!(t.log_ratio(&z, &mu, i.dt).is_finite());
        }
    }
    let g = SMatrix::<f32, 2, 3>::from_row_slice(&i.g);
    let r = SMatrix::<f32, 3, 3>::from_diagonal(&SVector::<f32, 3>::new(i.r[0], i.r[1], i.r[2]));
    if let Ok(gcal) = substitution_matrix(&g, &r) {
        assert!(gcal.iter().all(|v| v.is_finite()));
        let _ = general_update(&gcal, &g, &SVector::<f32, 3>::new(i.u[0], i.u[1], i.r[3]), &SVector::from(i.du));
    }
    // Special case: finite for moderate inputs and any nu > 0 not too close to 0.
    let r2 = SMatrix::<f32, 2, 2>::new(i.r[0], 0.0, 0.0, i.r[1]);
    if moderate(&i.u, 1e6) && moderate(&i.du, 1e6) && moderate(&i.r, 1e6) && i.nu.is_finite() && i.nu >= 1e-6 {
        let c = control_terms(&SVector::from(i.u), &SVector::from(i.du), &r2, exploration_coeff(i.nu));
        assert!(c.is_finite(), "control terms {c}");
    }
});
