//! The paper's MPPI-vs-MPC-DDP comparisons (Figs. 3-5, 7-8) and the team success rates
//! (Figs. 9-10), as library functions driven by TOML files in `mppi-sim/experiments/compare/`.
//!
//! Each runner writes CSV files and plots (PNG and SVG, [`crate::plot::Chart`]) into an output
//! folder and returns a short CSV
//! summary. `mppi-sim compare <file.toml>` (or `mppi-compare <file.toml>`) runs one file.

pub mod controller;
pub mod forest;
pub mod racecar;
pub mod stats;
pub mod team;
pub mod team_runs;

use std::path::Path;

use serde::Deserialize;

use crate::engine::EngineKind;
use crate::experiment::Shard;
use crate::experiment::files::{self, FileError, TOML_LIMIT, read_text};
use crate::plot::Chart;

/// An experiment failed: its file could not be read, a bad setting, or an I/O error.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CompareError {
    /// The experiment file is missing, not a regular file (a directory, a FIFO, a device) or
    /// larger than [`TOML_LIMIT`]; the error names the path and the limit.
    File(FileError),
    /// A bad setting, a controller that failed, or an output that could not be written.
    Run(String),
}

impl CompareError {
    fn from_debug(e: impl core::fmt::Debug) -> Self {
        Self::Run(format!("{e:?}"))
    }
}

impl core::fmt::Display for CompareError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::File(e) => e.fmt(f),
            Self::Run(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for CompareError {}

impl From<FileError> for CompareError {
    fn from(e: FileError) -> Self {
        Self::File(e)
    }
}

/// Creates the folder `path` goes into.
fn create_parent(path: &Path) -> Result<(), CompareError> {
    match path.parent() {
        Some(dir) => std::fs::create_dir_all(dir)
            .map_err(|e| CompareError::Run(format!("{}: {e}", dir.display()))),
        None => Ok(()),
    }
}

fn write_file(path: &Path, text: &str) -> Result<(), CompareError> {
    create_parent(path)?;
    std::fs::write(path, text).map_err(|e| CompareError::Run(format!("{}: {e}", path.display())))
}

/// Draws `chart` as `<stem>.png` and `<stem>.svg`.
fn draw(chart: &Chart, stem: &Path) -> Result<(), CompareError> {
    create_parent(stem)?;
    files::draw(chart, stem)
        .map(drop)
        .map_err(CompareError::File)
}

#[derive(Deserialize)]
struct Kind {
    kind: String,
}

/// Parses a TOML document into its experiment's settings without running it.
pub fn check_toml(text: &str) -> Result<(), CompareError> {
    let parse_err = |e: toml::de::Error| CompareError::Run(format!("experiment file: {e}"));
    let kind: Kind = toml::from_str(text).map_err(parse_err)?;
    match kind.kind.as_str() {
        "fig3" | "fig4-5" => toml::from_str::<racecar::RaceConfig>(text).map(drop),
        "fig7-8" => toml::from_str::<forest::ForestExperiment>(text).map(drop),
        "fig9-10" => toml::from_str::<team::TeamExperiment>(text).map(drop),
        other => {
            return Err(CompareError::Run(format!(
                "experiment kind `{other}` unknown"
            )));
        }
    }
    .map_err(parse_err)
}

/// Runs the experiment a TOML document describes (its `kind` picks the runner), writing into
/// `out`. Returns the summary CSV.
pub fn run_toml(text: &str, out: &Path) -> Result<String, CompareError> {
    run_toml_part(text, out, None)
}

/// [`run_toml`], or with `shard` one share of the runs ([`team_runs`]; the team runs of
/// Figs. 9-10 only, the other kinds are refused naming the flag).
pub fn run_toml_part(text: &str, out: &Path, shard: Option<Shard>) -> Result<String, CompareError> {
    let parse_err = |e: toml::de::Error| CompareError::Run(format!("experiment file: {e}"));
    let kind: Kind = toml::from_str(text).map_err(parse_err)?;
    if shard.is_some() && kind.kind != "fig9-10" {
        return Err(CompareError::Run(format!(
            "--shard: splits the team runs (kind fig9-10); kind `{}` runs on one machine",
            kind.kind
        )));
    }
    match kind.kind.as_str() {
        "fig3" => racecar::fig3(&toml::from_str(text).map_err(parse_err)?, out),
        "fig4-5" => racecar::fig4_5(&toml::from_str(text).map_err(parse_err)?, out),
        "fig7-8" => forest::fig7_8(&toml::from_str(text).map_err(parse_err)?, out),
        "fig9-10" => team::fig9_10_part(&toml::from_str(text).map_err(parse_err)?, out, shard),
        other => Err(CompareError::Run(format!(
            "experiment kind `{other}` unknown (expected fig3, fig4-5, fig7-8, fig9-10)"
        ))),
    }
}

/// `text` with its `[controller] engine` set to `engine` (the CLI's `--engine`, which overrides
/// the file's).
fn with_engine(text: &str, engine: EngineKind) -> Result<String, CompareError> {
    let parse_err = |e: toml::de::Error| CompareError::Run(format!("experiment file: {e}"));
    let mut doc: toml::Table = toml::from_str(text).map_err(parse_err)?;
    let controller = doc
        .entry("controller")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let Some(table) = controller.as_table_mut() else {
        return Err(CompareError::Run(
            "experiment file: `controller` is not a table".into(),
        ));
    };
    table.insert("engine".into(), toml::Value::String(engine.name().into()));
    toml::to_string(&doc).map_err(|e| CompareError::Run(format!("experiment file: {e}")))
}

/// Runs the experiment file `path` on its `[controller] engine` or on `engine` when given,
/// writing into `out` (default `target/experiments/<file stem>`). Returns the summary CSV.
///
/// The file is read like every experiment file ([`read_text`]): only a regular file of at most
/// [`TOML_LIMIT`] bytes, so a FIFO, a directory or `/dev/zero` is refused
/// ([`CompareError::File`]) instead of blocking or filling memory.
pub fn run_file(
    path: &Path,
    out: Option<&Path>,
    engine: Option<EngineKind>,
) -> Result<String, CompareError> {
    run_file_part(path, out, engine, None)
}

/// [`run_file`], or with `shard` one share of the team runs, into `out` or
/// `target/experiments/<file stem>/shard-i-of-n`.
pub fn run_file_part(
    path: &Path,
    out: Option<&Path>,
    engine: Option<EngineKind>,
    shard: Option<Shard>,
) -> Result<String, CompareError> {
    let text = read_with_engine(path, engine)?;
    let out = match (out, shard) {
        (Some(out), _) => out.to_path_buf(),
        (None, None) => default_out(path),
        (None, Some(s)) => default_out(path).join(s.dir_name()),
    };
    run_toml_part(&text, &out, shard)
}

/// The comparison file `path`, with `--engine` applied when given.
fn read_with_engine(path: &Path, engine: Option<EngineKind>) -> Result<String, CompareError> {
    let text = read_text(path, TOML_LIMIT)?;
    match engine {
        Some(engine) => with_engine(&text, engine),
        None => Ok(text),
    }
}

/// `target/experiments/<file stem>`.
fn default_out(path: &Path) -> std::path::PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
    std::path::PathBuf::from("target/experiments").join(stem.unwrap_or_else(|| "out".into()))
}

