//! The controller's parameters in one flat struct, validated once into a [`Config`].
//!
//! Conventions (Sec. III.C, design notes section 2):
//! - natural control noise `du ~ N(0, Sigma_u / dt)`;
//! - exploration `du ~ N(0, nu * Sigma_u / dt)`, i.e. `A = sqrt(nu) I` in Theorem 1;
//! - the path-integral condition `B B^T = lambda G R^{-1} G^T` fixes the control weight
//!   `R = lambda * Sigma_u^{-1}`. [`MppiParams`] takes `(lambda, Sigma_u)` and derives `R`;
//!   [`lambda_from_control_weight`] derives `lambda` from `(R, Sigma_u)` and refuses a pair that
//!   is not proportional, so the three can never disagree silently.

use nalgebra::{Cholesky, SMatrix, SVector};

use crate::colored::{ColoredTerms, Ou};
use crate::likelihood::exploration_coeff;
use crate::scalar::fixed;
use crate::update::{EssTarget, Temperature};
use crate::{ParamError, Real};

/// How the rollouts are weighted at time step `i` (Eq. 34).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Weighting {
    /// The paper's Eq. (34): step `i` is weighted by the cost-to-go of steps `i..N` (plus
    /// `phi`). Needs `N` costs per rollout.
    #[default]
    CostToGo,
    /// Every step is weighted by the rollout's total cost (most implementations; one cost per
    /// rollout, which is what an offload link carries).
    Total,
}

/// Every parameter of the MPPI controller. The horizon `N` is the controller's const generic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MppiParams<T: Real, const NU: usize> {
    /// Temperature `lambda > 0` (Eq. 6).
    pub lambda: T,
    /// Exploration factor `nu > 0`: the sampling covariance is `nu` times the natural one
    /// (Sec. III.C, `A = sqrt(nu) I`).
    pub nu: T,
    /// Time step `dt > 0` in seconds.
    pub dt: T,
    /// Number of rollouts `K`, in `[1, 2^32 - 1]`.
    pub rollouts: usize,
    /// Natural control noise covariance `Sigma_u` (symmetric positive definite):
    /// `du ~ N(0, Sigma_u / dt)`. The paper uses `(1/rho) I`.
    pub noise_cov: SMatrix<T, NU, NU>,
    /// Lower control bounds (may be `-inf`).
    pub u_min: SVector<T, NU>,
    /// Upper control bounds (may be `+inf`), `u_min <= u_max`.
    pub u_max: SVector<T, NU>,
    /// The control appended by the shift (Algorithm 1 line 19), finite and inside the bounds.
    pub u_init: SVector<T, NU>,
    /// Time-step weighting of the update.
    pub weighting: Weighting,
    /// The importance weights' temperature ([`Temperature`]; the default is the paper's,
    /// `lambda`). The control weight stays `R = lambda Sigma_u^-1` whatever this is.
    pub temperature: Temperature<T>,
    /// The weight `w >= 0` of a control-rate penalty in the rollout cost: step `i >= 1` of a
    /// rollout is charged `w dt |(v_i - v_{i-1}) / dt|^2` for its sampled controls `v = u + du`
    /// (0, the default, is the paper's cost).
    pub control_rate_weight: T,
    /// The time correlation `a` in `[0, 1)` of the exploration noise: the normals of a rollout
    /// are coloured as `z_i = a z_{i-1} + sqrt(1 - a^2) eps_i` (a first-order low-pass, see
    /// [`colored`](crate::colored)), and the rollout cost charges the likelihood ratio of that
    /// sampling law. `0`, the default, is the paper's white noise.
    /// [`Ou::from_time_constant`](crate::colored::Ou::from_time_constant) gives `a` of a time
    /// constant.
    pub noise_correlation: T,
    /// Seed of the noise streams (see [`noise`](crate::noise)).
    pub seed: u64,
}

