//! The shader source: the engine's fixed WGSL (noise, rollout loop, update) around the model's,
//! with the sizes, the buffer layout and the weight cutoff written into its header.

use super::{CFG_HEAD, GpuEngine, GpuEngineOptions, Launch, Layout, STEP_HEAD};
use crate::gpu::noise::NOISE_WGSL;
use crate::gpu::{GpuContext, GpuError, GpuModel};

impl<M, const NX: usize, const NU: usize, const N: usize> GpuEngine<M, NX, NU, N>
where
    M: GpuModel<NX, NU>,
{
    /// The shader source, and how many rollouts one rollout workgroup covers.
    pub(super) fn source(
        model: &M,
        l: &Layout,
        options: GpuEngineOptions,
        reduce_wg: u32,
        lim: &wgpu::Limits,
    ) -> Result<(String, u32), GpuError> {
        let max_inv = lim
            .max_compute_invocations_per_workgroup
            .min(lim.max_compute_workgroup_size_x);
        let mut head = format!(
            "const NX: u32 = {NX}u;\nconst NU: u32 = {NU}u;\nconst N: u32 = {N}u;\n\
             const RWG: u32 = {reduce_wg}u;\nconst WEIGHT_CUTOFF: f32 = {cutoff:?};\n\
             const CFG_DT: u32 = 0u;\nconst CFG_INV_LAMBDA: u32 = 1u;\nconst CFG_SCALE: u32 = 2u;\n\
             const CFG_COEFF: u32 = 3u;\nconst CFG_K: u32 = 4u;\nconst CFG_WEIGHTING: u32 = 5u;\n\
             const CFG_RATE: u32 = 6u;\nconst CFG_CORR: u32 = 7u;\nconst CFG_CORR_B: u32 = 8u;\n\
             const CFG_CORR_INV_B2: u32 = 9u;\nconst CFG_HALF_INV_NU: u32 = 10u;\n\
             const CFG_ESS_TARGET: u32 = 11u;\nconst CFG_GROUPS: u32 = 12u;\n\
             const CFG_CHOL: u32 = {chol}u;\nconst CFG_R: u32 = {r}u;\nconst CFG_UMIN: u32 = {umin}u;\n\
             const CFG_UMAX: u32 = {umax}u;\nconst OFF_STEP: u32 = {step}u;\nconst OFF_X0: u32 = {x0}u;\n\
             const OFF_PLAN: u32 = {plan}u;\nconst W_SLOTS: u32 = 0u;\nconst W_MEAN: u32 = {wm}u;\n\
             const W_OUT: u32 = {wo}u;\nconst W_STATUS: u32 = {ws}u;\nconst W_TEMP: u32 = {wt}u;\n\
             const W_GMEAN: u32 = {wg}u;\nconst GROUPS: u32 = {groups}u;\nconst GROUP_NU: u32 = {gnu}u;\n",
            cutoff = mppi_core::update::weight_cutoff::<f32>(),
            chol = CFG_HEAD,
            r = CFG_HEAD + NU * NU,
            umin = CFG_HEAD + 2 * NU * NU,
            umax = CFG_HEAD + 2 * NU * NU + NU,
            step = l.off_step,
            x0 = l.off_step + STEP_HEAD,
            plan = l.off_step + STEP_HEAD + NX,
            wm = l.w_mean,
            wo = l.w_out,
            ws = l.w_out + N * NU,
            wt = l.w_temp,
            wg = l.w_gmean,
            groups = l.groups,
            gnu = NU / l.groups.max(1),
        );
        let common = include_str!("../wgsl/common.wgsl");
        let update = include_str!("../wgsl/update.wgsl");
        match options.launch {
            Launch::PerRollout => {
                let wg = options.workgroup_size;
                if wg == 0 || wg > max_inv {
                    return Err(GpuError::TooLarge {
                        what: "rollout workgroup size (0 is not allowed either)".into(),
                        needed: u64::from(wg),
                        limit: u64::from(max_inv),
                    });
                }
                head.push_str(&format!("const WG: u32 = {wg}u;\n"));
                let src = format!(
                    "{head}\n{NOISE_WGSL}\n{}\n{common}\n{}\n{update}",
                    model.wgsl(),
                    include_str!("../wgsl/rollout.wgsl")
                );
                Ok((src, wg))
            }
            Launch::PerVehicle => {
                let Some(b) = model.vehicles() else {
                    return Err(GpuError::Config(format!(
                        "model {} has no per-vehicle layout (GpuModel::vehicles)",
                        model.name()
                    )));
                };
                Self::check_block(&b)?;
                let m = b.vehicles as u32;
                if m > max_inv {
                    return Err(GpuError::TooLarge {
                        what: "vehicles per rollout (one invocation each, one workgroup)".into(),
                        needed: u64::from(m),
                        limit: u64::from(max_inv),
                    });
                }
                let rpw = (64 / m).max(1).min(max_inv / m);
                let wgb = rpw * m;
                let wg_bytes = u64::from(wgb) * (16 + 8);
                GpuContext::fits(
                    "per-vehicle workgroup memory (bytes)",
                    wg_bytes + u64::from(reduce_wg) * 12,
                    u64::from(lim.max_compute_workgroup_storage_size),
                )?;
                head.push_str(&format!(
                    "const M: u32 = {m}u;\nconst NXV: u32 = {}u;\nconst NUV: u32 = {}u;\n\
                     const RPW: u32 = {rpw}u;\nconst WGB: u32 = {wgb}u;\n",
                    b.nxv, b.nuv
                ));
                let src = format!(
                    "{head}\n{NOISE_WGSL}\n{}\n{common}\n{}\n{update}",
                    b.wgsl,
                    include_str!("../wgsl/rollout_block.wgsl")
                );
                Ok((src, rpw))
            }
        }
    }
}
