//! The threaded engine for any model: the core's reference rollout, chunks spread over threads.
//!
//! Every rollout is [`mppi_core::rollout::simulate`] itself, so each rollout's costs and
//! perturbations are bit for bit the reference engine's. Rollouts are grouped in chunks of
//! [`CHUNK`]; each chunk is the core's [`Accumulator`], and the chunks are merged in order with
//! [`Accumulator::merge`].
//! With `K <= CHUNK` the plan equals [`ReferenceEngine`](mppi_core::ReferenceEngine)'s bit for bit;
//! beyond, it differs only by the rounding of the merge, and never with the thread count.

mod team;

pub use team::ThreadedTeamEngine;

use core::convert::Infallible;

use mppi_core::nalgebra::SVector;
use mppi_core::rollout::{RolloutBuffers, simulate};
use mppi_core::{
    Config, Cost, Dynamics, Plan, Real, RolloutEngine, Sampler, UpdateStatus, Weighting,
};
use rayon::prelude::*;

use super::pool::{CHUNK, Workers, chunk_count, merge_in_order};
use super::stored::CostStore;
use mppi_core::Accumulator;

/// A multi-threaded engine over any [`Dynamics`] and [`Cost`].
#[derive(Debug)]
pub struct ThreadedEngine<D, C, T: Real, const NU: usize, const N: usize> {
    dynamics: D,
    cost: C,
    workers: Workers,
    chunks: Vec<Accumulator<T, NU, N>>,
    /// The costs kept under an adaptive temperature.
    store: CostStore<T, NU, N>,
}

impl<D, C, T: Real, const NU: usize, const N: usize> ThreadedEngine<D, C, T, NU, N> {
    /// An engine on rayon's global pool.
    pub fn new(dynamics: D, cost: C) -> Self {
        Self::with_workers(dynamics, cost, Workers::global())
    }

    /// An engine on the given workers.
    pub fn with_workers(dynamics: D, cost: C, workers: Workers) -> Self {
        Self {
            dynamics,
            cost,
            workers,
            chunks: Vec::new(),
            store: CostStore::default(),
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

    /// The cost, mutably (e.g. to move the goal between iterations).
    pub fn cost_mut(&mut self) -> &mut C {
        &mut self.cost
    }

    /// The worker threads.
    pub fn workers(&self) -> &Workers {
        &self.workers
    }
}

impl<D, C, T, const NX: usize, const NU: usize, const N: usize> RolloutEngine<T, NX, NU, N>
    for ThreadedEngine<D, C, T, NU, N>
where
    T: Real + Send + Sync,
    D: Dynamics<T, NX, NU> + Sync,
    C: Cost<T, NX> + Sync,
{
    type Error = Infallible;

    fn improve(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &mut Plan<T, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<T>, Infallible> {
        if config.ess_target().is_some() {
            let (mut store, workers) = (core::mem::take(&mut self.store), self.workers.clone());
            let status = store.improve(self, &workers, config, x0, t0, plan, iteration);
            self.store = store;
            return status;
        }
        let k_total = config.rollouts();
        let empty = Accumulator::for_config(config);
        self.chunks.clear();
        self.chunks.resize(chunk_count(k_total), empty);
        let (dynamics, cost, plan_ref) = (&self.dynamics, &self.cost, &*plan);
        let chunks = &mut self.chunks;
        self.workers.install(|| {
            chunks.par_iter_mut().enumerate().for_each(|(c, acc)| {
                let mut buf = RolloutBuffers::<T, NU, N>::default();
                let start = (c * CHUNK) as u32;
                let end = start.saturating_add(CHUNK as u32).min(k_total);
                for k in start..end {
                    let total = simulate(
                        dynamics, cost, config, x0, t0, plan_ref, iteration, k, &mut buf,
                    );
                    let dus = buf.perturbations.iter().copied();
                    match config.params().weighting {
                        Weighting::Total => acc.add_total(total, dus),
                        Weighting::CostToGo => acc.add_cost_to_go(&buf.cost_to_go, dus),
                    }
                }
            });
        });
        Ok(match merge_in_order(&mut self.chunks) {
            Some(acc) => acc.apply(plan, config),
            None => UpdateStatus::degenerate(0, 0),
        })
    }
}

impl<D, C, T, const NX: usize, const NU: usize, const N: usize> Sampler<T, NX, NU, N>
    for ThreadedEngine<D, C, T, NU, N>
where
    T: Real + Send + Sync,
    D: Dynamics<T, NX, NU> + Sync,
    C: Cost<T, NX> + Sync,
{
    type Error = Infallible;

    fn sample_totals(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        costs: &mut [T],
    ) -> Result<(), Infallible> {
        let write = |o: &mut T, total: T, _: &RolloutBuffers<T, NU, N>| *o = total;
        self.sample_into(config, x0, t0, plan, iteration, first, costs, write);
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
    ) -> Result<(), Infallible> {
        let write = |o: &mut [T; N], _: T, buf: &RolloutBuffers<T, NU, N>| *o = buf.cost_to_go;
        self.sample_into(config, x0, t0, plan, iteration, first, rows, write);
        Ok(())
    }
}

impl<D, C, T, const NU: usize, const N: usize> ThreadedEngine<D, C, T, NU, N>
where
    T: Real + Send + Sync,
{
    /// Rollouts `first ..` in chunks of [`CHUNK`] across the workers, each one's result written
    /// into its entry of `out` by `write(entry, total, buffers)`.
    #[allow(clippy::too_many_arguments)]
    fn sample_into<R: Send, const NX: usize>(
        &self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        out: &mut [R],
        write: impl Fn(&mut R, T, &RolloutBuffers<T, NU, N>) + Sync,
    ) where
        D: Dynamics<T, NX, NU> + Sync,
        C: Cost<T, NX> + Sync,
    {
        let (dynamics, cost) = (&self.dynamics, &self.cost);
        self.workers.install(|| {
            out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, out)| {
                let mut buf = RolloutBuffers::<T, NU, N>::default();
                for (i, o) in out.iter_mut().enumerate() {
                    let k = first.wrapping_add((c * CHUNK + i) as u32);
                    let total =
                        simulate(dynamics, cost, config, x0, t0, plan, iteration, k, &mut buf);
                    write(o, total, &buf);
                }
            });
        });
    }
}
