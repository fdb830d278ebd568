//! The paper's MPPI-vs-MPC-DDP comparisons (Figs. 3-5, 7-8) and the team success rates
//! (Figs. 9-10), as library functions driven by TOML files in `mppi-sim/experiments/compare/`.
//!
//! The files are in the sections of every experiment file ([`mod@file`]: `comparison = "fig3"`,
//! `[grid]`, `[controller]`, `[sim]`, ...). Each runner writes CSV files and plots (PNG and SVG,
//! [`crate::plot::Chart`]) into an output folder and returns a short CSV summary.
//! `mppi-sim compare <file.toml>` (or `mppi-sim run <file.toml>`) runs one file.

pub mod controller;
pub mod file;
pub mod forest;
pub mod racecar;
pub mod stats;
pub mod team;
pub mod team_runs;

use std::path::{Path, PathBuf};

use crate::engine::EngineKind;
use crate::experiment::Shard;
use crate::experiment::files::{self, FileError, TOML_LIMIT, read_text};
use crate::plot::Chart;
pub use file::{Comparison, ComparisonFile};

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

/// Parses a TOML document into its experiment's settings without running it.
pub fn check_toml(text: &str) -> Result<(), CompareError> {
    ComparisonFile::parse(text).map(drop)
}

/// Runs the experiment a TOML document describes (its `comparison` picks the runner), writing
/// into `out`. Returns the summary CSV.
pub fn run_toml(text: &str, out: &Path) -> Result<String, CompareError> {
    run(&ComparisonFile::parse(text)?.settings, out, None)
}

/// Runs `settings`, or with `shard` one share of the runs ([`team_runs`]; the team runs of
/// Figs. 9-10 only, the other comparisons are refused naming the flag), writing into `out`.
/// Returns the summary CSV.
pub fn run(
    settings: &Comparison,
    out: &Path,
    shard: Option<Shard>,
) -> Result<String, CompareError> {
    if shard.is_some() && !matches!(settings, Comparison::Team(_)) {
        return Err(CompareError::Run(format!(
            "--shard: splits the team runs (comparison fig9-10); comparison `{}` runs on one \
             machine",
            settings.kind()
        )));
    }
    match settings {
        Comparison::Race(c) if c.kind == "fig3" => racecar::fig3(c, out),
        Comparison::Race(c) => racecar::fig4_5(c, out),
        Comparison::Forest(c) => forest::fig7_8(c, out),
        Comparison::Team(c) => team::fig9_10_part(c, out, shard),
    }
}

/// Runs the experiment file `path` on its `engine` or on `engine` when given, writing into
/// `out` (default: the file's `[output] dir`, else `target/experiments/<file stem>`). Returns the
/// summary CSV.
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
/// `<output>/shard-i-of-n`.
pub fn run_file_part(
    path: &Path,
    out: Option<&Path>,
    engine: Option<EngineKind>,
    shard: Option<Shard>,
) -> Result<String, CompareError> {
    let (file, default) = load(path, engine)?;
    let out = match (out, shard) {
        (Some(out), _) => out.to_path_buf(),
        (None, None) => default,
        (None, Some(s)) => default.join(s.dir_name()),
    };
    run(&file.settings, &out, shard)
}

/// The comparison file `path`, with `--engine` applied when given, and its output folder.
fn load(
    path: &Path,
    engine: Option<EngineKind>,
) -> Result<(ComparisonFile, PathBuf), CompareError> {
    let mut file = ComparisonFile::parse(&read_text(path, TOML_LIMIT)?)?;
    if let Some(engine) = engine {
        file.settings = file.settings.with_engine(engine);
    }
    let out = file.output.clone().unwrap_or_else(|| default_out(path));
    Ok((file, out))
}

/// `target/experiments/<file stem>`.
fn default_out(path: &Path) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
    PathBuf::from("target/experiments").join(stem.unwrap_or_else(|| "out".into()))
}

/// Whether `text` is a comparison file (a top-level `comparison`, or the flat layout's `kind`,
/// which [`ComparisonFile::parse`] refuses saying where its keys went), not a sweep or a
/// scenario.
pub fn is_comparison(text: &str) -> bool {
    toml::from_str::<toml::Table>(text)
        .is_ok_and(|t| t.contains_key("comparison") || t.contains_key("kind"))
}

