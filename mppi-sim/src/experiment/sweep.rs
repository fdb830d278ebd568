//! Parameter sweeps (`mppi-sim sweep <sweep.toml>`): every combination of rollout count,
//! `nu` and seed for one experiment file, with a progress bar, a CSV that grows one row per
//! finished run, and a plot of mean cost against `nu` per rollout count (Fig. 2's layout).
//!
//! The grid is checked whole before any run: no repeated value, at most [`MAX_GRID_POINTS`]
//! points, and every point valid for the experiment (rollouts that fit in memory, a sampling
//! scale every engine represents, ...), a bad one named by its `grid.*` field and line.
//!
//! The output directory is locked for the sweep ([`DirLock`]). The CSV is rewritten whole
//! through a temporary file, a rename and a directory sync after each run, so an interrupted
//! sweep never leaves a half-written file; a rerun resumes from it ([`super::resume`]): rows are
//! keyed on the hash of the resolved experiment (its last column), and lines that no longer
//! belong are moved to `results.stale.csv`.
//!
//! A sweep too large for one machine runs as shards (`--shard i/n`, [`run_sweep_part`]), each
//! into its own directory, and [`merge`](super::shard::merge) joins their CSVs.

use std::collections::{BTreeMap, HashSet};
use std::error::Error;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};
use serde::Deserialize;

use super::config::{ConfigError, Experiment, toml_error};
use super::files::{
    CSV_LIMIT, FileError, TOML_LIMIT, append, create_dir, draw, read_text, read_text_if_present,
};
use super::hash::experiment_hash;
use super::limits::MAX_GRID_POINTS;
use super::lock::DirLock;
pub use super::resume::{HEADER, Row};
use super::resume::{Point, describe, plan};
use super::scenarios::{Overrides, RunReport, check, run};
use super::shard::Shard;
use crate::engine::EngineKind;
use crate::plot::SweepFigure;

pub use super::files::write_atomically;

/// `[grid]` of a sweep file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridToml {
    /// Exploration factors.
    pub nu: Vec<f64>,
    /// Rollout counts.
    pub rollouts: Vec<usize>,
    /// Seeds (controller noise and process noise): a list, or a count `n` for the seeds
    /// `0 .. n` (what `seeds = n` means in a comparison file's `[grid]` too).
    #[serde(default = "default_seeds", deserialize_with = "count_or_list")]
    pub seeds: Vec<u64>,
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// `seeds = n` as `0 .. n` (at most [`MAX_GRID_POINTS`]), or the list as given.
fn count_or_list<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<u64>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Seeds {
        Count(u64),
        List(Vec<u64>),
    }
    match Seeds::deserialize(d).map_err(|_| {
        serde::de::Error::custom("expected a count of seeds or a list of seeds (integers)")
    })? {
        Seeds::Count(n) if n > MAX_GRID_POINTS as u64 => Err(serde::de::Error::custom(format!(
            "{n} seeds: at most {MAX_GRID_POINTS}"
        ))),
        Seeds::Count(n) => Ok((0..n).collect()),
        Seeds::List(v) => Ok(v),
    }
}

/// A sweep file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepToml {
    /// The experiment file, relative to the sweep file.
    pub experiment: PathBuf,
    /// The grid.
    pub grid: GridToml,
    /// `[output]`: where and how the results go.
    #[serde(default)]
    pub output: SweepOutputToml,
}

/// `[output]` of a sweep file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepOutputToml {
    /// Output directory (default `out/sweep`; the CLI's `--out` overrides it).
    #[serde(default = "default_out")]
    pub dir: PathBuf,
    /// Plot title.
    #[serde(default)]
    pub title: Option<String>,
}

impl Default for SweepOutputToml {
    fn default() -> Self {
        Self {
            dir: default_out(),
            title: None,
        }
    }
}

fn default_out() -> PathBuf {
    PathBuf::from("out/sweep")
}

/// A loaded sweep: its settings and the experiment it varies.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The sweep file's contents.
    pub spec: SweepToml,
    /// The base experiment.
    pub experiment: Experiment,
}

