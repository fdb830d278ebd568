//! The wgpu engine behind [`SimEngine`]: an f64 <-> f32 adapter.
//!
//! The simulator's controller is f64; the GPU engine is f32. At each iteration the state, the
//! start time and the plan are rounded to f32 and the improved plan and status widened back.
//! The f32 [`Config`] is cached and rebuilt only when the f64 parameters change (e.g. `nu` set
//! between iterations). The f64 cost stays on the host: the scenario's hook may change it
//! between iterations (a new goal), and the scenario's `sync` copies what changed into the GPU
//! model's parameters before the next iteration ([`forest`] has the forest scenes' mapping
//! and syncs).

pub mod forest;

use mppi_core::{Config, MppiParams, Plan, RolloutEngine, UpdateStatus};
use mppi_host_gpu::gpu::{GpuContext, GpuEngine, GpuEngineOptions, GpuModel, Launch};
use nalgebra::SVector;

use super::{EngineError, SimEngine};

/// How a scenario runs on the GPU engine.
pub enum GpuSupport<M, C> {
    /// The GPU model mirroring the scenario's model and cost.
    Supported {
        /// The model with its parameters filled from the scenario's.
        model: M,
        /// Copies the host cost's time-varying parts (goals) into the model; `true` when it
        /// changed something (the parameters are then uploaded).
        sync: fn(&C, &mut M) -> bool,
        /// Invocation layout (teams: per vehicle).
        launch: Launch,
    },
    /// The GPU engine lacks this feature the scenario uses (e.g. "moving obstacles").
    Missing(String),
}

/// The f64 parameters rounded to f32.
pub fn params_f32<const NU: usize>(p: &MppiParams<f64, NU>) -> MppiParams<f32, NU> {
    MppiParams {
        lambda: p.lambda as f32,
        nu: p.nu as f32,
        dt: p.dt as f32,
        rollouts: p.rollouts,
        noise_cov: p.noise_cov.cast::<f32>(),
        u_min: p.u_min.cast::<f32>(),
        u_max: p.u_max.cast::<f32>(),
        u_init: p.u_init.cast::<f32>(),
        weighting: p.weighting,
        temperature: p.temperature.map(|v| v as f32),
        control_rate_weight: p.control_rate_weight as f32,
        noise_correlation: p.noise_correlation as f32,
        seed: p.seed,
    }
}

fn validate<const NU: usize>(
    p: &MppiParams<f64, NU>,
    n: usize,
) -> Result<Config<f32, NU>, EngineError> {
    params_f32(p)
        .validate(n)
        .map_err(|e| EngineError(format!("the parameters rounded to f32 are invalid: {e}")))
}

/// The GPU engine for model `M` with the host's f64 cost `C`.
pub struct GpuAdapter<M, C, const NX: usize, const NU: usize, const N: usize> {
    engine: GpuEngine<M, NX, NU, N>,
    cost: C,
    sync: fn(&C, &mut M) -> bool,
    cached: (MppiParams<f64, NU>, Config<f32, NU>),
    plan: Plan<f32, NU, N>,
}

impl<M, C, const NX: usize, const NU: usize, const N: usize> GpuAdapter<M, C, NX, NU, N>
where
    M: GpuModel<NX, NU> + Clone,
{
    /// Builds the GPU engine on `ctx`, sized for `params` (rollouts, horizon `N`).
    pub fn new(
        ctx: &GpuContext,
        mut model: M,
        cost: C,
        sync: fn(&C, &mut M) -> bool,
        launch: Launch,
        params: &MppiParams<f64, NU>,
    ) -> Result<Self, EngineError> {
        let config = validate(params, N)?;
        sync(&cost, &mut model);
        let options = GpuEngineOptions {
            launch,
            ..GpuEngineOptions::default()
        };
        let engine =
            GpuEngine::new(ctx, model, &config, options).map_err(|e| EngineError(e.to_string()))?;
        Ok(Self {
            engine,
            cost,
            sync,
            cached: (*params, config),
            plan: Plan::filled(SVector::zeros()),
        })
    }

    /// The wrapped GPU engine.
    pub fn gpu(&self) -> &GpuEngine<M, NX, NU, N> {
        &self.engine
    }
}

