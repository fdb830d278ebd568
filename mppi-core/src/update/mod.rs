//! The importance-weighted update of Eq. (34) as a one-pass streaming accumulator.
//!
//! ```text
//! u_i <- u_i + sum_k w_{i,k} du_{i,k},   w_{i,k} = exp(-S~_{i,k}/lambda) / sum_k' exp(-S~_{i,k'}/lambda)
//! ```
//!
//! Rollouts arrive one at a time, in any order. For every weight slot the accumulator keeps the
//! smallest cost seen `m`, `s = sum exp(-(S - m)/lambda)`, `s2 = sum exp(-2(S - m)/lambda)` and
//! the weighted perturbation sum `a = sum exp(-(S - m)/lambda) du`; a new minimum rescales the
//! sums by `exp(-(m_old - m_new)/lambda)` (online log-sum-exp). The exponent is always of a
//! difference taken in cost units before dividing by `lambda`: with the paper's
//! `lambda = 1e-4` and costs near `2e3`, `S/lambda` itself would not even be representable to
//! integer precision in `f32`. Memory is `O(N * NU)`, independent of `K`.
//!
//! Non-finite costs get zero weight and are counted; if no rollout had a finite cost the plan is
//! left unchanged and [`UpdateStatus::degenerate`] says so.

use nalgebra::SVector;

use crate::scalar::fixed;
use crate::{Config, Plan, Real, Weighting};

pub mod groups;
mod temperature;
mod weight;

pub use temperature::{
    CostRange, ESS_TOLERANCE, EssTarget, MAX_SEARCH_STEPS, Temperature, TemperatureFit,
    effective_samples_at, fit_temperature, fit_temperature_with,
};
pub use weight::{LogSumExp, Weights, softmin_weights, weight_cutoff};

/// How an update ended.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct UpdateStatus<T> {
    /// The smallest total cost `S~` among the rollouts (`+inf` when none was finite).
    pub min_cost: T,
    /// The mean total cost `S~` of the rollouts whose total was finite (`+inf` when none was).
    pub mean_cost: T,
    /// Effective sample size `1 / sum_k w_k^2` of the total-cost weights, in `[1, K]`
    /// (`0` when degenerate).
    pub effective_samples: T,
    /// Rollouts accepted into the update (finite or not).
    pub rollouts: u32,
    /// Rollouts whose total cost was NaN or infinite (they got zero weight).
    pub non_finite: u32,
    /// No rollout had a finite cost: the plan was left unchanged.
    pub degenerate: bool,
    /// The temperature the weights used (`0` when degenerate).
    pub temperature: T,
}

impl<T: Real> UpdateStatus<T> {
    /// The status of an update that received nothing usable.
    pub fn degenerate(rollouts: u32, non_finite: u32) -> Self {
        Self {
            min_cost: T::one() / T::zero(),
            mean_cost: T::one() / T::zero(),
            effective_samples: T::zero(),
            rollouts,
            non_finite,
            degenerate: true,
            temperature: T::zero(),
        }
    }
}

/// A block of rollouts reduced against its own minima, for [`Accumulator::add_reduced`].
///
/// Under [`Weighting::Total`], `total` holds the rollouts' total costs and
/// `weighted[i] = sum_k w_k du_{i,k}` with `w_k = Weights::relative(S_k, total.min())`; `steps`
/// is unused. Under [`Weighting::CostToGo`], `steps[i]` holds the cost-to-go of step `i`,
/// `weighted[i]` is weighted against `steps[i].min()`, and `total` holds the totals `S_0` (for
/// the status). Rollouts whose total is not finite count in `non_finite` and nowhere else.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reduced<T: Real, const NU: usize, const N: usize> {
    /// The total-cost slot.
    pub total: LogSumExp<T>,
    /// The per-step slots (cost-to-go weighting).
    pub steps: [LogSumExp<T>; N],
    /// The weighted perturbation sums of every step.
    pub weighted: [SVector<T, NU>; N],
    /// Rollouts in the block (finite or not).
    pub rollouts: u32,
    /// Rollouts whose total cost was not finite.
    pub non_finite: u32,
    /// The mean of the block's finite totals (any value when all were non-finite).
    pub mean_cost: T,
}

impl<T: Real, const NU: usize, const N: usize> Reduced<T, NU, N> {
    /// A block of no rollouts.
    pub fn empty() -> Self {
        Self {
            total: LogSumExp::empty(),
            steps: [LogSumExp::empty(); N],
            weighted: [fixed::zeros(); N],
            rollouts: 0,
            non_finite: 0,
            mean_cost: T::zero(),
        }
    }
}