impl Sweep {
    /// Loads a sweep file and its experiment, and checks every grid point.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let source = read_text(path, TOML_LIMIT)?;
        let spec: SweepToml = toml::from_str(&source).map_err(|e| toml_error(&source, path, &e))?;
        let locate = |key: &str, message: String| ConfigError {
            path: path.to_path_buf(),
            line: super::config::locate(&source, "grid", key),
            field: Some(format!("grid.{key}")),
            message,
        };
        let g = &spec.grid;
        if g.nu.is_empty() || g.nu.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(locate(
                "nu",
                "need at least one value, each positive and finite".into(),
            ));
        }
        if g.rollouts.is_empty() || g.rollouts.contains(&0) {
            return Err(locate(
                "rollouts",
                "need at least one value, each at least 1".into(),
            ));
        }
        if g.seeds.is_empty() {
            return Err(locate("seeds", "need at least one seed".into()));
        }
        let nu_bits: Vec<u64> = g.nu.iter().map(|v| v.to_bits()).collect();
        let rollouts: Vec<u64> = g.rollouts.iter().map(|&k| k as u64).collect();
        let repeats = [
            (
                "nu",
                first_repeat(&nu_bits).map(|b| f64::from_bits(b).to_string()),
            ),
            ("rollouts", first_repeat(&rollouts).map(|k| k.to_string())),
            ("seeds", first_repeat(&g.seeds).map(|s| s.to_string())),
        ];
        for (key, value) in repeats {
            if let Some(v) = value {
                return Err(locate(
                    key,
                    format!("{v} appears more than once (each point runs once)"),
                ));
            }
        }
        let points =
            g.nu.len()
                .checked_mul(g.rollouts.len())
                .and_then(|n| n.checked_mul(g.seeds.len()));
        if points.is_none_or(|n| n > MAX_GRID_POINTS) {
            return Err(locate(
                "nu",
                format!(
                    "the grid has {} x {} x {} (nu x rollouts x seeds) points; allowed at most \
                     {MAX_GRID_POINTS}",
                    g.nu.len(),
                    g.rollouts.len(),
                    g.seeds.len()
                ),
            ));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let experiment = Experiment::load(&base.join(&spec.experiment))?;
        // Validity depends on the rollout count and on nu separately (memory; sampling scale):
        // each value is checked against the other's first value.
        let point = |k: usize, nu: f64| Overrides {
            rollouts: Some(k),
            nu: Some(nu),
            seed: None,
        };
        // The experiment's message already starts with the value.
        let regrid = |key: &str, e: ConfigError| {
            if e.field.as_deref() == Some(format!("controller.{key}").as_str()) {
                locate(key, e.message)
            } else {
                e
            }
        };
        for &k in &g.rollouts {
            check(&point(k, g.nu[0]).apply(&experiment)).map_err(|e| regrid("rollouts", e))?;
        }
        for &nu in &g.nu {
            check(&point(g.rollouts[0], nu).apply(&experiment)).map_err(|e| regrid("nu", e))?;
        }
        Ok(Self { spec, experiment })
    }

    /// Every point of the grid (rollouts, then nu, then seed), with its experiment hash.
    pub fn points(&self, engine: EngineKind) -> Vec<(Overrides, Point)> {
        let g = &self.spec.grid;
        let mut out = Vec::new();
        for &k in &g.rollouts {
            for &nu in &g.nu {
                for &seed in &g.seeds {
                    let o = Overrides {
                        rollouts: Some(k),
                        nu: Some(nu),
                        seed: Some(seed),
                    };
                    let hash = experiment_hash(&o.apply(&self.experiment), engine);
                    out.push((
                        o,
                        Point {
                            rollouts: k,
                            nu,
                            seed,
                            hash,
                        },
                    ));
                }
            }
        }
        out
    }
}

/// The first value seen twice.
fn first_repeat(values: &[u64]) -> Option<u64> {
    let mut seen = HashSet::new();
    values.iter().copied().find(|v| !seen.insert(*v))
}

fn row_from(r: &RunReport, seed: u64, hash: &str) -> Row {
    Row {
        rollouts: r.rollouts,
        nu: r.nu,
        seed,
        mean_cost: r.metrics.mean_cost,
        total_cost: r.metrics.total_cost,
        time_to_goal: r.metrics.time_to_goal.unwrap_or(f64::NAN),
        success: r.metrics.success,
        crashed: r.metrics.crashed,
        mean_compute_ms: r.metrics.mean_compute_ms,
        hash: hash.to_string(),
    }
}

