//! Parameter sweeps (`mppi-sim sweep <sweep.toml>`): every combination of rollout count,
//! `nu` and seed for one experiment file, with a progress bar, a CSV that grows one row per
//! finished run, and a plot of mean cost against `nu` per rollout count (Fig. 2's layout).
//!
//! The CSV is rewritten whole through a temporary file and a rename after each run, so an
//! interrupted sweep never leaves a half-written file; a re-run reads it back and skips the
//! combinations already there.

use std::collections::BTreeMap;
use std::error::Error;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};
use serde::Deserialize;

use super::config::{ConfigError, Experiment};
use super::scenarios::{Overrides, RunReport, run};
use crate::engine::EngineKind;
use crate::plot::{SweepFigure, render};

/// Writes `bytes` to `path` through `path.tmp` and a rename (atomic on one file system).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

/// `[grid]` of a sweep file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridToml {
    /// Exploration factors.
    pub nu: Vec<f64>,
    /// Rollout counts.
    pub rollouts: Vec<usize>,
    /// Seeds (controller noise and process noise).
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// A sweep file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepToml {
    /// The experiment file, relative to the sweep file.
    pub experiment: PathBuf,
    /// The grid.
    pub grid: GridToml,
    /// Output directory (the CLI's `--out` overrides it).
    #[serde(default = "default_out")]
    pub output: PathBuf,
    /// Plot title.
    #[serde(default)]
    pub title: Option<String>,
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
    /// Loads a sweep file and its experiment.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let source = std::fs::read_to_string(path).map_err(|e| ConfigError {
            path: path.to_path_buf(),
            line: None,
            field: None,
            message: e.to_string(),
        })?;
        let spec: SweepToml = toml::from_str(&source).map_err(|e| ConfigError {
            path: path.to_path_buf(),
            line: e.span().map(|s| {
                source
                    .get(..s.start)
                    .map_or(1, |p| p.matches('\n').count() + 1)
            }),
            field: None,
            message: e.message().trim().to_string(),
        })?;
        let locate = |key: &str, message: &str| ConfigError {
            path: path.to_path_buf(),
            line: super::config::locate(&source, "grid", key),
            field: Some(format!("grid.{key}")),
            message: message.to_string(),
        };
        if spec.grid.nu.is_empty() || spec.grid.nu.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(locate(
                "nu",
                "need at least one value, each positive and finite",
            ));
        }
        if spec.grid.rollouts.is_empty() || spec.grid.rollouts.contains(&0) {
            return Err(locate(
                "rollouts",
                "need at least one value, each at least 1",
            ));
        }
        if spec.grid.seeds.is_empty() {
            return Err(locate("seeds", "need at least one seed"));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let experiment = Experiment::load(&base.join(&spec.experiment))?;
        Ok(Self { spec, experiment })
    }
}

/// One row of the results CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Rollouts `K`.
    pub rollouts: usize,
    /// Exploration factor.
    pub nu: f64,
    /// Seed.
    pub seed: u64,
    /// Mean running cost.
    pub mean_cost: f64,
    /// Total cost `sum q dt`.
    pub total_cost: f64,
    /// Time to goal \[s\] (NaN: never).
    pub time_to_goal: f64,
    /// Success.
    pub success: bool,
    /// Crash.
    pub crashed: bool,
    /// Mean controller iteration time \[ms\].
    pub mean_compute_ms: f64,
}

const HEADER: &str =
    "rollouts,nu,seed,mean_cost,total_cost,time_to_goal,success,crashed,mean_compute_ms";

impl Row {
    fn from_report(r: &RunReport, seed: u64) -> Self {
        Self {
            rollouts: r.rollouts,
            nu: r.nu,
            seed,
            mean_cost: r.metrics.mean_cost,
            total_cost: r.metrics.total_cost,
            time_to_goal: r.metrics.time_to_goal.unwrap_or(f64::NAN),
            success: r.metrics.success,
            crashed: r.metrics.crashed,
            mean_compute_ms: r.metrics.mean_compute_ms,
        }
    }

    fn key(&self) -> (usize, u64, u64) {
        (self.rollouts, self.nu.to_bits(), self.seed)
    }

