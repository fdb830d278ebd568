//! The update per vehicle of a team plant ([`mppi_core::update::groups`]) on the threaded
//! engine: each rollout is the core's [`simulate_shares`] (the reference rollout, each
//! vehicle's share of its cost-to-go recorded), chunks of [`CHUNK`] rollouts spread over the
//! threads, each vehicle's temperature fitted to its own totals, and the chunks'
//! accumulators merged in order.
//!
//! With `K <= CHUNK` the plan is [`improve_groups`](mppi_core::plant::improve_groups)'s bit
//! for bit; beyond, it differs only by the rounding of the merge, never with the thread count.

use mppi_core::nalgebra::SVector;
use mppi_core::plant::{PlantModel, TeamPlant, check_team, simulate_shares};
use mppi_core::scalar::fixed;
use mppi_core::update::groups::group_temperatures;
use mppi_core::{Config, ParamError, Plan, Real, SeededNoise, UpdateStatus};
use rayon::prelude::*;

use crate::cpu::pool::{CHUNK, Workers, update_groups_in_chunks};

/// The threaded engine for team plant `P` of `G` vehicles with weights per vehicle, on the
/// scalar `T`.
#[derive(Debug)]
pub struct ThreadedTeamEngine<P, T, const N: usize, const G: usize> {
    model: PlantModel<P>,
    workers: Workers,
    /// The last iteration's shares: `rows[k][g]` is rollout `k`'s vehicle `g` cost-to-go.
    rows: Vec<[[T; N]; G]>,
    /// One vehicle's totals, for its temperature's fit.
    totals: Vec<T>,
}

impl<P, T: Real, const N: usize, const G: usize> ThreadedTeamEngine<P, T, N, G> {
    /// An engine on rayon's global pool.
    pub fn new(plant: P) -> Self {
        Self::with_workers(plant, Workers::global())
    }

    /// An engine on the given workers.
    pub fn with_workers(plant: P, workers: Workers) -> Self {
        Self {
            model: PlantModel(plant),
            workers,
            rows: Vec::new(),
            totals: Vec::new(),
        }
    }

    /// The plant.
    pub fn plant(&self) -> &P {
        &self.model.0
    }

    /// The plant, mutably (a goal or a moving scene changed between iterations).
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.model.0
    }

    /// The last iteration's shares ([`improve_groups`](Self::improve_groups)).
    pub fn rows(&self) -> &[[[T; N]; G]] {
        &self.rows
    }
}

impl<P, T, const N: usize, const G: usize> ThreadedTeamEngine<P, T, N, G>
where
    T: Real + Send + Sync,
{
    /// Each vehicle's cost-to-go of rollouts `first .. first + rows.len()` of `iteration`
    /// (`rows[j][g][i]`: vehicle `g`'s share of `S~_{i,k}`, `k = first + j`), each rollout the
    /// core's reference rollout.
    ///
    /// # Errors
    /// [`ParamError::GroupLayout`] unless the plant has `G` vehicles of `NUV` controls
    /// (`G NUV = NU`), [`ParamError::NotBlockDiagonal`] when `Sigma_u` couples two vehicles.
    #[allow(clippy::too_many_arguments)]
    pub fn sample_group_cost_to_go<
        const NX: usize,
        const NU: usize,
        const NXV: usize,
        const NUV: usize,
    >(
        &self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &Plan<T, NU, N>,
        iteration: u64,
        first: u32,
        rows: &mut [[[T; N]; G]],
    ) -> Result<(), ParamError>
    where
        P: TeamPlant<NX, NU, NXV, NUV> + Sync,
    {
        check_team::<P, T, NX, NU, NXV, NUV, G>(config)?;
        let model = &self.model;
        self.workers.install(|| {
            rows.par_chunks_mut(CHUNK).enumerate().for_each(|(c, out)| {
                let mut du = [fixed::zeros::<T, NU, 1>(); N];
                for (i, row) in out.iter_mut().enumerate() {
                    let k = first.wrapping_add((c * CHUNK + i) as u32);
                    let sampled = simulate_shares::<P, T, _, NX, NU, NXV, NUV, G, N>(
                        model,
                        config,
                        &SeededNoise,
                        x0,
                        t0,
                        plan,
                        iteration,
                        k,
                        &mut du,
                        row,
                    );
                    if let Err(never) = sampled {
                        match never {}
                    }
                }
            });
        });
        Ok(())
    }

    /// One iteration of the update per vehicle: the rollouts' shares
    /// ([`sample_group_cost_to_go`](Self::sample_group_cost_to_go)), each vehicle's
    /// temperature ([`group_temperatures`]), and the update of each vehicle's channels from
    /// its own costs. One rollout pass.
    ///
    /// # Errors
    /// As [`sample_group_cost_to_go`](Self::sample_group_cost_to_go).
    pub fn improve_groups<const NX: usize, const NU: usize, const NXV: usize, const NUV: usize>(
        &mut self,
        config: &Config<T, NU>,
        x0: &SVector<T, NX>,
        t0: T,
        plan: &mut Plan<T, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<T>, ParamError>
    where
        P: TeamPlant<NX, NU, NXV, NUV> + Sync,
    {
        let k = config.rollouts() as usize;
        let mut rows = core::mem::take(&mut self.rows);
        rows.resize(k, [[T::zero(); N]; G]);
        self.totals.resize(k, T::zero());
        let sampled = self.sample_group_cost_to_go::<NX, NU, NXV, NUV>(
            config, x0, t0, plan, iteration, 0, &mut rows,
        );
        self.rows = rows;
        sampled?;
        let temps = group_temperatures(config, &self.rows, &mut self.totals);
        Ok(update_groups_in_chunks::<T, NU, NUV, N, G>(
            &self.workers,
            CHUNK,
            config,
            plan,
            iteration,
            &self.rows,
            temps,
        ))
    }
}
