//! The importance weight `exp(-(S - m)/lambda)`: its one formula, its one cutoff, and the
//! log-sum-exp state of one weight slot.
//!
//! Every weighting in the workspace goes through here: the streaming [`Accumulator`], its merge,
//! [`softmin_weights`], the SIMD CPU engine's lanes (through [`Accumulator::add_reduced`]), the
//! link's top-n selection and the firmware's all-costs update; the GPU's WGSL takes
//! [`weight_cutoff`] from Rust.
//!
//! [`Accumulator`]: super::Accumulator
//! [`Accumulator::add_reduced`]: super::Accumulator::add_reduced

use crate::Real;

/// The weight cutoff `24 - ln(eps)` of the scalar (about 39.94 for `f32`, 60.04 for `f64`): a
/// weight below `eps * e^-24` of the minimum's is exactly `0`.
///
/// Weights only shrink as the minimum falls, so the mass dropped from a sum of up to `2^32`
/// rollouts stays below `0.2 eps` of the total: under one rounding unit. Beyond its accuracy
/// this avoids subnormal arithmetic (slow on x86 and Cortex-M), and a zero weight lets the
/// caller skip generating that rollout's noise; with `lambda = 1e-4` most rollouts land there.
pub fn weight_cutoff<T: Real>() -> T {
    T::c(24.0) - T::default_epsilon().fast_ln()
}

/// The importance weights at one temperature: `w = exp(-(cost - min)/lambda)`, or exactly `0`
/// when the exponent is beyond [`weight_cutoff`].
///
/// ```
/// use mppi_core::update::Weights;
/// let w = Weights::new(0.5f64);
/// assert_eq!(w.relative(3.0, 3.0), 1.0);
/// assert!((w.relative(4.0, 3.0) - (-2.0f64).exp()).abs() < 1e-15);
/// assert_eq!(w.relative(40.0, 3.0), 0.0); // exponent 74 > 60.04
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights<T> {
    lambda: T,
    inv_lambda: T,
    cutoff: T,
}

impl<T: Real> Weights<T> {
    /// The weights at temperature `lambda`. A `lambda` without a finite positive inverse makes
    /// the temperature unusable ([`is_usable`](Self::is_usable) is `false`): every cost is then
    /// refused.
    pub fn new(lambda: T) -> Self {
        let inv = T::one() / lambda;
        Self {
            lambda,
            // NaN marks an unusable temperature.
            inv_lambda: if inv.is_finite() && inv > T::zero() {
                inv
            } else {
                T::zero() / T::zero()
            },
            cutoff: weight_cutoff(),
        }
    }

    /// The temperature `lambda`.
    #[inline(always)]
    pub fn temperature(&self) -> T {
        self.lambda
    }

    /// `1 / lambda` (NaN when the temperature is unusable).
    #[inline(always)]
    pub fn inv_lambda(&self) -> T {
        self.inv_lambda
    }

    /// The cutoff on the exponent ([`weight_cutoff`]).
    #[inline(always)]
    pub fn cutoff(&self) -> T {
        self.cutoff
    }

    /// Whether the temperature has a finite positive inverse.
    #[inline(always)]
    pub fn is_usable(&self) -> bool {
        self.inv_lambda.is_finite()
    }

    /// Whether `cost` takes part in an update: finite, at a usable temperature.
    #[inline(always)]
    pub fn accepts(&self, cost: T) -> bool {
        cost.is_finite() && self.is_usable()
    }

    /// The exponent `(cost - min) / lambda` of a cost's weight.
    #[inline(always)]
    pub fn exponent(&self, cost: T, min: T) -> T {
        (cost - min) * self.inv_lambda
    }

    /// The weight `exp(-(cost - min)/lambda)` of `cost` relative to `min <= cost`: exactly `0`
    /// beyond the cutoff (and for `cost = +inf`), `1` at `cost = min`. Branch-free, so a loop
    /// over SIMD lanes vectorises; in `f32` the same bits as [`fastmath::exp`] (tested).
    ///
    /// [`fastmath::exp`]: crate::fastmath::exp
    #[inline(always)]
    pub fn relative(&self, cost: T, min: T) -> T {
        self.relative_with(cost, min, T::fast_exp_nonpositive)
    }