/// The running mean of the finite totals, merged by counts, so that costs near `T::MAX` do not
/// overflow a sum.
#[derive(Clone, Copy, Debug, PartialEq)]
struct RunningMean<T> {
    mean: T,
    count: u32,
}

impl<T: Real> RunningMean<T> {
    fn empty() -> Self {
        Self {
            mean: T::zero(),
            count: 0,
        }
    }

    fn push(&mut self, cost: T) {
        self.merge(cost, 1);
    }

    /// Takes in `count` costs of mean `mean`.
    fn merge(&mut self, mean: T, count: u32) {
        if count == 0 {
            return;
        }
        self.count = self.count.saturating_add(count);
        // `f32` counts, exact below 2^24 rollouts, so the MCU does no `f64` division.
        let share = T::of_f32(count as f32) / T::of_f32(self.count as f32);
        self.mean += (mean - self.mean) * share;
    }
}

/// The streaming accumulator of Eq. (34) for horizon `N` and `NU` controls.
///
/// ```
/// use mppi_core::update::Accumulator;
/// use mppi_core::{Weighting, nalgebra::SVector};
/// let mut acc = Accumulator::<f64, 1, 2>::new(Weighting::Total, 1.0);
/// // Two rollouts, costs 0 and ln 3: weights 3/4 and 1/4.
/// acc.add_total(0.0, [SVector::<f64, 1>::new(1.0); 2]);
/// acc.add_total(3f64.ln(), [SVector::<f64, 1>::new(-1.0); 2]);
/// assert!((acc.mean_perturbation(0).unwrap()[0] - 0.5).abs() < 1e-12);
/// let status = acc.status();
/// assert_eq!(status.min_cost, 0.0);
/// assert!((status.effective_samples - 1.6).abs() < 1e-12); // 1 / (9/16 + 1/16)
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Accumulator<T: Real, const NU: usize, const N: usize> {
    weighting: Weighting,
    weights: Weights<T>,
    /// Cost-to-go weighting: one slot per step (unused under total weighting).
    slots: [LogSumExp<T>; N],
    /// Total-cost slot, kept in both modes for the status (min cost, ESS).
    total: LogSumExp<T>,
    acc: [SVector<T, NU>; N],
    rollouts: u32,
    non_finite: u32,
    mean: RunningMean<T>,
}

impl<T: Real, const NU: usize, const N: usize> Accumulator<T, NU, N> {
    /// An empty accumulator for `weighting` and temperature `lambda`.
    ///
    /// `lambda` must be positive with a finite inverse (as
    /// [`MppiParams::validate`](crate::MppiParams::validate) ensures); otherwise every rollout
    /// is rejected as non-finite and the update reports itself degenerate.
    pub fn new(weighting: Weighting, lambda: T) -> Self {
        Self::with_weights(weighting, Weights::new(lambda))
    }

    fn with_weights(weighting: Weighting, weights: Weights<T>) -> Self {
        Self {
            weighting,
            weights,
            slots: [LogSumExp::empty(); N],
            total: LogSumExp::empty(),
            acc: [fixed::zeros(); N],
            rollouts: 0,
            non_finite: 0,
            mean: RunningMean::empty(),
        }
    }

    /// An empty accumulator with `config`'s weighting and temperature
    /// ([`Config::weight_temperature`]: under an adaptive temperature, `lambda` until the
    /// iteration's fit is known).
    pub fn for_config(config: &Config<T, NU>) -> Self {
        Self::new(config.params().weighting, config.weight_temperature())
    }

    /// The weighting this accumulator applies.
    pub fn weighting(&self) -> Weighting {
        self.weighting
    }

    /// The weights' temperature and cutoff.
    pub fn weights(&self) -> &Weights<T> {
        &self.weights
    }

    /// Empties the accumulator for the next iteration.
    pub fn reset(&mut self) {
        *self = Self::with_weights(self.weighting, self.weights);
    }

    /// Adds a rollout weighted by its total cost `S~`.
    ///
    /// `perturbations` yields the rollout's (clamped) `du_0 .. du_{N-1}`; it is consumed lazily
    /// and only when the cost is finite, so a caller that regenerates noise pays nothing for a
    /// rejected rollout. Under [`Weighting::CostToGo`] this uses the total cost at every step.
    pub fn add_total<I>(&mut self, cost: T, perturbations: I)
    where
        I: IntoIterator<Item = SVector<T, NU>>,
    {
        if self.weighting == Weighting::CostToGo {
            self.add_cost_to_go(&[cost; N], perturbations);
            return;
        }
        self.rollouts = self.rollouts.saturating_add(1);
        if !self.weights.accepts(cost) {
            self.non_finite = self.non_finite.saturating_add(1);
            return;
        }
        self.mean.push(cost);
        let (w, rescale) = self.total.push(cost, &self.weights);
        let one = T::one();
        if w == T::zero() {
            // Contributes nothing (and `rescale` is 1): the noise need not be generated.
            return;
        }
        // A short iterator contributes zero at the missing steps; every step is rescaled.
        let mut dus = perturbations.into_iter();
        for a in self.acc.iter_mut() {
            if rescale != one {
                *a *= rescale;
            }
            if let Some(du) = dus.next() {
                *a += du * w;
            }
        }
    }