impl<T: Real, const NU: usize> MppiParams<T, NU> {
    /// Parameters with isotropic natural noise `Sigma_u = sigma^2 I`, unbounded controls,
    /// `u_init = 0`, cost-to-go weighting and seed 0.
    pub fn isotropic(lambda: T, nu: T, dt: T, rollouts: usize, sigma: T) -> Self {
        Self {
            lambda,
            nu,
            dt,
            rollouts,
            noise_cov: fixed::diagonal::<T, NU, NU>(sigma * sigma),
            u_min: fixed::repeat(-T::one() / T::zero()),
            u_max: fixed::repeat(T::one() / T::zero()),
            u_init: fixed::zeros(),
            weighting: Weighting::CostToGo,
            temperature: Temperature::Coupled,
            control_rate_weight: T::zero(),
            noise_correlation: T::zero(),
            seed: 0,
        }
    }

    /// Checks every field and derives the quantities the controller needs.
    ///
    /// `horizon` is the controller's `N`, checked to be at least 1.
    pub fn validate(&self, horizon: usize) -> Result<Config<T, NU>, ParamError> {
        positive_finite("lambda", self.lambda)?;
        if !(T::one() / self.lambda).is_finite() {
            return Err(ParamError::OutOfRange {
                field: "lambda",
                value: self.lambda.to_f64(),
                allowed: "(0, inf) with 1/lambda finite",
            });
        }
        positive_finite("nu", self.nu)?;
        positive_finite("dt", self.dt)?;
        count("rollouts", self.rollouts, 1, u64::from(u32::MAX))?;
        count("horizon", horizon, 1, u64::from(u32::MAX))?;
        // `NU == 0` would make every plan empty; a controller with no controls is a mistake.
        count("NU (number of controls)", NU, 1, u64::from(u32::MAX))?;

        let cov = self.noise_cov;
        let not_spd = ParamError::NotSpd { field: "noise_cov" };
        if cov.iter().any(|v| !v.is_finite()) {
            return Err(not_spd);
        }
        let scale = cov.iter().fold(T::zero(), |m, v| m.max(v.abs()));
        let asym = (cov - cov.transpose())
            .iter()
            .fold(T::zero(), |m, v| m.max(v.abs()));
        if asym > scale * T::c(1e-5) {
            return Err(not_spd);
        }
        let chol = Cholesky::new(cov).ok_or(not_spd)?;
        let cov_inv = chol.inverse();
        if cov_inv.iter().any(|v| !v.is_finite()) {
            return Err(not_spd);
        }
        let chol_l = chol.l();

        let channels = self
            .u_min
            .iter()
            .zip(self.u_max.iter())
            .zip(self.u_init.iter());
        for (ch, ((&lo, &hi), &init)) in channels.enumerate() {
            if lo.is_nan_value() || hi.is_nan_value() || lo > hi {
                return Err(ParamError::BoundsOrder { channel: ch });
            }
            if !init.is_finite() || init < lo || init > hi {
                return Err(ParamError::OutsideBounds {
                    field: "u_init",
                    channel: ch,
                });
            }
        }

        let control_weight = cov_inv * self.lambda;
        if control_weight.iter().any(|v| !v.is_finite()) {
            return Err(ParamError::OutOfRange {
                field: "lambda",
                value: self.lambda.to_f64(),
                allowed: "(0, inf) with lambda * Sigma_u^-1 finite",
            });
        }
        self.check_temperature()?;
        if !(self.control_rate_weight.is_finite() && self.control_rate_weight >= T::zero()) {
            return Err(ParamError::OutOfRange {
                field: "control_rate_weight",
                value: self.control_rate_weight.to_f64(),
                allowed: "[0, inf), finite",
            });
        }
        if !(self.control_rate_weight / self.dt).is_finite() {
            return Err(ParamError::OutOfRange {
                field: "control_rate_weight",
                value: self.control_rate_weight.to_f64(),
                allowed: "[0, inf) with control_rate_weight / dt finite",
            });
        }
        let (sample_scale, exploration_coeff) = derived(self.nu, self.dt)?;
        let colored = ColoredTerms::new(Ou::new(self.noise_correlation)?, self.nu)?;
        Ok(Config {
            params: *self,
            horizon,
            chol_l,
            cov_inv,
            control_weight,
            sample_scale,
            exploration_coeff,
            colored,
        })
    }
}

