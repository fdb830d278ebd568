//! Experiment files: every parameter of a run in TOML, mapped field for field onto
//! [`MppiParams`], [`SimSettings`] and the scenario's settings.
//!
//! A bad file is an error naming the field and the line: syntax errors, unknown fields and
//! wrong types come from `toml`/`serde` with the span of the offending value; semantic errors
//! (a negative `nu`, a wrong-length `noise_std`, ...) are located by their key in the file.

use std::fmt;
use std::path::{Path, PathBuf};

use mppi_core::params::lambda_from_control_weight;
use mppi_core::update::{EssTarget, Temperature};

use crate::smoothing::PlanSmoother;
use mppi_core::{MppiParams, Weighting};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use super::files::{FileError, TOML_LIMIT, read_text};
use super::limits::{available_memory, check_rollouts, check_sample_scale};
pub use super::sections::{ForestToml, OutputToml, TeamToml};
use crate::engine::{EngineKind, ErrorPolicy};
use crate::models::race_lap::RaceLapParams;
use crate::models::swing_up::SwingUpParams;
use crate::sim::{Passes, SimSettings, num};

/// A problem with an experiment file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConfigError {
    /// The file.
    pub path: PathBuf,
    /// 1-based line of the offending field, when known.
    pub line: Option<usize>,
    /// The dotted field name, when known (`controller.nu`).
    pub field: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(field) = &self.field {
            write!(f, ": field `{field}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ConfigError {}

impl From<FileError> for ConfigError {
    fn from(e: FileError) -> Self {
        Self {
            path: e.path,
            line: None,
            field: None,
            message: format!("cannot {}: {}", e.action, e.message),
        }
    }
}

/// The scenario an experiment runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    /// Sec. VI.A cart-pole swing-up (velocity-controlled variant).
    Cartpole,
    /// Sec. VI.B race car on the elliptical track.
    Racecar,
    /// Sec. VI.C quadrotor through a forest.
    Quadrotor,
    /// Sec. VI.D team of 3 or 9 quadrotors through a forest.
    Team,
}

impl Scenario {
    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cartpole => "cartpole",
            Self::Racecar => "racecar",
            Self::Quadrotor => "quadrotor",
            Self::Team => "team",
        }
    }
}

/// `[controller]`: the MPPI parameters ([`MppiParams`]).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerToml {
    /// Number of rollouts `K`.
    pub rollouts: usize,
    /// Exploration factor `nu`.
    pub nu: f64,
    /// Temperature `lambda`. Give `lambda` or `control_weight` (or both, if they agree).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda: Option<f64>,
    /// Control weight `R` per channel (diagonal); `lambda = R_j sigma_j^2` must be the same for
    /// every channel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control_weight: Option<Vec<f64>>,
    /// Natural noise standard deviation per channel: `Sigma_u = diag(noise_std^2)`
    /// (`1/sqrt(rho)` in the paper).
    pub noise_std: Vec<f64>,
    /// Control period and rollout step \[s\] (0.02: 50 Hz).
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// `"cost-to-go"` (Eq. 34, default) or `"total"`.
    #[serde(default)]
    pub weighting: WeightingToml,
    /// A fixed temperature of the importance weights (default: `lambda`, the paper's); `R`
    /// stays `lambda Sigma_u^-1`. At most one of `temperature`, `ess_fraction`, `ess_count`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    /// An adaptive temperature: each iteration, the one whose effective sample size is this
    /// fraction of the rollouts, in `(0, 1]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ess_fraction: Option<f64>,
    /// An adaptive temperature aiming at this many effective samples, in `[1, rollouts]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ess_count: Option<f64>,
    /// The weight `w` of the control-rate penalty `w dt |du/dt|^2` on each rollout step after
    /// the first (default 0: the paper's cost).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_rate_weight: Option<f64>,
    /// Time-correlated exploration: the AR(1) correlation `a` in `[0, 1)` of consecutive
    /// steps' noise (default 0: the paper's white noise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_correlation: Option<f64>,
    /// Time-correlated exploration by its time constant `tau_c` \[s\]: `a = exp(-dt / tau_c)`
    /// (at most one of this and `noise_correlation`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_time_constant: Option<f64>,
    /// Smooth the plan after each update with a Savitzky-Golay filter of this window (odd,
    /// 3 to 21, 25 or 31; default: no smoothing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub smoothing_window: Option<usize>,
    /// The smoothing polynomial's order, below the window (default 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub smoothing_order: Option<usize>,
    /// Noise seed.
    #[serde(default)]
    pub seed: u64,
    /// Lower control bounds (default: the scenario's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_min: Option<Vec<f64>>,
    /// Upper control bounds (default: the scenario's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_max: Option<Vec<f64>>,
    /// Control appended by the shift (default: the scenario's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_init: Option<Vec<f64>>,
    /// Number of steps the horizon must have; each scenario's horizon is compiled in, and a file
    /// that expects another one is refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon_steps: Option<usize>,
}

