//! The paper's MPPI-vs-MPC-DDP comparisons (Figs. 3-5, 7-8) and the team success rates
//! (Figs. 9-10), as library functions driven by TOML files in `mppi-sim/experiments/`.
//!
//! Each runner writes CSV files and SVG plots into an output folder and returns a short CSV
//! summary. `mppi-compare <file.toml>` runs one file.

pub mod forest;
pub mod racecar;
pub mod stats;
pub mod svg;

use std::path::Path;

use serde::Deserialize;

/// An experiment failed: a bad file, a bad setting, or an I/O error.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CompareError(pub String);

impl CompareError {
    fn from_debug(e: impl core::fmt::Debug) -> Self {
        Self(format!("{e:?}"))
    }
}

impl core::fmt::Display for CompareError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CompareError {}

fn write_file(path: &Path, text: &str) -> Result<(), CompareError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| CompareError(format!("{}: {e}", dir.display())))?;
    }
    std::fs::write(path, text).map_err(|e| CompareError(format!("{}: {e}", path.display())))
}

#[derive(Deserialize)]
struct Kind {
    kind: String,
}

/// Runs the experiment a TOML document describes (its `kind` picks the runner), writing into
/// `out`. Returns the summary CSV.
pub fn run_toml(text: &str, out: &Path) -> Result<String, CompareError> {
    let parse_err = |e: toml::de::Error| CompareError(format!("experiment file: {e}"));
    let kind: Kind = toml::from_str(text).map_err(parse_err)?;
    match kind.kind.as_str() {
        "fig3" => racecar::fig3(&toml::from_str(text).map_err(parse_err)?, out),
        "fig4-5" => racecar::fig4_5(&toml::from_str(text).map_err(parse_err)?, out),
        "fig7-8" => forest::fig7_8(&toml::from_str(text).map_err(parse_err)?, out),
        other => Err(CompareError(format!(
            "experiment kind `{other}` unknown (expected fig3, fig4-5, fig7-8, fig9-10)"
        ))),
    }
}
