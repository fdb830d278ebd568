//! The comparison files of Figs. 3-10, in the sections of every experiment file: a scenario
//! file's `[controller]`, `[sim]` and `[output]`, a sweep's `[grid]`, and `[ddp]` for the
//! baseline.
//!
//! ```toml
//! comparison = "fig9-10"   # fig3, fig4-5, fig7-8 or fig9-10 (a scenario file has `scenario`)
//! engine = "batch"         # reference (the default), cpu, batch or gpu; `--engine` overrides it
//!
//! [grid]                   # the points: each list is swept, `seeds` runs at each point
//! teams = [3, 9]
//! rollouts = [300, 1000]
//! speeds = [0.0, 3.0]
//! seeds = 20
//!
//! [controller]             # the keys mean what they mean in a scenario file
//! nu = 1.0
//! lambda = 0.1
//! noise_std = [20.0]       # natural noise [rpm sqrt(s)], every rotor
//! collective = 1.0
//! ess_fraction = 0.02
//! weights = "per-vehicle"
//!
//! [sim]
//! duration = 10.0          # the time limit of a flight
//! substeps = 4             # RK4 sub-steps of the plant per control period
//!
//! [forest]
//! spacing = 5.0
//! ```
//!
//! Which keys each comparison takes is [`settings_of`]; a key of the schema that a comparison
//! does not use is refused, naming it and the comparison, so a setting is never silently
//! ignored. Every key is optional: an absent one keeps the comparison's default (the paper's
//! settings, [`RaceConfig::default`], [`ForestExperiment::default`],
//! [`TeamExperiment::default`]).

use std::path::PathBuf;

use serde::Deserialize;

use super::CompareError;
use super::controller::{ControllerSettings, Weights};
use super::forest::ForestExperiment;
use super::racecar::RaceConfig;
use super::team::TeamExperiment;
use crate::engine::EngineKind;

/// A comparison's settings, by its `comparison` key.
#[derive(Clone, Debug, PartialEq)]
pub enum Comparison {
    /// `fig3` or `fig4-5`: the race car, MPPI against MPC-DDP.
    Race(RaceConfig),
    /// `fig7-8`: one quadrotor through forests, MPPI against MPC-DDP.
    Forest(ForestExperiment),
    /// `fig9-10`: the teams' success rates.
    Team(TeamExperiment),
}

/// A parsed comparison file: the settings and the file's `[output] dir`, if it names one.
#[derive(Clone, Debug, PartialEq)]
pub struct ComparisonFile {
    /// The comparison.
    pub settings: Comparison,
    /// `[output] dir`.
    pub output: Option<PathBuf>,
}

/// The comparisons, by their `comparison` key.
pub const COMPARISONS: [&str; 4] = ["fig3", "fig4-5", "fig7-8", "fig9-10"];

/// The keys (`section.key`) the comparison `kind` takes, beyond `comparison` and `engine` and the
/// averaging controller's keys that every comparison takes; `None` for an unknown comparison.
pub fn settings_of(kind: &str) -> Option<Vec<&'static str>> {
    const RACE: &[&str] = &[
        "grid.nu",
        "grid.rollouts",
        "grid.seeds",
        "controller.lambda",
        "controller.noise_std",
        "controller.steer_max",
        "controller.force_max",
        "controller.dt",
        "sim.duration",
        "sim.substeps",
        "sim.initial_state",
        "ddp.iterations",
        "output.cap",
    ];
    // The quadrotors' controller and plant, one vehicle or a team.
    const ROTORS: &[&str] = &[
        "controller.nu",
        "controller.lambda",
        "controller.noise_std",
        "controller.collective",
        "controller.rpm_max",
        "controller.dt",
        "sim.duration",
        "sim.substeps",
        "forest.length",
    ];
    const FOREST: &[&str] = &[
        "grid.spacings",
        "grid.seeds",
        "controller.rollouts",
        "ddp.iterations",
        "output.path_spacing",
    ];
    const TEAM: &[&str] = &[
        "grid.teams",
        "grid.rollouts",
        "grid.speeds",
        "grid.seeds",
        "forest.spacing",
        "output.paths",
    ];
    let parts: &[&[&str]] = match kind {
        "fig3" | "fig4-5" => &[RACE],
        "fig7-8" => &[FOREST, ROTORS],
        "fig9-10" => &[TEAM, ROTORS],
        _ => return None,
    };
    Some(parts.concat())
}

