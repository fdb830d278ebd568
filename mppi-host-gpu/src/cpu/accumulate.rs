//! A mergeable streaming update: the core's online log-sum-exp, per chunk, merged in order.
//!
//! Each chunk of rollouts is accumulated exactly as [`mppi_core::Accumulator`] does (same
//! operations in the same order, so one chunk reproduces the core bit for bit); chunks are then
//! merged in chunk order with the log-sum-exp merge
//!
//! ```text
//! m = min(m1, m2),  s = s1 e^{-(m1-m)/lambda} + s2 e^{-(m2-m)/lambda}   (likewise s2 and a)
//! ```
//!
//! The chunk size is fixed independently of the thread count, so the result depends only on
//! the seed and the inputs, never on how many threads ran the chunks.

use mppi_core::nalgebra::SVector;
use mppi_core::{Config, Plan, Real, UpdateStatus, Weighting};

/// Chunks whose minima differ by more than this many `lambda` are not blended: the lighter
/// one's weight is below `e^-40 = 4e-18` relative, under one ulp of any sum of at most
/// [`CHUNK`](super::CHUNK) weights even in `f64`.
const MERGE_CUTOFF: f64 = 40.0;

/// One log-sum-exp slot: the smallest cost seen and the sums shifted by it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Slot<T> {
    pub(crate) min: T,
    pub(crate) sum: T,
    pub(crate) sum_sq: T,
}

impl<T: Real> Slot<T> {
    fn empty() -> Self {
        Self {
            min: T::zero(),
            sum: T::zero(),
            sum_sq: T::zero(),
        }
    }

    fn is_empty(&self) -> bool {
        self.sum == T::zero()
    }

    /// Adds a finite cost; returns `(weight of the sample, factor rescaling earlier sums)`.
    /// The same operations as the core's slot, so a single chunk matches it bit for bit.
    #[inline]
    pub(crate) fn push(&mut self, cost: T, inv_lambda: T) -> (T, T) {
        let one = T::one();
        if self.is_empty() {
            *self = Self {
                min: cost,
                sum: one,
                sum_sq: one,
            };
            (one, one)
        } else if cost < self.min {
            let f = (-(self.min - cost) * inv_lambda).exp();
            self.min = cost;
            self.sum = self.sum * f + one;
            self.sum_sq = self.sum_sq * f * f + one;
            (one, f)
        } else {
            let e = (-(cost - self.min) * inv_lambda).exp();
            self.sum += e;
            self.sum_sq += e * e;
            (e, one)
        }
    }

    /// Merges `other` into `self`; returns the factors `(f_self, f_other)` by which the
    /// weighted sums of each side are multiplied. An empty side contributes nothing.
    #[inline]
    fn merge(&mut self, other: &Self, inv_lambda: T) -> Merge<T> {
        let one = T::one();
        if other.is_empty() {
            Merge::KeepSelf
        } else if self.is_empty() {
            *self = *other;
            Merge::TakeOther
        } else if (self.min - other.min) * inv_lambda > T::c(MERGE_CUTOFF) {
            // `self` weighs less than e^-40 of `other`: it changes no sum, and scaling by a
            // subnormal factor would only be slow.
            *self = *other;
            Merge::TakeOther
        } else if (other.min - self.min) * inv_lambda > T::c(MERGE_CUTOFF) {
            Merge::KeepSelf
        } else if other.min < self.min {
            let f = (-(self.min - other.min) * inv_lambda).exp();
            self.min = other.min;
            self.sum = self.sum * f + other.sum;
            self.sum_sq = self.sum_sq * f * f + other.sum_sq;
            Merge::Scale(f, one)
        } else {
            let g = (-(other.min - self.min) * inv_lambda).exp();
            self.sum += other.sum * g;
            self.sum_sq += other.sum_sq * g * g;
            Merge::Scale(one, g)
        }
    }
}

/// How the weighted sums combine after a slot merge.
enum Merge<T> {
    KeepSelf,
    TakeOther,
    Scale(T, T),
}

/// The fields of a [`ChunkAccumulator`], borrowed for the batched path to fill directly.
pub(crate) struct Parts<'a, T: Real, const NU: usize, const N: usize> {
    pub(crate) slots: &'a mut [Slot<T>; N],
    pub(crate) total: &'a mut Slot<T>,
    pub(crate) sums: &'a mut [SVector<T, NU>; N],
    pub(crate) rollouts: &'a mut u32,
    pub(crate) non_finite: &'a mut u32,
}

/// The streaming update of one chunk of rollouts, mergeable with the next chunk's.
#[derive(Clone, Debug, PartialEq)]
pub struct ChunkAccumulator<T: Real, const NU: usize, const N: usize> {
    weighting: Weighting,
    inv_lambda: T,
    slots: [Slot<T>; N],
    total: Slot<T>,
    acc: [SVector<T, NU>; N],
    rollouts: u32,
    non_finite: u32,
}