    /// Adds a rollout under the paper's weighting: `cost_to_go[i] = S~_{i,k}`, the cost of
    /// steps `i..N` plus `phi`, weights step `i` (Eq. 34). `cost_to_go[0]` is the total cost.
    pub fn add_cost_to_go<I>(&mut self, cost_to_go: &[T; N], perturbations: I)
    where
        I: IntoIterator<Item = SVector<T, NU>>,
    {
        self.rollouts = self.rollouts.saturating_add(1);
        // A rollout whose total `S~_0` is unusable takes no part at any step, even where its
        // later cost-to-go is finite: it is one rollout, counted once as non-finite.
        match cost_to_go.first() {
            Some(c) if self.weights.accepts(*c) => {
                self.mean.push(*c);
                self.total.push(*c, &self.weights);
            }
            _ => {
                self.non_finite = self.non_finite.saturating_add(1);
                return;
            }
        }
        // First the weights of every step, then the perturbations only as far as the last step
        // whose weight is not zero (the rest contribute nothing and need not be generated).
        let one = T::one();
        let weights = self.weights;
        let mut pushed = [(T::zero(), one); N];
        let mut needed = 0;
        for (i, ((slot, c), out)) in self
            .slots
            .iter_mut()
            .zip(cost_to_go.iter())
            .zip(pushed.iter_mut())
            .enumerate()
        {
            if weights.accepts(*c) {
                *out = slot.push(*c, &weights);
                if out.0 != T::zero() {
                    needed = i + 1;
                }
            }
        }
        for ((a, (w, rescale)), du) in self
            .acc
            .iter_mut()
            .zip(pushed.iter())
            .zip(perturbations)
            .take(needed)
        {
            if *rescale != one {
                *a *= *rescale;
            }
            if *w != T::zero() {
                *a += du * *w;
            }
        }
    }

    /// Merges the rollouts another accumulator has seen into this one (the log-sum-exp of the
    /// union), so rollouts can be accumulated in parallel chunks and combined. Merging chunks in
    /// a fixed order gives a result that does not depend on how many threads ran them; it equals
    /// one accumulator over all rollouts up to rounding.
    ///
    /// Both must have the same weighting and temperature; otherwise `other` is ignored and
    /// `false` is returned.
    pub fn merge(&mut self, other: &Self) -> bool {
        if self.weighting != other.weighting
            || self.weights.inv_lambda().to_f64().to_bits()
                != other.weights.inv_lambda().to_f64().to_bits()
        {
            return false;
        }
        self.merge_parts(
            &other.total,
            &other.slots,
            &other.acc,
            other.rollouts,
            other.non_finite,
        );
        self.mean.merge(other.mean.mean, other.mean.count);
        true
    }

    /// Adds rollouts reduced elsewhere against their own minima: the lane API of a batched
    /// engine (mppi-host-gpu's SIMD engine sums lane weights from [`Weights::relative_with`],
    /// then hands the sums here). The same as [`merge`](Self::merge) with an accumulator that
    /// holds `reduced`.
    pub fn add_reduced(&mut self, reduced: &Reduced<T, NU, N>) {
        self.merge_parts(
            &reduced.total,
            &reduced.steps,
            &reduced.weighted,
            reduced.rollouts,
            reduced.non_finite,
        );
        let finite = reduced.rollouts.saturating_sub(reduced.non_finite);
        self.mean.merge(reduced.mean_cost, finite);
    }

    /// The log-sum-exp of the union with another set of rollouts, given as its parts.
    fn merge_parts(
        &mut self,
        total: &LogSumExp<T>,
        slots: &[LogSumExp<T>; N],
        acc: &[SVector<T, NU>; N],
        rollouts: u32,
        non_finite: u32,
    ) {
        let weights = self.weights;
        self.rollouts = self.rollouts.saturating_add(rollouts);
        self.non_finite = self.non_finite.saturating_add(non_finite);
        let f = self.total.merge(total, &weights);
        match self.weighting {
            Weighting::Total => {
                for (a, b) in self.acc.iter_mut().zip(acc.iter()) {
                    *a = *a * f.0 + b * f.1;
                }
            }
            Weighting::CostToGo => {
                for ((slot, a), (other_slot, b)) in self
                    .slots
                    .iter_mut()
                    .zip(self.acc.iter_mut())
                    .zip(slots.iter().zip(acc.iter()))
                {
                    let (f1, f2) = slot.merge(other_slot, &weights);
                    *a = *a * f1 + b * f2;
                }
            }
        }
    }

