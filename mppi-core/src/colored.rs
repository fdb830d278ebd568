//! Time-correlated (coloured) exploration noise: a first-order low-pass (discrete
//! Ornstein-Uhlenbeck, AR(1)) colouring of the seeded normals, and the likelihood ratio it
//! brings into the path-integral cost.
//!
//! # The colouring
//!
//! The white normals `eps_0, eps_1, ...` of a rollout (any [`NoiseSource`], the seeded contract
//! of [`noise`](crate::noise) included) become
//!
//! ```text
//! z_0 = eps_0,     z_i = a z_{i-1} + b eps_i,     b = sqrt(1 - a^2),     a = exp(-dt / tau_c) in [0, 1)
//! ```
//!
//! Each `z_i` is marginally standard normal (the recursion starts in its stationary law), and
//! `Cov(z_i, z_j) = a^|i-j| I`. The perturbation `du_i = sqrt(nu/dt) L z_i` (`Sigma_u = L L^T`)
//! keeps the per-step covariance `nu Sigma_u / dt` and only adds correlation across time: the
//! whole horizon's `dU = (du_0, ..., du_{N-1})` is `N(0, (nu/dt) C (x) Sigma_u)` with
//! `C_ij = a^|i-j|`. `a = 0` is white noise, and then the normals pass through unchanged, bit
//! for bit. The colouring needs only the previous `z`, so every party holding the seed
//! regenerates it ([`ColoredNoise`] wraps a source, [`Colored`] a stream).
//!
//! # The likelihood ratio (Sec. III, Theorem 1)
//!
//! The base (uncontrolled) law stays white: the applied control `v_i = u_i + du_i` is
//! `N(0, Sigma_u / dt)` per step, i.e. `dU ~ p = N(-U, (1/dt) I (x) Sigma_u)`; the sampling law
//! is `q = N(0, (nu/dt) C (x) Sigma_u)`. With `S = Sigma_u^{-1}`,
//!
//! ```text
//! log p/q (dU) = -(dt/2) sum_i (du_i + u_i)^T S (du_i + u_i)
//!                + (dt / (2 nu)) dU^T (C^{-1} (x) S) dU
//!                + (N NU / 2) ln nu + (NU / 2) ln det C
//! ```
//!
//! because `ln det(C (x) Sigma_u) = NU ln det C + N ln det Sigma_u` and the `ln det Sigma_u`
//! and `2 pi` terms of the two laws cancel. The AR(1) correlation has a tridiagonal inverse and
//! a closed-form determinant:
//!
//! ```text
//! C^{-1} = 1/(1 - a^2) tridiag(-a, [1, 1 + a^2, ..., 1 + a^2, 1], -a)     (N >= 2; [1] at N = 1)
//! ln det C = (N - 1) ln(1 - a^2)
//! ```
//!
//! so the quadratic form is a sum over steps with the previous perturbation only:
//!
//! ```text
//! dU^T (C^{-1} (x) S) dU = 1/(1 - a^2) [ sum_i w_i du_i^T S du_i - 2 a sum_{i>=1} du_i^T S du_{i-1} ]
//!                        = du_0^T S du_0 + sum_{i>=1} e_i^T S e_i / (1 - a^2),   e_i = du_i - a du_{i-1}
//! ```
//!
//! with `w_0 = w_{N-1} = 1`, `w_i = 1 + a^2` inside (and `w_0 = 1 - a^2` when `N = 1`). The
//! second, causal form ([`Ou::precision_step`]) needs no horizon length: its step `i` is the
//! conditional law `q(du_i | du_{i-1}) = N(a du_{i-1}, (nu/dt)(1 - a^2) Sigma_u)`, so the whole
//! log ratio is a sum of exact per-step conditional log ratios ([`ColoredTerms::log_ratio_step`]),
//! with the constant `(NU/2) ln nu` at step 0 and `(NU/2) ln(nu (1 - a^2))` after it. The
//! tridiagonal form ([`Ou::precision_tridiagonal`], given `i` and `N`) has the same total.
//!
//! # The cost a rollout is charged
//!
//! With `R = lambda S`, `-lambda log p/q` without its constants is `dt sum_i c_i`,
//!
//! ```text
//! c_i = 1/2 du_i^T R du_i - 1/(2 nu) m_i + u_i^T R du_i + 1/2 u_i^T R u_i
//!     = (1 - 1/nu)/2 du_i^T R du_i + (du_i^T R du_i - m_i) / (2 nu) + u_i^T R du_i + 1/2 u_i^T R u_i
//! m_0 = du_0^T R du_0,      m_i = e_i^T R e_i / (1 - a^2)   (i >= 1)
//! ```
//!
//! ([`ColoredTerms::control_terms`]). Only the exploration term changes: the mean-shift term
//! `u^T R du` and `1/2 u^T R u` come from the base law, which is white whatever the sampling
//! law, and are those of the special case. At `a = 0`, `m_i = du_i^T R du_i` and `c_i` is
//! [`likelihood::control_terms`](crate::likelihood::control_terms) exactly. Under `q`,
//! `e_i = sqrt(nu/dt) b L eps_i` for an unclamped sample, so `m_i = (nu/dt) |eps_i|^2 lambda`
//! does not grow with the correlation; clamping to the control bounds breaks the Gaussian law
//! here as it does for white noise, and the terms are evaluated on the clamped `du`.
//!
//! # In the engines
//!
//! [`MppiParams::noise_correlation`](crate::MppiParams::noise_correlation) sets `a` for every
//! engine: the perturbation stream colours the seeded normals before `L` and the scale, and the
//! rollout charges the white terms of the special case plus, at each step `i >= 1`, the
//! [`correction`](ColoredTerms::correction) `dt (du_i^T R du_i - m_i) / (2 nu)` in a pass after
//! the rollout loop (as the control-rate penalty is). At `a = 0` both are skipped, so white
//! noise costs nothing extra. A [`ColoredNoise`] source colours the normals of any other
//! source the same way, for callers that bring their own; it does not change the charge.

