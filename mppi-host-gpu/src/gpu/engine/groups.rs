//! The update per vehicle of a team ([`mppi_core::update::groups`]) on the GPU engine: the
//! per-vehicle launch writes each vehicle's share of every step's cost beside the team's (the
//! shares it sums in workgroup memory anyway), the host reads them back, fits each vehicle's
//! temperature to its own totals and updates each vehicle's channels from its own costs, in
//! chunks merged in order as the CPU engines do.
//!
//! The update runs on the host: it regenerates the perturbations from the seed
//! ([`accumulate_group_costs`](mppi_core::update::groups::accumulate_group_costs)), as the
//! split API does, so the readback is `K x M x N` costs and no perturbations.

use mppi_core::nalgebra::SVector;
use mppi_core::update::groups::check_groups;
use mppi_core::{Config, Plan, UpdateStatus};

use super::{GpuEngine, Launch};
use crate::cpu::Workers;
use crate::cpu::groups::GroupBuffers;
use crate::gpu::{GpuError, GpuModel};

impl<M, const NX: usize, const NU: usize, const N: usize> GpuEngine<M, NX, NU, N>
where
    M: GpuModel<NX, NU>,
{
    /// Each vehicle's cost-to-go of rollouts `first .. first + rows.len()` of `iteration`
    /// (`rows[j][g][i]`: vehicle `g`'s share of `S~_{i,k}`, `k = first + j`), from one
    /// per-vehicle launch of rollouts `0 .. first + rows.len()`.
    ///
    /// # Errors
    /// [`GpuError::Config`] unless the launch is per vehicle with `G` vehicles of `NUV`
    /// controls, or when `Sigma_u` couples two vehicles (naming `noise_cov`); a device error.
    #[allow(clippy::too_many_arguments)]
    pub fn sample_group_cost_to_go<const NUV: usize, const G: usize>(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        first: u32,
        rows: &mut [[[f32; N]; G]],
    ) -> Result<(), GpuError> {
        check_groups::<f32, NU, NUV, G>(config)
            .map_err(|e| GpuError::Config(format!("weights per vehicle: {e}")))?;
        let block = self.model.vehicles();
        let fits = self.options.launch == Launch::PerVehicle
            && block
                .as_ref()
                .is_some_and(|b| b.vehicles == G && b.nuv == NUV);
        if !fits {
            return Err(GpuError::Config(format!(
                "weights per vehicle need the per-vehicle launch of {G} vehicles of {NUV} \
                 controls (the engine: {:?}, {:?} vehicles)",
                self.options.launch,
                block.as_ref().map(|b| (b.vehicles, b.nuv))
            )));
        }
        if rows.is_empty() {
            return Ok(());
        }
        let end = first as usize + rows.len();
        self.record_groups = true;
        let ran = self.run_first(config, x0, t0, plan, iteration, end);
        self.record_groups = false;
        ran?;
        // Vehicle g's row i of rollout k at `costs[((g + 1) N + i) K + k]`, after the team's.
        let bytes = self.ctx.read_buffer(
            &self.bufs.costs,
            (end * N * 4) as u64,
            (end * N * G * 4) as u64,
        )?;
        let shares: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        for (j, row) in rows.iter_mut().enumerate() {
            let k = first as usize + j;
            for (g, r) in row.iter_mut().enumerate() {
                for (i, dst) in r.iter_mut().enumerate() {
                    *dst = shares
                        .get((g * N + i) * end + k)
                        .copied()
                        .unwrap_or(f32::NAN);
                }
            }
        }
        Ok(())
    }

    /// One iteration of the update per vehicle: the shares of every rollout from the device
    /// ([`sample_group_cost_to_go`](Self::sample_group_cost_to_go)), each vehicle's
    /// temperature ([`group_temperatures`](mppi_core::update::groups::group_temperatures)) and the update of each vehicle's channels on the
    /// host.
    ///
    /// # Errors
    /// As [`sample_group_cost_to_go`](Self::sample_group_cost_to_go).
    pub fn improve_groups<const NUV: usize, const G: usize>(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &mut Plan<f32, NU, N>,
        iteration: u64,
        buffers: &mut GroupBuffers<N, G>,
    ) -> Result<UpdateStatus<f32>, GpuError> {
        buffers.resize(config.rollouts() as usize);
        self.sample_group_cost_to_go::<NUV, G>(
            config,
            x0,
            t0,
            plan,
            iteration,
            0,
            &mut buffers.rows,
        )?;
        Ok(buffers.update::<NU, NUV>(&Workers::global(), config, plan, iteration))
    }
}