impl<T: Real, const NU: usize> MppiParams<T, NU> {
    fn check_temperature(&self) -> Result<(), ParamError> {
        match self.temperature {
            Temperature::Coupled => Ok(()),
            Temperature::Fixed(t) => {
                positive_finite("temperature", t)?;
                if (T::one() / t).is_finite() {
                    Ok(())
                } else {
                    Err(ParamError::OutOfRange {
                        field: "temperature",
                        value: t.to_f64(),
                        allowed: "(0, inf) with 1/temperature finite",
                    })
                }
            }
            Temperature::Adaptive(EssTarget::Fraction(f)) => {
                if f.is_finite() && f > T::zero() && f <= T::one() {
                    Ok(())
                } else {
                    Err(ParamError::OutOfRange {
                        field: "temperature.ess_fraction",
                        value: f.to_f64(),
                        allowed: "(0, 1]",
                    })
                }
            }
            Temperature::Adaptive(EssTarget::Count(n)) => {
                let k = T::of_usize(self.rollouts);
                if n.is_finite() && n >= T::one() && n <= k {
                    Ok(())
                } else {
                    Err(ParamError::OutOfRange {
                        field: "temperature.ess_count",
                        value: n.to_f64(),
                        allowed: "[1, rollouts]",
                    })
                }
            }
        }
    }
}

/// Derives `lambda` from a control weight `R` and the natural noise `Sigma_u` through
/// `R = lambda * Sigma_u^{-1}`, i.e. `lambda I = R Sigma_u`.
///
/// Fails with [`ParamError::Inconsistent`] when `R Sigma_u` is not a positive multiple of the
/// identity within a relative `1e-4`, and with [`ParamError::NotSpd`] for a bad `R`.
///
/// ```
/// use mppi_core::nalgebra::SMatrix;
/// use mppi_core::params::lambda_from_control_weight;
/// // The paper's cart-pole: R = 1 and 1/sqrt(rho) = 0.01 give lambda = 1e-4.
/// let lambda = lambda_from_control_weight(&SMatrix::<f64, 1, 1>::new(1.0), &SMatrix::<f64, 1, 1>::new(1e-4))?;
/// assert!((lambda - 1e-4).abs() < 1e-15);
/// # Ok::<(), mppi_core::ParamError>(())
/// ```
pub fn lambda_from_control_weight<T: Real, const NU: usize>(
    r: &SMatrix<T, NU, NU>,
    noise_cov: &SMatrix<T, NU, NU>,
) -> Result<T, ParamError> {
    if NU == 0 || r.iter().any(|v| !v.is_finite()) || Cholesky::new(*r).is_none() {
        return Err(ParamError::NotSpd {
            field: "control_weight",
        });
    }
    let prod = r * noise_cov;
    let lambda = prod.trace() / T::of_usize(NU);
    if lambda <= T::zero() || !lambda.is_finite() {
        return Err(ParamError::Inconsistent {
            deviation: f64::INFINITY,
        });
    }
    let dev = (prod - fixed::diagonal::<T, NU, NU>(lambda))
        .iter()
        .fold(T::zero(), |m, v| m.max(v.abs()))
        / lambda;
    if dev > T::c(1e-4) {
        return Err(ParamError::Inconsistent {
            deviation: dev.to_f64(),
        });
    }
    Ok(lambda)
}

/// `(sqrt(nu/dt), (1 - 1/nu)/2)`, refusing a `nu` or `dt` so small (subnormal) that either
/// overflows.
fn derived<T: Real>(nu: T, dt: T) -> Result<(T, T), ParamError> {
    let coeff = exploration_coeff(nu);
    if !coeff.is_finite() {
        return Err(ParamError::OutOfRange {
            field: "nu",
            value: nu.to_f64(),
            allowed: "(0, inf) with 1/nu finite",
        });
    }
    let scale = (nu / dt).sqrt();
    if !scale.is_finite() {
        return Err(ParamError::OutOfRange {
            field: "dt",
            value: dt.to_f64(),
            allowed: "(0, inf) with sqrt(nu/dt) finite",
        });
    }
    Ok((scale, coeff))
}

fn positive_finite<T: Real>(field: &'static str, value: T) -> Result<(), ParamError> {
    if value.is_finite() && value > T::zero() {
        Ok(())
    } else {
        Err(ParamError::OutOfRange {
            field,
            value: value.to_f64(),
            allowed: "(0, inf), finite",
        })
    }
}

