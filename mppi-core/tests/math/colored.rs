//! The coloured (AR(1)) exploration noise of `mppi_core::colored`: the correlation of the
//! coloured stream on 10^6 samples, the white case bit for bit, and the likelihood ratio of a
//! whole horizon against the two Gaussian densities evaluated directly (dense Kronecker
//! covariances, the plain f64 Cholesky of `common`), the tridiagonal inverse and the
//! log-determinant against dense matrices, and the white case against the special case and
//! Theorem 1.

use mppi_core::ParamError;
use mppi_core::colored::{ColoredNoise, ColoredTerms, Ou};
use mppi_core::likelihood::{control_terms, exploration_coeff};
use mppi_core::noise::{NoiseSource, SeededNoise, SeededNormals};
use mppi_core::theorem1::ImportanceTerms;
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;

use crate::common::{cholesky, config, log_normal, spd_from, square, vector};

/// `C_ij = a^|i-j|`, row-major `n x n`.
fn correlation(a: f64, n: usize) -> Vec<f64> {
    let mut c = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            c[i * n + j] = a.powi((i as i32 - j as i32).abs());
        }
    }
    c
}

/// The Kronecker product `A (x) B` of row-major `n x n` and `m x m` matrices.
fn kron(a: &[f64], n: usize, b: &[f64], m: usize) -> Vec<f64> {
    let d = n * m;
    let mut out = vec![0.0; d * d];
    for i in 0..n {
        for j in 0..n {
            for r in 0..m {
                for c in 0..m {
                    out[(i * m + r) * d + j * m + c] = a[i * n + j] * b[r * m + c];
                }
            }
        }
    }
    out
}

/// `ln det` of an SPD matrix through its Cholesky factor.
fn log_det(c: &[f64], n: usize) -> f64 {
    let l = cholesky(c, n).expect("SPD");
    (0..n).map(|i| 2.0 * l[i * n + i].ln()).sum()
}