use nalgebra::{SMatrix, SVector};

use crate::likelihood::exploration_coeff;
use crate::noise::NoiseSource;
use crate::{ParamError, Real};

/// The first-order (AR(1), discrete Ornstein-Uhlenbeck) colouring `z_i = a z_{i-1} + b eps_i`,
/// `b = sqrt(1 - a^2)`, of unit-variance normals.
///
/// ```
/// use mppi_core::colored::Ou;
/// use mppi_core::nalgebra::SVector;
/// let ou = Ou::new(0.6f64)?;
/// assert!((ou.b() - 0.8).abs() < 1e-15);
/// let eps = SVector::<f64, 1>::new(1.0);
/// let z0 = ou.step(None, &eps);
/// assert_eq!(z0, eps);
/// assert!((ou.step(Some(&z0), &eps)[0] - 1.4).abs() < 1e-15);
/// # Ok::<(), mppi_core::ParamError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ou<T: Real> {
    a: T,
    b: T,
    inv_b2: T,
}

impl<T: Real> Ou<T> {
    /// The colouring with correlation `a = Cov(z_i, z_{i+1})`, in `[0, 1)` (`a = 0`: white).
    pub fn new(a: T) -> Result<Self, ParamError> {
        validate(a)?;
        let b2 = T::one() - a * a;
        Ok(Self {
            a,
            b: b2.sqrt(),
            inv_b2: T::one() / b2,
        })
    }

    /// The colouring of a first-order low-pass with time constant `tau_c` sampled every `dt`:
    /// `a = exp(-dt / tau_c)` (`tau_c = 0` is white noise).
    ///
    /// `dt` must be positive and finite, `tau_c` non-negative and finite, and `a` below 1
    /// (a `tau_c` so long against `dt` that `a` rounds to 1 names `noise_correlation`).
    pub fn from_time_constant(dt: T, tau_c: T) -> Result<Self, ParamError> {
        Self::new(correlation_of(dt, tau_c)?)
    }

    /// The correlation `a` of consecutive steps.
    #[inline]
    pub fn a(&self) -> T {
        self.a
    }

    /// The innovation's weight `b = sqrt(1 - a^2)`.
    #[inline]
    pub fn b(&self) -> T {
        self.b
    }

    /// `1 / (1 - a^2)`, the weight of the innovations' quadratic form.
    #[inline]
    pub fn inv_b2(&self) -> T {
        self.inv_b2
    }

    /// One step of the colouring: `eps` at the first step (`prev = None`), `a prev + b eps`
    /// after it; with `a = 0`, `eps` unchanged.
    #[inline]
    pub fn step<const NU: usize>(
        &self,
        prev: Option<&SVector<T, NU>>,
        eps: &SVector<T, NU>,
    ) -> SVector<T, NU> {
        match prev {
            Some(z) if self.a != T::zero() => z * self.a + eps * self.b,
            _ => *eps,
        }
    }

