//! The GPU engine with weights per vehicle for a team (`[controller] weights = "per-vehicle"`,
//! `engine = "gpu"`): the per-vehicle launch writes each vehicle's share of the rollouts' cost,
//! and the device fits each vehicle's temperature and updates its channels
//! ([`GpuEngine::improve_groups`]), through the f64 <-> f32 bridge of
//! [`GpuAdapter`](super::GpuAdapter).

use mppi_core::{Config, MppiParams, Plan, RolloutEngine, UpdateStatus};
use mppi_host_gpu::gpu::{
    GpuContext, GpuEngine, GpuEngineOptions, GpuModel, Launch, PerVehicleWeights,
};
use nalgebra::SVector;

use crate::engine::narrow::Narrowed;
use crate::engine::{EngineError, SimEngine};

/// The GPU engine for team model `M` of `G` vehicles of `NUV` controls with the host's f64 cost
/// `C`, each vehicle weighed by its own share.
pub struct GpuGroupAdapter<
    M,
    C,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const G: usize,
    const NUV: usize,
> {
    engine: GpuEngine<M, NX, NU, N>,
    cost: C,
    sync: fn(&C, &mut M) -> bool,
    narrowed: Narrowed<NU, N>,
}

impl<M, C, const NX: usize, const NU: usize, const N: usize, const G: usize, const NUV: usize>
    GpuGroupAdapter<M, C, NX, NU, N, G, NUV>
where
    M: GpuModel<NX, NU> + Clone,
{
    /// The per-vehicle GPU engine on `ctx`, sized for `params`; refused (naming the field) when
    /// `params` cannot be split by vehicle or the model has no per-vehicle layout of `G`
    /// vehicles.
    pub fn new(
        ctx: &GpuContext,
        mut model: M,
        cost: C,
        sync: fn(&C, &mut M) -> bool,
        params: &MppiParams<f64, NU>,
    ) -> Result<Self, EngineError> {
        let mut narrowed = Narrowed::new(params)?;
        let config = *narrowed.config(params)?;
        mppi_core::update::groups::check_groups::<f32, NU, NUV, G>(&config)
            .map_err(|e| EngineError(format!("weights per vehicle: {e}")))?;
        match model.vehicles() {
            Some(b) if b.vehicles == G && b.nuv == NUV => {}
            other => {
                return Err(EngineError(format!(
                    "weights per vehicle: the GPU model has {:?} vehicles of controls, the \
                     engine {G} of {NUV}",
                    other.map(|b| (b.vehicles, b.nuv))
                )));
            }
        }
        sync(&cost, &mut model);
        let options = GpuEngineOptions {
            launch: Launch::PerVehicle,
            ..GpuEngineOptions::default()
        };
        let engine =
            GpuEngine::new(ctx, model, &config, options).map_err(|e| EngineError(e.to_string()))?;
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

impl<M, C, const NX: usize, const NU: usize, const N: usize, const G: usize, const NUV: usize>
    RolloutEngine<f64, NX, NU, N> for GpuGroupAdapter<M, C, NX, NU, N, G, NUV>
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
        super::sync_model(&mut self.engine, &self.cost, self.sync)?;
        let mut shaped = PerVehicleWeights::<M, NX, NU, N, NUV, G>::new(&mut self.engine);
        self.narrowed
            .improve(&mut shaped, config, x0, t0, plan, iteration, |e| {
                EngineError(format!("weights per vehicle: {e}"))
            })
    }
}

impl<M, C, const NX: usize, const NU: usize, const N: usize, const G: usize, const NUV: usize>
    SimEngine<C, NX, NU, N> for GpuGroupAdapter<M, C, NX, NU, N, G, NUV>
where
    M: GpuModel<NX, NU> + Clone,
{
    fn name(&self) -> &'static str {
        "gpu, weights per vehicle"
    }
    fn cost_mut(&mut self) -> &mut C {
        &mut self.cost
    }
}