fn default_dt() -> f64 {
    0.02
}

/// The update's time weighting in files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum WeightingToml {
    /// [`Weighting::CostToGo`].
    #[default]
    CostToGo,
    /// [`Weighting::Total`].
    Total,
}

/// `[sim]`: the closed loop ([`SimSettings`]).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SimToml {
    /// Episode length \[s\].
    #[serde(default = "default_duration")]
    pub duration: f64,
    /// RK4 sub-steps per control period.
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// Process-noise standard deviation per state \[unit/sqrt(s)\] (empty: none).
    #[serde(default)]
    pub process_noise: Vec<f64>,
    /// Process-noise seed.
    #[serde(default)]
    pub noise_seed: u64,
    /// Optimisation passes before the first control.
    #[serde(default)]
    pub warmup_iterations: usize,
    /// Optimisation iterations per control period (default 1).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub iterations: usize,
    /// Initial state (default: the scenario's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_state: Option<Vec<f64>>,
}

fn default_duration() -> f64 {
    10.0
}
fn one() -> usize {
    1
}
fn is_one(v: &usize) -> bool {
    *v == 1
}
fn default_substeps() -> usize {
    10
}

impl Default for SimToml {
    fn default() -> Self {
        Self {
            duration: default_duration(),
            substeps: default_substeps(),
            process_noise: Vec::new(),
            noise_seed: 0,
            warmup_iterations: 0,
            iterations: 1,
            initial_state: None,
        }
    }
}

/// A whole experiment file.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Which scenario.
    pub scenario: Scenario,
    /// Engine name: `cpu`, `gpu` or `auto` (the CLI's `--engine` overrides it).
    #[serde(default, skip_serializing)]
    pub engine: Option<String>,
    /// What an engine error mid-run does: `stop` (default) or `fallback` to the CPU engine
    /// (the CLI's `--on-engine-error` overrides it).
    #[serde(default, skip_serializing)]
    pub on_engine_error: Option<String>,
    /// Controller parameters.
    pub controller: ControllerToml,
    /// Closed-loop settings.
    #[serde(default)]
    pub sim: SimToml,
    /// Forest (quadrotor scenarios).
    #[serde(default)]
    pub forest: ForestToml,
    /// Team (team scenario).
    #[serde(default)]
    pub team: TeamToml,
    /// Cart-pole model (cartpole scenario).
    #[serde(default)]
    pub cartpole: SwingUpParams,
    /// Race-car model (racecar scenario).
    #[serde(default)]
    pub racecar: RaceLapParams,
    /// Output (not part of the experiment's hash: it changes no result).
    #[serde(default, skip_serializing)]
    pub output: OutputToml,
    /// The file's text (for locating fields in later errors).
    #[serde(skip)]
    pub source: String,
    /// The file's path.
    #[serde(skip)]
    pub path: PathBuf,
}

mod locate;

pub use locate::{field_at, line_of, locate, toml_error};

impl Experiment {
    /// Parses experiment text (`path` is used in messages only).
    pub fn parse(source: &str, path: &Path) -> Result<Self, ConfigError> {
        let mut exp: Experiment =
            toml::from_str(source).map_err(|e| toml_error(source, path, &e))?;
        exp.source = source.to_string();
        exp.path = path.to_path_buf();
        Ok(exp)
    }

