//! The update per vehicle of a team ([`mppi_core::update::groups`]) on the GPU engine: the
//! per-vehicle launch writes each vehicle's share of every step's cost beside the team's (the
//! shares it sums in workgroup memory anyway), and the update passes run once per vehicle on
//! its own rows: a temperature fitted to its totals, its own slots and weights, its own
//! channels moved (`update.wgsl`, `CFG_GROUPS == 2`). One submission and the usual small
//! readback, as the joint update.
//!
//! [`sample_group_cost_to_go`](GpuEngine::sample_group_cost_to_go) is the sampler: the shares
//! themselves, `K x M x N` costs, for an update elsewhere (the split API's
//! [`accumulate_group_costs`](mppi_core::update::groups::accumulate_group_costs), which
//! regenerates the perturbations from the seed).

use mppi_core::nalgebra::SVector;
use mppi_core::update::groups::check_groups;
use mppi_core::{Config, Plan, RolloutEngine, UpdateStatus};

use super::{GpuEngine, GroupsMode, Launch};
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
        self.check_group_launch::<NUV, G>(config)?;
        if rows.is_empty() {
            return Ok(());
        }
        let end = first as usize + rows.len();
        self.run_first(config, x0, t0, plan, iteration, end, GroupsMode::Record)?;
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

    /// One iteration of the update per vehicle on the device: the rollouts with each
    /// vehicle's share, each vehicle's temperature (fitted to its own totals under an adaptive
    /// temperature), its weights from its own cost-to-go and its channels moved by them, as
    /// [`GroupedAccumulator::apply`](mppi_core::update::groups::GroupedAccumulator::apply): a
    /// degenerate vehicle keeps its channels while the others move, and the status is the
    /// worst vehicle's.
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
    ) -> Result<UpdateStatus<f32>, GpuError> {
        self.check_group_launch::<NUV, G>(config)?;
        self.run(config, x0, t0, plan, iteration, GroupsMode::Update)?;
        self.read_update(config, plan, true)
    }

    /// Refuses weights per vehicle unless the launch is per vehicle with `G` vehicles of `NUV`
    /// controls and `Sigma_u` does not couple two vehicles.
    fn check_group_launch<const NUV: usize, const G: usize>(
        &self,
        config: &Config<f32, NU>,
    ) -> Result<(), GpuError> {
        check_groups::<f32, NU, NUV, G>(config)
            .map_err(|e| GpuError::Config(format!("weights per vehicle: {e}")))?;
        let block = self.model.vehicles();
        let fits = self.options.launch == Launch::PerVehicle
            && block
                .as_ref()
                .is_some_and(|b| b.vehicles == G && b.nuv == NUV);
        if fits {
            return Ok(());
        }
        Err(GpuError::Config(format!(
            "weights per vehicle need the per-vehicle launch of {G} vehicles of {NUV} \
             controls (the engine: {:?}, {:?} vehicles)",
            self.options.launch,
            block.as_ref().map(|b| (b.vehicles, b.nuv))
        )))
    }
}

/// A [`GpuEngine`] whose iteration weighs each of its `G` vehicles of `NUV` controls by its own
/// share ([`GpuEngine::improve_groups`]), as a [`RolloutEngine`]: what
/// [`Mppi::step`](mppi_core::Mppi::step) drives.
#[derive(Debug)]
pub struct PerVehicleWeights<
    'e,
    M,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const NUV: usize,
    const G: usize,
> {
    engine: &'e mut GpuEngine<M, NX, NU, N>,
}

impl<'e, M, const NX: usize, const NU: usize, const N: usize, const NUV: usize, const G: usize>
    PerVehicleWeights<'e, M, NX, NU, N, NUV, G>
{
    /// `engine` with weights per vehicle (refused at the first iteration unless its launch is
    /// per vehicle with `G` vehicles of `NUV` controls).
    pub fn new(engine: &'e mut GpuEngine<M, NX, NU, N>) -> Self {
        Self { engine }
    }
}

impl<M, const NX: usize, const NU: usize, const N: usize, const NUV: usize, const G: usize>
    RolloutEngine<f32, NX, NU, N> for PerVehicleWeights<'_, M, NX, NU, N, NUV, G>
where
    M: GpuModel<NX, NU>,
{
    type Error = GpuError;

    fn improve(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &mut Plan<f32, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<f32>, GpuError> {
        self.engine
            .improve_groups::<NUV, G>(config, x0, t0, plan, iteration)
    }
}
