//! The SIMD CPU engine behind [`SimEngine`]: `mppi-host-gpu`'s [`BatchEngine`] (blocks of `f32`
//! lanes on every core, the widest instruction set the CPU has) running a scenario's plant,
//! through the same f64 <-> f32 bridge as the GPU engine.
//!
//! A scenario whose model is a plant hands the GPU path the plant's generated WGSL
//! ([`WgslPlant`]). The SIMD engine runs the same plant on its lanes ([`PlantModel`]), so
//! `--engine batch` needs nothing the GPU path does not have already. The scenario's `sync`
//! mirrors the host cost's time-varying parts (a goal, a moving forest) into a copy of the
//! `WgslPlant` before each iteration; when it changed something, the engine's plant becomes the
//! copy's. A caller with a plant of its own (the comparisons' teams) builds a [`BatchAdapter`]
//! with a sync on the plant directly.
//!
//! An unoptimised build keeps a block's states and temporaries on the worker threads' stacks:
//! for a quadrotor team (144 states) that is more than std's 2 MiB default, so set
//! `RUST_MIN_STACK` (this workspace's `.cargo/config.toml` sets 16 MiB) or build optimised. A GPU model that is not a plant is refused with
//! the reason.

use mppi_core::plant::{Plant, PlantModel, TeamPlant};
use mppi_core::update::groups::check_groups;
use mppi_core::{Config, MppiParams, ParamError, Plan, RolloutEngine, UpdateStatus};
use mppi_host_gpu::cpu::BatchEngine;
use mppi_host_gpu::cpu::groups::GroupBuffers;
use mppi_host_gpu::gpu::WgslPlant;
use nalgebra::SVector;

use super::narrow::Narrowed;
use super::{BoxedEngine, EngineError, SimEngine};

/// How a scenario's GPU model runs on the SIMD CPU engine.
pub trait SimdSupport<C, const NX: usize, const NU: usize, const N: usize>: Sized {
    /// The SIMD engine for this model with the host's cost `cost` and its `sync`, sized for
    /// `params`. The default refuses: the SIMD engine runs plants only.
    fn simd_engine<'a>(
        self,
        sync: fn(&C, &mut Self) -> bool,
        cost: C,
        params: &MppiParams<f64, NU>,
    ) -> Result<BoxedEngine<'a, C, NX, NU, N>, EngineError>
    where
        Self: 'a,
        C: 'a,
    {
        let _ = (sync, cost, params);
        Err(EngineError(
            "the SIMD CPU engine runs plants, and this model is not one yet; use --engine cpu"
                .into(),
        ))
    }
}

impl<P, C, const NX: usize, const NU: usize, const N: usize> SimdSupport<C, NX, NU, N>
    for WgslPlant<P>
where
    P: Plant<NX, NU> + Clone + Sync,
{
    fn simd_engine<'a>(
        self,
        sync: fn(&C, &mut Self) -> bool,
        cost: C,
        params: &MppiParams<f64, NU>,
    ) -> Result<BoxedEngine<'a, C, NX, NU, N>, EngineError>
    where
        Self: 'a,
        C: 'a,
    {
        // The scenario's sync works on a copy of the mirror, kept (and its plant handed to the
        // engine) only when it changed something, as the GPU adapter does.
        let plant = self.plant().clone();
        let mut mirror = self;
        let sync = move |c: &C, plant: &mut P| {
            let mut next = mirror.clone();
            let changed = sync(c, &mut next);
            if changed {
                *plant = next.plant().clone();
                mirror = next;
            }
            changed
        };
        Ok(Box::new(BatchAdapter::new(plant, cost, sync, params)?))
    }
}

/// The sync of a [`BatchAdapter`]: copies what changed in the host's cost into the plant, and
/// says whether it changed anything.
pub type PlantSync<'a, C, P> = Box<dyn FnMut(&C, &mut P) -> bool + 'a>;

/// The SIMD CPU engine for plant `P` with the host's f64 cost `C` (whatever the scenario's hook
/// changes between iterations: a goal, the clock of a moving forest).
pub struct BatchAdapter<'a, P, C, const NX: usize, const NU: usize, const N: usize> {
    engine: BatchEngine<PlantModel<P>, NU, N>,
    cost: C,
    sync: PlantSync<'a, C, P>,
    narrowed: Narrowed<NU, N>,
}