/// Reads the well-formed rows of a results CSV (a missing file has none).
pub fn read_rows(path: &Path) -> Result<Vec<Row>, FileError> {
    Ok(read_text_if_present(path, CSV_LIMIT)?
        .map(|text| text.lines().skip(1).filter_map(Row::parse).collect())
        .unwrap_or_default())
}

pub(crate) fn write_rows<'a>(
    path: &Path,
    rows: impl Iterator<Item = &'a Row>,
) -> Result<(), FileError> {
    let mut text = String::from(HEADER);
    text.push('\n');
    for r in rows {
        text.push_str(&r.to_csv());
        text.push('\n');
    }
    write_atomically(path, text.as_bytes())
}

/// One `(rollouts, nu)` cell of a sweep, averaged over seeds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    /// Exploration factor.
    pub nu: f64,
    /// Mean over seeds of the mean running cost.
    pub mean_cost: f64,
    /// Mean time to goal over the runs that reached it \[s\] (NaN if none did).
    pub time_to_goal: f64,
    /// Runs that reached the goal.
    pub reached: usize,
    /// Runs.
    pub runs: usize,
}

/// What a sweep did.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepReport {
    /// All rows (earlier and new), in grid order.
    pub rows: Vec<Row>,
    /// Runs done now.
    pub ran: usize,
    /// Runs skipped because the CSV had them.
    pub skipped: usize,
    /// What the sweep did besides running (lines set aside, a stale lock taken over).
    pub notes: Vec<String>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

impl SweepReport {
    /// Means over seeds for each `(rollouts, nu)`, by rollout count.
    pub fn table(&self) -> BTreeMap<usize, Vec<Cell>> {
        table(&self.rows)
    }

    /// The table as Markdown: one row per `nu`, one column per rollout count; each cell is the
    /// mean cost over seeds, then (in parentheses) how many runs reached the goal and their mean
    /// time to it.
    pub fn markdown(&self) -> String {
        markdown(&self.rows)
    }
}

/// [`SweepReport::table`] of any rows (a merge's too).
pub(crate) fn table(rows: &[Row]) -> BTreeMap<usize, Vec<Cell>> {
    let mut acc: BTreeMap<(usize, u64), (Cell, f64)> = BTreeMap::new();
    for r in rows {
        let empty = Cell {
            nu: r.nu,
            mean_cost: 0.0,
            time_to_goal: f64::NAN,
            reached: 0,
            runs: 0,
        };
        let e = acc
            .entry((r.rollouts, r.nu.to_bits()))
            .or_insert((empty, 0.0));
        e.0.mean_cost += r.mean_cost;
        if r.time_to_goal.is_finite() {
            e.0.reached += 1;
            e.1 += r.time_to_goal;
        }
        e.0.runs += 1;
    }
    let mut out: BTreeMap<usize, Vec<Cell>> = BTreeMap::new();
    for ((k, _), (mut cell, goal_sum)) in acc {
        cell.mean_cost /= cell.runs.max(1) as f64;
        if cell.reached > 0 {
            cell.time_to_goal = goal_sum / cell.reached as f64;
        }
        out.entry(k).or_default().push(cell);
    }
    for v in out.values_mut() {
        v.sort_by(|a, b| a.nu.total_cmp(&b.nu));
    }
    out
}

/// [`SweepReport::markdown`] of any rows.
pub(crate) fn markdown(rows: &[Row]) -> String {
    let table = table(rows);
    let ks: Vec<usize> = table.keys().copied().collect();
    let mut nus: Vec<f64> = table.values().flatten().map(|e| e.nu).collect();
    nus.sort_by(f64::total_cmp);
    nus.dedup();
    let mut s = String::from("| nu |");
    for k in &ks {
        let _ = write!(s, " K = {k} |");
    }
    s.push_str("\n| ---: |");
    for _ in &ks {
        s.push_str(" ---: |");
    }
    s.push('\n');
    for nu in nus {
        let _ = write!(s, "| {nu} |");
        for k in &ks {
            match table.get(k).and_then(|v| v.iter().find(|e| e.nu == nu)) {
                Some(c) if c.reached > 0 => {
                    let _ = write!(
                        s,
                        " {:.1} ({}/{}, {:.2} s) |",
                        c.mean_cost, c.reached, c.runs, c.time_to_goal
                    );
                }
                Some(c) => {
                    let _ = write!(s, " {:.1} (0/{}) |", c.mean_cost, c.runs);
                }
                None => s.push_str(" - |"),
            }
        }
        s.push('\n');
    }
    s
}