/// The keys every comparison takes: the averaging controller's (docs/averaging.md), the passes
/// per tick and the output folder.
const EVERY: &[&str] = &[
    "controller.ess_fraction",
    "controller.smoothing_window",
    "controller.smoothing_order",
    "controller.noise_correlation",
    "controller.control_rate_weight",
    "controller.weights",
    "sim.iterations",
    "output.dir",
];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileToml {
    comparison: String,
    engine: Option<String>,
    #[serde(default)]
    grid: GridToml,
    #[serde(default)]
    controller: ControllerToml,
    #[serde(default)]
    sim: SimToml,
    #[serde(default)]
    ddp: DdpToml,
    #[serde(default)]
    forest: ForestToml,
    #[serde(default)]
    output: OutputToml,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridToml {
    nu: Option<Vec<f64>>,
    rollouts: Option<Vec<usize>>,
    seeds: Option<u64>,
    spacings: Option<Vec<f64>>,
    teams: Option<Vec<usize>>,
    speeds: Option<Vec<f64>>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerToml {
    rollouts: Option<usize>,
    nu: Option<f64>,
    lambda: Option<f64>,
    noise_std: Option<Vec<f64>>,
    collective: Option<f64>,
    steer_max: Option<f64>,
    force_max: Option<f64>,
    rpm_max: Option<f64>,
    dt: Option<f64>,
    ess_fraction: Option<f64>,
    smoothing_window: Option<usize>,
    smoothing_order: Option<usize>,
    noise_correlation: Option<f64>,
    control_rate_weight: Option<f64>,
    weights: Option<Weights>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SimToml {
    duration: Option<f64>,
    substeps: Option<usize>,
    initial_state: Option<Vec<f64>>,
    iterations: Option<usize>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct DdpToml {
    iterations: Option<usize>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ForestToml {
    spacing: Option<f64>,
    length: Option<f64>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputToml {
    dir: Option<PathBuf>,
    cap: Option<f64>,
    path_spacing: Option<f64>,
    paths: Option<bool>,
}

fn run_error(message: String) -> CompareError {
    CompareError::Run(message)
}

/// Refuses a key of the schema that the comparison `kind` does not take.
fn check_applicable(table: &toml::Table, kind: &str) -> Result<(), CompareError> {
    let Some(own) = settings_of(kind) else {
        return Err(run_error(format!(
            "comparison: `{kind}` unknown (expected {})",
            COMPARISONS.join(", ")
        )));
    };
    for (section, value) in table {
        let Some(keys) = value.as_table() else {
            continue;
        };
        for key in keys.keys() {
            let name = format!("{section}.{key}");
            if !own.contains(&name.as_str()) && !EVERY.contains(&name.as_str()) {
                return Err(run_error(format!(
                    "{name}: not a setting of comparison {kind} (its settings: {}, {})",
                    own.join(", "),
                    EVERY.join(", ")
                )));
            }
        }
    }
    Ok(())
}

/// Refuses a file of the flat layout that came before the sections (a top-level `kind`), saying
/// where its keys went.
fn refuse_flat(table: &toml::Table) -> Result<(), CompareError> {
    if table.contains_key("kind") && !table.contains_key("comparison") {
        return Err(run_error(
            "kind: a comparison file names its comparison with `comparison = \"fig3\"` (or \
             fig4-5, fig7-8, fig9-10) and keeps its settings in the sections of every experiment \
             file: [grid], [controller], [sim], [ddp], [forest] and [output] \
             (mppi_sim::compare::file, docs/reproduction.md)"
                .into(),
        ));
    }
    Ok(())
}

/// `values` as `N` numbers: the field `name` with its expected length in the message.
fn exactly<const N: usize>(name: &str, values: &[f64]) -> Result<[f64; N], CompareError> {
    values.try_into().map_err(|_| {
        run_error(format!(
            "{name}: expected {N} value{} here, got {}",
            if N == 1 { "" } else { "s" },
            values.len()
        ))
    })
}

impl ControllerToml {
    /// The averaging controller's settings over the defaults, with the passes and the engine.
    fn settings(&self, iterations: Option<usize>, engine: Option<&String>) -> ControllerSettings {
        let d = ControllerSettings::default();
        ControllerSettings {
            ess_fraction: self.ess_fraction.or(d.ess_fraction),
            engine: engine.cloned().unwrap_or(d.engine),
            iterations: iterations.unwrap_or(d.iterations),
            smoothing_window: self.smoothing_window.or(d.smoothing_window),
            smoothing_order: self.smoothing_order.unwrap_or(d.smoothing_order),
            noise_correlation: self.noise_correlation.unwrap_or(d.noise_correlation),
            control_rate_weight: self.control_rate_weight.unwrap_or(d.control_rate_weight),
            weights: self.weights.unwrap_or(d.weights),
        }
    }
}

impl Comparison {
    /// The comparison's key (`fig3`, `fig4-5`, `fig7-8` or `fig9-10`).
    pub fn kind(&self) -> &str {
        match self {
            Self::Race(c) => &c.kind,
            Self::Forest(c) => &c.kind,
            Self::Team(c) => &c.kind,
        }
    }

    /// The MPPI controller's settings.
    pub fn controller_mut(&mut self) -> &mut ControllerSettings {
        match self {
            Self::Race(c) => &mut c.controller,
            Self::Forest(c) => &mut c.controller,
            Self::Team(c) => &mut c.controller,
        }
    }

    /// The same comparison on `engine` (the CLI's `--engine`, which overrides the file's).
    pub fn with_engine(mut self, engine: EngineKind) -> Self {
        self.controller_mut().engine = engine.name().into();
        self
    }
}

impl ComparisonFile {
    /// Parses a comparison file's text. Syntax errors, unknown keys and wrong types name the
    /// line (from `toml`); a key the comparison does not take, or a list of the wrong length,
    /// names the key.
    pub fn parse(text: &str) -> Result<Self, CompareError> {
        let parse_error = |e: toml::de::Error| run_error(format!("experiment file: {e}"));
        // The text's keys, for the two checks by name; the typed parse below reports a syntax
        // error with its line, so it is the one that names it.
        let table = toml::from_str::<toml::Table>(text);
        if let Ok(table) = &table {
            refuse_flat(table)?;
        }
        let file: FileToml = toml::from_str(text).map_err(parse_error)?;
        check_applicable(&table.map_err(parse_error)?, &file.comparison)?;
        let (g, c, s) = (&file.grid, &file.controller, &file.sim);
        let controller = c.settings(s.iterations, file.engine.as_ref());
        let settings = match file.comparison.as_str() {
            "fig3" | "fig4-5" => {
                let d = RaceConfig::default();
                let (sigma_steer, sigma_force) = match &c.noise_std {
                    Some(v) => exactly::<2>("controller.noise_std", v)?.into(),
                    None => (d.sigma_steer, d.sigma_force),
                };
                let x0 = match &s.initial_state {
                    Some(v) => exactly::<8>("sim.initial_state", v)?,
                    None => d.x0,
                };
                Comparison::Race(RaceConfig {
                    kind: file.comparison.clone(),
                    duration: s.duration.unwrap_or(d.duration),
                    dt: c.dt.unwrap_or(d.dt),
                    plant_substeps: s.substeps.unwrap_or(d.plant_substeps),
                    lambda: c.lambda.unwrap_or(d.lambda),
                    sigma_steer,
                    sigma_force,
                    steer_max: c.steer_max.unwrap_or(d.steer_max),
                    force_max: c.force_max.unwrap_or(d.force_max),
                    x0,
                    nu: g.nu.clone().unwrap_or(d.nu),
                    rollouts: g.rollouts.clone().unwrap_or(d.rollouts),
                    seeds: g.seeds.unwrap_or(d.seeds),
                    ddp_iterations: file.ddp.iterations.unwrap_or(d.ddp_iterations),
                    cap: file.output.cap.unwrap_or(d.cap),
                    controller,
                })
            }
            "fig7-8" => {
                let d = ForestExperiment::default();
                let sigma_rpm = match &c.noise_std {
                    Some(v) => exactly::<1>("controller.noise_std", v)?[0],
                    None => d.sigma_rpm,
                };
                Comparison::Forest(ForestExperiment {
                    kind: file.comparison.clone(),
                    spacings: g.spacings.clone().unwrap_or(d.spacings),
                    forests: g.seeds.unwrap_or(d.forests),
                    length: file.forest.length.unwrap_or(d.length),
                    time_limit: s.duration.unwrap_or(d.time_limit),
                    dt: c.dt.unwrap_or(d.dt),
                    plant_substeps: s.substeps.unwrap_or(d.plant_substeps),
                    rollouts: c.rollouts.unwrap_or(d.rollouts),
                    nu: c.nu.unwrap_or(d.nu),
                    lambda: c.lambda.unwrap_or(d.lambda),
                    sigma_rpm,
                    rpm_max: c.rpm_max.unwrap_or(d.rpm_max),
                    ddp_iterations: file.ddp.iterations.unwrap_or(d.ddp_iterations),
                    path_spacing: file.output.path_spacing.unwrap_or(d.path_spacing),
                    collective: c.collective.unwrap_or(d.collective),
                    controller,
                })
            }
            _ => {
                let d = TeamExperiment::default();
                let sigma_rpm = match &c.noise_std {
                    Some(v) => exactly::<1>("controller.noise_std", v)?[0],
                    None => d.sigma_rpm,
                };
                Comparison::Team(TeamExperiment {
                    kind: file.comparison.clone(),
                    teams: g.teams.clone().unwrap_or(d.teams),
                    rollouts: g.rollouts.clone().unwrap_or(d.rollouts),
                    speeds: g.speeds.clone().unwrap_or(d.speeds),
                    seeds: g.seeds.unwrap_or(d.seeds),
                    spacing: file.forest.spacing.unwrap_or(d.spacing),
                    length: file.forest.length.unwrap_or(d.length),
                    time_limit: s.duration.unwrap_or(d.time_limit),
                    dt: c.dt.unwrap_or(d.dt),
                    plant_substeps: s.substeps.unwrap_or(d.plant_substeps),
                    nu: c.nu.unwrap_or(d.nu),
                    lambda: c.lambda.unwrap_or(d.lambda),
                    sigma_rpm,
                    rpm_max: c.rpm_max.unwrap_or(d.rpm_max),
                    collective: c.collective.unwrap_or(d.collective),
                    paths: file.output.paths.unwrap_or(d.paths),
                    controller,
                })
            }
        };
        Ok(Self {
            settings,
            output: file.output.dir.clone(),
        })
    }
}

#[cfg(test)]
mod tests;
