//! The controller the closed loop drives: [`Controller`], one tick per control period.
//!
//! MPPI on any rollout engine ([`MppiController`]) and MPC-DDP
//! ([`DdpController`](crate::ddp::DdpController)) implement it, so
//! [`run_episode`](super::run_episode) is the one closed loop of the crate: the scenarios, the
//! sweeps and the comparisons of Figs. 3-10 all run through it.

use mppi_core::{Mppi, RolloutEngine, UpdateStatus};
use nalgebra::SVector;

use super::{MAX_ITERATIONS, SettingsError, optimise};
use crate::smoothing::PlanSmoother;

/// What one control tick produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tick<const NU: usize> {
    /// The control held over the period.
    pub control: SVector<f64, NU>,
    /// The importance-weighted update's report (MPPI's last pass); `None` for a controller
    /// without one (MPC-DDP).
    pub status: Option<UpdateStatus<f64>>,
}

/// A receding-horizon controller: from the measured state, the control to hold for one period.
pub trait Controller<const NX: usize, const NU: usize> {
    /// Why a tick could not run (a lost GPU device, a solver's bad input).
    type Error;

    /// The control period \[s\]: the closed loop holds each control this long.
    fn period(&self) -> f64;

    /// One optimisation from `x` at time `t` that acts on nothing (a warm-up before the first
    /// period). The default does nothing.
    fn warm_up(&mut self, x: &SVector<f64, NX>, t: f64) -> Result<(), Self::Error> {
        let _ = (x, t);
        Ok(())
    }

    /// One control period from the measured state `x` at time `t`: optimise, return the control
    /// to hold, and shift the plan for the next period.
    fn tick(&mut self, x: &SVector<f64, NX>, t: f64) -> Result<Tick<NU>, Self::Error>;
}

/// What MPPI does in one tick: its optimisation passes, each on fresh noise
/// ([`Mppi::improve_pass`]), then the optional smoothing of the plan before its first control is
/// executed. A controller's setting, not the closed loop's: MPC-DDP has its own iterations.
#[derive(Clone, Debug, PartialEq)]
pub struct Passes {
    iterations: usize,
    smoothing: Option<PlanSmoother>,
}

/// One pass, no smoothing: the paper's Algorithm 1.
static ALGORITHM_1: Passes = Passes {
    iterations: 1,
    smoothing: None,
};

impl Default for Passes {
    /// One pass, no smoothing: the paper's Algorithm 1.
    fn default() -> Self {
        ALGORITHM_1.clone()
    }
}

impl Passes {
    /// `iterations` passes per tick, in `1..=`[`MAX_ITERATIONS`], then `smoothing` of the plan
    /// (none: no smoothing). The error names the field `iterations`.
    pub fn new(iterations: usize, smoothing: Option<PlanSmoother>) -> Result<Self, SettingsError> {
        if !(1..=MAX_ITERATIONS).contains(&iterations) {
            return Err(SettingsError {
                field: "iterations",
                message: format!("{iterations}: allowed 1..={MAX_ITERATIONS}"),
            });
        }
        Ok(Self {
            iterations,
            smoothing,
        })
    }

    /// The optimisation passes per tick.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// The smoothing of the plan after the passes.
    pub fn smoothing(&self) -> Option<&PlanSmoother> {
        self.smoothing.as_ref()
    }
}

/// MPPI on a rollout engine: its [`Passes`] per tick (each with its own noise,
/// [`Mppi::improve_pass`]), the optional Savitzky-Golay smoothing of the plan, then the plan's
/// first control ([`Mppi::advance`]).
///
/// It borrows the controller and the engine, so the caller keeps both after the episode (the
/// engine's name and notes for a report); the hook of [`run_episode`](super::run_episode)
/// reaches the engine's cost through [`engine`](Self::engine).
#[derive(Debug)]
pub struct MppiController<'a, E: ?Sized, const NX: usize, const NU: usize, const N: usize> {
    /// The controller: its parameters, plan and iteration count.
    pub mppi: &'a mut Mppi<f64, NX, NU, N>,
    /// The engine that performs its rollouts.
    pub engine: &'a mut E,
    passes: &'a Passes,
}

impl<'a, E, const NX: usize, const NU: usize, const N: usize> MppiController<'a, E, NX, NU, N>
where
    E: RolloutEngine<f64, NX, NU, N> + ?Sized,
{
    /// One pass per tick, no smoothing: the paper's Algorithm 1.
    pub fn new(mppi: &'a mut Mppi<f64, NX, NU, N>, engine: &'a mut E) -> Self {
        Self {
            mppi,
            engine,
            passes: &ALGORITHM_1,
        }
    }

    /// The passes and smoothing of each tick.
    pub fn with_passes(mut self, passes: &'a Passes) -> Self {
        self.passes = passes;
        self
    }

    /// The optimisation passes per tick.
    pub fn passes(&self) -> usize {
        self.passes.iterations
    }
}

impl<E, const NX: usize, const NU: usize, const N: usize> Controller<NX, NU>
    for MppiController<'_, E, NX, NU, N>
where
    E: RolloutEngine<f64, NX, NU, N> + ?Sized,
{
    type Error = E::Error;

    fn period(&self) -> f64 {
        self.mppi.config().params().dt
    }

    fn warm_up(&mut self, x: &SVector<f64, NX>, t: f64) -> Result<(), E::Error> {
        self.mppi.improve(self.engine, x, t).map(drop)
    }

    fn tick(&mut self, x: &SVector<f64, NX>, t: f64) -> Result<Tick<NU>, E::Error> {
        let p = self.passes;
        let status = optimise(self.mppi, self.engine, x, t, p.iterations, p.smoothing())?;
        Ok(Tick {
            control: self.mppi.advance(),
            status: Some(status),
        })
    }
}