impl<T: Real, const NU: usize, const N: usize> ChunkAccumulator<T, NU, N> {
    /// An empty accumulator with `config`'s weighting and temperature.
    pub fn for_config(config: &Config<T, NU>) -> Self {
        Self {
            weighting: config.params().weighting,
            inv_lambda: T::one() / config.params().lambda,
            slots: [Slot::empty(); N],
            total: Slot::empty(),
            acc: [SVector::<T, NU>::zeros(); N],
            rollouts: 0,
            non_finite: 0,
        }
    }

    /// The inverse temperature `1 / lambda`.
    pub(crate) fn inv_lambda(&self) -> T {
        self.inv_lambda
    }

    /// Adds a rollout weighted by its total cost (as [`mppi_core::Accumulator::add_total`]).
    pub fn add_total<I>(&mut self, cost: T, perturbations: I)
    where
        I: IntoIterator<Item = SVector<T, NU>>,
    {
        if self.weighting == Weighting::CostToGo {
            self.add_cost_to_go(&[cost; N], perturbations);
            return;
        }
        self.rollouts = self.rollouts.saturating_add(1);
        if !cost.is_finite() {
            self.non_finite = self.non_finite.saturating_add(1);
            return;
        }
        let (w, rescale) = self.total.push(cost, self.inv_lambda);
        let one = T::one();
        for (a, du) in self.acc.iter_mut().zip(perturbations) {
            if rescale != one {
                *a *= rescale;
            }
            *a += du * w;
        }
    }

    /// Adds a rollout under cost-to-go weighting (as
    /// [`mppi_core::Accumulator::add_cost_to_go`]).
    pub fn add_cost_to_go<I>(&mut self, cost_to_go: &[T; N], perturbations: I)
    where
        I: IntoIterator<Item = SVector<T, NU>>,
    {
        self.rollouts = self.rollouts.saturating_add(1);
        // As in the core: a rollout whose total is not finite takes no part at any step.
        match cost_to_go.first() {
            Some(c) if c.is_finite() => {
                self.total.push(*c, self.inv_lambda);
            }
            _ => {
                self.non_finite = self.non_finite.saturating_add(1);
                return;
            }
        }
        let one = T::one();
        let inv_lambda = self.inv_lambda;
        for ((slot, a), (c, du)) in self
            .slots
            .iter_mut()
            .zip(self.acc.iter_mut())
            .zip(cost_to_go.iter().zip(perturbations))
        {
            if !c.is_finite() {
                continue;
            }
            let (w, rescale) = slot.push(*c, inv_lambda);
            if rescale != one {
                *a *= rescale;
            }
            *a += du * w;
        }
    }

    /// Merges the next chunk into this one (call in chunk order for a deterministic result).
    pub fn merge(&mut self, other: &Self) {
        self.rollouts = self.rollouts.saturating_add(other.rollouts);
        self.non_finite = self.non_finite.saturating_add(other.non_finite);
        let inv_lambda = self.inv_lambda;
        let total_merge = self.total.merge(&other.total, inv_lambda);
        match self.weighting {
            Weighting::Total => {
                for (a, b) in self.acc.iter_mut().zip(other.acc.iter()) {
                    combine(a, b, &total_merge);
                }
            }
            Weighting::CostToGo => {
                for ((slot, a), (oslot, b)) in self
                    .slots
                    .iter_mut()
                    .zip(self.acc.iter_mut())
                    .zip(other.slots.iter().zip(other.acc.iter()))
                {
                    let m = slot.merge(oslot, inv_lambda);
                    combine(a, b, &m);
                }
            }
        }
    }

    /// Mutable access to the slots, sums and counters (for the batched path).
    #[inline]
    pub(crate) fn parts_mut(&mut self) -> Parts<'_, T, NU, N> {
        Parts {
            slots: &mut self.slots,
            total: &mut self.total,
            sums: &mut self.acc,
            rollouts: &mut self.rollouts,
            non_finite: &mut self.non_finite,
        }
    }

    /// The status of the accumulated rollouts.
    pub fn status(&self) -> UpdateStatus<T> {
        if self.total.is_empty() {
            return UpdateStatus::degenerate(self.rollouts, self.non_finite);
        }
        UpdateStatus {
            min_cost: self.total.min,
            effective_samples: self.total.sum * self.total.sum / self.total.sum_sq,
            rollouts: self.rollouts,
            non_finite: self.non_finite,
            degenerate: false,
        }
    }

    /// The weighted mean perturbation of step `i` (`None` when no finite cost reached it).
    pub fn mean_perturbation(&self, i: usize) -> Option<SVector<T, NU>> {
        let slot = match self.weighting {
            Weighting::Total => &self.total,
            Weighting::CostToGo => self.slots.get(i)?,
        };
        let a = self.acc.get(i)?;
        (slot.sum > T::zero()).then(|| a / slot.sum)
    }

    /// Applies the update to `plan` exactly as [`mppi_core::Accumulator::apply`] does.
    pub fn apply(&self, plan: &mut Plan<T, NU, N>, config: &Config<T, NU>) -> UpdateStatus<T> {
        let status = self.status();
        if status.degenerate {
            return status;
        }
        for (i, u) in plan.iter_mut().enumerate() {
            if let Some(du) = self.mean_perturbation(i) {
                let next = config.clamp(&(*u + du));
                if next.iter().all(|v| v.is_finite()) {
                    *u = next;
                }
            }
        }
        status
    }
}