fn count(field: &'static str, value: usize, min: u64, max: u64) -> Result<(), ParamError> {
    let v = value as u64;
    if v >= min && v <= max {
        Ok(())
    } else {
        Err(ParamError::CountOutOfRange {
            field,
            value: v,
            min,
            max,
        })
    }
}

/// Validated parameters and the quantities derived from them once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config<T: Real, const NU: usize> {
    params: MppiParams<T, NU>,
    horizon: usize,
    chol_l: SMatrix<T, NU, NU>,
    cov_inv: SMatrix<T, NU, NU>,
    control_weight: SMatrix<T, NU, NU>,
    sample_scale: T,
    exploration_coeff: T,
    colored: ColoredTerms<T>,
}

impl<T: Real, const NU: usize> Config<T, NU> {
    /// The validated parameters.
    #[inline]
    pub fn params(&self) -> &MppiParams<T, NU> {
        &self.params
    }
    /// The horizon `N` this configuration was validated for.
    #[inline]
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// Number of rollouts `K` (fits `u32` by validation).
    #[inline]
    pub fn rollouts(&self) -> u32 {
        // Validated to be in [1, u32::MAX].
        self.params.rollouts as u32
    }
    /// Lower Cholesky factor `L` of `Sigma_u` (`Sigma_u = L L^T`).
    #[inline]
    pub fn noise_chol(&self) -> &SMatrix<T, NU, NU> {
        &self.chol_l
    }
    /// `Sigma_u^{-1}`.
    #[inline]
    pub fn noise_cov_inv(&self) -> &SMatrix<T, NU, NU> {
        &self.cov_inv
    }
    /// The control weight `R = lambda * Sigma_u^{-1}` (path-integral condition).
    #[inline]
    pub fn control_weight(&self) -> &SMatrix<T, NU, NU> {
        &self.control_weight
    }
    /// `sqrt(nu / dt)`: a standard normal `eps` becomes `du = sqrt(nu/dt) L eps`.
    #[inline]
    pub fn sample_scale(&self) -> T {
        self.sample_scale
    }
    /// `(1 - 1/nu) / 2`, the coefficient of `du^T R du` (Sec. III.C).
    #[inline]
    pub fn exploration_coeff(&self) -> T {
        self.exploration_coeff
    }
    /// Clamps a control into `[u_min, u_max]`. NaN stays NaN: a missing or broken sample is
    /// never turned into a bound (which would look like a valid, finite sample).
    #[inline]
    pub fn clamp(&self, u: &SVector<T, NU>) -> SVector<T, NU> {
        let p = &self.params;
        u.zip_zip_map(&p.u_min, &p.u_max, |v, lo, hi| {
            if v.is_nan_value() {
                v
            } else {
                // `v.max(lo).min(hi)` written as the comparisons it means: on Arm `max`/`min`
                // are calls to `fmaxf`/`fminf` (about 28 instructions a clamp, once per rollout
                // step). Same selection as `fmax`/`fmin` for non-NaN arguments, ties included
                // (`fmax(x, y)` is `y` only when `x < y`, `fmin(x, y)` is `x` only when `x < y`).
                let m = if v < lo { lo } else { v };
                if m < hi { m } else { hi }
            }
        })
    }
    /// The temperature of the weights when it is known before the rollouts: `lambda` when
    /// coupled, the fixed one, and `lambda` under an adaptive temperature (whose value comes
    /// from each iteration's costs: [`ess_target`](Self::ess_target)).
    #[inline]
    pub fn weight_temperature(&self) -> T {
        match self.params.temperature {
            Temperature::Fixed(t) => t,
            Temperature::Coupled | Temperature::Adaptive(_) => self.params.lambda,
        }
    }
    /// Under an adaptive temperature, the effective sample size to fit, as a count in
    /// `[1, K]`; `None` otherwise.
    #[inline]
    pub fn ess_target(&self) -> Option<T> {
        match self.params.temperature {
            Temperature::Adaptive(target) => Some(target.count(self.rollouts())),
            Temperature::Coupled | Temperature::Fixed(_) => None,
        }
    }
    /// `w / dt`, the coefficient of `|v_i - v_{i-1}|^2` in the cost of rollout step `i >= 1`
    /// ([`MppiParams::control_rate_weight`]).
    #[inline]
    pub fn rate_coeff(&self) -> T {
        self.params.control_rate_weight / self.params.dt
    }
    /// The time correlation of the exploration noise and its likelihood-ratio terms
    /// ([`MppiParams::noise_correlation`]).
    #[inline]
    pub fn colored(&self) -> &ColoredTerms<T> {
        &self.colored
    }
    /// Changes the exploration factor `nu` in place (the rest stays validated).
    pub fn set_nu(&mut self, nu: T) -> Result<(), ParamError> {
        positive_finite("nu", nu)?;
        let (scale, coeff) = derived(nu, self.params.dt)?;
        let colored = ColoredTerms::new(*self.colored.ou(), nu)?;
        self.params.nu = nu;
        self.sample_scale = scale;
        self.exploration_coeff = coeff;
        self.colored = colored;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok_params() -> MppiParams<f64, 2> {
        MppiParams::isotropic(0.5, 10.0, 0.02, 64, 0.1)
    }

    #[test]
    fn valid_params_derive_r_from_lambda_and_sigma() {
        let cfg = ok_params().validate(10).unwrap();
        // Sigma_u = 0.01 I, lambda = 0.5: R = 50 I.
        assert!((cfg.control_weight()[(0, 0)] - 50.0).abs() < 1e-12);
        assert!(cfg.control_weight()[(0, 1)].abs() < 1e-12);
        assert!((cfg.sample_scale() - (10.0f64 / 0.02).sqrt()).abs() < 1e-12);
        assert!((cfg.exploration_coeff() - 0.45).abs() < 1e-12);
        let l = cfg.noise_chol();
        assert!((l * l.transpose() - ok_params().noise_cov).norm() < 1e-15);
    }

    #[test]
    fn each_bad_field_is_named() {
        type Mutation = fn(&mut MppiParams<f64, 2>);
        let cases: [(Mutation, &str); 6] = [
            (|p| p.lambda = 0.0, "lambda"),
            (|p| p.nu = f64::NAN, "nu"),
            (|p| p.dt = -1.0, "dt"),
            (|p| p.rollouts = 0, "rollouts"),
            (|p| p.noise_cov[(0, 0)] = -1.0, "noise_cov"),
            (|p| p.u_init[1] = f64::INFINITY, "u_init"),
        ];
        for (mutate, field) in cases {
            let mut p = ok_params();
            mutate(&mut p);
            let err = p.validate(10).unwrap_err();
            let text = format!("{err}");
            assert!(text.contains(field), "{text} should name {field}");
        }
        assert!(matches!(
            ok_params().validate(0),
            Err(ParamError::CountOutOfRange {
                field: "horizon",
                ..
            })
        ));
    }

    #[test]
    fn bounds_must_be_ordered_and_contain_u_init() {
        let mut p = ok_params();
        p.u_min = SVector::<f64, 2>::new(-1.0, 2.0);
        p.u_max = SVector::<f64, 2>::new(1.0, 1.0);
        assert_eq!(p.validate(5), Err(ParamError::BoundsOrder { channel: 1 }));
        p.u_min[1] = 0.5;
        assert_eq!(
            p.validate(5),
            Err(ParamError::OutsideBounds {
                field: "u_init",
                channel: 1
            })
        );
    }

    #[test]
    fn asymmetric_covariance_is_refused() {
        let mut p = ok_params();
        p.noise_cov[(0, 1)] = 0.001;
        assert_eq!(
            p.validate(5),
            Err(ParamError::NotSpd { field: "noise_cov" })
        );
    }

    #[test]
    fn lambda_from_r_accepts_proportional_and_refuses_disagreeing() {
        // The paper's cart-pole: R = 1, 1/sqrt(rho) = 0.01 => Sigma_u = 1e-4, lambda = 1e-4.
        let r = SMatrix::<f64, 1, 1>::new(1.0);
        let cov = SMatrix::<f64, 1, 1>::new(1e-4);
        assert!((lambda_from_control_weight(&r, &cov).unwrap() - 1e-4).abs() < 1e-18);
        let r2 = SMatrix::<f64, 2, 2>::new(1.0, 0.0, 0.0, 2.0);
        let cov2 = SMatrix::<f64, 2, 2>::identity();
        assert!(matches!(
            lambda_from_control_weight(&r2, &cov2),
            Err(ParamError::Inconsistent { .. })
        ));
    }
}
