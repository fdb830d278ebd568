//! Rollout engines by name (`std`): the `--engine cpu|gpu|auto|reference|batch` flag of the CLI
//! and the `--on-engine-error stop|fallback` policy.
//!
//! [`make_engine`] is the one place that maps a name to an engine:
//! - `cpu`: the threaded CPU engine of `mppi-host-gpu` (f64, all cores);
//! - `gpu`: the wgpu engine on any adapter (software ones included) through the f64 <-> f32
//!   adapter of [`gpu`]; refused, naming the feature, where the GPU model lacks one the
//!   scenario uses;
//! - `auto`: a hardware GPU if present (and the scenario is supported there), else `cpu`;
//! - `reference`: the core's single-threaded [`ReferenceEngine`];
//! - `batch`: the SIMD CPU engine (`f32` lanes, all cores) running the scenario's plant through
//!   the same f64 <-> f32 bridge as the GPU ([`batch`]); refused for a model that is not a plant.
//!
//! The engine actually built and why is in [`Built::describe`].

pub mod batch;
pub mod fallback;
pub mod gpu;
pub mod groups;
mod narrow;

use std::fmt;
use std::str::FromStr;

use mppi_core::{
    Config, Cost, Dynamics, MppiParams, Plan, ReferenceEngine, RolloutEngine, UpdateStatus,
};
use mppi_host_gpu::cpu::{Isa, ThreadedEngine, Workers};
use mppi_host_gpu::gpu::GpuModel;
use mppi_host_gpu::select::{self, Selection, select_engine};
use nalgebra::SVector;

pub use batch::{BatchAdapter, SimdSupport};
pub use fallback::{ErrorPolicy, FallbackEngine};
pub use gpu::{GpuAdapter, GpuSupport};

/// Which engine to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EngineKind {
    /// The threaded CPU engine (all cores).
    Cpu,
    /// The wgpu engine on any adapter.
    Gpu,
    /// A hardware GPU if one works for the scenario, else `Cpu`.
    #[default]
    Auto,
    /// The core's single-threaded reference engine.
    Reference,
    /// The SIMD CPU engine (`f32` lanes, all cores), for scenarios whose model is a plant.
    Batch,
}

impl EngineKind {
    /// The name used on the command line and in TOML.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Gpu => "gpu",
            Self::Auto => "auto",
            Self::Reference => "reference",
            Self::Batch => "batch",
        }
    }
}

impl FromStr for EngineKind {
    type Err = EngineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cpu" => Ok(Self::Cpu),
            "gpu" => Ok(Self::Gpu),
            "auto" => Ok(Self::Auto),
            "reference" => Ok(Self::Reference),
            "batch" => Ok(Self::Batch),
            other => Err(EngineError(format!(
                "unknown engine `{other}` (expected cpu, gpu, auto, reference or batch)"
            ))),
        }
    }
}

impl fmt::Display for EngineKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An engine could not be built or an iteration failed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EngineError(pub String);

impl fmt::Display for EngineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for EngineError {}

/// A rollout engine the simulator can drive: the core's [`RolloutEngine`] with a uniform error
/// type, plus access to the cost so time-varying scenes can be updated between iterations.
pub trait SimEngine<C, const NX: usize, const NU: usize, const N: usize>:
    RolloutEngine<f64, NX, NU, N, Error = EngineError>
{
    /// The engine's name, for summaries (`"cpu-threaded"`, `"gpu"`, ...).
    fn name(&self) -> &'static str;
    /// The cost the rollouts use (e.g. to set the rollout start time of moving obstacles).
    fn cost_mut(&mut self) -> &mut C;
    /// What happened to the engine during the run worth a line in the summary (a fallback).
    fn note(&self) -> Option<String> {
        None
    }
}

fn infallible<T>(r: Result<T, core::convert::Infallible>) -> T {
    match r {
        Ok(v) => v,
        Err(never) => match never {},
    }
}

/// The core's reference engine behind [`SimEngine`].
#[derive(Clone, Debug)]
pub struct CpuEngine<D, C, const NU: usize, const N: usize>(
    /// The wrapped engine.
    pub ReferenceEngine<D, C, f64, NU, N>,
);

impl<D, C, const NX: usize, const NU: usize, const N: usize> RolloutEngine<f64, NX, NU, N>
    for CpuEngine<D, C, NU, N>
where
    D: Dynamics<f64, NX, NU>,
    C: Cost<f64, NX>,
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
        Ok(infallible(self.0.improve(config, x0, t0, plan, iteration)))
    }
}

impl<D, C, const NX: usize, const NU: usize, const N: usize> SimEngine<C, NX, NU, N>
    for CpuEngine<D, C, NU, N>
where
    D: Dynamics<f64, NX, NU>,
    C: Cost<f64, NX>,
{
    fn name(&self) -> &'static str {
        "cpu-reference"
    }
    fn cost_mut(&mut self) -> &mut C {
        self.0.cost_mut()
    }
}