/// Writes `table.md` and, if `plot` and the experiment asks for plots, `sweep.png`/`.svg` for
/// `rows` into `out`; returns the files written.
pub(crate) fn write_summary(
    sweep: &Sweep,
    rows: &[Row],
    out: &Path,
    plot: bool,
) -> Result<Vec<PathBuf>, FileError> {
    let mut files = Vec::new();
    if plot && sweep.experiment.output.plots {
        let lines: Vec<(usize, Vec<(f64, f64)>)> = table(rows)
            .into_iter()
            .map(|(k, v)| (k, v.into_iter().map(|e| (e.nu, e.mean_cost)).collect()))
            .collect();
        let title = sweep
            .spec
            .output
            .title
            .clone()
            .unwrap_or_else(|| format!("{} sweep", sweep.experiment.scenario.name()));
        files.extend(draw(
            &SweepFigure {
                lines: &lines,
                title,
            },
            &out.join("sweep"),
        )?);
    }
    let path = out.join("table.md");
    write_atomically(&path, markdown(rows).as_bytes())?;
    files.push(path);
    Ok(files)
}

/// Runs (or resumes) a sweep into `out`, holding its lock throughout.
pub fn run_sweep(
    sweep: &Sweep,
    engine: EngineKind,
    out: &Path,
    progress: bool,
) -> Result<SweepReport, Box<dyn Error>> {
    run_sweep_part(sweep, engine, out, None, progress)
}

