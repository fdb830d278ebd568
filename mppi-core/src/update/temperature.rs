//! The weights' own temperature, apart from the control cost.
//!
//! The path-integral condition ties the control weight to the temperature, `R = lambda
//! Sigma_u^-1` (Sec. III.C). With that `lambda` and rollout costs of `10^2 .. 10^4`, the
//! weights `exp(-(S - min)/lambda)` are a hard argmin: the effective sample size is about 1 and
//! the update copies one random perturbation (the plan chatters). Keeping `R` as derived but
//! weighting at another temperature changes only how many rollouts are averaged; Eq. (34) is
//! the same estimator with a softer softmin. [`Temperature`] chooses it:
//!
//! - [`Temperature::Coupled`] (the default): the paper's, `lambda`;
//! - [`Temperature::Fixed`]: a constant of the user's;
//! - [`Temperature::Adaptive`]: per iteration, the temperature at which the total-cost weights
//!   have an effective sample size of [`EssTarget`], found from that iteration's costs by
//!   [`fit_temperature`]. One temperature per iteration: under cost-to-go weighting every step
//!   uses the temperature fitted to the totals `S~_0`, so that a step's weights are the
//!   rollouts' total-cost ranking softened the same way at every step (a per-step fit would
//!   average late steps, whose cost-to-go spread shrinks to nothing, ever more flatly).
//!
//! The search is on `u = ln(spread / tau)`: the effective sample size falls monotonically in
//! `u` (`d ln ESS / d(1/tau) = 2 (E_{2/tau}[S] - E_{1/tau}[S]) <= 0`), from the number of finite
//! costs as `tau -> inf` to the number of ties at the minimum as `tau -> 0`; bisection on `u`
//! brackets the target and stops within [`ESS_TOLERANCE`] of it, after at most
//! [`MAX_SEARCH_STEPS`] evaluations of the log-sum-exp over the costs.

use super::Weights;
use crate::Real;

/// The effective sample size an adaptive temperature aims at.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum EssTarget<T> {
    /// A fraction of the rollouts `K`, in `(0, 1]`.
    Fraction(T),
    /// A number of rollouts, in `[1, K]`.
    Count(T),
}

impl<T> EssTarget<T> {
    /// The same target in another scalar (e.g. `f64` parameters rounded to `f32`).
    pub fn map<U>(self, f: impl FnOnce(T) -> U) -> EssTarget<U> {
        match self {
            Self::Fraction(v) => EssTarget::Fraction(f(v)),
            Self::Count(v) => EssTarget::Count(f(v)),
        }
    }
}

impl<T: Real> EssTarget<T> {
    /// The target as a count of rollouts out of `rollouts`, at least 1.
    pub fn count(&self, rollouts: u32) -> T {
        let k = T::c(f64::from(rollouts));
        let n = match *self {
            Self::Fraction(f) => f * k,
            Self::Count(n) => n,
        };
        n.max(T::one())
    }
}

/// The temperature of the importance weights.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Temperature<T> {
    /// The paper's: the weights use `lambda`, the temperature in `R = lambda Sigma_u^-1`.
    #[default]
    Coupled,
    /// A fixed temperature `> 0` with a finite inverse; `R` stays `lambda Sigma_u^-1`.
    Fixed(T),
    /// Each iteration, the temperature whose total-cost weights have this effective sample
    /// size ([`fit_temperature`]).
    Adaptive(EssTarget<T>),
}

impl<T> Temperature<T> {
    /// The same temperature in another scalar.
    pub fn map<U>(self, f: impl FnOnce(T) -> U) -> Temperature<U> {
        match self {
            Self::Coupled => Temperature::Coupled,
            Self::Fixed(v) => Temperature::Fixed(f(v)),
            Self::Adaptive(target) => Temperature::Adaptive(target.map(f)),
        }
    }
}

/// The relative tolerance on the effective sample size of a fitted temperature:
/// `|ESS(tau) - target| <= ESS_TOLERANCE * target` unless the search ran out of steps (then
/// `tau` is the last bracket's midpoint, within a relative `e^(59 / 2^64)` of the exact one).
pub const ESS_TOLERANCE: f64 = 1e-3;

/// The most evaluations of the effective sample size one fit makes (each is one pass over the
/// costs with one exponential per cost that is within the cutoff).
pub const MAX_SEARCH_STEPS: u32 = 64;

/// The search interval of `u = ln(spread / tau)`. At `u = -17` every exponent is below
/// `e^-17 = 4e-8` (all weights are 1 to `f32` precision); at `u = 42` a cost `1.7e-17 spread`
/// above the minimum is beyond the `f64` cutoff: only ties with the minimum keep weight.
const U_MIN: f64 = -17.0;
const U_MAX: f64 = 42.0;

/// A temperature fitted to one iteration's costs.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TemperatureFit<T> {
    /// The temperature.
    pub temperature: T,
    /// The effective sample size of the total-cost weights at it.
    pub effective_samples: T,
    /// Evaluations of the effective sample size the search made.
    pub steps: u32,
    /// `|ESS - target| <= ESS_TOLERANCE * target`, or the target was out of reach (below the
    /// ties at the minimum, or at or above the number of finite costs) and the nearest end of
    /// the search interval was returned.
    pub converged: bool,
}

