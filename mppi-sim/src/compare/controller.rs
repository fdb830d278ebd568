//! The MPPI controller of the comparisons, one definition for Figs. 3-5, 7-8 and 9-10: the
//! averaging controller's keys of their files (the paper's settings when they are absent;
//! [`mod@super::file`] reads them), built into the closed loop's [`MppiController`] on the chosen
//! engine.
//!
//! ```toml
//! engine = "cpu"           # or "reference" (the default); "batch" or "gpu" for Figs. 7-10
//!
//! [controller]
//! ess_fraction = 0.02      # adaptive temperature (none: lambda, the paper's)
//! smoothing_window = 15    # Savitzky-Golay of the plan after the passes (none: off)
//! smoothing_order = 2
//! noise_correlation = 0.0  # AR(1) time correlation of the exploration noise
//! control_rate_weight = 0.0
//! weights = "joint"        # or "per-vehicle" for the teams of Figs. 9-10 (any engine)
//!
//! [sim]
//! iterations = 1           # optimisation passes per tick
//! ```
//!
//! The keys mean what they mean in a scenario file (see `docs/averaging.md`).

use mppi_core::update::{EssTarget, Temperature};
use mppi_core::{Cost, Dynamics, Mppi, MppiParams, ReferenceEngine, RolloutEngine};
use serde::Deserialize;

use super::CompareError;
use crate::engine::batch::SimdSupport;
use crate::engine::gpu::GpuSupport;
use crate::engine::{BoxedEngine, CpuEngine, EngineKind, cpu_engine, make_engine};
use crate::sim::{MppiController, Passes};
use crate::smoothing::PlanSmoother;
use mppi_host_gpu::gpu::GpuModel;

/// The settings of the averaging controller (issue 12) that differ from the paper's: the file's
/// `engine`, its `[controller]` keys of the averaging controller and `[sim] iterations`. Every
/// default is the paper's.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerSettings {
    /// An adaptive temperature of the weights: each iteration, the one whose effective sample
    /// size is this fraction of `K` (none: `lambda`, the paper's).
    pub ess_fraction: Option<f64>,
    /// The engine: `reference` (the core's, single-threaded), `cpu` (threaded, the same
    /// rollouts), or for the quadrotors' plants `batch` (SIMD CPU, `f32`) and `gpu`.
    pub engine: String,
    /// Optimisation passes per control tick, in `[1, 64]`.
    pub iterations: usize,
    /// Savitzky-Golay smoothing of the plan after the passes: its window (none: off).
    pub smoothing_window: Option<usize>,
    /// The smoothing polynomial's order, below the window.
    pub smoothing_order: usize,
    /// The AR(1) time correlation `a` in `[0, 1)` of the exploration noise (0: white).
    pub noise_correlation: f64,
    /// The weight of the control-rate penalty `w dt |du/dt|^2` (0: none).
    pub control_rate_weight: f64,
    /// Whose cost weighs a team's controls: the team's (`joint`, the paper's), or each
    /// vehicle's own share for its own rotors (`per-vehicle`, `mppi_core::update::groups`).
    pub weights: Weights,
}

/// Whose cost weighs each control channel.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Weights {
    /// Every channel by the rollout's total (Eq. 34).
    #[default]
    Joint,
    /// Each vehicle's channels by its own share of the cost, at its own temperature.
    PerVehicle,
}

impl Default for ControllerSettings {
    fn default() -> Self {
        Self {
            ess_fraction: None,
            engine: "reference".into(),
            iterations: 1,
            smoothing_window: None,
            smoothing_order: 2,
            noise_correlation: 0.0,
            control_rate_weight: 0.0,
            weights: Weights::Joint,
        }
    }
}

impl ControllerSettings {
    /// The weights' temperature these settings ask for.
    pub fn temperature(&self) -> Temperature<f64> {
        match self.ess_fraction {
            Some(f) => Temperature::Adaptive(EssTarget::Fraction(f)),
            None => Temperature::Coupled,
        }
    }

    /// `params` with these settings' temperature, noise correlation and control-rate weight.
    pub fn apply<const NU: usize>(&self, mut params: MppiParams<f64, NU>) -> MppiParams<f64, NU> {
        params.temperature = self.temperature();
        params.noise_correlation = self.noise_correlation;
        params.control_rate_weight = self.control_rate_weight;
        params
    }

