//! The likelihood-ratio cost terms of the special case (Sec. III.C).
//!
//! With dynamics `dx = (f + G (u + du)) dt`, exploration `A = sqrt(nu) I` and
//! `R = lambda Sigma_u^{-1}`, the likelihood ratio `p/q` of Theorem 1 folds into the running cost
//! as (design notes, erratum 3: the factor `dt` belongs to every running term)
//!
//! ```text
//! q~_i = q(x_{i+1}) + (1 - 1/nu)/2 du_i^T R du_i + u_i^T R du_i + 1/2 u_i^T R u_i
//! S~   = phi(x_N) + sum_i dt q~_i
//! ```
//!
//! The general form lives in [`theorem1`](crate::theorem1); the property tests check that the
//! two agree.

use nalgebra::{SMatrix, SVector};

use crate::Real;

/// The three control terms of `q~` (without `dt`):
/// `c du^T R du + u^T R du + 1/2 u^T R u`, with `c = (1 - 1/nu)/2`
/// ([`Config::exploration_coeff`](crate::Config::exploration_coeff)).
///
/// ```
/// use mppi_core::likelihood::{control_terms, exploration_coeff};
/// use mppi_core::nalgebra::{SMatrix, SVector};
/// let r = SMatrix::<f64, 1, 1>::new(2.0);
/// let (u, du) = (SVector::<f64, 1>::new(1.0), SVector::<f64, 1>::new(0.5));
/// // nu = 2: 1/4 * 2 * 0.25 + 1 * 2 * 0.5 + 1/2 * 2 * 1 = 2.125
/// assert!((control_terms(&u, &du, &r, exploration_coeff(2.0)) - 2.125).abs() < 1e-12);
/// ```
#[inline]
pub fn control_terms<T: Real, const NU: usize>(
    u: &SVector<T, NU>,
    du: &SVector<T, NU>,
    r: &SMatrix<T, NU, NU>,
    exploration_coeff: T,
) -> T {
    let r_du = r * du;
    let r_u = r * u;
    exploration_coeff * du.dot(&r_du) + u.dot(&r_du) + T::c(0.5) * u.dot(&r_u)
}

/// `(1 - 1/nu)/2` for an exploration factor `nu`.
#[inline]
pub fn exploration_coeff<T: Real>(nu: T) -> T {
    T::c(0.5) * (T::one() - T::one() / nu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_terms_match_the_expanded_scalar_formula() {
        let r = SMatrix::<f64, 1, 1>::new(2.0);
        let (u, du, nu) = (0.3, -1.5, 4.0);
        let c = exploration_coeff(nu);
        let want = (1.0 - 1.0 / nu) / 2.0 * du * 2.0 * du + u * 2.0 * du + 0.5 * u * 2.0 * u;
        let got = control_terms(
            &SVector::<f64, 1>::new(u),
            &SVector::<f64, 1>::new(du),
            &r,
            c,
        );
        assert!((got - want).abs() < 1e-14);
    }

    #[test]
    fn natural_variance_has_no_exploration_term() {
        // nu = 1: q = p, only the Girsanov terms remain.
        assert_eq!(exploration_coeff(1.0f64), 0.0);
    }
}
