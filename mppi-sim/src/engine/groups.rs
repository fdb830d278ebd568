//! Weights per vehicle on the scalar engines (`[controller] weights = "per-vehicle"` with
//! `engine = "reference"` or `"cpu"`): a team plant in `f64`, each vehicle's channels weighed by
//! its own share of the rollouts' cost ([`mppi_core::update::groups`]).
//!
//! The reference engine is the core's heap-free [`improve_groups`], one rollout after another;
//! the threaded one is [`ThreadedTeamEngine`], the same rollouts in chunks over the cores. The
//! SIMD engine's counterpart is [`GroupAdapter`](super::batch::GroupAdapter).

use mppi_core::plant::{PlantModel, TeamPlant, improve_groups};
use mppi_core::update::groups::check_groups;
use mppi_core::{Config, MppiParams, Plan, RolloutEngine, UpdateStatus};
use mppi_host_gpu::cpu::ThreadedTeamEngine;
use nalgebra::SVector;

use super::batch::PlantSync;
use super::{EngineError, SimEngine};

/// Where the rollouts of a [`ScalarGroupAdapter`] run.
enum Runner<P, const N: usize, const G: usize> {
    /// One after another: the core's [`improve_groups`] with its buffers.
    Reference {
        model: PlantModel<P>,
        rows: Vec<[[f64; N]; G]>,
        scratch: Vec<f64>,
    },
    /// In chunks over the cores.
    Threaded(ThreadedTeamEngine<P, f64, N, G>),
}

impl<P, const N: usize, const G: usize> Runner<P, N, G> {
    fn plant_mut(&mut self) -> &mut P {
        match self {
            Self::Reference { model, .. } => &mut model.0,
            Self::Threaded(engine) => engine.plant_mut(),
        }
    }
}

/// A scalar engine with weights per vehicle for a team plant of `G` vehicles of `NXV` states
/// and `NUV` controls, in `f64`, with the host's cost `C` and a sync of the plant from it.
pub struct ScalarGroupAdapter<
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
    runner: Runner<P, N, G>,
    cost: C,
    sync: PlantSync<'a, C, P>,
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
> ScalarGroupAdapter<'a, P, C, NX, NU, N, G, NXV, NUV>
where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    /// The reference (`threaded = false`) or threaded engine for `plant`, synced from `cost`
    /// first; refused (naming the field) when `params` cannot be split by vehicle
    /// ([`check_groups`]) or the plant is not `G` vehicles.
    pub fn new(
        mut plant: P,
        cost: C,
        sync: impl FnMut(&C, &mut P) -> bool + 'a,
        params: &MppiParams<f64, NU>,
        threaded: bool,
    ) -> Result<Self, EngineError> {
        let config = params.validate(N).map_err(|e| EngineError(e.to_string()))?;
        check_groups::<f64, NU, NUV, G>(&config)
            .map_err(|e| EngineError(format!("weights per vehicle: {e}")))?;
        if P::VEHICLES != G {
            return Err(EngineError(format!(
                "weights per vehicle: the plant has {} vehicles, the engine {G}",
                P::VEHICLES
            )));
        }
        let mut sync: PlantSync<'a, C, P> = Box::new(sync);
        sync(&cost, &mut plant);
        let runner = if threaded {
            Runner::Threaded(ThreadedTeamEngine::new(plant))
        } else {
            Runner::Reference {
                model: PlantModel(plant),
                rows: Vec::new(),
                scratch: Vec::new(),
            }
        };
        Ok(Self { runner, cost, sync })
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
> RolloutEngine<f64, NX, NU, N> for ScalarGroupAdapter<'_, P, C, NX, NU, N, G, NXV, NUV>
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
        (self.sync)(&self.cost, self.runner.plant_mut());
        let status = match &mut self.runner {
            Runner::Reference {
                model,
                rows,
                scratch,
            } => {
                let k = config.rollouts() as usize;
                rows.resize(k, [[0.0; N]; G]);
                scratch.resize(k, 0.0);
                improve_groups::<P, f64, NX, NU, NXV, NUV, G, N>(
                    model, config, x0, t0, plan, iteration, rows, scratch,
                )
            }
            Runner::Threaded(engine) => {
                engine.improve_groups::<NX, NU, NXV, NUV>(config, x0, t0, plan, iteration)
            }
        };
        status.map_err(|e| EngineError(format!("weights per vehicle: {e}")))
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
> SimEngine<C, NX, NU, N> for ScalarGroupAdapter<'_, P, C, NX, NU, N, G, NXV, NUV>
where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    fn name(&self) -> &'static str {
        match self.runner {
            Runner::Reference { .. } => "cpu-reference, weights per vehicle",
            Runner::Threaded(_) => "cpu-threaded, weights per vehicle",
        }
    }
    fn cost_mut(&mut self) -> &mut C {
        &mut self.cost
    }
}