    fn to_csv(&self) -> String {
        format!(
            "{},{},{},{:.4},{:.4},{:.3},{},{},{:.3}",
            self.rollouts,
            self.nu,
            self.seed,
            self.mean_cost,
            self.total_cost,
            self.time_to_goal,
            self.success,
            self.crashed,
            self.mean_compute_ms
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 9 {
            return None;
        }
        Some(Self {
            rollouts: f.first()?.parse().ok()?,
            nu: f.get(1)?.parse().ok()?,
            seed: f.get(2)?.parse().ok()?,
            mean_cost: f.get(3)?.parse().ok()?,
            total_cost: f.get(4)?.parse().ok()?,
            time_to_goal: f.get(5)?.parse().ok()?,
            success: f.get(6)?.parse().ok()?,
            crashed: f.get(7)?.parse().ok()?,
            mean_compute_ms: f.get(8)?.parse().ok()?,
        })
    }
}

/// Reads finished rows back (a missing file is an empty sweep; unparsable lines are dropped).
pub fn read_rows(path: &Path) -> Vec<Row> {
    std::fs::read_to_string(path)
        .map(|text| text.lines().skip(1).filter_map(Row::parse).collect())
        .unwrap_or_default()
}

fn write_rows(path: &Path, rows: &[Row]) -> std::io::Result<()> {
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
    /// Files written.
    pub files: Vec<PathBuf>,
}

impl SweepReport {
    /// Means over seeds for each `(rollouts, nu)`, by rollout count.
    pub fn table(&self) -> BTreeMap<usize, Vec<Cell>> {
        let mut acc: BTreeMap<(usize, u64), (Cell, f64)> = BTreeMap::new();
        for r in &self.rows {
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

    /// The table as Markdown: one row per `nu`, one column per rollout count; each cell is the
    /// mean cost over seeds, then (in parentheses) how many runs reached the goal and their mean
    /// time to it.
    pub fn markdown(&self) -> String {
        let table = self.table();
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
}

/// Runs (or resumes) a sweep into `out`.
pub fn run_sweep(
    sweep: &Sweep,
    engine: EngineKind,
    out: &Path,
    progress: bool,
) -> Result<SweepReport, Box<dyn Error>> {
    std::fs::create_dir_all(out)?;
    let csv = out.join("results.csv");
    let mut rows = read_rows(&csv);
    let g = &sweep.spec.grid;
    let mut todo = Vec::new();
    for &k in &g.rollouts {
        for &nu in &g.nu {
            for &seed in &g.seeds {
                todo.push(Overrides {
                    rollouts: Some(k),
                    nu: Some(nu),
                    seed: Some(seed),
                });
            }
        }
    }
    let done: std::collections::HashSet<_> = rows.iter().map(Row::key).collect();
    let before = todo.len();
    todo.retain(|o| {
        let key = (
            o.rollouts.unwrap_or(0),
            o.nu.unwrap_or(0.0).to_bits(),
            o.seed.unwrap_or(0),
        );
        !done.contains(&key)
    });
    let skipped = before - todo.len();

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
    for o in todo {
        bar.set_message(format!(
            "K = {} nu = {} seed = {}",
            o.rollouts.unwrap_or(0),
            o.nu.unwrap_or(0.0),
            o.seed.unwrap_or(0)
        ));
        let report = run(&sweep.experiment, engine, &o, None)?;
        rows.push(Row::from_report(&report, o.seed.unwrap_or(0)));
        write_rows(&csv, &rows)?;
        bar.inc(1);
    }
    bar.finish_and_clear();

    // Keep grid order in the file (resumed rows may have come in any order).
    rows.sort_by(|a, b| {
        (a.rollouts, a.nu, a.seed)
            .partial_cmp(&(b.rollouts, b.nu, b.seed))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    write_rows(&csv, &rows)?;
    let mut report = SweepReport {
        rows,
        ran,
        skipped,
        files: vec![csv],
    };
    let lines: Vec<(usize, Vec<(f64, f64)>)> = report
        .table()
        .into_iter()
        .map(|(k, v)| (k, v.into_iter().map(|e| (e.nu, e.mean_cost)).collect()))
        .collect();
    if sweep.experiment.output.plots {
        let title = sweep
            .spec
            .title
            .clone()
            .unwrap_or_else(|| format!("{} sweep", sweep.experiment.scenario.name()));
        report.files.extend(render(
            &SweepFigure {
                lines: &lines,
                title,
            },
            &out.join("sweep"),
        )?);
    }
    let table = out.join("table.md");
    write_atomically(&table, report.markdown().as_bytes())?;
    report.files.push(table);
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_through_csv() {
        let r = Row {
            rollouts: 100,
            nu: 1500.0,
            seed: 3,
            mean_cost: 123.4567,
            total_cost: 1234.5,
            time_to_goal: f64::NAN,
            success: false,
            crashed: false,
            mean_compute_ms: 1.25,
        };
        let back = Row::parse(&r.to_csv()).unwrap();
        assert_eq!(back.key(), r.key());
        assert!(back.time_to_goal.is_nan());
        assert!((back.mean_cost - 123.4567).abs() < 1e-9);
        assert!(Row::parse("1,2,3").is_none());
    }

    #[test]
    fn sweep_writes_rows_and_a_rerun_skips_them() {
        let dir = std::env::temp_dir().join(format!("mppi-sim-sweep-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let base = r#"
scenario = "cartpole"
[controller]
rollouts = 5
nu = 10.0
lambda = 1e-4
noise_std = [0.01]
[sim]
duration = 0.1
substeps = 1
[output]
plots = false
"#;
        std::fs::write(dir.join("base.toml"), base).unwrap();
        std::fs::write(
            dir.join("sweep.toml"),
            "experiment = \"base.toml\"\n[grid]\nnu = [1.0, 100.0]\nrollouts = [4]\nseeds = [0, 1]\n",
        )
        .unwrap();
        let sweep = Sweep::load(&dir.join("sweep.toml")).unwrap();
        let out = dir.join("out");
        let first = run_sweep(&sweep, EngineKind::Cpu, &out, false).unwrap();
        assert_eq!((first.ran, first.skipped, first.rows.len()), (4, 0, 4));
        // Drop one row, as if the sweep had been interrupted: the re-run does only that one.
        let csv = out.join("results.csv");
        let mut rows = read_rows(&csv);
        let dropped = rows.pop().unwrap();
        write_rows(&csv, &rows).unwrap();
        let second = run_sweep(&sweep, EngineKind::Cpu, &out, false).unwrap();
        assert_eq!((second.ran, second.skipped), (1, 3));
        let again = read_rows(&csv);
        assert_eq!(again.len(), 4);
        let redone = again.iter().find(|r| r.key() == dropped.key()).unwrap();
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
    fn atomic_write_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("mppi-sim-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.csv");
        write_atomically(&p, b"a\n").unwrap();
        write_atomically(&p, b"b\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "b\n");
        assert!(!dir.join("x.csv.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
