//! The rollout-engine trait, and the core's single-threaded reference engine.
//!
//! An engine runs one MPPI iteration (Algorithm 1, lines 8-15): it samples `K` rollouts around
//! the plan from the current state with the noise of `(seed, iteration)`, and updates the plan
//! in place. The CPU and GPU engines of `mppi-host-gpu` implement the same trait, so the
//! controller and the simulators run unchanged on any of them; for the same seed they agree
//! with [`ReferenceEngine`] within the tolerances their tests state.

use nalgebra::SVector;

use crate::noise::{NoiseSource, PerturbationStream, SeededNoise};
use crate::rollout::{RolloutBuffers, simulate_with};
use crate::update::{
    Accumulator, CostRange, effective_samples_at, fit_temperature, fit_temperature_with,
};
use crate::{Config, Cost, Dynamics, Plan, Real, UpdateStatus, Weighting};

/// One MPPI iteration over `K` sampled rollouts.
pub trait RolloutEngine<T: Real, const NX: usize, const NU: usize, const N: usize> {
    /// Why an iteration could not run (device lost, ...). A degenerate update is not an error:
    /// it is reported in the [`UpdateStatus`].
    type Error;

    /// Samples `config.rollouts()` rollouts of `iteration` from `x0` (at time `t0`) around
    /// `plan` and applies the importance-weighted update to `plan`.
    fn improve(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &mut Plan<T, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<T>, Self::Error>;
}

/// The sampling half of an engine: the total costs `S~_k` of a range of one iteration's
/// rollouts, with the seeded noise contract's perturbations.
///
/// This is all an update by total cost needs from the rollouts: the perturbations regenerate
/// from `(seed, iteration, k)` wherever the update runs (the offload host answers an MCU's
/// request with these costs; the MCU regenerates the noise of the rollouts that carry weight).
/// For a seeded engine, [`RolloutEngine::improve`] under [`Weighting::Total`] is these costs
/// followed by the update that [`Accumulator::add_total`] computes (tested per engine).
pub trait Sampler<T: Real, const NX: usize, const NU: usize, const N: usize> {
    /// Why the costs could not be computed.
    type Error;

    /// Writes the total cost of rollouts `first .. first + costs.len()` of `iteration`, sampled
    /// from `x0` (at time `t0`) around `plan`, into `costs` (NaN or infinite where a rollout's
    /// cost is not finite). Rollout indices wrap at `2^32`.
    #[allow(clippy::too_many_arguments)]
    fn sample_totals(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        costs: &mut [T],
    ) -> Result<(), Self::Error>;

