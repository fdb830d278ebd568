//! The generalised likelihood ratio of Theorem 1 (Eq. 29-31) and the general update of
//! Eq. (32) with the substitution matrix of Eq. (18).
//!
//! Per time step, on the directly actuated block `c` of the state (Eq. 2):
//!
//! ```text
//! z_i      = dx^c_i / dt - f_c(x_i)          mu_i = G_c(x_i) u_i
//! Sigma_i  = B_c B_c^T                         (erratum 1: not B_c B_c^T dt; Cov(z_i) = Sigma_i / dt)
//! Lambda_i = A_i Sigma_i A_i^T                 (erratum 2: q's diffusion is A_i B_c)
//! Gamma_i^{-1} = Sigma_i^{-1} - Lambda_i^{-1}  (kept as the inverse: Gamma is singular at A = I)
//! Q_i = (z-mu)^T Gamma^{-1} (z-mu) + 2 mu^T Sigma^{-1} (z-mu) + mu^T Sigma^{-1} mu      (Eq. 29)
//! log p/q = sum_i [ log|det A_i| - (dt/2) Q_i ]                                          (Eq. 31)
//! ```
//!
//! The identity is exact: `log N(z; 0, Sigma/dt) - log N(z; mu, Lambda/dt)` equals the step's
//! term, which the property tests check against an independent f64 evaluation.

use nalgebra::{Cholesky, SMatrix, SVector};

use crate::{Dynamics, LikelihoodError, Real};

/// The per-step likelihood-ratio terms for a fixed `Sigma` and exploration matrix `A`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImportanceTerms<T: Real, const NC: usize> {
    sigma_inv: SMatrix<T, NC, NC>,
    lambda_inv: SMatrix<T, NC, NC>,
    gamma_inv: SMatrix<T, NC, NC>,
    log_det_a: T,
}

impl<T: Real, const NC: usize> ImportanceTerms<T, NC> {
    /// Precomputes `Sigma^{-1}`, `Lambda^{-1}`, `Gamma^{-1}` and `log|det A|`.
    ///
    /// `sigma` must be symmetric positive definite and `a` invertible (Theorem 1's conditions;
    /// `Gamma^{-1}` itself may be singular, e.g. at `A = I`).
    ///
    /// ```
    /// use mppi_core::nalgebra::{SMatrix, SVector};
    /// use mppi_core::theorem1::ImportanceTerms;
    /// // One actuated state, Sigma = 1, A = 2 (four times the natural variance).
    /// let t = ImportanceTerms::new(&SMatrix::<f64, 1, 1>::new(1.0), &SMatrix::<f64, 1, 1>::new(2.0))?;
    /// assert!((t.gamma_inv()[(0, 0)] - 0.75).abs() < 1e-12);
    /// assert!((t.log_det_a() - 2f64.ln()).abs() < 1e-12);
    /// // mu = 0: Q = (3/4) z^2.
    /// let q = t.q(&SVector::<f64, 1>::new(2.0), &SVector::<f64, 1>::new(0.0));
    /// assert!((q - 3.0).abs() < 1e-12);
    /// # Ok::<(), mppi_core::LikelihoodError>(())
    /// ```
    pub fn new(
        sigma: &SMatrix<T, NC, NC>,
        a: &SMatrix<T, NC, NC>,
    ) -> Result<Self, LikelihoodError> {
        if sigma.iter().any(|v| !v.is_finite()) {
            return Err(LikelihoodError::SigmaNotSpd);
        }
        let sigma_sym = (sigma + sigma.transpose()) * T::c(0.5);
        let chol = Cholesky::new(sigma_sym).ok_or(LikelihoodError::SigmaNotSpd)?;
        let sigma_inv = chol.inverse();
        if a.iter().any(|v| !v.is_finite()) {
            return Err(LikelihoodError::SingularA);
        }
        // |det A| = sqrt(det(A A^T)) = prod diag(chol(A A^T)); the factorisation also rejects
        // a singular A.
        let gram = a * a.transpose();
        let gram_chol = Cholesky::new((gram + gram.transpose()) * T::c(0.5))
            .ok_or(LikelihoodError::SingularA)?;
        let log_det_a = gram_chol
            .l_dirty()
            .diagonal()
            .iter()
            .fold(T::zero(), |s, d| s + d.ln());
        if !log_det_a.is_finite() {
            return Err(LikelihoodError::SingularA);
        }
        let lambda = a * sigma_sym * a.transpose();
        let lambda_sym = (lambda + lambda.transpose()) * T::c(0.5);
        let lambda_inv = Cholesky::new(lambda_sym)
            .ok_or(LikelihoodError::SingularA)?
            .inverse();
        if sigma_inv
            .iter()
            .chain(lambda_inv.iter())
            .any(|v| !v.is_finite())
        {
            return Err(LikelihoodError::SigmaNotSpd);
        }
        let gamma_inv = sigma_inv - lambda_inv;
        if gamma_inv.iter().any(|v| !v.is_finite()) {
            return Err(LikelihoodError::SigmaNotSpd);
        }
        Ok(Self {
            sigma_inv,
            lambda_inv,
            gamma_inv,
            log_det_a,
        })
    }