/// The threaded CPU engine (f64, rayon's global pool) behind [`SimEngine`].
#[derive(Debug)]
pub struct ThreadedCpuEngine<D, C, const NU: usize, const N: usize>(
    /// The wrapped engine.
    pub ThreadedEngine<D, C, f64, NU, N>,
);

impl<D, C, const NX: usize, const NU: usize, const N: usize> RolloutEngine<f64, NX, NU, N>
    for ThreadedCpuEngine<D, C, NU, N>
where
    D: Dynamics<f64, NX, NU> + Sync,
    C: Cost<f64, NX> + Sync,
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
        Ok(infallible(self.0.improve(config, x0, t0, plan, iteration)))
    }
}

impl<D, C, const NX: usize, const NU: usize, const N: usize> SimEngine<C, NX, NU, N>
    for ThreadedCpuEngine<D, C, NU, N>
where
    D: Dynamics<f64, NX, NU> + Sync,
    C: Cost<f64, NX> + Sync,
{
    fn name(&self) -> &'static str {
        "cpu-threaded"
    }
    fn cost_mut(&mut self) -> &mut C {
        self.0.cost_mut()
    }
}

/// A boxed engine for cost `C`.
pub type BoxedEngine<'a, C, const NX: usize, const NU: usize, const N: usize> =
    Box<dyn SimEngine<C, NX, NU, N> + 'a>;

/// An engine and the line saying which one it is and why.
pub struct Built<'a, C, const NX: usize, const NU: usize, const N: usize> {
    /// The engine.
    pub engine: BoxedEngine<'a, C, NX, NU, N>,
    /// `engine: ... (why)`, for stdout and the summary.
    pub describe: String,
}

/// The threaded CPU engine, boxed.
pub fn cpu_engine<'a, D, C, const NX: usize, const NU: usize, const N: usize>(
    dynamics: D,
    cost: C,
) -> BoxedEngine<'a, C, NX, NU, N>
where
    D: Dynamics<f64, NX, NU> + Sync + Send + 'a,
    C: Cost<f64, NX> + Sync + Send + 'a,
{
    Box::new(ThreadedCpuEngine(ThreadedEngine::new(dynamics, cost)))
}