    /// Colours a stream of per-step standard normals.
    ///
    /// ```
    /// use mppi_core::colored::Ou;
    /// use mppi_core::noise::SeededNormals;
    /// let white = SeededNormals::<f64, 2>::new(7, 0, 3);
    /// let z: Vec<_> = Ou::new(0.9)?.colour(white.clone()).take(3).collect();
    /// let eps: Vec<_> = white.take(3).collect();
    /// assert_eq!(z[0], eps[0]);
    /// assert!((z[1] - (eps[0] * 0.9 + eps[1] * 0.19f64.sqrt())).norm() < 1e-12);
    /// # Ok::<(), mppi_core::ParamError>(())
    /// ```
    #[inline]
    pub fn colour<const NU: usize, I>(self, normals: I) -> Colored<T, NU, I>
    where
        I: Iterator<Item = SVector<T, NU>>,
    {
        Colored {
            ou: self,
            prev: None,
            normals,
        }
    }

    /// Step `i`'s share of `dU^T (C^{-1} (x) S) dU` in the causal form: `du^T S du` at the
    /// first step (`du_prev = None`), `e^T S e / (1 - a^2)` with `e = du - a du_prev` after it.
    /// The shares of a horizon sum to the whole quadratic form, whatever its length.
    #[inline]
    pub fn precision_step<const NU: usize>(
        &self,
        du: &SVector<T, NU>,
        du_prev: Option<&SVector<T, NU>>,
        s: &SMatrix<T, NU, NU>,
    ) -> T {
        match du_prev {
            None => du.dot(&(s * du)),
            Some(p) => {
                let e = du - p * self.a;
                e.dot(&(s * e)) * self.inv_b2
            }
        }
    }

    /// The diagonal of `(1 - a^2) C^{-1}` at step `i` of a horizon of `n` steps: `1` at both
    /// ends, `1 + a^2` inside, `1 - a^2` when `n = 1` (where `C^{-1} = [1]`).
    #[inline]
    pub fn tridiagonal_weight(&self, i: usize, n: usize) -> T {
        let a2 = self.a * self.a;
        if n <= 1 {
            T::one() - a2
        } else if i == 0 || i + 1 >= n {
            T::one()
        } else {
            T::one() + a2
        }
    }

    /// Step `i`'s share of `dU^T (C^{-1} (x) S) dU` in the tridiagonal form, for a horizon of
    /// `n` steps: `(w_i du^T S du - 2 a du^T S du_prev) / (1 - a^2)` (no cross term without a
    /// `du_prev`, as at `i = 0`). The shares of a horizon sum to the same total as
    /// [`precision_step`](Ou::precision_step)'s.
    #[inline]
    pub fn precision_tridiagonal<const NU: usize>(
        &self,
        du: &SVector<T, NU>,
        du_prev: Option<&SVector<T, NU>>,
        i: usize,
        n: usize,
        s: &SMatrix<T, NU, NU>,
    ) -> T {
        let s_du = s * du;
        let own = self.tridiagonal_weight(i, n) * du.dot(&s_du);
        let cross = du_prev.map_or_else(T::zero, |p| T::c(2.0) * self.a * s_du.dot(p));
        (own - cross) * self.inv_b2
    }

    /// `ln det C = (n - 1) ln(1 - a^2)` for a horizon of `n >= 1` steps (`0` for `n <= 1`).
    #[inline]
    pub fn log_det_correlation(&self, n: usize) -> T {
        T::of_usize(n.saturating_sub(1)) * (T::one() - self.a * self.a).ln()
    }
}

/// `a` in `[0, 1)`, NaN refused.
fn validate<T: Real>(a: T) -> Result<(), ParamError> {
    if a >= T::zero() && a < T::one() {
        Ok(())
    } else {
        Err(ParamError::OutOfRange {
            field: "noise_correlation",
            value: a.to_f64(),
            allowed: "[0, 1)",
        })
    }
}

