//! Iterations whose weights' temperature comes from their own costs (an adaptive
//! temperature, [`Config::ess_target`]).
//!
//! The engine's sampler computes the rollouts once and its costs are kept (`K` totals, and
//! `K x N` cost-to-go under that weighting); the temperature is fitted to the totals
//! ([`fit_temperature`]); the update then regenerates the perturbations of the rollouts that
//! carry weight from the seeded noise, in chunks of [`CHUNK`] merged in order. That is the
//! core's [`update_from_costs`](mppi_core::engine::update_from_costs) spread over threads: the
//! same plan up to the rounding of the merges (bit for bit with `K <= CHUNK`), and never
//! dependent on the thread count.

use mppi_core::nalgebra::SVector;
use mppi_core::noise::{PerturbationStream, SeededNormals};
use mppi_core::update::fit_temperature;
use mppi_core::{Accumulator, Config, Plan, Real, Sampler, UpdateStatus, Weighting};
use rayon::prelude::*;

use super::pool::{CHUNK, Workers, merge_in_order};

/// The kept costs and the chunks' accumulators of the last adaptive iteration.
#[derive(Clone, Debug)]
pub(crate) struct CostStore<T: Real, const NU: usize, const N: usize> {
    totals: Vec<T>,
    rows: Vec<[T; N]>,
    chunks: Vec<Accumulator<T, NU, N>>,
}

impl<T: Real, const NU: usize, const N: usize> Default for CostStore<T, NU, N> {
    fn default() -> Self {
        Self {
            totals: Vec::new(),
            rows: Vec::new(),
            chunks: Vec::new(),
        }
    }
}

impl<T, const NU: usize, const N: usize> CostStore<T, NU, N>
where
    T: Real + Send + Sync,
{
    /// One iteration of `sampler` at the temperature fitted to its costs.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn improve<E, const NX: usize>(
        &mut self,
        sampler: &mut E,
        workers: &Workers,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &mut Plan<T, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<T>, E::Error>
    where
        E: Sampler<T, NX, NU, N> + ?Sized,
    {
        let k = config.rollouts() as usize;
        let weighting = config.params().weighting;
        let nan = T::zero() / T::zero();
        self.totals.clear();
        self.totals.resize(k, nan);
        match weighting {
            Weighting::Total => {
                sampler.sample_totals(config, x0, t0, plan, iteration, 0, &mut self.totals)?;
            }
            Weighting::CostToGo => {
                self.rows.clear();
                self.rows.resize(k, [nan; N]);
                sampler.sample_cost_to_go(config, x0, t0, plan, iteration, 0, &mut self.rows)?;
                for (t, r) in self.totals.iter_mut().zip(&self.rows) {
                    *t = r.first().copied().unwrap_or(nan);
                }
            }
        }
        let temperature = config
            .ess_target()
            .and_then(|target| fit_temperature(&self.totals, target))
            .map_or(config.weight_temperature(), |fit| fit.temperature);
        let empty = Accumulator::new(weighting, temperature);
        self.chunks.clear();
        self.chunks.resize(k.div_ceil(CHUNK), empty);
        let (totals, rows, current) = (&self.totals, &self.rows, &*plan);
        let seed = config.params().seed;
        let chunks = &mut self.chunks;
        workers.install(|| {
            chunks.par_iter_mut().enumerate().for_each(|(c, acc)| {
                let start = c * CHUNK;
                for k in start..(start + CHUNK).min(totals.len()) {
                    let normals = SeededNormals::<T, NU>::new(seed, iteration, k as u32);
                    let mut du = PerturbationStream::from_normals(config, normals);
                    let dus = current.iter().map(|u| du.next_clamped(u));
                    match (weighting, rows.get(k)) {
                        (Weighting::CostToGo, Some(row)) => acc.add_cost_to_go(row, dus),
                        _ => acc.add_total(totals.get(k).copied().unwrap_or(nan), dus),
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