    /// Reads (a regular file of at most [`TOML_LIMIT`] bytes) and parses an experiment file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let source = read_text(path, TOML_LIMIT).map_err(ConfigError::from)?;
        Self::parse(&source, path)
    }

    /// An error about `section.key`, located in the file.
    pub fn error(&self, section: &str, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError {
            path: self.path.clone(),
            line: locate(&self.source, section, key),
            field: Some(if section.is_empty() {
                key.to_string()
            } else {
                format!("{section}.{key}")
            }),
            message: message.into(),
        }
    }

    /// The engine to use: `cli` if given, else the file's, else `auto`.
    pub fn engine_kind(&self, cli: Option<EngineKind>) -> Result<EngineKind, ConfigError> {
        match (cli, &self.engine) {
            (Some(k), _) => Ok(k),
            (None, Some(name)) => name
                .parse()
                .map_err(|e: crate::engine::EngineError| self.error("", "engine", e.0)),
            (None, None) => Ok(EngineKind::Auto),
        }
    }

    /// The engine-failure policy: the file's `on_engine_error`, else `stop`.
    pub fn engine_error_policy(&self) -> Result<ErrorPolicy, ConfigError> {
        match &self.on_engine_error {
            Some(name) => name
                .parse()
                .map_err(|e: crate::engine::EngineError| self.error("", "on_engine_error", e.0)),
            None => Ok(ErrorPolicy::Stop),
        }
    }

    /// A fixed-length vector from a list field; a single value is repeated `K` times.
    pub fn vector<const K: usize>(
        &self,
        section: &str,
        key: &str,
        values: &[f64],
    ) -> Result<SVector<f64, K>, ConfigError> {
        if let [v] = values {
            return Ok(SVector::<f64, K>::repeat(*v));
        }
        if values.len() != K {
            return Err(self.error(
                section,
                key,
                format!("expected {K} values (or one for all), got {}", values.len()),
            ));
        }
        Ok(SVector::<f64, K>::from_column_slice(values))
    }

    /// The [`MppiParams`] of `[controller]` for a scenario with `NU` controls and horizon `n`,
    /// with the scenario's defaults for bounds and `u_init`.
    pub fn mppi_params<const NU: usize>(
        &self,
        horizon: usize,
        u_min: SVector<f64, NU>,
        u_max: SVector<f64, NU>,
        u_init: SVector<f64, NU>,
    ) -> Result<MppiParams<f64, NU>, ConfigError> {
        let c = &self.controller;
        if let Some(n) = c.horizon_steps.filter(|&n| n != horizon) {
            return Err(self.error(
                "controller",
                "horizon_steps",
                format!(
                    "the {} scenario is compiled with a horizon of {horizon} steps, not {n}",
                    self.scenario.name()
                ),
            ));
        }
        let std = self.vector::<NU>("controller", "noise_std", &c.noise_std)?;
        if std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(self.error(
                "controller",
                "noise_std",
                "every entry must be positive and finite",
            ));
        }
        let cov = SMatrix::<f64, NU, NU>::from_diagonal(&std.component_mul(&std));
        if let Some(l) = c.lambda.filter(|l| !(l.is_finite() && *l > 0.0)) {
            return Err(self.error(
                "controller",
                "lambda",
                format!("{}: must be positive and finite", num(l)),
            ));
        }
        let lambda = match (&c.lambda, &c.control_weight) {
            (Some(l), None) => *l,
            (lambda, Some(r)) => {
                let r = self.vector::<NU>("controller", "control_weight", r)?;
                let from_r = lambda_from_control_weight(&SMatrix::from_diagonal(&r), &cov)
                    .map_err(|e| {
                        self.error(
                            "controller",
                            "control_weight",
                            format!("R * Sigma_u must be lambda * I (R = lambda Sigma_u^-1): {e}"),
                        )
                    })?;
                // A NaN deviation disagrees too.
                let disagrees = |l: &f64| {
                    let deviation = ((l - from_r) / from_r).abs();
                    deviation.is_nan() || deviation > 1e-6
                };
                if let Some(l) = lambda.filter(disagrees) {
                    return Err(self.error(
                        "controller",
                        "lambda",
                        format!(
                            "lambda = {l} disagrees with control_weight * noise_std^2 = {from_r}"
                        ),
                    ));
                }
                from_r
            }
            (None, None) => {
                return Err(self.error(
                    "controller",
                    "lambda",
                    "give `lambda` or `control_weight`",
                ));
            }
        };
        let mut p = MppiParams::<f64, NU>::isotropic(lambda, c.nu, c.dt, c.rollouts, 1.0);
        p.noise_cov = cov;
        p.u_min = match &c.u_min {
            Some(v) => self.vector::<NU>("controller", "u_min", v)?,
            None => u_min,
        };
        p.u_max = match &c.u_max {
            Some(v) => self.vector::<NU>("controller", "u_max", v)?,
            None => u_max,
        };
        p.u_init = match &c.u_init {
            Some(v) => self.vector::<NU>("controller", "u_init", v)?,
            None => u_init,
        };
        p.weighting = match c.weighting {
            WeightingToml::CostToGo => Weighting::CostToGo,
            WeightingToml::Total => Weighting::Total,
        };
        p.seed = c.seed;
        p.temperature = match (c.temperature, c.ess_fraction, c.ess_count) {
            (None, None, None) => Temperature::Coupled,
            (Some(t), None, None) => Temperature::Fixed(t),
            (None, Some(f), None) => Temperature::Adaptive(EssTarget::Fraction(f)),
            (None, None, Some(n)) => Temperature::Adaptive(EssTarget::Count(n)),
            _ => {
                let key = if c.temperature.is_some() {
                    "temperature"
                } else {
                    "ess_fraction"
                };
                return Err(self.error(
                    "controller",
                    key,
                    "give at most one of temperature (fixed), ess_fraction or ess_count \
                     (adaptive)",
                ));
            }
        };
        p.control_rate_weight = c.control_rate_weight.unwrap_or(0.0);
        p.noise_correlation = match (c.noise_correlation, c.noise_time_constant) {
            (None, None) => 0.0,
            (Some(a), None) => a,
            (None, Some(tau_c)) => mppi_core::colored::Ou::from_time_constant(c.dt, tau_c)
                .map_err(|e| self.error("controller", "noise_time_constant", e.to_string()))?
                .a(),
            (Some(_), Some(_)) => {
                return Err(self.error(
                    "controller",
                    "noise_correlation",
                    "give at most one of noise_correlation and noise_time_constant",
                ));
            }
        };
        p.validate(horizon).map_err(|e| {
            let text = e.to_string();
            // The core names its field; map it to the file's key.
            let key = [
                ("temperature.ess_fraction", "ess_fraction"),
                ("temperature.ess_count", "ess_count"),
                ("temperature", "temperature"),
                ("control_rate_weight", "control_rate_weight"),
                ("noise_correlation", "noise_correlation"),
                ("noise_cov", "noise_std"),
                ("u_init", "u_init"),
                ("lambda", "lambda"),
                ("nu", "nu"),
                ("dt", "dt"),
                ("rollouts", "rollouts"),
                ("bound", "u_min"),
            ]
            .iter()
            .find(|(core, _)| text.contains(core))
            .map_or("rollouts", |(_, file)| *file);
            let key = if key == "lambda" && c.lambda.is_none() {
                "control_weight"
            } else {
                key
            };
            self.error("controller", key, text)
        })?;
        let max_std = std.iter().copied().fold(0.0, f64::max);
        check_sample_scale(c.nu, c.dt, max_std)
            .map_err(|m| self.error("controller", "nu", format!("{}: {m}", num(c.nu))))?;
        check_rollouts(c.rollouts, horizon, NU, available_memory())
            .map_err(|m| self.error("controller", "rollouts", m))?;
        Ok(p)
    }

    /// The [`SimSettings`] of `[sim]` for a scenario with `NX` states, checked against the
    /// control period ([`SimSettings::periods`]).
    pub fn sim_settings<const NX: usize>(&self) -> Result<SimSettings, ConfigError> {
        let s = &self.sim;
        if !s.process_noise.is_empty() && s.process_noise.len() != NX {
            return Err(self.error(
                "sim",
                "process_noise",
                format!(
                    "expected {NX} values (one per state) or none, got {}",
                    s.process_noise.len()
                ),
            ));
        }
        if let Some(v) = s
            .process_noise
            .iter()
            .find(|v| !(v.is_finite() && **v >= 0.0))
        {
            return Err(self.error(
                "sim",
                "process_noise",
                format!("{v}: every entry must be finite and at least 0"),
            ));
        }
        let settings = SimSettings {
            duration: s.duration,
            substeps: s.substeps,
            process_noise: s.process_noise.clone(),
            noise_seed: s.noise_seed,
            warmup_iterations: s.warmup_iterations,
            stop_at_goal: false,
        };
        settings
            .periods(self.controller.dt)
            .map_err(|e| self.error("sim", e.field, e.message))?;
        Ok(settings)
    }

    /// What the MPPI controller does each tick ([`Passes`]): `[sim] iterations` passes, then
    /// the smoothing of `[controller] smoothing_window` and `smoothing_order`.
    pub fn passes(&self) -> Result<Passes, ConfigError> {
        let c = &self.controller;
        let smoothing = match (c.smoothing_window, c.smoothing_order) {
            (None, None) => None,
            (None, Some(_)) => {
                return Err(self.error(
                    "controller",
                    "smoothing_order",
                    "give smoothing_window too (the order alone smooths nothing)",
                ));
            }
            (Some(w), order) => Some(PlanSmoother::new(w, order.unwrap_or(2)).map_err(|m| {
                let key = if m.starts_with("smoothing_window") {
                    "smoothing_window"
                } else {
                    "smoothing_order"
                };
                self.error("controller", key, m)
            })?),
        };
        Passes::new(self.sim.iterations, smoothing)
            .map_err(|e| self.error("sim", e.field, e.message))
    }

    /// The initial state: `[sim] initial_state` or the scenario's default.
    pub fn initial_state<const NX: usize>(
        &self,
        default: SVector<f64, NX>,
    ) -> Result<SVector<f64, NX>, ConfigError> {
        let x = match &self.sim.initial_state {
            Some(v) => self.vector::<NX>("sim", "initial_state", v)?,
            None => default,
        };
        match x.iter().find(|v| !v.is_finite()) {
            Some(v) => Err(self.error(
                "sim",
                "initial_state",
                format!("{v}: every entry must be finite"),
            )),
            None => Ok(x),
        }
    }
}

#[cfg(test)]
mod tests;
