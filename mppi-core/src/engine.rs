//! The rollout-engine trait, and the core's single-threaded reference engine.
//!
//! An engine runs one MPPI iteration (Algorithm 1, lines 8-15): it samples `K` rollouts around
//! the plan from the current state with the noise of `(seed, iteration)`, and updates the plan
//! in place. The CPU and GPU engines of `mppi-host-gpu` implement the same trait, so the
//! controller and the simulators run unchanged on any of them; for the same seed they agree
//! with [`ReferenceEngine`] within the tolerances their tests state.

use nalgebra::SVector;

use crate::noise::{NoiseSource, SeededNoise};
use crate::rollout::{RolloutBuffers, simulate_with};
use crate::update::Accumulator;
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
        let mut acc = Accumulator::<T, NU, N>::for_config(config);
        for k in 0..config.rollouts() {
            let total = simulate_with(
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
            )?;
            let dus = self.buf.perturbations.iter().copied();
            match config.params().weighting {
                Weighting::Total => acc.add_total(total, dus),
                Weighting::CostToGo => acc.add_cost_to_go(&self.buf.cost_to_go, dus),
            }
        }
        Ok(acc.apply(plan, config))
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
            *out = simulate_with(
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
            )?;
        }
        Ok(())
    }
}