    /// [`relative`](Self::relative) with a branch that skips the exponential beyond the cutoff:
    /// the same value, cheaper on the scalar paths (the streaming accumulator and the merges),
    /// where at small temperatures most weights are zero.
    #[inline(always)]
    pub fn relative_or_skip(&self, cost: T, min: T) -> T {
        if self.exponent(cost, min) > self.cutoff {
            T::zero()
        } else {
            self.relative(cost, min)
        }
    }

    /// [`relative`](Self::relative) with the caller's `e^x` for `x` in `[-cutoff, 0]`: a SIMD
    /// engine's exponential with fused multiply-adds (within an ulp of
    /// [`Real::fast_exp_nonpositive`]; the same bits where it evaluates the same operations
    /// unfused). The exponent, the clamp and the cutoff stay this function's.
    #[inline(always)]
    pub fn relative_with(&self, cost: T, min: T, exp: impl Fn(T) -> T) -> T {
        let d = self.exponent(cost, min);
        // The exponential of the clamped exponent is always inside its range; the select then
        // drops what lies beyond the cutoff.
        let w = exp(-clamp_exponent(d, self.cutoff));
        if d > self.cutoff { T::zero() } else { w }
    }
}

/// `d` clamped into `[0, cutoff]`, with comparisons, not `min`/`max` (those are `fminf` calls
/// on the Cortex-M4F).
#[inline(always)]
fn clamp_exponent<T: Real>(d: T, cutoff: T) -> T {
    let zero = T::zero();
    let d = if d > cutoff { cutoff } else { d };
    if d < zero { zero } else { d }
}

/// The log-sum-exp state of one weight slot: the smallest cost `m` seen, `sum = sum_k w_k` and
/// `sum_sq = sum_k w_k^2` with `w_k = exp(-(S_k - m)/lambda)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogSumExp<T> {
    min: T,
    sum: T,
    sum_sq: T,
}

impl<T: Real> LogSumExp<T> {
    /// No cost seen yet.
    pub fn empty() -> Self {
        Self {
            min: T::zero(),
            sum: T::zero(),
            sum_sq: T::zero(),
        }
    }

    /// The state of costs whose weights were summed elsewhere (SIMD lanes) against their
    /// minimum `min` with [`Weights::relative`]: `sum` of the weights, `sum_sq` of their squares.
    /// `sum = 0` is the empty state.
    pub fn from_sums(min: T, sum: T, sum_sq: T) -> Self {
        if sum == T::zero() {
            Self::empty()
        } else {
            Self { min, sum, sum_sq }
        }
    }

    /// Whether no finite cost has been added.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.sum == T::zero()
    }

    /// The smallest cost seen (meaningless when empty).
    #[inline]
    pub fn min(&self) -> T {
        self.min
    }

    /// `sum_k exp(-(S_k - m)/lambda)`.
    #[inline]
    pub fn sum(&self) -> T {
        self.sum
    }

    /// `sum_k exp(-2(S_k - m)/lambda)`.
    #[inline]
    pub fn sum_sq(&self) -> T {
        self.sum_sq
    }

    /// The effective sample size `sum^2 / sum_sq` (`0` when empty).
    pub fn effective_samples(&self) -> T {
        if self.is_empty() {
            T::zero()
        } else {
            self.sum * self.sum / self.sum_sq
        }
    }

    /// Adds a cost the caller has checked with [`Weights::accepts`]; returns `(weight of the
    /// new sample, factor rescaling the earlier weighted sums)` relative to the (possibly new)
    /// minimum.
    #[inline]
    pub(crate) fn push(&mut self, cost: T, weights: &Weights<T>) -> (T, T) {
        let one = T::one();
        if self.is_empty() {
            *self = Self {
                min: cost,
                sum: one,
                sum_sq: one,
            };
            (one, one)
        } else if cost < self.min {
            let f = weights.relative_or_skip(self.min, cost);
            self.min = cost;
            self.sum = self.sum * f + one;
            self.sum_sq = self.sum_sq * f * f + one;
            (one, f)
        } else {
            let e = weights.relative_or_skip(cost, self.min);
            self.sum += e;
            self.sum_sq += e * e;
            (e, one)
        }
    }

    /// Merges another slot: the log-sum-exp of the union. Returns the factors that rescale this
    /// slot's and the other's weighted sums (a side beyond the cutoff gets factor `0`).
    #[inline]
    pub(crate) fn merge(&mut self, other: &Self, weights: &Weights<T>) -> (T, T) {
        let (zero, one) = (T::zero(), T::one());
        if other.is_empty() {
            return (one, zero);
        }
        if self.is_empty() {
            *self = *other;
            return (zero, one);
        }
        // The side holding the minimum keeps factor 1 (which `relative` gives exactly): one
        // exponential per merge.
        let (m, f1, f2) = if other.min < self.min {
            (
                other.min,
                weights.relative_or_skip(self.min, other.min),
                one,
            )
        } else {
            (self.min, one, weights.relative_or_skip(other.min, self.min))
        };
        self.min = m;
        self.sum = self.sum * f1 + other.sum * f2;
        self.sum_sq = self.sum_sq * f1 * f1 + other.sum_sq * f2 * f2;
        (f1, f2)
    }
}

