//! Shared proptest strategies and an independent f64 linear-algebra reference.

use proptest::prelude::*;

/// Cases per property: `PROPTEST_CASES`, 1000 by default (CI's test run sets 1000; its mutation
/// shard sets 64, since a mutant fails on its first bad case).
pub fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000)
        .max(1)
}

pub fn config() -> ProptestConfig {
    ProptestConfig {
        cases: cases(),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// A row-major `n x n` matrix with entries in `[-1, 1]`.
pub fn square(n: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-1.0f64..1.0, n * n)
}

pub fn vector(n: usize, scale: f64) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-scale..scale, n)
}

/// `M M^T + eps I`: symmetric positive definite.
pub fn spd_from(m: &[f64], n: usize, eps: f64) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut s = 0.0;
            for k in 0..n {
                s += m[i * n + k] * m[j * n + k];
            }
            out[i * n + j] = s + if i == j { eps } else { 0.0 };
        }
    }
    out
}

/// `L U` with `L` unit lower triangular and `U` upper triangular with `|diag| >= 0.5`:
/// invertible by construction.
pub fn invertible_from(m: &[f64], diag: &[f64], n: usize) -> Vec<f64> {
    let mut l = vec![0.0; n * n];
    let mut u = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            if i > j {
                l[i * n + j] = m[i * n + j];
            } else {
                u[i * n + j] = m[i * n + j] * 0.5;
            }
        }
        l[i * n + i] = 1.0;
        let d = diag[i];
        u[i * n + i] = if d >= 0.0 { 0.5 + d } else { -0.5 + d };
    }
    matmul(&l, &u, n)
}

pub fn matmul(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = (0..n).map(|k| a[i * n + k] * b[k * n + j]).sum();
        }
    }
    out
}

pub fn transpose(a: &[f64], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            out[j * n + i] = a[i * n + j];
        }
    }
    out
}

/// Plain Cholesky `C = L L^T` (row-major lower `L`), written independently of nalgebra.
pub fn cholesky(c: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = c[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    Some(l)
}

/// `log N(z; m, C)` through the Cholesky factor of `C`.
pub fn log_normal(z: &[f64], m: &[f64], c: &[f64], n: usize) -> f64 {
    let l = cholesky(c, n).expect("covariance must be SPD");
    // Solve L y = z - m.
    let mut y = vec![0.0; n];
    for i in 0..n {
        let mut s = z[i] - m[i];
        for k in 0..i {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    let quad: f64 = y.iter().map(|v| v * v).sum();
    let log_det: f64 = (0..n).map(|i| 2.0 * l[i * n + i].ln()).sum();
    -0.5 * quad - 0.5 * log_det - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
}

/// `softmin` weights in f64 by the two-pass definition: the reference's.
pub fn softmin_ref(costs: &[f64], lambda: f64) -> Vec<f64> {
    crate::reference::weights(costs, lambda)
}

/// A one-state, two-control model: `dx = (-x/2 + u_0 - u_1/2) dt`, cost `(x - 1)^2`.
pub struct Drift;

impl mppi_core::Dynamics<f64, 1, 2> for Drift {
    fn drift(&self, x: &nalgebra::SVector<f64, 1>, _t: f64) -> nalgebra::SVector<f64, 1> {
        -0.5 * x
    }
    fn control_matrix(
        &self,
        _x: &nalgebra::SVector<f64, 1>,
        _t: f64,
    ) -> nalgebra::SMatrix<f64, 1, 2> {
        nalgebra::SMatrix::<f64, 1, 2>::new(1.0, -0.5)
    }
}

impl mppi_core::Cost<f64, 1> for Drift {
    fn running(&self, x: &nalgebra::SVector<f64, 1>, _step: usize) -> f64 {
        (x[0] - 1.0).powi(2)
    }
}