    /// The status the accumulated rollouts give, without changing anything.
    pub fn status(&self) -> UpdateStatus<T> {
        if self.total.is_empty() {
            return UpdateStatus::degenerate(self.rollouts, self.non_finite);
        }
        UpdateStatus {
            min_cost: self.total.min(),
            mean_cost: self.mean.mean,
            effective_samples: self.total.effective_samples(),
            rollouts: self.rollouts,
            non_finite: self.non_finite,
            degenerate: false,
            temperature: self.weights.temperature(),
        }
    }

    /// The weighted mean perturbation `sum_k w_{i,k} du_{i,k}` of step `i`, or `None` when no
    /// finite cost reached that step's slot (or `i >= N`).
    pub fn mean_perturbation(&self, i: usize) -> Option<SVector<T, NU>> {
        let slot = match self.weighting {
            Weighting::Total => &self.total,
            Weighting::CostToGo => self.slots.get(i)?,
        };
        let a = self.acc.get(i)?;
        (slot.sum() > T::zero()).then(|| a / slot.sum())
    }

    /// Applies the update to `plan` (clamped into `config`'s bounds) and returns the status.
    /// A degenerate update leaves the plan unchanged.
    pub fn apply(&self, plan: &mut Plan<T, NU, N>, config: &Config<T, NU>) -> UpdateStatus<T> {
        let status = self.status();
        if status.degenerate {
            return status;
        }
        for (i, u) in plan.iter_mut().enumerate() {
            if let Some(du) = self.mean_perturbation(i) {
                let next = config.clamp(&(*u + du));
                // A non-finite mean (only possible from non-finite perturbations) never
                // overwrites a finite plan entry.
                if next.iter().all(|v| v.is_finite()) {
                    *u = next;
                }
            }
        }
        status
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MppiParams;

    fn cfg(weighting: Weighting) -> Config<f64, 1> {
        let mut p = MppiParams::<f64, 1>::isotropic(0.5, 2.0, 0.1, 3, 1.0);
        p.weighting = weighting;
        p.validate(2).unwrap()
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn total_weighting_matches_direct_softmin() {
        let c = cfg(Weighting::Total);
        let mut acc = Accumulator::<f64, 1, 2>::for_config(&c);
        let costs = [3.0, 1.0, 2.0];
        let dus = [[1.0, -1.0], [2.0, 0.5], [-3.0, 4.0]];
        for (cost, du) in costs.iter().zip(dus) {
            acc.add_total(*cost, du.map(SVector::<f64, 1>::new));
        }
        let mut w = [0.0; 3];
        softmin_weights(&costs, 0.5, &mut w);
        for i in 0..2 {
            let want: f64 = (0..3).map(|k| w[k] * dus[k][i]).sum();
            assert!((acc.mean_perturbation(i).unwrap()[0] - want).abs() < 1e-12);
        }
        let st = acc.status();
        assert_eq!(st.min_cost, 1.0);
        let ess = 1.0 / w.iter().map(|x| x * x).sum::<f64>();
        assert!((st.effective_samples - ess).abs() < 1e-9);
    }

    #[test]
    fn all_non_finite_is_degenerate_and_keeps_the_plan() {
        let c = cfg(Weighting::CostToGo);
        let mut acc = Accumulator::<f64, 1, 2>::for_config(&c);
        acc.add_cost_to_go(&[f64::NAN, f64::NAN], [SVector::<f64, 1>::new(9.0); 2]);
        acc.add_cost_to_go(&[f64::INFINITY, 1.0], [SVector::<f64, 1>::new(9.0); 2]);
        let mut plan = Plan::<f64, 1, 2>::filled(SVector::<f64, 1>::new(0.25));
        let st = acc.apply(&mut plan, &c);
        assert!(st.degenerate);
        assert_eq!(st.non_finite, 2);
        assert_eq!(st.rollouts, 2);
        assert_eq!((st.min_cost, st.mean_cost), (f64::INFINITY, f64::INFINITY));
        assert_eq!((st.effective_samples, st.temperature), (0.0, 0.0));
        assert_eq!(plan, Plan::filled(SVector::<f64, 1>::new(0.25)));
    }

    #[test]
    fn reset_empties_but_keeps_mode_and_temperature() {
        let c = cfg(Weighting::Total);
        let mut acc = Accumulator::<f64, 1, 2>::for_config(&c);
        acc.add_total(1.0, [SVector::<f64, 1>::new(1.0); 2]);
        acc.reset();
        assert_eq!(acc, Accumulator::for_config(&c));
    }
}