/// `exp(-dt / tau_c)` after checking `dt` and `tau_c`.
fn correlation_of<T: Real>(dt: T, tau_c: T) -> Result<T, ParamError> {
    if !(dt.is_finite() && dt > T::zero()) {
        return Err(ParamError::OutOfRange {
            field: "dt",
            value: dt.to_f64(),
            allowed: "(0, inf), finite",
        });
    }
    if !(tau_c.is_finite() && tau_c >= T::zero()) {
        return Err(ParamError::OutOfRange {
            field: "noise_time_constant",
            value: tau_c.to_f64(),
            allowed: "[0, inf), finite",
        });
    }
    Ok((-(dt / tau_c)).exp())
}

/// A stream of per-step normals coloured by an [`Ou`] (see [`Ou::colour`]); it ends with the
/// white stream.
#[derive(Clone, Debug)]
pub struct Colored<T: Real, const NU: usize, I> {
    ou: Ou<T>,
    prev: Option<SVector<T, NU>>,
    normals: I,
}

impl<T, const NU: usize, I> Iterator for Colored<T, NU, I>
where
    T: Real,
    I: Iterator<Item = SVector<T, NU>>,
{
    type Item = SVector<T, NU>;
    #[inline]
    fn next(&mut self) -> Option<SVector<T, NU>> {
        let eps = self.normals.next()?;
        let z = self.ou.step(self.prev.as_ref(), &eps);
        self.prev = Some(z);
        Some(z)
    }
}

/// A [`NoiseSource`] whose rollouts are another source's, coloured: hand
/// `ColoredNoise { source: SeededNoise, ou }` to any engine and every party holding the seed
/// regenerates the same coloured perturbations.
///
/// ```
/// use mppi_core::colored::{ColoredNoise, Ou};
/// use mppi_core::noise::{NoiseSource, SeededNoise};
/// let noise = ColoredNoise { source: SeededNoise, ou: Ou::new(0.5f64)? };
/// let z: Vec<_> = NoiseSource::<f64, 1>::normals(&noise, 1, 2, 3).unwrap().take(4).collect();
/// assert_eq!(z.len(), 4);
/// # Ok::<(), mppi_core::ParamError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColoredNoise<S, T: Real> {
    /// The white normals.
    pub source: S,
    /// Their colouring.
    pub ou: Ou<T>,
}

impl<S, T, const NU: usize> NoiseSource<T, NU> for ColoredNoise<S, T>
where
    S: NoiseSource<T, NU>,
    T: Real,
{
    type Error = S::Error;
    type Normals<'a>
        = Colored<T, NU, S::Normals<'a>>
    where
        Self: 'a;
    #[inline]
    fn normals(&self, seed: u64, iteration: u64, k: u32) -> Result<Self::Normals<'_>, S::Error> {
        Ok(self.ou.colour(self.source.normals(seed, iteration, k)?))
    }
}

/// The likelihood-ratio terms of coloured sampling with exploration factor `nu` (module docs):
/// the per-step log ratio and the cost a rollout is charged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColoredTerms<T: Real> {
    ou: Ou<T>,
    nu: T,
    exploration_coeff: T,
    half_inv_nu: T,
}

impl<T: Real> ColoredTerms<T> {
    /// The terms for the colouring `ou` and `nu > 0` (with `1/nu` finite).
    pub fn new(ou: Ou<T>, nu: T) -> Result<Self, ParamError> {
        let half_inv_nu = half_inverse(nu)?;
        Ok(Self {
            ou,
            nu,
            exploration_coeff: exploration_coeff(nu),
            half_inv_nu,
        })
    }

    /// The colouring.
    #[inline]
    pub fn ou(&self) -> &Ou<T> {
        &self.ou
    }

    /// `1 / (2 nu)`, the weight of the correction's quadratic forms.
    #[inline]
    pub fn half_inv_nu(&self) -> T {
        self.half_inv_nu
    }