/// [`run_sweep`] of one [`Shard`]'s points (`None`: all of them). The CSV keeps every row of
/// the grid found in `out`, whichever shard ran it, so a shard run into a merged directory
/// only fills in its own missing points; `skipped` counts the shard's points only. A shard
/// writes the table of its directory's rows but no plot: a shard's plot is a scatter of
/// fragments, and [`merge`](super::shard::merge) draws the whole one.
pub fn run_sweep_part(
    sweep: &Sweep,
    engine: EngineKind,
    out: &Path,
    shard: Option<Shard>,
    progress: bool,
) -> Result<SweepReport, Box<dyn Error>> {
    let mine = |i: usize| shard.is_none_or(|s| s.owns(i));
    create_dir(out)?;
    let lock = DirLock::acquire(out)?;
    let mut notes = Vec::new();
    if let Some(holder) = &lock.took_over {
        notes.push(format!(
            "took over a stale lock ({holder}: no longer running)"
        ));
    }
    let csv = out.join("results.csv");
    let (overrides, points): (Vec<Overrides>, Vec<Point>) =
        sweep.points(engine).into_iter().unzip();
    let old = read_text_if_present(&csv, CSV_LIMIT)?;
    let resume = plan(old.as_deref(), &points);
    if !resume.aside.is_empty() {
        // Saved before the CSV is rewritten without them: nothing is lost at any moment.
        let stale = out.join("results.stale.csv");
        let text: String = resume.aside.iter().map(|(_, l)| format!("{l}\n")).collect();
        append(&stale, &text)?;
        notes.push(format!(
            "{} lines of {} moved to {} ({})",
            resume.aside.len(),
            csv.display(),
            stale.display(),
            describe(&resume.aside)
        ));
    }
    let mut done = resume.done;
    let skipped = (done.iter().enumerate())
        .filter(|(i, r)| r.is_some() && mine(*i))
        .count();
    let todo: Vec<usize> = resume.todo.into_iter().filter(|&i| mine(i)).collect();
    write_rows(&csv, done.iter().flatten())?;

    let bar = if progress {
        ProgressBar::new(todo.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let ran = todo.len();
    for i in todo {
        let (o, p) = (&overrides[i], &points[i]);
        bar.set_message(format!(
            "K = {} nu = {} seed = {}",
            p.rollouts, p.nu, p.seed
        ));
        let report = run(&sweep.experiment, engine, o, None)?;
        done[i] = Some(row_from(&report, p.seed, &p.hash));
        // Grid order in the file, rewritten whole after each run.
        write_rows(&csv, done.iter().flatten())?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let rows: Vec<Row> = done.into_iter().flatten().collect();

    let files = write_summary(sweep, &rows, out, shard.is_none())?;
    drop(lock);
    Ok(SweepReport {
        rows,
        ran,
        skipped,
        notes,
        files: std::iter::once(csv).chain(files).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_writes_rows_and_a_rerun_does_only_the_missing_ones() {
        let dir = std::env::temp_dir().join(format!("mppi-sim-sweep-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let base = "scenario = \"cartpole\"\n[controller]\nrollouts = 5\nnu = 10.0\n\
                    lambda = 1e-4\nnoise_std = [0.01]\n[sim]\nduration = 0.1\nsubsteps = 1\n\
                    [output]\nplots = false\n";
        std::fs::write(dir.join("base.toml"), base).unwrap();
        std::fs::write(
            dir.join("sweep.toml"),
            "experiment = \"base.toml\"\n[grid]\nnu = [1.0, 100.0]\nrollouts = [4]\n\
             seeds = [0, 1]\n",
        )
        .unwrap();
        let sweep = Sweep::load(&dir.join("sweep.toml")).unwrap();
        let out = dir.join("out");
        let first = run_sweep(&sweep, EngineKind::Cpu, &out, false).unwrap();
        assert_eq!((first.ran, first.skipped, first.rows.len()), (4, 0, 4));
        assert!(first.notes.is_empty(), "{:?}", first.notes);
        // Drop one row, as if the sweep had been interrupted: the rerun does only that one.
        let csv = out.join("results.csv");
        let mut rows = read_rows(&csv).unwrap();
        let dropped = rows.pop().unwrap();
        write_rows(&csv, rows.iter()).unwrap();
        let second = run_sweep(&sweep, EngineKind::Cpu, &out, false).unwrap();
        assert_eq!((second.ran, second.skipped), (1, 3));
        let again = read_rows(&csv).unwrap();
        assert_eq!(again.len(), 4);
        let redone = again.iter().find(|r| r.hash == dropped.hash).unwrap();
        assert_eq!(
            redone.mean_cost.to_bits(),
            dropped.mean_cost.to_bits(),
            "runs are deterministic"
        );
        assert!(second.markdown().contains("| 100 |"));
        // A bad grid names its field and line.
        std::fs::write(
            dir.join("bad.toml"),
            "experiment = \"base.toml\"\n[grid]\nnu = [-1.0]\nrollouts = [4]\n",
        )
        .unwrap();
        let err = Sweep::load(&dir.join("bad.toml")).unwrap_err();
        assert_eq!((err.field.as_deref(), err.line), (Some("grid.nu"), Some(3)));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_grid_is_capped_in_points() {
        let dir = std::env::temp_dir().join(format!("mppi-sim-grid-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let nus: Vec<String> = (1..=1000).map(|i| format!("{i}.0")).collect();
        let ks: Vec<String> = (1..=101).map(|i| i.to_string()).collect();
        std::fs::write(
            dir.join("big.toml"),
            format!(
                "experiment = \"none.toml\"\n[grid]\nnu = [{}]\nrollouts = [{}]\n",
                nus.join(", "),
                ks.join(", ")
            ),
        )
        .unwrap();
        let err = Sweep::load(&dir.join("big.toml")).unwrap_err();
        assert!(err.message.contains("1000 x 101 x 1"), "{err}");
        assert_eq!(err.field.as_deref(), Some("grid.nu"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn seeds_are_a_list_or_a_count_from_zero() {
        let grid = |seeds: &str| {
            toml::from_str::<GridToml>(&format!("nu = [1.0]\nrollouts = [4]\n{seeds}"))
                .map(|g| g.seeds)
                .map_err(|e| e.to_string())
        };
        assert_eq!(grid("seeds = 3").unwrap(), vec![0, 1, 2]);
        assert_eq!(grid("seeds = [5, 9]").unwrap(), vec![5, 9]);
        assert_eq!(grid("").unwrap(), vec![0]);
        assert_eq!(grid("seeds = 0").unwrap(), Vec::<u64>::new());
        let e = grid(&format!("seeds = {}", MAX_GRID_POINTS + 1)).unwrap_err();
        assert!(e.contains("at most"), "{e}");
        let e = grid("seeds = \"all\"").unwrap_err();
        assert!(e.contains("count of seeds or a list"), "{e}");
    }
}
