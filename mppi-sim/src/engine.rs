//! Rollout engines by name (`std`): the `--engine cpu|gpu|auto` flag of the CLI.
//!
//! [`make_engine`] is the one place that maps a name to an engine. Today `cpu` (and `auto`) is
//! the core's single-threaded [`ReferenceEngine`]; `gpu` reports that no GPU engine is built in.
//! The GPU engine of `mppi-host-gpu` plugs in here: add a branch that constructs it and wraps it
//! in a type implementing [`SimEngine`].

use std::fmt;
use std::str::FromStr;

use mppi_core::{Config, Cost, Dynamics, Plan, ReferenceEngine, RolloutEngine, UpdateStatus};
use nalgebra::SVector;

/// Which engine to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EngineKind {
    /// The core's single-threaded reference engine.
    Cpu,
    /// A GPU engine (not built in yet).
    Gpu,
    /// The best available: a GPU engine if one works, else `Cpu`.
    #[default]
    Auto,
}

impl EngineKind {
    /// The name used on the command line and in TOML.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Gpu => "gpu",
            Self::Auto => "auto",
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
            other => Err(EngineError(format!(
                "unknown engine `{other}` (expected cpu, gpu or auto)"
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
    /// The engine's name, for summaries (`"cpu-reference"`, ...).
    fn name(&self) -> &'static str;
    /// The cost the rollouts use (e.g. to set the rollout start time of moving obstacles).
    fn cost_mut(&mut self) -> &mut C;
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
        match self.0.improve(config, x0, t0, plan, iteration) {
            Ok(status) => Ok(status),
            Err(never) => match never {},
        }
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

/// A boxed engine for model `D` and cost `C`.
pub type BoxedEngine<'a, C, const NX: usize, const NU: usize, const N: usize> =
    Box<dyn SimEngine<C, NX, NU, N> + 'a>;

/// Builds the engine `kind` names for `dynamics` and `cost`.
pub fn make_engine<'a, D, C, const NX: usize, const NU: usize, const N: usize>(
    kind: EngineKind,
    dynamics: D,
    cost: C,
) -> Result<BoxedEngine<'a, C, NX, NU, N>, EngineError>
where
    D: Dynamics<f64, NX, NU> + 'a,
    C: Cost<f64, NX> + 'a,
{
    match kind {
        EngineKind::Cpu | EngineKind::Auto => {
            Ok(Box::new(CpuEngine(ReferenceEngine::new(dynamics, cost))))
        }
        EngineKind::Gpu => Err(EngineError(
            "no GPU engine is built into mppi-sim yet (use --engine cpu or auto)".into(),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costs::cartpole::CartPoleCost;
    use crate::models::cartpole::CartPoleVelocity;
    use mppi_core::MppiParams;

    #[test]
    fn names_parse_and_gpu_is_refused_for_now() {
        for k in [EngineKind::Cpu, EngineKind::Gpu, EngineKind::Auto] {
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
        assert!(make_engine::<_, _, 4, 1, 10>(EngineKind::Gpu, m, c).is_err());
    }

    #[test]
    fn boxed_cpu_engine_matches_the_reference_engine() {
        let m = CartPoleVelocity::<f64>::default();
        let c = CartPoleCost::<f64>::default();
        let cfg = MppiParams::<f64, 1>::isotropic(1e-4, 100.0, 0.02, 32, 0.01)
            .validate(10)
            .unwrap();
        let x0 = SVector::<f64, 4>::new(0.0, 0.3, 0.0, 0.0);
        let mut a = Plan::<f64, 1, 10>::filled(SVector::zeros());
        let mut b = a;
        let mut boxed = make_engine::<_, _, 4, 1, 10>(EngineKind::Auto, m, c).unwrap();
        assert_eq!(boxed.name(), "cpu-reference");
        boxed.improve(&cfg, &x0, 0.0, &mut a, 3).unwrap();
        let mut reference = ReferenceEngine::<_, _, f64, 1, 10>::new(m, c);
        match reference.improve(&cfg, &x0, 0.0, &mut b, 3) {
            Ok(_) => {}
            Err(never) => match never {},
        }
        assert_eq!(a, b);
        boxed.cost_mut().angle = 1.0;
    }
}