/// Builds the engine `kind` names for `dynamics` and `cost` under `params` (validated for
/// horizon `N` by the caller's controller). `gpu` says how the scenario runs on the GPU, or
/// which feature the GPU engine lacks for it.
pub fn make_engine<'a, D, C, M, const NX: usize, const NU: usize, const N: usize>(
    kind: EngineKind,
    dynamics: D,
    cost: C,
    params: &MppiParams<f64, NU>,
    gpu: GpuSupport<M, C>,
) -> Result<Built<'a, C, NX, NU, N>, EngineError>
where
    D: Dynamics<f64, NX, NU> + Sync + Send + 'a,
    C: Cost<f64, NX> + Clone + Sync + Send + 'a,
    M: GpuModel<NX, NU> + SimdSupport<C, NX, NU, N> + Clone + 'a,
{
    let cpu = |dynamics, cost, why: String| Built {
        engine: cpu_engine(dynamics, cost),
        describe: format!("engine: cpu ({why})"),
    };
    match kind {
        EngineKind::Reference => Ok(Built {
            engine: Box::new(CpuEngine(ReferenceEngine::new(dynamics, cost))),
            describe: "engine: cpu-reference (asked for with --engine reference)".into(),
        }),
        EngineKind::Cpu => Ok(cpu(dynamics, cost, "asked for with --engine cpu".into())),
        EngineKind::Batch => {
            let (model, sync) = match gpu {
                GpuSupport::Missing(feature) => {
                    return Err(EngineError(format!(
                        "--engine batch: the SIMD CPU engine does not support {feature}; \
                         use --engine cpu"
                    )));
                }
                GpuSupport::Supported { model, sync, .. } => (model, sync),
            };
            let engine = model
                .simd_engine(sync, cost, params)
                .map_err(|e| EngineError(format!("--engine batch: {}", e.0)))?;
            Ok(Built {
                engine,
                describe: format!(
                    "engine: batch (SIMD CPU, f32 lanes, {} on {} threads; asked for with \
                     --engine batch)",
                    Isa::from_env_or_detect().name(),
                    Workers::global().threads()
                ),
            })
        }
        EngineKind::Gpu => {
            let (model, sync, launch) = match gpu {
                GpuSupport::Missing(feature) => {
                    return Err(EngineError(format!(
                        "--engine gpu: the GPU engine does not support {feature}; \
                         use --engine cpu"
                    )));
                }
                GpuSupport::Supported {
                    model,
                    sync,
                    launch,
                } => (model, sync, launch),
            };
            let selection = select_engine(select::DeviceChoice::Gpu)
                .map_err(|e| EngineError(format!("--engine gpu: {e}")))?;
            let Selection::Gpu(ctx) = &selection else {
                return Err(EngineError("--engine gpu: no GPU was selected".into()));
            };
            let engine = GpuAdapter::<M, C, NX, NU, N>::new(ctx, model, cost, sync, launch, params)
                .map_err(|e| EngineError(format!("--engine gpu: {e}")))?;
            Ok(Built {
                engine: Box::new(engine),
                describe: selection.describe(),
            })
        }
        EngineKind::Auto => {
            let (model, sync, launch) = match gpu {
                GpuSupport::Missing(feature) => {
                    return Ok(cpu(
                        dynamics,
                        cost,
                        format!("auto: the GPU engine does not support {feature}"),
                    ));
                }
                GpuSupport::Supported {
                    model,
                    sync,
                    launch,
                } => (model, sync, launch),
            };
            // `auto` never errs: only a hardware adapter is tried, and any failure is the CPU.
            let selection = match select_engine(select::DeviceChoice::Auto) {
                Ok(s) => s,
                Err(e) => return Ok(cpu(dynamics, cost, format!("auto: {e}"))),
            };
            match &selection {
                Selection::Cpu { reason } => Ok(cpu(dynamics, cost, reason.clone())),
                Selection::Gpu(ctx) => {
                    match GpuAdapter::<M, C, NX, NU, N>::new(
                        ctx,
                        model,
                        cost.clone(),
                        sync,
                        launch,
                        params,
                    ) {
                        Ok(engine) => Ok(Built {
                            engine: Box::new(engine),
                            describe: format!("{} (auto: hardware GPU)", selection.describe()),
                        }),
                        Err(e) => Ok(cpu(
                            dynamics,
                            cost,
                            format!(
                                "auto: the GPU engine on {} failed to build: {e}",
                                ctx.adapter_description()
                            ),
                        )),
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costs::cartpole::CartPoleCost;
    use crate::models::cartpole::CartPoleVelocity;
    use mppi_host_gpu::gpu::WgslPlant;
    type CartPole = WgslPlant<crate::models::swing_up::CartPoleSwingUp>;

    fn params() -> MppiParams<f64, 1> {
        MppiParams::<f64, 1>::isotropic(1e-4, 100.0, 0.02, 32, 0.01)
    }

    #[test]
    fn names_parse_and_a_missing_gpu_feature_is_refused_or_falls_back() {
        for k in [
            EngineKind::Cpu,
            EngineKind::Gpu,
            EngineKind::Auto,
            EngineKind::Reference,
        ] {
            assert_eq!(k.name().parse::<EngineKind>().unwrap(), k);
        }
        assert!(
            "tpu"
                .parse::<EngineKind>()
                .unwrap_err()
                .to_string()
                .contains("tpu")
        );
        let m = CartPoleVelocity::<f64>::default();
        let c = CartPoleCost::<f64>::default();
        let missing =
            || GpuSupport::<CartPole, CartPoleCost<f64>>::Missing("moving obstacles".into());
        let err = make_engine::<_, _, _, 4, 1, 10>(EngineKind::Gpu, m, c, &params(), missing())
            .err()
            .unwrap();
        assert!(err.0.contains("moving obstacles"), "{err}");
        let auto =
            make_engine::<_, _, _, 4, 1, 10>(EngineKind::Auto, m, c, &params(), missing()).unwrap();
        assert_eq!(auto.engine.name(), "cpu-threaded");
        assert!(
            auto.describe.contains("moving obstacles"),
            "{}",
            auto.describe
        );
    }

    #[test]
    fn cpu_engines_match_the_reference_engine() {
        let m = CartPoleVelocity::<f64>::default();
        let c = CartPoleCost::<f64>::default();
        let cfg = params().validate(10).unwrap();
        let x0 = SVector::<f64, 4>::new(0.0, 0.3, 0.0, 0.0);
        let mut reference = ReferenceEngine::<_, _, f64, 1, 10>::new(m, c);
        let mut want = Plan::<f64, 1, 10>::filled(SVector::zeros());
        infallible(reference.improve(&cfg, &x0, 0.0, &mut want, 3));
        for (kind, name) in [
            (EngineKind::Cpu, "cpu-threaded"),
            (EngineKind::Reference, "cpu-reference"),
        ] {
            let mut built = make_engine::<_, _, CartPole, 4, 1, 10>(
                kind,
                m,
                c,
                &params(),
                GpuSupport::Missing("-".into()),
            )
            .unwrap();
            assert_eq!(built.engine.name(), name);
            let mut got = Plan::<f64, 1, 10>::filled(SVector::zeros());
            built.engine.improve(&cfg, &x0, 0.0, &mut got, 3).unwrap();
            // K = 32 <= one chunk: the threaded engine equals the reference bit for bit.
            assert_eq!(got, want, "{name}");
            built.engine.cost_mut().angle = 1.0;
        }
    }
}
