//! What the host reads back besides the plan: the totals of a range of rollouts (the
//! engine's [`Sampler`]), and every rollout's cost-to-go and perturbations (tests and
//! diagnostics).

use mppi_core::{Config, Plan, Sampler, nalgebra::SVector};

use super::{GpuEngine, GroupsMode};
use crate::gpu::{GpuError, GpuModel};

/// The per-rollout data of the last iteration, read back for tests and diagnostics.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutData {
    /// Rollouts `K`.
    pub rollouts: usize,
    /// `cost_to_go[k * N + i] = S~_{i,k}` (`[k * N]` is the total cost).
    pub cost_to_go: Vec<f32>,
    /// `perturbations[(k * N + i) * NU + j]`: the clamped `du` of rollout `k`, step `i`,
    /// channel `j`.
    pub perturbations: Vec<f32>,
}

impl<M, const NX: usize, const NU: usize, const N: usize> GpuEngine<M, NX, NU, N>
where
    M: GpuModel<NX, NU>,
{
    /// Reads back the last iteration's per-rollout cost-to-go and perturbations (slow: for
    /// tests and diagnostics, not the control loop).
    pub fn read_rollouts(&self) -> Result<RolloutData, GpuError> {
        let k = self.last_k as usize;
        let costs: Vec<f32> = bytemuck::pod_collect_to_vec(&self.ctx.read_buffer(
            &self.bufs.costs,
            0,
            (k * N * 4).max(4) as u64,
        )?);
        let dus: Vec<f32> = bytemuck::pod_collect_to_vec(&self.ctx.read_buffer(
            &self.bufs.dus,
            0,
            (k * N * NU * 4).max(4) as u64,
        )?);
        let mut cost_to_go = vec![0.0; k * N];
        let mut perturbations = vec![0.0; k * N * NU];
        for kk in 0..k {
            for i in 0..N {
                cost_to_go[kk * N + i] = costs[i * k + kk];
                for j in 0..NU {
                    perturbations[(kk * N + i) * NU + j] = dus[(i * NU + j) * k + kk];
                }
            }
        }
        Ok(RolloutData {
            rollouts: k,
            cost_to_go,
            perturbations,
        })
    }
}

impl<M, const NX: usize, const NU: usize, const N: usize> Sampler<f32, NX, NU, N>
    for GpuEngine<M, NX, NU, N>
where
    M: GpuModel<NX, NU>,
{
    type Error = GpuError;

    /// Runs rollouts `0 .. first + costs.len()` on the device and reads back the totals of the
    /// range asked for (the rollouts before `first` are computed and not read; the offload host
    /// asks from 0).
    fn sample_totals(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        first: u32,
        costs: &mut [f32],
    ) -> Result<(), GpuError> {
        if costs.is_empty() {
            return Ok(());
        }
        let end = first as usize + costs.len();
        self.run_first(config, x0, t0, plan, iteration, end, GroupsMode::Joint)?;
        // Row 0 of the cost-to-go, `costs[0 * K + k]`, is each rollout's total.
        let bytes = self.ctx.read_buffer(
            &self.bufs.costs,
            u64::from(first) * 4,
            (costs.len() * 4) as u64,
        )?;
        let totals: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        for (out, c) in costs.iter_mut().zip(totals) {
            *out = c;
        }
        Ok(())
    }

    /// Runs rollouts `0 .. first + rows.len()` and reads back the cost-to-go of the range.
    fn sample_cost_to_go(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        first: u32,
        rows: &mut [[f32; N]],
    ) -> Result<(), GpuError> {
        if rows.is_empty() {
            return Ok(());
        }
        let end = first as usize + rows.len();
        self.run_first(config, x0, t0, plan, iteration, end, GroupsMode::Joint)?;
        // Step-major on the device: `costs[i * K + k]`.
        let bytes = self
            .ctx
            .read_buffer(&self.bufs.costs, 0, (end * N * 4) as u64)?;
        let costs: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        for (j, row) in rows.iter_mut().enumerate() {
            let k = first as usize + j;
            for (i, dst) in row.iter_mut().enumerate() {
                *dst = costs.get(i * end + k).copied().unwrap_or(f32::NAN);
            }
        }
        Ok(())
    }
}

impl<M, const NX: usize, const NU: usize, const N: usize> GpuEngine<M, NX, NU, N>
where
    M: GpuModel<NX, NU>,
{
    /// Runs the first `end` rollouts of `iteration` on the device (`config` with `end`
    /// rollouts), the vehicles' shares as `mode` says.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn run_first(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        end: usize,
        mode: GroupsMode,
    ) -> Result<(), GpuError> {
        let mut params = *config.params();
        params.rollouts = end;
        let cfg = params
            .validate(N)
            .map_err(|e| GpuError::Config(format!("sampling rollouts 0..{end}: {e}")))?;
        self.run(&cfg, x0, t0, plan, iteration, mode)
    }
}