    /// Step `i`'s control terms of the cost, without `dt` (module docs):
    /// `(1 - 1/nu)/2 du^T R du + (du^T R du - m_i)/(2 nu) + u^T R du + 1/2 u^T R u`, with
    /// `m_i` the [`precision_step`](Ou::precision_step) of `R` (`du_prev = None` at step 0).
    /// At `a = 0` it is [`likelihood::control_terms`](crate::likelihood::control_terms).
    ///
    /// ```
    /// use mppi_core::colored::{ColoredTerms, Ou};
    /// use mppi_core::likelihood::{control_terms, exploration_coeff};
    /// use mppi_core::nalgebra::{SMatrix, SVector};
    /// let r = SMatrix::<f64, 1, 1>::new(2.0);
    /// let (u, du, prev) = (SVector::<f64, 1>::new(1.0), SVector::<f64, 1>::new(0.5), SVector::<f64, 1>::new(-1.0));
    /// let white = ColoredTerms::new(Ou::new(0.0)?, 2.0)?;
    /// assert_eq!(white.control_terms(&u, &du, Some(&prev), &r), control_terms(&u, &du, &r, exploration_coeff(2.0)));
    /// # Ok::<(), mppi_core::ParamError>(())
    /// ```
    #[inline]
    pub fn control_terms<const NU: usize>(
        &self,
        u: &SVector<T, NU>,
        du: &SVector<T, NU>,
        du_prev: Option<&SVector<T, NU>>,
        r: &SMatrix<T, NU, NU>,
    ) -> T {
        let r_du = r * du;
        let r_u = r * u;
        let own = du.dot(&r_du);
        let m = self.ou.precision_step(du, du_prev, r);
        self.exploration_coeff * own
            + (own - m) * self.half_inv_nu
            + u.dot(&r_du)
            + T::c(0.5) * u.dot(&r_u)
    }

    /// What step `i >= 1` is charged beyond the white terms of the special case, without `dt`:
    /// `(du^T R du - m_i) / (2 nu)` with `m_i = e^T R e / (1 - a^2)`, `e = du - a du_prev`, so
    /// that `control_terms = likelihood::control_terms + correction`. Zero at step 0
    /// (`du_prev = None`) and at `a = 0`.
    #[inline]
    pub fn correction<const NU: usize>(
        &self,
        du: &SVector<T, NU>,
        du_prev: Option<&SVector<T, NU>>,
        r: &SMatrix<T, NU, NU>,
    ) -> T {
        match du_prev {
            Some(_) if self.ou.a != T::zero() => {
                (du.dot(&(r * du)) - self.ou.precision_step(du, du_prev, r)) * self.half_inv_nu
            }
            _ => T::zero(),
        }
    }

    /// Step `i`'s exact conditional log ratio `ln p(du_i) - ln q(du_i | du_{i-1})` (module
    /// docs), with `sigma_inv = Sigma_u^{-1}`: `-(dt/2) (du + u)^T S (du + u) + dt/(2 nu) m_i`
    /// plus `(NU/2) ln nu` at step 0 (`du_prev = None`) and `(NU/2) ln(nu (1 - a^2))` after
    /// it. The steps of a horizon sum to `ln p(dU) - ln q(dU)`.
    #[inline]
    pub fn log_ratio_step<const NU: usize>(
        &self,
        u: &SVector<T, NU>,
        du: &SVector<T, NU>,
        du_prev: Option<&SVector<T, NU>>,
        sigma_inv: &SMatrix<T, NU, NU>,
        dt: T,
    ) -> T {
        let v = du + u;
        let m = self.ou.precision_step(du, du_prev, sigma_inv);
        let var_ratio = match du_prev {
            None => self.nu,
            Some(_) => self.nu * (T::one() - self.ou.a * self.ou.a),
        };
        dt * (m * self.half_inv_nu - T::c(0.5) * v.dot(&(sigma_inv * v)))
            + T::c(0.5) * T::of_usize(NU) * var_ratio.ln()
    }

    /// The constant of a horizon of `n` steps, `(n NU / 2) ln nu + (NU / 2) ln det C`: the sum
    /// of [`log_ratio_step`](ColoredTerms::log_ratio_step)'s constants, the same for every
    /// rollout (it cancels in the weights).
    #[inline]
    pub fn log_ratio_constant<const NU: usize>(&self, n: usize) -> T {
        T::c(0.5)
            * T::of_usize(NU)
            * (T::of_usize(n) * self.nu.ln() + self.ou.log_det_correlation(n))
    }
}

/// `1/(2 nu)` for `nu > 0` with `1/nu` finite: `1/(2 nu)` positive (no negative `nu`, no
/// infinity, no NaN) and finite (no zero, no subnormal `nu`).
fn half_inverse<T: Real>(nu: T) -> Result<T, ParamError> {
    let h = T::c(0.5) / nu;
    if h > T::zero() && h.is_finite() {
        Ok(h)
    } else {
        Err(ParamError::OutOfRange {
            field: "nu",
            value: nu.to_f64(),
            allowed: "(0, inf) with 1/nu finite",
        })
    }
}
