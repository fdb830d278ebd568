//! The wgpu engine behind [`SimEngine`]: an f64 <-> f32 adapter.
//!
//! The simulator's controller is f64; the GPU engine is f32. At each iteration the state, the
//! start time and the plan are rounded to f32 and the improved plan and status widened back,
//! through the bridge the SIMD CPU engine shares (`engine/narrow.rs`). The f64 cost stays on
//! the host: the scenario's hook may change it between iterations (a new goal), and the
//! scenario's `sync` copies what changed into the GPU model's parameters before the next
//! iteration ([`forest`] has the forest scenes' mapping and syncs).

pub mod forest;
pub mod groups;

use mppi_core::{Config, MppiParams, Plan, RolloutEngine, UpdateStatus};
use mppi_host_gpu::gpu::{GpuContext, GpuEngine, GpuEngineOptions, GpuModel, Launch};
use nalgebra::SVector;

use super::narrow::Narrowed;
pub use super::narrow::params_f32;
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

impl<M, C> GpuSupport<M, C> {
    /// The stand-in of a run on a scalar engine, which does not build the plant.
    pub fn not_built() -> Self {
        Self::Missing("a plant (not built for a scalar engine)".into())
    }
}

/// The GPU engine for model `M` with the host's f64 cost `C`.
pub struct GpuAdapter<M, C, const NX: usize, const NU: usize, const N: usize> {
    engine: GpuEngine<M, NX, NU, N>,
    cost: C,
    sync: fn(&C, &mut M) -> bool,
    narrowed: Narrowed<NU, N>,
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
        let mut narrowed = Narrowed::new(params)?;
        sync(&cost, &mut model);
        let options = GpuEngineOptions {
            launch,
            ..GpuEngineOptions::default()
        };
        let engine = GpuEngine::new(ctx, model, narrowed.config(params)?, options)
            .map_err(|e| EngineError(e.to_string()))?;
        Ok(Self {
            engine,
            cost,
            sync,
            narrowed,
        })
    }

    /// The wrapped GPU engine.
    pub fn gpu(&self) -> &GpuEngine<M, NX, NU, N> {
        &self.engine
    }
}

/// Runs a scenario's `sync` on a copy of the engine's model and uploads the copy when it changed
/// something.
fn sync_model<M, C, const NX: usize, const NU: usize, const N: usize>(
    engine: &mut GpuEngine<M, NX, NU, N>,
    cost: &C,
    sync: fn(&C, &mut M) -> bool,
) -> Result<(), EngineError>
where
    M: GpuModel<NX, NU> + Clone,
{
    let mut model = engine.model().clone();
    if sync(cost, &mut model) {
        engine
            .set_model(model)
            .map_err(|e| EngineError(e.to_string()))?;
    }
    Ok(())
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
        sync_model(&mut self.engine, &self.cost, self.sync)?;
        self.narrowed
            .improve(&mut self.engine, config, x0, t0, plan, iteration, |e| {
                EngineError(e.to_string())
            })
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