/// The smallest and largest finite cost, and how many there are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostRange<T> {
    /// The smallest finite cost.
    pub min: T,
    /// The largest finite cost.
    pub max: T,
    /// The number of finite costs.
    pub finite: u32,
}

impl<T: Real> CostRange<T> {
    /// The range of `costs` (`None` when none is finite).
    pub fn of(costs: &[T]) -> Option<Self> {
        Self::of_iter(costs.iter().copied())
    }

    /// The range of costs given one at a time.
    pub fn of_iter(costs: impl IntoIterator<Item = T>) -> Option<Self> {
        let mut range: Option<Self> = None;
        for c in costs.into_iter().filter(|c| c.is_finite()) {
            range = Some(match range {
                None => Self {
                    min: c,
                    max: c,
                    finite: 1,
                },
                Some(r) => Self {
                    min: r.min.min(c),
                    max: r.max.max(c),
                    finite: r.finite.saturating_add(1),
                },
            });
        }
        range
    }
}

/// The effective sample size `(sum w)^2 / sum w^2` of `costs` at temperature `tau`, with the
/// weights of the update ([`Weights::relative_or_skip`], cutoff included) against `min`, the
/// smallest finite cost. Non-finite costs have weight 0; an unusable `tau` gives 0.
pub fn effective_samples_at<T: Real>(costs: impl IntoIterator<Item = T>, min: T, tau: T) -> T {
    let weights = Weights::new(tau);
    let (mut sum, mut sum_sq) = (T::zero(), T::zero());
    for c in costs.into_iter().filter(|c| weights.accepts(*c)) {
        let w = weights.relative_or_skip(c, min);
        sum += w;
        sum_sq += w * w;
    }
    if sum > T::zero() {
        sum * sum / sum_sq
    } else {
        T::zero()
    }
}

/// The temperature at which the total-cost weights of `costs` have an effective sample size of
/// `target` (a count), to within [`ESS_TOLERANCE`]. `None` when no cost is finite.
///
/// A target at or below the ties at the minimum gets the smallest temperature of the search
/// interval; one at or above the number of finite costs (or costs all equal) gets the largest,
/// both with `converged = true`, since no temperature does better.
///
/// ```
/// use mppi_core::update::{effective_samples_at, fit_temperature};
/// let costs: Vec<f64> = (0..1000).map(|k| (k as f64 * 0.37).sin() * 50.0 + 60.0).collect();
/// let fit = fit_temperature(&costs, 20.0).unwrap();
/// let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
/// let ess = effective_samples_at(costs.iter().copied(), min, fit.temperature);
/// assert!(fit.converged && (ess - 20.0).abs() <= 1e-3 * 20.0);
/// ```
pub fn fit_temperature<T: Real>(costs: &[T], target: T) -> Option<TemperatureFit<T>> {
    let range = CostRange::of(costs)?;
    Some(fit_temperature_with(range, target, |tau| {
        effective_samples_at(costs.iter().copied(), range.min, tau)
    }))
}

/// [`fit_temperature`] for costs the caller holds in another form: `range` is their
/// [`CostRange`], and `ess(tau)` evaluates their effective sample size at `tau` (e.g. by
/// recomputing them, where there is no memory to keep `K` costs).
pub fn fit_temperature_with<T: Real>(
    range: CostRange<T>,
    target: T,
    mut ess: impl FnMut(T) -> T,
) -> TemperatureFit<T> {
    // Costs near the largest float can differ by more than it: halve both before subtracting.
    let half = T::c(0.5);
    let spread = match range.max - range.min {
        s if s.is_finite() => s,
        _ => range.max * half - range.min * half,
    };
    let tau_at = |u: T| match spread * (-u).exp() {
        t if t.is_finite() => t,
        _ => spread,
    };
    let (mut lo, mut hi) = (T::c(U_MIN), T::c(U_MAX));
    let finite = T::c(f64::from(range.finite));
    let reached = |tau: T, e: T, steps: u32| TemperatureFit {
        temperature: tau,
        effective_samples: e,
        steps,
        converged: true,
    };
    // Equal costs, or a target no temperature exceeds: the flattest weights.
    if spread <= T::zero() || target >= finite {
        let tau = if spread > T::zero() {
            tau_at(lo)
        } else {
            T::one()
        };
        return reached(tau, ess(tau), 1);
    }
    let tol = T::c(ESS_TOLERANCE) * target;
    let sharpest = tau_at(hi);
    let e_sharpest = ess(sharpest);
    if e_sharpest >= target - tol {
        return reached(sharpest, e_sharpest, 1);
    }
    let mut steps = 1;
    let mut best = (sharpest, e_sharpest);
    while steps < MAX_SEARCH_STEPS {
        let mid = (lo + hi) * T::c(0.5);
        let tau = tau_at(mid);
        let e = ess(tau);
        steps += 1;
        best = (tau, e);
        if (e - target).abs() <= tol {
            return reached(tau, e, steps);
        }
        // ESS falls as `u` grows: too many samples means too flat, so sharpen.
        if e > target { lo = mid } else { hi = mid }
    }
    TemperatureFit {
        temperature: best.0,
        effective_samples: best.1,
        steps,
        converged: false,
    }
}