    /// `Sigma^{-1}`.
    pub fn sigma_inv(&self) -> &SMatrix<T, NC, NC> {
        &self.sigma_inv
    }
    /// `Lambda^{-1} = (A Sigma A^T)^{-1}`.
    pub fn lambda_inv(&self) -> &SMatrix<T, NC, NC> {
        &self.lambda_inv
    }
    /// `Gamma^{-1} = Sigma^{-1} - Lambda^{-1}` (Eq. 30, inverted).
    pub fn gamma_inv(&self) -> &SMatrix<T, NC, NC> {
        &self.gamma_inv
    }
    /// `log|det A|`.
    pub fn log_det_a(&self) -> T {
        self.log_det_a
    }

    /// `Q_i` of Eq. (29).
    #[inline]
    pub fn q(&self, z: &SVector<T, NC>, mu: &SVector<T, NC>) -> T {
        let e = z - mu;
        let s_mu = self.sigma_inv * mu;
        e.dot(&(self.gamma_inv * e)) + T::c(2.0) * s_mu.dot(&e) + mu.dot(&s_mu)
    }

    /// One step's `log p/q = log|det A| - (dt/2) Q_i` (Eq. 31).
    #[inline]
    pub fn log_ratio(&self, z: &SVector<T, NC>, mu: &SVector<T, NC>, dt: T) -> T {
        self.log_det_a - dt * T::c(0.5) * self.q(z, mu)
    }

    /// The cost a rollout is charged for this step, `lambda (dt/2) Q_i`: the part of
    /// `-lambda log p/q` that differs between rollouts (`log|det A|` cancels in the weights,
    /// Sec. III.B).
    #[inline]
    pub fn running_cost(&self, z: &SVector<T, NC>, mu: &SVector<T, NC>, dt: T, lambda: T) -> T {
        lambda * dt * T::c(0.5) * self.q(z, mu)
    }
}

/// `Sigma = lambda G_c R^{-1} G_c^T`, the noise the path-integral condition ties to `R`.
pub fn path_integral_sigma<T: Real, const NC: usize, const NU: usize>(
    lambda: T,
    g_c: &SMatrix<T, NC, NU>,
    r_inv: &SMatrix<T, NU, NU>,
) -> SMatrix<T, NC, NC> {
    g_c * r_inv * g_c.transpose() * lambda
}

/// The substitution matrix of Eq. (18), `Gcal = R^{-1} G_c^T (G_c R^{-1} G_c^T)^{-1}`
/// (`NU x NC`); it is `G_c^{-1}` when `G_c` is square and invertible, and a right inverse of
/// `G_c` when the system is over-actuated (`NU > NC`).
///
/// ```
/// use mppi_core::nalgebra::SMatrix;
/// use mppi_core::theorem1::substitution_matrix;
/// let g = SMatrix::<f64, 2, 2>::new(2.0, 0.0, 1.0, 4.0);
/// let gcal = substitution_matrix(&g, &SMatrix::<f64, 2, 2>::identity())?;
/// assert!((gcal * g - SMatrix::<f64, 2, 2>::identity()).norm() < 1e-12);
/// # Ok::<(), mppi_core::LikelihoodError>(())
/// ```
pub fn substitution_matrix<T: Real, const NC: usize, const NU: usize>(
    g_c: &SMatrix<T, NC, NU>,
    r_inv: &SMatrix<T, NU, NU>,
) -> Result<SMatrix<T, NU, NC>, LikelihoodError> {
    let h = g_c * r_inv * g_c.transpose();
    let h_sym = (h + h.transpose()) * T::c(0.5);
    let h_inv = Cholesky::new(h_sym)
        .ok_or(LikelihoodError::SingularGcal)?
        .inverse();
    let out = r_inv * g_c.transpose() * h_inv;
    if out.iter().any(|v| !v.is_finite()) {
        return Err(LikelihoodError::SingularGcal);
    }
    Ok(out)
}

/// The general update of Eq. (32): `u* = Gcal (G_c u + E_q[w (z - mu)])`, given the
/// importance-weighted mean of `z - mu` (`= B_c eps / sqrt(dt)` under `q`).
pub fn general_update<T: Real, const NC: usize, const NU: usize>(
    gcal: &SMatrix<T, NU, NC>,
    g_c: &SMatrix<T, NC, NU>,
    u: &SVector<T, NU>,
    weighted_innovation: &SVector<T, NC>,
) -> SVector<T, NU> {
    gcal * (g_c * u + weighted_innovation)
}