    /// The engine named by `engine`: [`EngineKind::Reference`], [`EngineKind::Cpu`] or, for
    /// the quadrotors of Figs. 7-10, [`EngineKind::Batch`] and [`EngineKind::Gpu`] (their
    /// plants; the race car of Figs. 3-5 has none here).
    pub fn engine_kind(&self) -> Result<EngineKind, CompareError> {
        match self.engine.parse::<EngineKind>() {
            Ok(
                kind @ (EngineKind::Reference
                | EngineKind::Cpu
                | EngineKind::Batch
                | EngineKind::Gpu),
            ) => Ok(kind),
            _ => Err(CompareError::Run(format!(
                "engine: `{}`: expected reference, cpu, batch or gpu",
                self.engine
            ))),
        }
    }

    /// The controller for `params` (with these settings applied), checked.
    pub fn build<const NX: usize, const NU: usize, const N: usize>(
        &self,
        params: MppiParams<f64, NU>,
    ) -> Result<MppiSetup<NX, NU, N>, CompareError> {
        let smoother = match self.smoothing_window {
            None => None,
            Some(w) => Some(
                PlanSmoother::new(w, self.smoothing_order)
                    .map_err(|e| CompareError::Run(format!("controller.smoothing_window: {e}")))?,
            ),
        };
        let passes = Passes::new(self.iterations, smoother)
            .map_err(|e| CompareError::Run(format!("sim.{e}")))?;
        let mppi = Mppi::new(self.apply(params))
            .map_err(|e| CompareError::Run(format!("controller: {e}")))?;
        let engine = self.engine_kind()?;
        Ok(MppiSetup {
            mppi,
            engine,
            passes,
            weights: self.weights,
        })
    }
}

/// An MPPI controller of the comparisons, checked: the core's controller, the engine to run it
/// on, its passes per tick and its smoothing.
#[derive(Clone, Debug)]
pub struct MppiSetup<const NX: usize, const NU: usize, const N: usize> {
    mppi: Mppi<f64, NX, NU, N>,
    engine: EngineKind,
    passes: Passes,
    weights: Weights,
}

impl<const NX: usize, const NU: usize, const N: usize> MppiSetup<NX, NU, N> {
    /// The engine these settings name.
    pub fn kind(&self) -> EngineKind {
        self.engine
    }

    /// Whose cost weighs each channel.
    pub fn weights(&self) -> Weights {
        self.weights
    }

    /// Refuses weights per vehicle, for an experiment of one vehicle (`what`).
    pub fn joint_only(&self, what: &str) -> Result<(), CompareError> {
        match self.weights {
            Weights::Joint => Ok(()),
            Weights::PerVehicle => Err(CompareError::Run(format!(
                "controller.weights = \"per-vehicle\" is for the teams of Figs. 9-10; {what} \
                 has one vehicle (use \"joint\")"
            ))),
        }
    }

    /// The parameters of the controller.
    pub fn params(&self) -> &MppiParams<f64, NU> {
        self.mppi.config().params()
    }