/// Merges the shards' team runs of the comparison file `path` ([`team_runs::merge`]) into `out`
/// (default: the file's output folder), with the engine the shards ran (`--engine`).
pub fn merge_file(
    path: &Path,
    inputs: &[PathBuf],
    out: Option<&Path>,
    engine: Option<EngineKind>,
) -> Result<(PathBuf, team_runs::TeamMerge), CompareError> {
    let (file, default) = load(path, engine)?;
    let Comparison::Team(exp) = &file.settings else {
        return Err(CompareError::Run(format!(
            "merge: joins the team runs (comparison fig9-10); comparison `{}` runs on one \
             machine",
            file.settings.kind()
        )));
    };
    let out = out.map_or(default, Path::to_path_buf);
    let report = team_runs::merge(exp, inputs, &out)?;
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
                "comparison = \"fig3\"\n[grid]\nnu = [100.0]\nrollouts = [5]\nseeds = 2\n[sim]\nduration = 0.1\n",
                &["fig3.png", "fig3.svg", "fig3_summary.csv", "fig3_runs.csv"][..],
            ),
            (
                "comparison = \"fig4-5\"\n[grid]\nnu = [100.0]\nrollouts = [5]\n[sim]\nduration = 0.1\n",
                &["fig4.png", "fig4.svg", "fig5.svg", "fig4-5_traj.csv"][..],
            ),
            (
                "comparison = \"fig7-8\"\n[grid]\nspacings = [5.0]\nseeds = 1\n[controller]\nrollouts = 5\n[sim]\nduration = 0.1\n[output]\npath_spacing = 5.0\n",
                &["fig7.svg", "fig8.png", "fig8.svg", "fig8_summary.csv"][..],
            ),
            (
                "comparison = \"fig9-10\"\n[grid]\nteams = [3]\nrollouts = [5]\nspeeds = [0.0, 3.0]\nseeds = 1\n[sim]\nduration = 0.1\n",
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
    fn unknown_comparison_and_unknown_field_are_errors() {
        let out = tmp("bad");
        let err = |text: &str| run_toml(text, &out).unwrap_err().to_string();
        assert!(err("comparison = \"fig99\"\n").contains("fig99"));
        let e = err("comparison = \"fig3\"\n[grid]\nnuu = [1.0]\n");
        assert!(e.contains("nuu") && e.contains("line 3"), "{e}");
        let e = err("kind = \"fig3\"\n");
        assert!(e.contains("kind"), "the old flat schema is refused: {e}");
    }

    #[test]
    fn the_cli_engine_overrides_the_files_and_each_figure_names_what_it_runs_on() {
        let parse = |text: &str| ComparisonFile::parse(text).unwrap().settings;
        let engine_of = |mut c: Comparison| c.controller_mut().engine.clone();
        let with = parse("comparison = \"fig3\"\n").with_engine(EngineKind::Reference);
        assert_eq!(engine_of(with), "reference");
        let file = parse("comparison = \"fig3\"\nengine = \"cpu\"\n[sim]\niterations = 2\n");
        assert_eq!(engine_of(file.clone()), "cpu");
        let mut with = file.with_engine(EngineKind::Batch);
        assert_eq!(with.controller_mut().engine, "batch");
        assert_eq!(with.controller_mut().iterations, 2);
        let out = tmp("engines");
        let tiny_race = parse(
            "comparison = \"fig3\"\n[grid]\nnu = [100.0]\nrollouts = [5]\nseeds = 1\n\
             [sim]\nduration = 0.1\n",
        );
        let err = run(&tiny_race.clone().with_engine(EngineKind::Auto), &out, None).unwrap_err();
        assert!(
            err.to_string()
                .contains("expected reference, cpu, batch or gpu"),
            "{err}"
        );
        let summary = run(&tiny_race.with_engine(EngineKind::Batch), &out, None).unwrap();
        assert!(summary.starts_with("controller,nu,rollouts"), "{summary}");
        let tiny_team = parse(
            "comparison = \"fig9-10\"\n[grid]\nteams = [3]\nrollouts = [8]\nspeeds = [3.0]\n\
             seeds = 1\n[sim]\nduration = 0.06\n",
        );
        let summary = run(&tiny_team.with_engine(EngineKind::Batch), &out, None).unwrap();
        assert_eq!(summary.lines().count(), 2, "{summary}");
        let _ = std::fs::remove_dir_all(&out);
    }
}
