//! What happens when an engine fails mid-run (`--on-engine-error`, issue 8): `stop` ends the
//! episode with the error (the simulator names the step and time, the CLI exits non-zero);
//! `fallback` swaps in the CPU engine, with the same cost, and retries the failed iteration.

use std::fmt;
use std::str::FromStr;

use mppi_core::{Config, Plan, RolloutEngine, UpdateStatus};
use nalgebra::SVector;

use super::{BoxedEngine, EngineError, SimEngine};

/// The engine-failure policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ErrorPolicy {
    /// Stop the episode with the error.
    #[default]
    Stop,
    /// Continue on the CPU engine.
    Fallback,
}

impl ErrorPolicy {
    /// The name used on the command line and in TOML.
    pub fn name(self) -> &'static str {
        match self {
            Self::Stop => "stop",
            Self::Fallback => "fallback",
        }
    }
}

impl FromStr for ErrorPolicy {
    type Err = EngineError;
    fn from_str(s: &str) -> Result<Self, EngineError> {
        match s {
            "stop" => Ok(Self::Stop),
            "fallback" => Ok(Self::Fallback),
            other => Err(EngineError(format!(
                "unknown engine-error policy `{other}` (expected stop or fallback)"
            ))),
        }
    }
}

impl fmt::Display for ErrorPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Builds the replacement engine from the failed engine's cost.
pub type MakeFallback<'a, C, const NX: usize, const NU: usize, const N: usize> =
    Box<dyn FnOnce(C) -> BoxedEngine<'a, C, NX, NU, N> + 'a>;

/// An engine that, on its first error, switches to a fallback engine and retries the iteration.
pub struct FallbackEngine<'a, C, const NX: usize, const NU: usize, const N: usize> {
    current: BoxedEngine<'a, C, NX, NU, N>,
    make_fallback: Option<MakeFallback<'a, C, NX, NU, N>>,
    note: Option<String>,
    calls: u64,
}

impl<'a, C: Clone, const NX: usize, const NU: usize, const N: usize>
    FallbackEngine<'a, C, NX, NU, N>
{
    /// `primary`, replaced by `make_fallback(cost)` on its first error.
    pub fn new(
        primary: BoxedEngine<'a, C, NX, NU, N>,
        make_fallback: MakeFallback<'a, C, NX, NU, N>,
    ) -> Self {
        Self {
            current: primary,
            make_fallback: Some(make_fallback),
            note: None,
            calls: 0,
        }
    }
}

impl<C: Clone, const NX: usize, const NU: usize, const N: usize> RolloutEngine<f64, NX, NU, N>
    for FallbackEngine<'_, C, NX, NU, N>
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
        self.calls += 1;
        match self.current.improve(config, x0, t0, plan, iteration) {
            Ok(s) => Ok(s),
            Err(e) => {
                let Some(make) = self.make_fallback.take() else {
                    return Err(e);
                };
                let failed = self.current.name();
                let replacement = make(self.current.cost_mut().clone());
                let note = format!(
                    "{failed} failed on iteration call {} (t = {t0:.2} s): {e}; continued on {}",
                    self.calls,
                    replacement.name()
                );
                eprintln!("warning: {note}");
                self.note = Some(note);
                self.current = replacement;
                self.current.improve(config, x0, t0, plan, iteration)
            }
        }
    }
}

impl<C: Clone, const NX: usize, const NU: usize, const N: usize> SimEngine<C, NX, NU, N>
    for FallbackEngine<'_, C, NX, NU, N>
{
    fn name(&self) -> &'static str {
        self.current.name()
    }
    fn cost_mut(&mut self) -> &mut C {
        self.current.cost_mut()
    }
    fn note(&self) -> Option<String> {
        self.note.clone().or_else(|| self.current.note())
    }
}