    /// The engine of these settings for `dynamics` and `cost`; `plant` is the model the SIMD
    /// CPU and GPU engines run ([`make_engine`]), or the reason they cannot.
    pub fn engine_with<'a, D, C, M>(
        &self,
        dynamics: D,
        cost: C,
        plant: GpuSupport<M, C>,
    ) -> Result<BoxedEngine<'a, C, NX, NU, N>, CompareError>
    where
        D: Dynamics<f64, NX, NU> + Sync + Send + 'a,
        C: Cost<f64, NX> + Clone + Sync + Send + 'a,
        M: GpuModel<NX, NU> + SimdSupport<C, NX, NU, N> + Clone + 'a,
    {
        match self.engine {
            EngineKind::Reference | EngineKind::Cpu => self.engine(dynamics, cost),
            kind => make_engine(kind, dynamics, cost, self.params(), plant)
                .map(|built| built.engine)
                .map_err(|e| CompareError::Run(format!("engine: {e}"))),
        }
    }

    /// The scalar engine of these settings for `dynamics` and `cost`; `batch` and `gpu` are
    /// refused here (they need a plant: [`engine_with`](Self::engine_with)).
    pub fn engine<'a, D, C>(
        &self,
        dynamics: D,
        cost: C,
    ) -> Result<BoxedEngine<'a, C, NX, NU, N>, CompareError>
    where
        D: Dynamics<f64, NX, NU> + Sync + Send + 'a,
        C: Cost<f64, NX> + Sync + Send + 'a,
    {
        match self.engine {
            EngineKind::Reference => Ok(Box::new(CpuEngine(ReferenceEngine::new(dynamics, cost)))),
            EngineKind::Cpu => Ok(cpu_engine(dynamics, cost)),
            other => Err(CompareError::Run(format!(
                "engine: `{other}` runs plants, and no plant was given for this \
                 model; expected reference or cpu"
            ))),
        }
    }

    /// The closed loop's controller: this MPPI on `engine`.
    pub fn controller<'a, E>(&'a mut self, engine: &'a mut E) -> MppiController<'a, E, NX, NU, N>
    where
        E: RolloutEngine<f64, NX, NU, N> + ?Sized,
    {
        MppiController::new(&mut self.mppi, engine).with_passes(&self.passes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compare::{Comparison, ComparisonFile};

    /// The controller settings of a race-car comparison file with `top` (top-level keys and
    /// sections) after its `comparison` key.
    fn race(top: &str) -> Result<ControllerSettings, CompareError> {
        match ComparisonFile::parse(&format!("comparison = \"fig3\"\n{top}\n"))?.settings {
            Comparison::Race(c) => Ok(c.controller),
            other => panic!("{other:?}"),
        }
    }

    /// [`race`] with `keys` in its `[controller]` table.
    fn table(keys: &str) -> Result<ControllerSettings, CompareError> {
        race(&format!("[controller]\n{keys}"))
    }

    #[test]
    fn the_table_sets_the_controller_and_its_absence_is_the_papers() {
        let paper = race("").unwrap();
        assert_eq!(paper, ControllerSettings::default());
        assert_eq!(paper.temperature(), Temperature::Coupled);
        let c = race(
            "engine = \"cpu\"\n[controller]\ness_fraction = 0.02\nsmoothing_window = 9\n\
             noise_correlation = 0.5\ncontrol_rate_weight = 0.1\n[sim]\niterations = 3",
        )
        .unwrap();
        assert_eq!((c.iterations, c.smoothing_window), (3, Some(9)));
        assert_eq!(
            c.temperature(),
            Temperature::Adaptive(EssTarget::Fraction(0.02))
        );
        assert_eq!(c.engine_kind().unwrap(), EngineKind::Cpu);
        let p = c.apply(MppiParams::<f64, 2>::isotropic(0.1, 1.0, 0.02, 100, 1.0));
        assert_eq!(
            (p.noise_correlation, p.control_rate_weight),
            (0.5, 0.1),
            "the settings reach the parameters"
        );
        assert!(c.build::<8, 2, 10>(p).is_ok());
    }

    #[test]
    fn weights_are_joint_unless_per_vehicle_is_asked_for() {
        assert_eq!(ControllerSettings::default().weights, Weights::Joint);
        let p = MppiParams::<f64, 2>::isotropic(0.1, 1.0, 0.02, 100, 1.0);
        for engine in ["reference", "cpu", "batch", "gpu"] {
            let c = race(&format!(
                "engine = \"{engine}\"\n[controller]\nweights = \"per-vehicle\""
            ))
            .unwrap();
            let setup = c.build::<8, 2, 10>(p).unwrap();
            assert_eq!(setup.weights(), Weights::PerVehicle, "{engine}");
            match setup.joint_only("the race car") {
                Err(CompareError::Run(m)) => assert!(m.contains("controller.weights"), "{m}"),
                other => panic!("{other:?}"),
            }
        }
        let joint = table("weights = \"joint\"").unwrap();
        assert!(
            joint
                .build::<8, 2, 10>(p)
                .unwrap()
                .joint_only("the race car")
                .is_ok()
        );
        let e = table("weights = \"each\"").unwrap_err().to_string();
        assert!(e.contains("per-vehicle"), "{e}");
    }

    #[test]
    fn bad_settings_name_their_key() {
        assert!(
            table("ess_fractoin = 0.1").is_err(),
            "unknown keys are refused"
        );
        let p = MppiParams::<f64, 2>::isotropic(0.1, 1.0, 0.02, 100, 1.0);
        for (table, key) in [
            ("engine = \"tpu\"", "engine"),
            ("engine = \"auto\"", "engine"),
            ("[sim]\niterations = 0", "sim.iterations"),
            ("[sim]\niterations = 65", "sim.iterations"),
            (
                "[controller]\nsmoothing_window = 4",
                "controller.smoothing_window",
            ),
            ("[controller]\nnoise_correlation = 1.0", "noise_correlation"),
            ("[controller]\ness_fraction = 1.5", "ess_fraction"),
        ] {
            let c = race(table).unwrap();
            match c.build::<8, 2, 40>(p) {
                Err(CompareError::Run(m)) => assert!(m.contains(key), "{table}: {m}"),
                other => panic!("{table}: {other:?}"),
            }
        }
    }
}