fn widen(s: UpdateStatus<f32>) -> UpdateStatus<f64> {
    UpdateStatus {
        min_cost: f64::from(s.min_cost),
        mean_cost: f64::from(s.mean_cost),
        effective_samples: f64::from(s.effective_samples),
        rollouts: s.rollouts,
        non_finite: s.non_finite,
        degenerate: s.degenerate,
        temperature: f64::from(s.temperature),
    }
}

impl<M, C, const NX: usize, const NU: usize, const N: usize> RolloutEngine<f64, NX, NU, N>
    for GpuAdapter<M, C, NX, NU, N>
where
    M: GpuModel<NX, NU> + Clone,
{
    type Error = EngineError;

    fn improve(
        &mut self,
        config: &Config<f64, NU>,
        x0: &SVector<f64, NX>,
        t0: f64,
        plan: &mut Plan<f64, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<f64>, EngineError> {
        if self.cached.0 != *config.params() {
            self.cached = (*config.params(), validate(config.params(), N)?);
        }
        let mut model = self.engine.model().clone();
        if (self.sync)(&self.cost, &mut model) {
            self.engine
                .set_model(model)
                .map_err(|e| EngineError(e.to_string()))?;
        }
        for (d, s) in self.plan.iter_mut().zip(plan.iter()) {
            *d = s.cast::<f32>();
        }
        let x = x0.cast::<f32>();
        let status = self
            .engine
            .improve(&self.cached.1, &x, t0 as f32, &mut self.plan, iteration)
            .map_err(|e| EngineError(e.to_string()))?;
        // Only a successful iteration touches the caller's plan. The device clamped to the
        // bounds rounded to f32, which can lie an f32 ulp outside the f64 ones (0.6 rounds up to
        // 0.600000024): clamp again in f64, or a saturated plan is inadmissible to the
        // controller and every update is dropped as degenerate.
        let p = config.params();
        for (d, s) in plan.iter_mut().zip(self.plan.iter()) {
            *d = s.cast::<f64>();
            for ((v, lo), hi) in d.iter_mut().zip(p.u_min.iter()).zip(p.u_max.iter()) {
                // Comparisons, not `max`/`min`, so a non-finite entry stays visible.
                *v = if *v > *hi {
                    *hi
                } else if *v < *lo {
                    *lo
                } else {
                    *v
                };
            }
        }
        Ok(widen(status))
    }
}

impl<M, C, const NX: usize, const NU: usize, const N: usize> SimEngine<C, NX, NU, N>
    for GpuAdapter<M, C, NX, NU, N>
where
    M: GpuModel<NX, NU> + Clone,
{
    fn name(&self) -> &'static str {
        "gpu"
    }
    fn cost_mut(&mut self) -> &mut C {
        &mut self.cost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_round_to_f32_field_by_field() {
        let mut p = MppiParams::<f64, 2>::isotropic(0.3, 50.0, 0.02, 100, 0.1);
        p.u_min = SVector::<f64, 2>::new(-1.5, f64::NEG_INFINITY);
        p.seed = 9;
        let q = params_f32(&p);
        assert_eq!(q.lambda, 0.3f32);
        assert_eq!(q.nu, 50.0f32);
        assert_eq!(q.dt, 0.02f32);
        assert_eq!(q.rollouts, 100);
        assert_eq!(q.noise_cov[(1, 1)], (0.1f64 * 0.1) as f32);
        assert_eq!(q.u_min[1], f32::NEG_INFINITY);
        assert_eq!(q.seed, 9);
        assert!(q.validate(10).is_ok());
    }
}