    /// Writes the cost-to-go profile `rows[j][i] = S~_{i,k}` (the cost of steps `i..N` plus
    /// `phi`; `rows[j][0]` is the total) of rollouts `k = first + j`, as
    /// [`sample_totals`](Self::sample_totals) does for the totals.
    #[allow(clippy::too_many_arguments)]
    fn sample_cost_to_go(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        rows: &mut [[T; N]],
    ) -> Result<(), Self::Error>;
}

impl<T: Real, const NX: usize, const NU: usize, const N: usize, E> Sampler<T, NX, NU, N> for &mut E
where
    E: Sampler<T, NX, NU, N> + ?Sized,
{
    type Error = E::Error;
    fn sample_totals(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        costs: &mut [T],
    ) -> Result<(), Self::Error> {
        (**self).sample_totals(config, x0, t0, plan, iteration, first, costs)
    }
    fn sample_cost_to_go(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        rows: &mut [[T; N]],
    ) -> Result<(), Self::Error> {
        (**self).sample_cost_to_go(config, x0, t0, plan, iteration, first, rows)
    }
}

/// One iteration's costs, kept by an engine for an update whose temperature depends on them.
#[derive(Clone, Copy, Debug)]
pub enum StoredCosts<'a, T, const N: usize> {
    /// The total cost of rollout `k` at index `k` ([`Weighting::Total`]).
    Totals(&'a [T]),
    /// The cost-to-go profile of rollout `k` at index `k` ([`Weighting::CostToGo`]).
    CostToGo(&'a [[T; N]]),
}

/// The update of one iteration from its stored costs at `temperature`, the perturbations
/// regenerated from `noise` (the source the rollouts were sampled with) as the split API does:
/// the same plan as an engine's streaming update at that temperature, without the rollouts.
///
/// Rollout `k` is the costs' `k`-th entry; a rollout whose weight is zero costs no noise.
pub fn update_from_costs<T, S, const NU: usize, const N: usize>(
    config: &Config<T, NU>,
    noise: &S,
    plan: &mut Plan<T, NU, N>,
    iteration: u64,
    costs: StoredCosts<'_, T, N>,
    temperature: T,
) -> Result<UpdateStatus<T>, S::Error>
where
    T: Real,
    S: NoiseSource<T, NU> + ?Sized,
{
    let mut acc = Accumulator::<T, NU, N>::new(config.params().weighting, temperature);
    let seed = config.params().seed;
    let mut k = 0u32;
    let stream = |k: u32| {
        noise
            .normals(seed, iteration, k)
            .map(|n| PerturbationStream::from_normals(config, n))
    };
    let current = *plan;
    match costs {
        StoredCosts::Totals(totals) => {
            for &cost in totals {
                let mut du = stream(k)?;
                acc.add_total(cost, current.iter().map(|u| du.next_clamped(u)));
                k = k.wrapping_add(1);
            }
        }
        StoredCosts::CostToGo(rows) => {
            for row in rows {
                let mut du = stream(k)?;
                acc.add_cost_to_go(row, current.iter().map(|u| du.next_clamped(u)));
                k = k.wrapping_add(1);
            }
        }
    }
    Ok(acc.apply(plan, config))
}

/// One iteration of a [`Sampler`] whose update's temperature is fitted to the iteration's own
/// costs ([`Config::ess_target`]): the rollouts once, their costs into `totals` (and `rows`
/// under cost-to-go weighting), the fit, then [`update_from_costs`]. This is how the host
/// engines run an adaptive temperature; `totals` and `rows` must hold `K` entries (a shorter
/// buffer samples only as many rollouts). Under a fixed or coupled temperature it is the same
/// update at that temperature.
#[allow(clippy::too_many_arguments)]
pub fn improve_from_stored<E, S, T, const NX: usize, const NU: usize, const N: usize>(
    sampler: &mut E,
    noise: &S,
    config: &Config<T, NU>,
    x0: &SVector<T, NX>,
    t0: T,
    plan: &mut Plan<T, NU, N>,
    iteration: u64,
    totals: &mut [T],
    rows: &mut [[T; N]],
) -> Result<UpdateStatus<T>, E::Error>
where
    T: Real,
    E: Sampler<T, NX, NU, N> + ?Sized,
    S: NoiseSource<T, NU> + ?Sized,
    S::Error: Into<E::Error>,
{
    let k = config.rollouts() as usize;
    let weighting = config.params().weighting;
    let n = match weighting {
        Weighting::Total => k.min(totals.len()),
        Weighting::CostToGo => k.min(totals.len()).min(rows.len()),
    };
    let totals = totals.get_mut(..n).unwrap_or_default();
    let rows = rows.get_mut(..n).unwrap_or_default();
    if weighting == Weighting::Total {
        sampler.sample_totals(config, x0, t0, plan, iteration, 0, totals)?;
    } else {
        sampler.sample_cost_to_go(config, x0, t0, plan, iteration, 0, rows)?;
        for (t, r) in totals.iter_mut().zip(rows.iter()) {
            if let Some(total) = r.first() {
                *t = *total;
            }
        }
    }
    let temperature = config
        .ess_target()
        .and_then(|target| fit_temperature(totals, target))
        .map_or(config.weight_temperature(), |fit| fit.temperature);
    let costs = match weighting {
        Weighting::Total => StoredCosts::Totals(&*totals),
        Weighting::CostToGo => StoredCosts::CostToGo(&*rows),
    };
    update_from_costs(config, noise, plan, iteration, costs, temperature).map_err(Into::into)
}

impl<T: Real, const NX: usize, const NU: usize, const N: usize, E> RolloutEngine<T, NX, NU, N>
    for &mut E
where
    E: RolloutEngine<T, NX, NU, N> + ?Sized,
{
    type Error = E::Error;
    fn improve(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &mut Plan<T, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<T>, Self::Error> {
        (**self).improve(config, x0, t0, plan, iteration)
    }
}

/// The reference engine: rollouts one after another on the calling thread, then the streaming
/// update, in `O(N * NU)` memory. It is what the other engines are tested against.
///
/// Its normals come from a [`NoiseSource`]: the seeded streams by default, or a tensor the
/// caller supplies ([`with_noise`](Self::with_noise)), which makes its errors the source's.
#[derive(Clone, Debug)]
pub struct ReferenceEngine<D, C, T: Real, const NU: usize, const N: usize, S = SeededNoise> {
    dynamics: D,
    cost: C,
    noise: S,
    buf: RolloutBuffers<T, NU, N>,
}

impl<D, C, T: Real, const NU: usize, const N: usize> ReferenceEngine<D, C, T, NU, N> {
    /// An engine for a model and its cost, with the seeded noise.
    pub fn new(dynamics: D, cost: C) -> Self {
        Self::with_noise(dynamics, cost, SeededNoise)
    }
}

impl<D, C, T: Real, const NU: usize, const N: usize, S> ReferenceEngine<D, C, T, NU, N, S> {
    /// An engine whose rollouts take their standard normals from `noise`.
    pub fn with_noise(dynamics: D, cost: C, noise: S) -> Self {
        Self {
            dynamics,
            cost,
            noise,
            buf: RolloutBuffers::default(),
        }
    }
    /// The model.
    pub fn dynamics(&self) -> &D {
        &self.dynamics
    }
    /// The cost.
    pub fn cost(&self) -> &C {
        &self.cost
    }
    /// The cost, mutably (e.g. to move obstacles or the goal between iterations).
    pub fn cost_mut(&mut self) -> &mut C {
        &mut self.cost
    }
}

impl<D, C, T, S, const NX: usize, const NU: usize, const N: usize> RolloutEngine<T, NX, NU, N>
    for ReferenceEngine<D, C, T, NU, N, S>
where
    T: Real,
    D: Dynamics<T, NX, NU>,
    C: Cost<T, NX>,
    S: NoiseSource<T, NU>,
{
    type Error = S::Error;

    fn improve(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &mut Plan<T, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<T>, S::Error> {
        let temperature = match config.ess_target() {
            Some(target) => self.fit_by_recomputing(config, x0, t0, plan, iteration, target)?,
            None => config.weight_temperature(),
        };
        let mut acc = Accumulator::<T, NU, N>::new(config.params().weighting, temperature);
        for k in 0..config.rollouts() {
            let total = self.rollout(config, x0, t0, plan, iteration, k)?;
            let dus = self.buf.perturbations.iter().copied();
            match config.params().weighting {
                Weighting::Total => acc.add_total(total, dus),
                Weighting::CostToGo => acc.add_cost_to_go(&self.buf.cost_to_go, dus),
            }
        }
        Ok(acc.apply(plan, config))
    }
}

impl<D, C, T, const NU: usize, const N: usize, S> ReferenceEngine<D, C, T, NU, N, S>
where
    T: Real,
    S: NoiseSource<T, NU>,
{
    /// The adaptive temperature without memory for `K` costs: every evaluation of the search
    /// recomputes the iteration's total costs (heap-free, and exactly the fit the host engines
    /// make from stored costs; `steps + 1` rollout passes instead of one).
    fn fit_by_recomputing<const NX: usize>(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        target: T,
    ) -> Result<T, S::Error>
    where
        D: Dynamics<T, NX, NU>,
        C: Cost<T, NX>,
    {
        let mut failed = None;
        let mut totals = |engine: &mut Self, k: u32| {
            let total = engine.rollout(config, x0, t0, plan, iteration, k);
            // After an error the fit is discarded: any stand-in cost will do.
            total.unwrap_or_else(|e| {
                failed.get_or_insert(e);
                T::zero()
            })
        };
        let k_all = config.rollouts();
        let range = CostRange::of_iter((0..k_all).map(|k| totals(self, k)));
        let fit = range.map(|range| {
            fit_temperature_with(range, target, |tau| {
                let costs = (0..k_all).map(|k| totals(self, k));
                effective_samples_at(costs, range.min, tau)
            })
        });
        match failed {
            Some(e) => Err(e),
            None => Ok(fit.map_or(config.weight_temperature(), |f| f.temperature)),
        }
    }
}

impl<D, C, T, S, const NX: usize, const NU: usize, const N: usize> Sampler<T, NX, NU, N>
    for ReferenceEngine<D, C, T, NU, N, S>
where
    T: Real,
    D: Dynamics<T, NX, NU>,
    C: Cost<T, NX>,
    S: NoiseSource<T, NU>,
{
    type Error = S::Error;

    fn sample_totals(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        costs: &mut [T],
    ) -> Result<(), S::Error> {
        for (i, out) in costs.iter_mut().enumerate() {
            let k = first.wrapping_add(i as u32);
            *out = self.rollout(config, x0, t0, plan, iteration, k)?;
        }
        Ok(())
    }

    fn sample_cost_to_go(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        rows: &mut [[T; N]],
    ) -> Result<(), S::Error> {
        for (i, out) in rows.iter_mut().enumerate() {
            let k = first.wrapping_add(i as u32);
            self.rollout(config, x0, t0, plan, iteration, k)?;
            *out = self.buf.cost_to_go;
        }
        Ok(())
    }
}

impl<D, C, T, S, const NU: usize, const N: usize> ReferenceEngine<D, C, T, NU, N, S>
where
    T: Real,
    S: NoiseSource<T, NU>,
{
    /// Rollout `k` of `iteration` into the engine's buffers; returns its total cost.
    fn rollout<const NX: usize>(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        k: u32,
    ) -> Result<T, S::Error>
    where
        D: Dynamics<T, NX, NU>,
        C: Cost<T, NX>,
    {
        simulate_with(
            &self.dynamics,
            &self.cost,
            config,
            &self.noise,
            x0,
            t0,
            plan,
            iteration,
            k,
            &mut self.buf,
        )
    }
}