fn combine<T: Real, const NU: usize>(a: &mut SVector<T, NU>, b: &SVector<T, NU>, m: &Merge<T>) {
    match m {
        Merge::KeepSelf => {}
        Merge::TakeOther => *a = *b,
        Merge::Scale(fa, fb) => *a = *a * *fa + b * *fb,
    }
}

/// Merges chunk accumulators in index order into the first one.
pub(crate) fn merge_in_order<T: Real, const NU: usize, const N: usize>(
    chunks: &mut [ChunkAccumulator<T, NU, N>],
) -> Option<&ChunkAccumulator<T, NU, N>> {
    let (first, rest) = chunks.split_first_mut()?;
    for c in rest.iter() {
        first.merge(c);
    }
    Some(first)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mppi_core::{Accumulator, MppiParams};

    fn cfg(weighting: Weighting) -> Config<f64, 2> {
        let mut p = MppiParams::<f64, 2>::isotropic(0.3, 2.0, 0.1, 8, 1.0);
        p.weighting = weighting;
        p.validate(3).unwrap()
    }

    fn data(k: usize) -> ([f64; 3], [SVector<f64, 2>; 3]) {
        let f = k as f64;
        let ctg = [
            3.0 + (f * 1.7).sin(),
            2.0 + (f * 0.3).cos(),
            if k == 5 { f64::NAN } else { 1.0 + 0.1 * f },
        ];
        let du = [0, 1, 2].map(|i| SVector::<f64, 2>::new((f + i as f64).sin(), f.cos() - 0.5));
        (ctg, du)
    }

    #[test]
    fn one_chunk_reproduces_the_core_bit_for_bit_and_merging_agrees() {
        for w in [Weighting::Total, Weighting::CostToGo] {
            let c = cfg(w);
            let mut core = Accumulator::<f64, 2, 3>::for_config(&c);
            let mut one = ChunkAccumulator::<f64, 2, 3>::for_config(&c);
            let mut parts = vec![ChunkAccumulator::<f64, 2, 3>::for_config(&c); 3];
            for k in 0..9 {
                let (ctg, du) = data(k);
                match w {
                    Weighting::Total => {
                        core.add_total(ctg[0], du);
                        one.add_total(ctg[0], du);
                        parts[k / 3].add_total(ctg[0], du);
                    }
                    Weighting::CostToGo => {
                        core.add_cost_to_go(&ctg, du);
                        one.add_cost_to_go(&ctg, du);
                        parts[k / 3].add_cost_to_go(&ctg, du);
                    }
                }
            }
            assert_eq!(core.status(), one.status());
            for i in 0..3 {
                assert_eq!(core.mean_perturbation(i), one.mean_perturbation(i));
            }
            let merged = merge_in_order(&mut parts).unwrap();
            let (a, b) = (core.status(), merged.status());
            assert_eq!(a.min_cost, b.min_cost);
            assert_eq!((a.rollouts, a.non_finite), (b.rollouts, b.non_finite));
            assert!((a.effective_samples - b.effective_samples).abs() < 1e-12);
            for i in 0..3 {
                let (x, y) = (core.mean_perturbation(i), merged.mean_perturbation(i));
                assert!((x.unwrap() - y.unwrap()).norm() < 1e-12, "{w:?} step {i}");
            }
        }
    }

    #[test]
    fn a_chunk_far_above_the_minimum_is_not_blended() {
        // lambda = 0.3: a chunk 30 above the other is e^-100 lighter: exactly ignored, with no
        // subnormal arithmetic, whichever side it is on.
        let c = cfg(Weighting::Total);
        let du = [SVector::<f64, 2>::new(1.0, 2.0); 3];
        let mut low = ChunkAccumulator::<f64, 2, 3>::for_config(&c);
        low.add_total(1.0, du);
        let mut high = ChunkAccumulator::<f64, 2, 3>::for_config(&c);
        high.add_total(31.0, du.map(|d| -d));
        let mut a = low.clone();
        a.merge(&high);
        let mut b = high.clone();
        b.merge(&low);
        for m in [&a, &b] {
            assert_eq!(m.mean_perturbation(0), low.mean_perturbation(0));
            assert_eq!(m.status().min_cost, 1.0);
            assert_eq!(m.status().rollouts, 2);
        }
    }

    #[test]
    fn merging_empty_chunks_changes_nothing() {
        let c = cfg(Weighting::CostToGo);
        let mut a = ChunkAccumulator::<f64, 2, 3>::for_config(&c);
        let (ctg, du) = data(1);
        a.add_cost_to_go(&ctg, du);
        let before = a.clone();
        let empty = ChunkAccumulator::<f64, 2, 3>::for_config(&c);
        a.merge(&empty);
        assert_eq!(a, before);
        let mut e = empty.clone();
        e.merge(&before);
        assert_eq!(e, before);
    }
}