/// Whether `text` is a comparison file (a top-level `kind`), not a sweep.
pub fn is_comparison(text: &str) -> bool {
    toml::from_str::<Kind>(text).is_ok()
}

/// Merges the shards' team runs of the comparison file `path` ([`team_runs::merge`]) into `out`
/// (default `target/experiments/<file stem>`), with the engine the shards ran (`--engine`).
pub fn merge_file(
    path: &Path,
    inputs: &[std::path::PathBuf],
    out: Option<&Path>,
    engine: Option<EngineKind>,
) -> Result<(std::path::PathBuf, team_runs::TeamMerge), CompareError> {
    let text = read_with_engine(path, engine)?;
    let parse_err = |e: toml::de::Error| CompareError::Run(format!("experiment file: {e}"));
    let kind: Kind = toml::from_str(&text).map_err(parse_err)?;
    if kind.kind != "fig9-10" {
        return Err(CompareError::Run(format!(
            "merge: joins the team runs (kind fig9-10); kind `{}` runs on one machine",
            kind.kind
        )));
    }
    let exp: team::TeamExperiment = toml::from_str(&text).map_err(parse_err)?;
    let out = out.map_or_else(|| default_out(path), Path::to_path_buf);
    let report = team_runs::merge(&exp, inputs, &out)?;
    Ok((out, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("mppi-compare-test-{}-{name}", std::process::id()))
    }

    #[test]
    fn every_kind_runs_a_tiny_file_and_writes_its_outputs() {
        let cases = [
            (
                "kind = \"fig3\"\nduration = 0.1\nnu = [100.0]\nrollouts = [5]\nseeds = 2\n",
                &["fig3.png", "fig3.svg", "fig3_summary.csv", "fig3_runs.csv"][..],
            ),
            (
                "kind = \"fig4-5\"\nduration = 0.1\nnu = [100.0]\nrollouts = [5]\n",
                &["fig4.png", "fig4.svg", "fig5.svg", "fig4-5_traj.csv"][..],
            ),
            (
                "kind = \"fig7-8\"\nspacings = [5.0]\nforests = 1\nrollouts = 5\ntime_limit = 0.1\npath_spacing = 5.0\n",
                &["fig7.svg", "fig8.png", "fig8.svg", "fig8_summary.csv"][..],
            ),
            (
                "kind = \"fig9-10\"\nteams = [3]\nrollouts = [5]\nspeeds = [0.0, 3.0]\nseeds = 1\ntime_limit = 0.1\n",
                &["fig9.png", "fig9.svg", "fig10.svg", "fig10_summary.csv"][..],
            ),
        ];
        for (i, (text, files)) in cases.iter().enumerate() {
            let out = tmp(&i.to_string());
            let summary = run_toml(text, &out).unwrap();
            assert!(summary.lines().count() >= 2, "{summary}");
            // The plots need the `plot` feature; the CSV files are always written.
            let drawn = |f: &&str| cfg!(feature = "plot") || f.ends_with(".csv");
            for f in files.iter().copied().filter(drawn) {
                assert!(out.join(f).is_file(), "{} missing", f);
            }
            let _ = std::fs::remove_dir_all(&out);
        }
    }

    #[test]
    fn every_shipped_comparison_file_parses() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/compare");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                check_toml(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 8, "{n} files");
    }

    #[test]
    fn run_file_reads_only_bounded_regular_files_and_names_the_path() {
        let dir = tmp("files");
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.toml");
        std::fs::write(&big, vec![b'#'; TOML_LIMIT as usize + 1]).unwrap();
        let devices = ["/dev/zero", "/dev/urandom"].map(std::path::PathBuf::from);
        for (path, why) in [(dir.clone(), "a directory"), (big.clone(), "limit")]
            .into_iter()
            .chain(devices.into_iter().map(|p| (p, "a device")))
        {
            match run_file(&path, Some(&dir), None) {
                Err(CompareError::File(e)) => {
                    assert_eq!(e.path, path);
                    assert!(e.to_string().contains(why), "{e}");
                }
                other => panic!("{}: {other:?}", path.display()),
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn unknown_kind_and_unknown_field_are_errors() {
        let out = tmp("bad");
        assert!(
            run_toml("kind = \"fig99\"\n", &out)
                .unwrap_err()
                .to_string()
                .contains("fig99")
        );
        assert!(
            run_toml("kind = \"fig3\"\nnuu = [1.0]\n", &out)
                .unwrap_err()
                .to_string()
                .contains("nuu")
        );
    }

    #[test]
    fn the_cli_engine_overrides_the_files_and_each_figure_names_what_it_runs_on() {
        let table = |text: &str| -> toml::Table { toml::from_str(text).unwrap() };
        let engine_of = |text: &str| table(text)["controller"]["engine"].clone();
        let with = with_engine("kind = \"fig3\"\n", EngineKind::Reference).unwrap();
        assert_eq!(engine_of(&with), toml::Value::from("reference"));
        let file = "kind = \"fig3\"\n[controller]\nengine = \"cpu\"\niterations = 2\n";
        let with = with_engine(file, EngineKind::Batch).unwrap();
        assert_eq!(engine_of(&with), toml::Value::from("batch"));
        assert_eq!(
            table(&with)["controller"]["iterations"],
            toml::Value::from(2)
        );
        let out = tmp("engines");
        let tiny_race =
            "kind = \"fig3\"\nduration = 0.1\nnu = [100.0]\nrollouts = [5]\nseeds = 1\n";
        let err = run_toml(&with_engine(tiny_race, EngineKind::Auto).unwrap(), &out).unwrap_err();
        assert!(
            err.to_string()
                .contains("expected reference, cpu, batch or gpu"),
            "{err}"
        );
        let summary = run_toml(&with_engine(tiny_race, EngineKind::Batch).unwrap(), &out).unwrap();
        assert!(summary.starts_with("controller,nu,rollouts"), "{summary}");
        let tiny_team = "kind = \"fig9-10\"\nteams = [3]\nrollouts = [8]\nspeeds = [3.0]\nseeds = 1\ntime_limit = 0.06\n";
        let summary = run_toml(&with_engine(tiny_team, EngineKind::Batch).unwrap(), &out).unwrap();
        assert_eq!(summary.lines().count(), 2, "{summary}");
        let _ = std::fs::remove_dir_all(&out);
    }
}