/// `z^T C^{-1} z` through the Cholesky factor of `C` (forward substitution).
fn inverse_quadratic(z: &[f64], c: &[f64], n: usize) -> f64 {
    let l = cholesky(c, n).expect("SPD");
    let mut y = vec![0.0; n];
    for i in 0..n {
        let mut s = z[i];
        for k in 0..i {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    y.iter().map(|v| v * v).sum()
}

/// A row-major `n x n` slice as an nalgebra matrix.
fn smatrix<const NU: usize>(m: &[f64]) -> SMatrix<f64, NU, NU> {
    SMatrix::<f64, NU, NU>::from_fn(|r, c| m[r * NU + c])
}

fn steps<const NU: usize>(flat: &[f64]) -> Vec<SVector<f64, NU>> {
    flat.chunks(NU)
        .map(|s| SVector::<f64, NU>::from_fn(|r, _| s[r]))
        .collect()
}

#[test]
fn white_colouring_passes_the_seeded_stream_through_bit_for_bit() {
    for ou in [
        Ou::new(0.0f32).unwrap(),
        Ou::from_time_constant(0.02f32, 0.0).unwrap(),
    ] {
        let white = SeededNormals::<f32, 3>::new(11, 4, 9);
        let z = ou.colour(white.clone()).take(20_000);
        for (z, e) in z.zip(white) {
            for (a, b) in z.iter().zip(e.iter()) {
                assert_eq!(a.to_bits(), b.to_bits());
            }
        }
    }
    // Through the noise source, in f64.
    let noise = ColoredNoise {
        source: SeededNoise,
        ou: Ou::new(0.0f64).unwrap(),
    };
    for k in 0..8 {
        let z = NoiseSource::<f64, 2>::normals(&noise, 5, 6, k).unwrap();
        let e = NoiseSource::<f64, 2>::normals(&SeededNoise, 5, 6, k).unwrap();
        for (z, e) in z.zip(e).take(500) {
            assert_eq!(z.map(f64::to_bits), e.map(f64::to_bits));
        }
    }
    // Whatever the previous value (even non-finite), and keeping a negative zero.
    let eps = SVector::<f64, 2>::new(-0.0, 1.5);
    let prev = SVector::<f64, 2>::new(f64::INFINITY, f64::NAN);
    let z = Ou::new(0.0f64).unwrap().step(Some(&prev), &eps);
    assert_eq!(z.map(f64::to_bits), eps.map(f64::to_bits));
}

#[test]
fn a_coloured_stream_ends_with_its_white_stream() {
    let eps = [SVector::<f64, 1>::new(1.0), SVector::<f64, 1>::new(2.0)];
    let z: Vec<_> = Ou::new(0.6).unwrap().colour(eps.into_iter()).collect();
    assert_eq!(z.len(), 2);
    assert_eq!(z[0][0], 1.0);
    assert!((z[1][0] - (0.6 + 0.8 * 2.0)).abs() < 1e-15);
}

/// The standard deviation of the known-mean sample autocovariance at lag `l` of `n` samples of
/// a Gaussian AR(1) with unit variance (Bartlett: `(1/n) sum_k [g_k^2 + g_{k+l} g_{k-l}]`).
fn autocov_sd(a: f64, l: usize, n: usize) -> f64 {
    let a2 = a * a;
    let al2 = a.powi(2 * l as i32);
    let var = (1.0 + a2) / (1.0 - a2) + (2 * l + 1) as f64 * al2 + 2.0 * al2 * a2 / (1.0 - a2);
    (var / n as f64).sqrt()
}

#[test]
fn the_coloured_stream_has_unit_variance_and_the_ar1_autocorrelation() {
    // One long stream (10^6 steps, two channels) per correlation; each estimate within 5
    // standard deviations of the Gaussian AR(1)'s (about 1 in 1.7 million per estimate).
    const N: usize = 1_000_000;
    const LAGS: usize = 6;
    for (i, a) in [0.3f64, 0.8, 0.95].into_iter().enumerate() {
        let ou = Ou::new(a).unwrap();
        let z: Vec<SVector<f64, 2>> = ou
            .colour(SeededNormals::<f64, 2>::new(2024, i as u64, 1))
            .take(N)
            .collect();
        for ch in 0..2 {
            let mean = z.iter().map(|v| v[ch]).sum::<f64>() / N as f64;
            let mean_sd = ((1.0 + a) / (1.0 - a) / N as f64).sqrt();
            assert!(mean.abs() < 5.0 * mean_sd, "a {a} ch {ch}: mean {mean}");
            for l in 0..LAGS {
                let m = N - l;
                let g = (0..m).map(|t| z[t][ch] * z[t + l][ch]).sum::<f64>() / m as f64;
                let tol = 5.0 * autocov_sd(a, l, m);
                assert!(
                    (g - a.powi(l as i32)).abs() < tol,
                    "a {a} ch {ch} lag {l}: {g} vs {} (tol {tol})",
                    a.powi(l as i32)
                );
            }
        }
        // The channels stay independent: sd (1/n) sum_k g_k^2 = (1 + a^2)/((1 - a^2) n).
        for l in 0..2 {
            let m = N - l;
            let g = (0..m).map(|t| z[t][0] * z[t + l][1]).sum::<f64>() / m as f64;
            let tol = 5.0 * ((1.0 + a * a) / (1.0 - a * a) / m as f64).sqrt();
            assert!(g.abs() < tol, "a {a} cross lag {l}: {g}");
        }
    }
}

#[test]
fn every_rollout_starts_in_the_stationary_law() {
    // Across 10^5 seeded rollouts, the covariance of the first six steps is a^|i-j| (each
    // entry within 5 sd, sd = sqrt((1 + rho^2) / K)): z_0 is a unit normal, not zero.
    const K: u32 = 100_000;
    const N: usize = 6;
    let a = 0.8f64;
    let noise = ColoredNoise {
        source: SeededNoise,
        ou: Ou::new(a).unwrap(),
    };
    let mut sum = [0.0f64; N];
    let mut prod = [[0.0f64; N]; N];
    for k in 0..K {
        let z: Vec<f64> = NoiseSource::<f64, 1>::normals(&noise, 77, 3, k)
            .unwrap()
            .take(N)
            .map(|v| v[0])
            .collect();
        for i in 0..N {
            sum[i] += z[i];
            for j in 0..N {
                prod[i][j] += z[i] * z[j];
            }
        }
    }
    let kf = f64::from(K);
    for i in 0..N {
        assert!((sum[i] / kf).abs() < 5.0 / kf.sqrt(), "mean {i}");
        for j in 0..N {
            let rho = a.powi((i as i32 - j as i32).abs());
            let tol = 5.0 * ((1.0 + rho * rho) / kf).sqrt();
            let got = prod[i][j] / kf;
            assert!((got - rho).abs() < tol, "({i}, {j}): {got} vs {rho}");
        }
    }
}

#[test]
fn the_accessors_and_the_time_constant() {
    let ou = Ou::new(0.6f64).unwrap();
    assert_eq!(ou.a(), 0.6);
    assert!((ou.b() - 0.8).abs() < 1e-15);
    let white = Ou::new(0.0f64).unwrap();
    assert_eq!((white.a(), white.b()), (0.0, 1.0));
    let lp = Ou::from_time_constant(0.1f64, 0.5).unwrap();
    assert!((lp.a() - (-0.2f64).exp()).abs() < 1e-16);
    assert!((lp.b() - (1.0 - (-0.4f64).exp()).sqrt()).abs() < 1e-15);
    assert_eq!(Ou::from_time_constant(0.1f64, 0.0).unwrap().a(), 0.0);
    let terms = ColoredTerms::new(ou, 3.0).unwrap();
    assert_eq!(terms.ou(), &ou);
}

fn out_of_range(e: ParamError) -> (&'static str, &'static str) {
    match e {
        ParamError::OutOfRange { field, allowed, .. } => (field, allowed),
        other => panic!("{other:?}"),
    }
}

#[test]
fn errors_name_the_field() {
    for a in [1.0f64, 1.5, -1e-3, -1.0, f64::NAN, f64::INFINITY] {
        let e = Ou::new(a).unwrap_err();
        assert_eq!(out_of_range(e), ("noise_correlation", "[0, 1)"), "{a}");
        assert!(format!("{e}").contains("noise_correlation"));
    }
    assert!(Ou::new(0.999f64).is_ok());
    for dt in [0.0f64, -0.1, f64::NAN, f64::INFINITY] {
        let e = Ou::from_time_constant(dt, 1.0).unwrap_err();
        assert_eq!(out_of_range(e).0, "dt", "{dt}");
    }
    for tau in [-1e-9f64, -1.0, f64::NAN, f64::INFINITY] {
        let e = Ou::from_time_constant(0.1, tau).unwrap_err();
        assert_eq!(out_of_range(e).0, "noise_time_constant", "{tau}");
        assert!(format!("{e}").contains("noise_time_constant"));
    }
    // A time constant so long that a rounds to 1.
    let e = Ou::from_time_constant(1e-3f32, 1e6).unwrap_err();
    assert_eq!(out_of_range(e).0, "noise_correlation");
    let ou = Ou::new(0.5f64).unwrap();
    for nu in [0.0f64, -0.0, -1.0, f64::NAN, f64::INFINITY, 1e-320] {
        let e = ColoredTerms::new(ou, nu).unwrap_err();
        assert_eq!(out_of_range(e).0, "nu", "{nu}");
    }
    assert!(ColoredTerms::new(ou, 1e-300).is_ok());
}

proptest! {
    #![proptest_config(config())]

    /// `C` times the tridiagonal inverse built from `tridiagonal_weight` is the identity, and
    /// `log_det_correlation` is the dense Cholesky log-determinant.
    #[test]
    fn the_tridiagonal_inverse_and_the_log_det_match_dense_matrices(
        a in 0.0f64..0.95,
        n in 1usize..=20,
    ) {
        let ou = Ou::new(a).unwrap();
        let c = correlation(a, n);
        let scale = 1.0 / (1.0 - a * a);
        let mut t = vec![0.0; n * n];
        for i in 0..n {
            t[i * n + i] = scale * ou.tridiagonal_weight(i, n);
            if i + 1 < n {
                t[i * n + i + 1] = -scale * a;
                t[(i + 1) * n + i] = -scale * a;
            }
        }
        for i in 0..n {
            for j in 0..n {
                let p: f64 = (0..n).map(|k| c[i * n + k] * t[k * n + j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                prop_assert!((p - want).abs() < 1e-12, "({i}, {j}): {p}");
            }
        }
        let ld = log_det(&c, n);
        prop_assert!((ou.log_det_correlation(n) - ld).abs() < 1e-12 * (1.0 + ld.abs()));
    }

    #[test]
    fn the_whole_horizon_log_ratio_is_the_dense_densities_nu1(
        case in horizon_case(1),
    ) {
        dense_property::<1>(case)?;
    }

    #[test]
    fn the_whole_horizon_log_ratio_is_the_dense_densities_nu2(
        case in horizon_case(2),
    ) {
        dense_property::<2>(case)?;
    }

    #[test]
    fn the_whole_horizon_log_ratio_is_the_dense_densities_nu3(
        case in horizon_case(3),
    ) {
        dense_property::<3>(case)?;
    }

    /// At `a = 0` the cost terms are the special case's, exactly, and the log ratio is
    /// Theorem 1's with `A = sqrt(nu) I`, `G_c = I`, `z = u + du`, `mu = u`.
    #[test]
    fn white_terms_are_the_special_case_and_theorem1(
        m in square(2),
        u in vector(2, 2.0),
        du in vector(2, 30.0),
        prev in vector(2, 30.0),
        nu in 1.0f64..10.0,
        lambda in 0.01f64..10.0,
        dt in 0.005f64..0.2,
    ) {
        let sigma = smatrix::<2>(&spd_from(&m, 2, 0.1));
        let sigma_inv = sigma.try_inverse().unwrap();
        let r = sigma_inv * lambda;
        let (u, du, prev) = (steps::<2>(&u)[0], steps::<2>(&du)[0], steps::<2>(&prev)[0]);
        let terms = ColoredTerms::new(Ou::new(0.0).unwrap(), nu).unwrap();
        let special = control_terms(&u, &du, &r, exploration_coeff(nu));
        for p in [None, Some(&prev)] {
            prop_assert_eq!(terms.control_terms(&u, &du, p, &r), special);
        }
        let a = SMatrix::<f64, 2, 2>::identity() * nu.sqrt();
        let t1 = ImportanceTerms::new(&sigma, &a).unwrap().log_ratio(&(u + du), &u, dt);
        for p in [None, Some(&prev)] {
            let got = terms.log_ratio_step(&u, &du, p, &sigma_inv, dt);
            prop_assert!((got - t1).abs() < 1e-12 * (1.0 + t1.abs()), "{got} vs {t1}");
        }
    }
}

/// One random horizon: `(a, n, nu, dt, lambda, Sigma_u raw, u, dU)`.
type HorizonCase = (f64, usize, f64, f64, f64, Vec<f64>, Vec<f64>, Vec<f64>);

fn horizon_case(nu_dim: usize) -> impl Strategy<Value = HorizonCase> {
    (
        0.0f64..0.95,
        prop_oneof![Just(1usize), Just(2), Just(5), Just(20)],
        1.0f64..10.0,
        0.005f64..0.2,
        0.01f64..10.0,
        square(nu_dim),
    )
        .prop_flat_map(move |(a, n, nu, dt, lambda, m)| {
            let s = (nu / dt).sqrt();
            (
                Just(a),
                Just(n),
                Just(nu),
                Just(dt),
                Just(lambda),
                Just(m),
                vector(n * nu_dim, 2.0 * s.min(10.0)),
                vector(n * nu_dim, 3.0 * s),
            )
        })
}

/// The streaming terms of one horizon against the direct evaluation of
/// `log N(dU; -U, (1/dt) I (x) Sigma_u) - log N(dU; 0, (nu/dt) C (x) Sigma_u)`.
fn dense_property<const NU: usize>(case: HorizonCase) -> Result<(), TestCaseError> {
    let (a, n, nu, dt, lambda, m, u_flat, du_flat) = case;
    let sig = spd_from(&m, NU, 0.1);
    let sigma = smatrix::<NU>(&sig);
    let sigma_inv = sigma.try_inverse().unwrap();
    let r = sigma_inv * lambda;
    let (u, du) = (steps::<NU>(&u_flat), steps::<NU>(&du_flat));
    let d = n * NU;

    // The dense laws.
    let identity: Vec<f64> = correlation(0.0, n);
    let cov_p: Vec<f64> = kron(&identity, n, &sig, NU)
        .iter()
        .map(|v| v / dt)
        .collect();
    let kron_c = kron(&correlation(a, n), n, &sig, NU);
    let cov_q: Vec<f64> = kron_c.iter().map(|v| v * nu / dt).collect();
    let mean_p: Vec<f64> = u_flat.iter().map(|v| -v).collect();
    let log_p = log_normal(&du_flat, &mean_p, &cov_p, d);
    let log_q = log_normal(&du_flat, &vec![0.0; d], &cov_q, d);
    let direct = log_p - log_q;
    let tol = 1e-9 * (1.0 + log_p.abs() + log_q.abs());

    // The streaming terms, step by step with the previous perturbation only.
    let terms = ColoredTerms::new(Ou::new(a).unwrap(), nu).unwrap();
    let ou = *terms.ou();
    let (mut log_ratio, mut cost, mut causal, mut tridiagonal) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let prev = i.checked_sub(1).map(|j| &du[j]);
        log_ratio += terms.log_ratio_step(&u[i], &du[i], prev, &sigma_inv, dt);
        cost += dt * terms.control_terms(&u[i], &du[i], prev, &r);
        causal += ou.precision_step(&du[i], prev, &sigma_inv);
        tridiagonal += ou.precision_tridiagonal(&du[i], prev, i, n, &sigma_inv);
    }
    prop_assert!(
        (log_ratio - direct).abs() < tol,
        "log ratio {log_ratio} vs direct {direct} (a {a}, n {n}, nu {nu})"
    );

    // The quadratic form dU^T (C^-1 (x) S) dU, both streaming forms against the dense one.
    let quad = inverse_quadratic(&du_flat, &kron_c, d);
    let qtol = 1e-9 * (1.0 + quad.abs());
    prop_assert!((causal - quad).abs() < qtol, "causal {causal} vs {quad}");
    prop_assert!(
        (tridiagonal - quad).abs() < qtol,
        "tridiagonal {tridiagonal} vs {quad}"
    );

    // The constant is the dense one, and the cost is -lambda (log p/q - constant).
    let constant = terms.log_ratio_constant::<NU>(n);
    let want_constant = 0.5 * (log_det(&cov_q, d) - log_det(&cov_p, d));
    prop_assert!((constant - want_constant).abs() < 1e-9 * (1.0 + want_constant.abs()));
    let want_cost = -lambda * (direct - want_constant);
    prop_assert!(
        (cost - want_cost).abs() < lambda * tol,
        "cost {cost} vs {want_cost}"
    );

    // The mean shift terms are the special case's: the plan enters as u^T R du + 1/2 u^T R u.
    let c = exploration_coeff(nu);
    let zero = SVector::<f64, NU>::zeros();
    for i in 0..n {
        let prev = i.checked_sub(1).map(|j| &du[j]);
        let shift = terms.control_terms(&u[i], &du[i], prev, &r)
            - terms.control_terms(&zero, &du[i], prev, &r);
        let white_shift = control_terms(&u[i], &du[i], &r, c) - control_terms(&zero, &du[i], &r, c);
        prop_assert!((shift - white_shift).abs() < 1e-9 * (1.0 + white_shift.abs()));
    }
    Ok(())
}

/// A model whose state never moves and costs nothing: a rollout's cost is its control terms.
struct Still;

impl mppi_core::Dynamics<f64, 1, 2> for Still {
    fn drift(&self, _: &SVector<f64, 1>, _: f64) -> SVector<f64, 1> {
        SVector::zeros()
    }
    fn control_matrix(&self, _: &SVector<f64, 1>, _: f64) -> SMatrix<f64, 1, 2> {
        SMatrix::zeros()
    }
}

impl mppi_core::Cost<f64, 1> for Still {
    fn running(&self, _: &SVector<f64, 1>, _: usize) -> f64 {
        0.0
    }
}

const RN: usize = 12;

/// A validated configuration with a non-diagonal `Sigma_u` and the noise correlation `a`.
fn colored_config(a: f64, nu: f64, lambda: f64, m: &[f64]) -> mppi_core::Config<f64, 2> {
    let mut p = mppi_core::MppiParams::<f64, 2>::isotropic(lambda, nu, 0.02, 8, 1.0);
    p.noise_cov = smatrix::<2>(&spd_from(m, 2, 0.1));
    p.noise_correlation = a;
    p.seed = 11;
    p.validate(RN).unwrap()
}

proptest! {
    #![proptest_config(config())]

    /// What the rollout samples and charges under `noise_correlation = a`, against
    /// computations that do not use the stream or the rollout:
    /// - its perturbations are `sqrt(nu/dt) L z` with `z` the AR(1) colouring of the seeded
    ///   normals (`Ou::colour`);
    /// - its cost (a model with no state cost) is `-lambda (log p/q - constant)` of the two
    ///   Gaussian laws of the whole horizon, evaluated densely (Theorem 1 with a covariance
    ///   correlated across time and within a step).
    #[test]
    fn the_rollout_samples_the_coloured_law_and_charges_its_likelihood_ratio(
        a in 0.0f64..0.95, nu in 1.0f64..10.0, lambda in 0.01f64..10.0, m in square(2),
        plan_steps in vector(2 * RN, 5.0), k in 0u32..8,
    ) {
        use mppi_core::rollout::{RolloutBuffers, simulate};
        let cfg = colored_config(a, nu, lambda, &m);
        let plan = mppi_core::Plan::<f64, 2, RN>::from_steps(core::array::from_fn(|i| {
            SVector::<f64, 2>::new(plan_steps[2 * i], plan_steps[2 * i + 1])
        }));
        let mut buf = RolloutBuffers::<f64, 2, RN>::default();
        let total = simulate(&Still, &Still, &cfg, &SVector::zeros(), 0.0, &plan, 3, k, &mut buf);

        let white = SeededNormals::<f64, 2>::new(11, 3, k);
        let z: Vec<SVector<f64, 2>> = Ou::new(a).unwrap().colour(white).take(RN).collect();
        let dt = 0.02;
        for (i, (zi, du)) in z.iter().zip(&buf.perturbations).enumerate() {
            let want = cfg.noise_chol() * zi * (nu / dt).sqrt();
            prop_assert!((du - want).norm() < 1e-9 * (1.0 + want.norm()), "step {i}: {du} vs {want}");
        }

        let sig: Vec<f64> = cfg.params().noise_cov.transpose().iter().copied().collect();
        let d = RN * 2;
        let du_flat: Vec<f64> = buf.perturbations.iter().flat_map(|v| [v[0], v[1]]).collect();
        let mean_p: Vec<f64> = plan.iter().flat_map(|u| [-u[0], -u[1]]).collect();
        let cov_p: Vec<f64> = kron(&correlation(0.0, RN), RN, &sig, 2).iter().map(|v| v / dt).collect();
        let cov_q: Vec<f64> = kron(&correlation(a, RN), RN, &sig, 2).iter().map(|v| v * nu / dt).collect();
        let log_p = log_normal(&du_flat, &mean_p, &cov_p, d);
        let log_q = log_normal(&du_flat, &vec![0.0; d], &cov_q, d);
        let constant = 0.5 * (log_det(&cov_q, d) - log_det(&cov_p, d));
        let want = -lambda * (log_p - log_q - constant);
        let tol = 1e-8 * lambda * (1.0 + log_p.abs() + log_q.abs());
        prop_assert!((total - want).abs() < tol, "charged {total} vs {want} (a {a})");
    }

    /// `correction` is what the coloured control terms add to the white ones.
    #[test]
    fn the_correction_is_the_coloured_terms_less_the_white_ones(
        a in 0.0f64..0.99, nu in 0.5f64..10.0, lambda in 0.01f64..10.0, m in square(2),
        v in vector(6, 3.0),
    ) {
        let sigma = smatrix::<2>(&spd_from(&m, 2, 0.1));
        let r = sigma.try_inverse().unwrap() * lambda;
        let terms = ColoredTerms::new(Ou::new(a).unwrap(), nu).unwrap();
        let (u, du, prev) = (
            SVector::<f64, 2>::new(v[0], v[1]),
            SVector::<f64, 2>::new(v[2], v[3]),
            SVector::<f64, 2>::new(v[4], v[5]),
        );
        let white = control_terms(&u, &du, &r, exploration_coeff(nu));
        for p in [None, Some(&prev)] {
            let full = terms.control_terms(&u, &du, p, &r);
            let got = white + terms.correction(&du, p, &r);
            prop_assert!((got - full).abs() < 1e-9 * (1.0 + full.abs()), "{got} vs {full}");
        }
        prop_assert_eq!(terms.correction(&du, None, &r), 0.0);
        // White noise charges nothing beyond the special case, whatever came before (even a
        // non-finite previous perturbation).
        let white_terms = ColoredTerms::new(Ou::new(0.0).unwrap(), nu).unwrap();
        for p in [prev, SVector::<f64, 2>::new(f64::INFINITY, f64::NAN)] {
            prop_assert_eq!(white_terms.correction(&du, Some(&p), &r), 0.0);
        }
    }
}

/// `noise_correlation` is validated by name, `a = 0` charges the white terms, a correlated
/// rollout differs from the white one from step 1 on, and `set_nu` keeps the terms' `nu`.
#[test]
fn the_noise_correlation_is_validated_and_zero_is_white() {
    let m = [1.0, 0.3, -0.2, 0.8];
    for bad in [-0.1, 1.0, 1.5, f64::NAN, f64::INFINITY] {
        let mut p = mppi_core::MppiParams::<f64, 2>::isotropic(1.0, 2.0, 0.02, 8, 1.0);
        p.noise_correlation = bad;
        let e = p.validate(RN).unwrap_err();
        assert_eq!(out_of_range(e), ("noise_correlation", "[0, 1)"), "{bad}");
    }
    use mppi_core::rollout::{RolloutBuffers, simulate};
    let plan = mppi_core::Plan::<f64, 2, RN>::filled(SVector::<f64, 2>::new(0.5, -0.25));
    let white = colored_config(0.0, 2.0, 1.0, &m);
    let mut a = RolloutBuffers::<f64, 2, RN>::default();
    let ta = simulate(
        &Still,
        &Still,
        &white,
        &SVector::zeros(),
        0.0,
        &plan,
        1,
        2,
        &mut a,
    );
    // Against the white terms written out.
    let (dt, r, coeff) = (0.02, white.control_weight(), white.exploration_coeff());
    let want: f64 = plan
        .iter()
        .zip(&a.perturbations)
        .map(|(u, du)| dt * control_terms(u, du, r, coeff))
        .sum();
    assert!(
        (ta - want).abs() < 1e-12 * (1.0 + want.abs()),
        "{ta} vs {want}"
    );
    // A correlated rollout is charged differently from the white one of the same normals.
    let mut c = RolloutBuffers::<f64, 2, RN>::default();
    let tc = simulate(
        &Still,
        &Still,
        &colored_config(0.8, 2.0, 1.0, &m),
        &SVector::zeros(),
        0.0,
        &plan,
        1,
        2,
        &mut c,
    );
    assert_ne!(ta, tc);
    assert_eq!(
        a.perturbations[0], c.perturbations[0],
        "step 0 is the stationary start"
    );
    assert_ne!(a.perturbations[1], c.perturbations[1]);
    let mut moved = colored_config(0.8, 2.0, 1.0, &m);
    moved.set_nu(4.0).unwrap();
    let fresh = colored_config(0.8, 4.0, 1.0, &m);
    assert_eq!(moved.colored(), fresh.colored());
}
