//! The configuration block: the words the shaders read (`CFG_*`), packed from a validated
//! [`Config`] and written only when they change, and the checks a configuration must pass on
//! this engine.

use mppi_core::{Config, Weighting};

use super::{GpuEngine, GpuError, GpuModel, GroupsMode, Launch};

impl<M, const NX: usize, const NU: usize, const N: usize> GpuEngine<M, NX, NU, N>
where
    M: GpuModel<NX, NU>,
{
    /// Packs `config` into the block's words; `true` when they differ from the last upload.
    pub(super) fn pack_config(&mut self, config: &Config<f32, NU>, mode: GroupsMode) -> bool {
        let p = config.params();
        let mut w = Vec::with_capacity(self.layout.cfg_len);
        w.extend([
            p.dt.to_bits(),
            (1.0 / config.weight_temperature()).to_bits(),
            config.sample_scale().to_bits(),
            config.exploration_coeff().to_bits(),
            config.rollouts(),
            u32::from(p.weighting == Weighting::Total),
            config.rate_coeff().to_bits(),
            config.colored().ou().a().to_bits(),
            config.colored().ou().b().to_bits(),
            config.colored().ou().inv_b2().to_bits(),
            config.colored().half_inv_nu().to_bits(),
            // The adaptive temperature's target ESS (0: none).
            config.ess_target().unwrap_or(0.0).to_bits(),
            // What the vehicles' shares are for (weights per vehicle).
            mode as u32,
        ]);
        let l = config.noise_chol();
        let r = config.control_weight();
        for m in [l, r] {
            for row in 0..NU {
                for col in 0..NU {
                    w.push(m[(row, col)].to_bits());
                }
            }
        }
        w.extend(p.u_min.iter().map(|v| finite_bound(*v).to_bits()));
        w.extend(p.u_max.iter().map(|v| finite_bound(*v).to_bits()));
        if w == self.cfg_words {
            return false;
        }
        self.cfg_words = w;
        true
    }

    /// Refuses a configuration this engine cannot run: another horizon, or (per-vehicle
    /// launch) noise or control weights that couple two vehicles.
    pub(super) fn check_config(&self, config: &Config<f32, NU>) -> Result<(), GpuError> {
        if config.horizon() != N {
            return Err(GpuError::Config(format!(
                "config validated for horizon {} but the engine's N is {N}",
                config.horizon()
            )));
        }
        if self.options.launch == Launch::PerVehicle
            && let Some(b) = self.model.vehicles()
        {
            // Each vehicle samples with its own block of L and is charged with its block of R.
            let (l, r) = (config.noise_chol(), config.control_weight());
            for row in 0..NU {
                for col in 0..NU {
                    if row / b.nuv != col / b.nuv && (l[(row, col)] != 0.0 || r[(row, col)] != 0.0)
                    {
                        return Err(GpuError::Config(format!(
                            "per-vehicle mode needs a block-diagonal noise_cov (one block per \
                             vehicle); entry ({row}, {col}) couples two vehicles"
                        )));
                    }
                }
            }
        }
        Ok(())
    }
}

/// Replaces infinite bounds by `+-f32::MAX`: the same clamp for every finite value, and no
/// infinities in the WGSL (which may assume there are none).
fn finite_bound(v: f32) -> f32 {
    v.clamp(-f32::MAX, f32::MAX)
}