/// `z_i` and `mu_i` of Proposition 1 for one step `x -> x_next` of a model under control `u`:
/// `z = (x^c_next - x^c) / dt - f_c(x)`, `mu = G_c(x) u`, with `x^c = x[NX - NC..]`.
///
/// Fails when the model's [`Dynamics::ACTUATED_START`] is not `NX - NC`.
pub fn innovation<T, D, const NX: usize, const NU: usize, const NC: usize>(
    model: &D,
    x: &SVector<T, NX>,
    x_next: &SVector<T, NX>,
    u: &SVector<T, NU>,
    t: T,
    dt: T,
) -> Result<(SVector<T, NC>, SVector<T, NC>), LikelihoodError>
where
    T: Real,
    D: Dynamics<T, NX, NU>,
{
    let start = NX.saturating_sub(NC);
    if D::ACTUATED_START != start || NC > NX {
        return Err(LikelihoodError::PartitionMismatch {
            actuated_start: D::ACTUATED_START,
            expected: start,
        });
    }
    let f = model.drift(x, t);
    let g = model.control_matrix(x, t);
    let dx = (x_next - x) / dt;
    let z = SVector::<T, NC>::from_fn(|r, _| {
        dx.get(start + r).copied().unwrap_or_else(T::zero)
            - f.get(start + r).copied().unwrap_or_else(T::zero)
    });
    let gu = g * u;
    let mu = SVector::<T, NC>::from_fn(|r, _| gu.get(start + r).copied().unwrap_or_else(T::zero));
    Ok((z, mu))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn q_is_zero_mean_gaussian_ratio_in_one_dimension() {
        // 1-D check by hand: Sigma = s, Lambda = a^2 s, Gamma^-1 = 1/s - 1/(a^2 s).
        let (s, a, z, mu, dt) = (0.7f64, 2.0f64, 0.3f64, -0.4f64, 0.05f64);
        let t = ImportanceTerms::new(&SMatrix::<f64, 1, 1>::new(s), &SMatrix::<f64, 1, 1>::new(a))
            .unwrap();
        let ln_n = |x: f64, m: f64, var: f64| {
            -0.5 * (x - m) * (x - m) / var - 0.5 * (2.0 * core::f64::consts::PI * var).ln()
        };
        let direct = ln_n(z, 0.0, s / dt) - ln_n(z, mu, a * a * s / dt);
        let got = t.log_ratio(&SVector::<f64, 1>::new(z), &SVector::<f64, 1>::new(mu), dt);
        assert!((got - direct).abs() < 1e-12, "{got} vs {direct}");
    }

    #[test]
    fn gamma_inverse_vanishes_at_natural_variance() {
        let sigma = SMatrix::<f64, 2, 2>::new(2.0, 0.3, 0.3, 1.0);
        let t = ImportanceTerms::new(&sigma, &SMatrix::<f64, 2, 2>::identity()).unwrap();
        assert!(t.gamma_inv().norm() < 1e-12);
        assert_eq!(t.log_det_a(), 0.0);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let bad = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 1.0);
        let id = SMatrix::<f64, 2, 2>::identity();
        assert_eq!(
            ImportanceTerms::new(&bad, &id),
            Err(LikelihoodError::SigmaNotSpd)
        );
        assert_eq!(
            ImportanceTerms::new(&id, &SMatrix::<f64, 2, 2>::zeros()),
            Err(LikelihoodError::SingularA)
        );
        let g = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 4.0);
        assert_eq!(
            substitution_matrix(&g, &id),
            Err(LikelihoodError::SingularGcal)
        );
    }

    #[test]
    fn substitution_matrix_is_the_inverse_for_square_and_a_right_inverse_otherwise() {
        let g = SMatrix::<f64, 2, 2>::new(2.0, 1.0, 0.0, 3.0);
        let r_inv = SMatrix::<f64, 2, 2>::new(0.5, 0.0, 0.0, 2.0);
        let gcal = substitution_matrix(&g, &r_inv).unwrap();
        assert!((gcal * g - SMatrix::<f64, 2, 2>::identity()).norm() < 1e-12);
        // Over-actuated: one actuated state, two controls.
        let g1 = SMatrix::<f64, 1, 2>::new(1.0, 2.0);
        let gcal1 = substitution_matrix(&g1, &r_inv).unwrap();
        assert!(((g1 * gcal1)[(0, 0)] - 1.0).abs() < 1e-12);
        // And it is the R-weighted minimum-norm right inverse: Gcal = R^-1 G^T (G R^-1 G^T)^-1.
        let want = r_inv * g1.transpose() / (g1 * r_inv * g1.transpose())[(0, 0)];
        assert!((gcal1 - want).norm() < 1e-12);
    }
}