/// The normalised softmin weights `w_k = exp(-(c_k - min)/lambda) / sum` of a slice of costs,
/// written into `out` (two passes, with [`Weights::relative`]; what a host uses to pick the
/// largest-weight rollouts). Non-finite costs get weight 0, and so does every cost when
/// `lambda` has no finite positive inverse.
///
/// Returns the number of finite costs; with none, `out` is all zeros. Only the first
/// `min(costs.len(), out.len())` entries are used.
///
/// ```
/// use mppi_core::update::softmin_weights;
/// let mut w = [0.0f64; 3];
/// assert_eq!(softmin_weights(&[1.0, 1.0 + 2f64.ln(), f64::NAN], 1.0, &mut w), 2);
/// assert!((w[0] - 2.0 / 3.0).abs() < 1e-12 && (w[1] - 1.0 / 3.0).abs() < 1e-12 && w[2] == 0.0);
/// ```
pub fn softmin_weights<T: Real>(costs: &[T], lambda: T, out: &mut [T]) -> usize {
    let weights = Weights::new(lambda);
    let min = costs
        .iter()
        .filter(|c| weights.accepts(**c))
        .fold(T::one() / T::zero(), |m, c| m.min(*c));
    let mut sum = T::zero();
    let mut finite = 0;
    for (w, c) in out.iter_mut().zip(costs) {
        *w = if weights.accepts(*c) {
            finite += 1;
            weights.relative(*c, min)
        } else {
            T::zero()
        };
        sum += *w;
    }
    if finite > 0 {
        for w in out.iter_mut().take(costs.len()) {
            *w /= sum;
        }
    }
    finite
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weight_is_fastmath_exp_up_to_the_cutoff_and_zero_beyond() {
        let w = Weights::new(0.25f32);
        let cutoff = weight_cutoff::<f32>();
        for i in 0..=4000 {
            let c = i as f32 * 0.0025 + 1.0; // exponents 0 .. 40 in steps of 0.01
            let d = (c - 1.0) * 4.0;
            let want = if d > cutoff {
                0.0
            } else {
                crate::fastmath::exp(-d)
            };
            assert_eq!(w.relative(c, 1.0).to_bits(), want.to_bits(), "cost {c}");
        }
        assert_eq!(w.relative(f32::INFINITY, 1.0), 0.0);
        assert_eq!(w.relative(1.0, 1.0), 1.0);
        for i in 0..=4400 {
            let c = i as f32 * 0.0025 + 1.0; // beyond the cutoff too
            let a = w.relative_or_skip(c, 1.0);
            assert_eq!(a.to_bits(), w.relative(c, 1.0).to_bits(), "cost {c}");
        }
    }

    #[test]
    fn an_unusable_temperature_accepts_no_cost() {
        for lambda in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-320] {
            let w = Weights::new(lambda);
            assert!(!w.is_usable() && !w.accepts(1.0), "lambda {lambda}");
        }
        assert!(Weights::new(1e-4f32).accepts(2e3));
    }

    #[test]
    fn from_sums_of_nothing_is_empty_and_merges_as_nothing() {
        let w = Weights::new(1.0f64);
        let mut a = LogSumExp::empty();
        a.push(2.0, &w);
        let before = a;
        assert_eq!(
            a.merge(&LogSumExp::from_sums(0.5, 0.0, 0.0), &w),
            (1.0, 0.0)
        );
        assert_eq!(a, before);
        assert_eq!(LogSumExp::<f64>::empty().effective_samples(), 0.0);
    }
}