impl<'a, P, C, const NX: usize, const NU: usize, const N: usize> BatchAdapter<'a, P, C, NX, NU, N>
where
    P: Plant<NX, NU> + Sync,
{
    /// The engine on rayon's global pool for `plant`, synced from `cost` first, sized for
    /// `params`.
    pub fn new(
        mut plant: P,
        cost: C,
        sync: impl FnMut(&C, &mut P) -> bool + 'a,
        params: &MppiParams<f64, NU>,
    ) -> Result<Self, EngineError> {
        let narrowed = Narrowed::new(params)?;
        let mut sync: PlantSync<'a, C, P> = Box::new(sync);
        sync(&cost, &mut plant);
        Ok(Self {
            engine: BatchEngine::new(PlantModel(plant)),
            cost,
            sync,
            narrowed,
        })
    }

    /// The wrapped engine.
    pub fn batch(&self) -> &BatchEngine<PlantModel<P>, NU, N> {
        &self.engine
    }
}

impl<P, C, const NX: usize, const NU: usize, const N: usize> RolloutEngine<f64, NX, NU, N>
    for BatchAdapter<'_, P, C, NX, NU, N>
where
    P: Plant<NX, NU> + Sync,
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
        (self.sync)(&self.cost, &mut self.engine.model_mut().0);
        self.narrowed.improve(
            &mut self.engine,
            config,
            x0,
            t0,
            plan,
            iteration,
            |never| match never {},
        )
    }
}

impl<P, C, const NX: usize, const NU: usize, const N: usize> SimEngine<C, NX, NU, N>
    for BatchAdapter<'_, P, C, NX, NU, N>
where
    P: Plant<NX, NU> + Sync,
{
    fn name(&self) -> &'static str {
        "batch"
    }
    fn cost_mut(&mut self) -> &mut C {
        &mut self.cost
    }
}

/// The SIMD CPU engine with weights per vehicle for a team plant of `G` vehicles of `NXV`
/// states and `NUV` controls ([`BatchEngine::improve_groups`]): each vehicle's channels
/// weighed by its own share of the rollouts' cost (`[controller] weights = "per-vehicle"`).
pub struct GroupAdapter<
    'a,
    P,
    C,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
> {
    engine: BatchEngine<PlantModel<P>, NU, N>,
    cost: C,
    sync: PlantSync<'a, C, P>,
    narrowed: Narrowed<NU, N>,
    buffers: GroupBuffers<N, G>,
}

impl<
    'a,
    P,
    C,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
> GroupAdapter<'a, P, C, NX, NU, N, G, NXV, NUV>
where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    /// As [`BatchAdapter::new`], refused (naming the field) when `params` cannot be split by
    /// vehicle ([`check_groups`]).
    pub fn new(
        mut plant: P,
        cost: C,
        sync: impl FnMut(&C, &mut P) -> bool + 'a,
        params: &MppiParams<f64, NU>,
    ) -> Result<Self, EngineError> {
        let mut narrowed = Narrowed::new(params)?;
        check_groups::<f32, NU, NUV, G>(narrowed.config(params)?)
            .map_err(|e| EngineError(format!("weights per vehicle: {e}")))?;
        if P::VEHICLES != G {
            return Err(EngineError(format!(
                "weights per vehicle: the plant has {} vehicles, the engine {G}",
                P::VEHICLES
            )));
        }
        let mut sync: PlantSync<'a, C, P> = Box::new(sync);
        sync(&cost, &mut plant);
        Ok(Self {
            engine: BatchEngine::new(PlantModel(plant)),
            cost,
            sync,
            narrowed,
            buffers: GroupBuffers::default(),
        })
    }
}

/// The `f32` iteration of a [`GroupAdapter`], for the f64 bridge.
struct Grouped<
    'e,
    P,
    const NU: usize,
    const N: usize,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
> {
    engine: &'e mut BatchEngine<PlantModel<P>, NU, N>,
    buffers: &'e mut GroupBuffers<N, G>,
}

impl<
    P,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
> RolloutEngine<f32, NX, NU, N> for Grouped<'_, P, NU, N, G, NXV, NUV>
where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    type Error = ParamError;

    fn improve(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &mut Plan<f32, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<f32>, ParamError> {
        self.engine
            .improve_groups::<NX, NXV, NUV, G>(config, x0, t0, plan, iteration, self.buffers)
    }
}

impl<
    P,
    C,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
> RolloutEngine<f64, NX, NU, N> for GroupAdapter<'_, P, C, NX, NU, N, G, NXV, NUV>
where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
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
        (self.sync)(&self.cost, &mut self.engine.model_mut().0);
        let mut shaped = Grouped::<P, NU, N, G, NXV, NUV> {
            engine: &mut self.engine,
            buffers: &mut self.buffers,
        };
        self.narrowed
            .improve(&mut shaped, config, x0, t0, plan, iteration, |e| {
                EngineError(format!("weights per vehicle: {e}"))
            })
    }
}

impl<
    P,
    C,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
> SimEngine<C, NX, NU, N> for GroupAdapter<'_, P, C, NX, NU, N, G, NXV, NUV>
where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    fn name(&self) -> &'static str {
        "batch, weights per vehicle"
    }
    fn cost_mut(&mut self) -> &mut C {
        &mut self.cost
    }
}
