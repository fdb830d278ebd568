//! A sweep over several machines: `mppi-sim sweep <sweep.toml> --shard i/n` runs one share of
//! the grid, and `mppi-sim merge <sweep.toml> <dir>...` joins the shards' CSVs into one.
//!
//! Shards are 1-based (`1 <= i <= n`, as a Slurm array `--array=1-n` numbers its tasks): point
//! `j` of [`Sweep::points`] (0-based) belongs to shard `j % n + 1`, so the `n` shards cover every
//! point once, whatever the grid, and the same `i/n` always names the same points. Each shard
//! writes its own directory (default `<output>/shard-i-of-n`), so shards share no lock or file.
//!
//! A merge keys rows on the experiment hash exactly as a resume does ([`plan`]): a row is taken
//! only if its hash is a grid point's and its `rollouts, nu, seed` agree. The merged CSV has the
//! single-machine format, rows in grid order, so `mppi-sim sweep <sweep.toml> --out <merged>`
//! resumes from it and runs only the missing points.

use std::collections::{BTreeSet, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use super::files::{CSV_LIMIT, FileError, append, create_dir, read_text};
use super::lock::{DirLock, LOCK_FILE, LockError};
use super::resume::{Aside, Point, Row, describe, plan};
use super::sweep::{Cell, Sweep, markdown, table, write_rows, write_summary};
use crate::engine::EngineKind;

/// One share of a sweep's grid: shard `index` of `count` (1-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    index: usize,
    count: usize,
}

/// A `--shard` value that is not `i/n` with `1 <= i <= n`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShardError {
    /// The value given.
    pub given: String,
}

impl fmt::Display for ShardError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let given = if self.given.is_empty() {
            "nothing"
        } else {
            &self.given
        };
        write!(f, "--shard: expected i/n with 1 <= i <= n, got {given}")
    }
}

impl std::error::Error for ShardError {}

impl Shard {
    /// Shard `index` of `count`, `1 <= index <= count`.
    pub fn new(index: usize, count: usize) -> Result<Self, ShardError> {
        if (1..=count).contains(&index) {
            Ok(Self { index, count })
        } else {
            Err(ShardError {
                given: format!("{index}/{count}"),
            })
        }
    }

    /// Which shard, 1-based.
    pub fn index(self) -> usize {
        self.index
    }

    /// How many shards.
    pub fn count(self) -> usize {
        self.count
    }

    /// Whether point `j` (0-based, in [`Sweep::points`] order) is this shard's.
    pub fn owns(self, j: usize) -> bool {
        j % self.count == self.index - 1
    }

    /// The shard of point `j` among `count` shards (`count >= 1`).
    fn of(j: usize, count: usize) -> Self {
        Self {
            index: j % count + 1,
            count,
        }
    }

    /// How many of `points` grid points are this shard's.
    pub fn share(self, points: usize) -> usize {
        (points + self.count - self.index) / self.count
    }

    /// The default directory name of the shard, `shard-i-of-n`.
    pub fn dir_name(self) -> String {
        format!("shard-{}-of-{}", self.index, self.count)
    }

    /// The shard a directory named by [`Shard::dir_name`] holds.
    fn from_dir_name(name: &str) -> Option<Self> {
        let (i, n) = name.strip_prefix("shard-")?.split_once("-of-")?;
        Self::new(i.parse().ok()?, n.parse().ok()?).ok()
    }
}

impl FromStr for Shard {
    type Err = ShardError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || ShardError {
            given: s.to_string(),
        };
        let (i, n) = s.trim().split_once('/').ok_or_else(err)?;
        let (i, n) = (i.trim().parse(), n.trim().parse());
        let (Ok(i), Ok(n)) = (i, n) else {
            return Err(err());
        };
        Self::new(i, n).map_err(|_| err())
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// A point as the messages name it: `K = 4, nu = 1, seed = 0 (experiment_hash 0123...)`.
pub fn name_point(p: &Point) -> String {
    format!(
        "K = {}, nu = {}, seed = {} (experiment_hash {})",
        p.rollouts, p.nu, p.seed, p.hash
    )
}

/// One point with different results in two files.
#[derive(Clone, Debug, PartialEq)]
pub struct Conflict {
    /// The point.
    pub point: Point,
    /// The file its first row came from, and that row.
    pub first: (PathBuf, String),
    /// The other file, and its row.
    pub second: (PathBuf, String),
    /// How many other points conflict.
    pub more: usize,
}

impl fmt::Display for Conflict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (a, b) = (self.first.0.display(), self.second.0.display());
        write!(
            f,
            "merge: point {} is in both {a} and {b} with different results:\n  {a}: {}\n  {b}: \
             {}\n",
            name_point(&self.point),
            self.first.1,
            self.second.1
        )?;
        if self.more > 0 {
            write!(f, "and {} more points conflict; ", self.more)?;
        }
        write!(
            f,
            "nothing was written: remove the wrong rows (or directory) and merge again"
        )
    }
}

/// Why a merge wrote nothing.
#[derive(Debug)]
pub enum MergeError {
    /// No input directory.
    NoInputs,
    /// A point has different results in two files (boxed: it is large).
    Conflict(Box<Conflict>),
    /// An input could not be read, or the output written.
    File(FileError),
    /// The output directory is locked.
    Lock(LockError),
}

impl fmt::Display for MergeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoInputs => write!(f, "merge: no shard directory given"),
            Self::Conflict(c) => c.fmt(f),
            Self::File(e) => e.fmt(f),
            Self::Lock(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for MergeError {}

impl From<FileError> for MergeError {
    fn from(e: FileError) -> Self {
        Self::File(e)
    }
}

impl From<LockError> for MergeError {
    fn from(e: LockError) -> Self {
        Self::Lock(e)
    }
}

/// What a merge did.
#[derive(Clone, Debug, PartialEq)]
pub struct MergeReport {
    /// The merged rows, in grid order.
    pub rows: Vec<Row>,
    /// The grid's points.
    pub points: usize,
    /// The points no input had, in grid order.
    pub missing: Vec<Point>,
    /// What the merge did besides merging (rows left out, duplicates kept once, ...).
    pub notes: Vec<String>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

impl MergeReport {
    /// Whether every point of the grid is in the merged CSV.
    pub fn is_complete(&self) -> bool {
        self.missing.is_empty()
    }

    /// Means over seeds for each `(rollouts, nu)` (as [`SweepReport::table`](super::SweepReport::table)).
    pub fn table(&self) -> std::collections::BTreeMap<usize, Vec<Cell>> {
        table(&self.rows)
    }

    /// The table as Markdown (as [`SweepReport::markdown`](super::SweepReport::markdown)).
    pub fn markdown(&self) -> String {
        markdown(&self.rows)
    }
}

/// The results CSV of an input: `<dir>/results.csv`, or the path itself if it is a file.
fn csv_of(input: &Path) -> PathBuf {
    if input.is_dir() {
        input.join("results.csv")
    } else {
        input.to_path_buf()
    }
}

/// Whether two paths name the same file (by canonical path once both exist).
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

/// Merges the results CSVs of `inputs` (sweep output directories, or CSV files) into
/// `out/results.csv`, holding `out`'s lock, and writes the table and plot of a full sweep.
///
/// Rows that are no point of `sweep` (run on another engine, of an edited experiment, damaged)
/// are left out and reported; the inputs are never modified. A point found in two files is
/// kept once if both rows agree on every result (the compute time, a measurement of the
/// machine, may differ); if they disagree the merge fails before writing anything, naming the
/// point and both files. A CSV already in `out` is merged too, so that nothing in it is lost
/// (its unmergeable lines move to `out/results.stale.csv`, as a resume would move them).
/// Missing points leave a partial merge, written all the same and listed in the report.
pub fn merge(
    sweep: &Sweep,
    engine: EngineKind,
    inputs: &[PathBuf],
    out: &Path,
) -> Result<MergeReport, MergeError> {
    if inputs.is_empty() {
        return Err(MergeError::NoInputs);
    }
    create_dir(out)?;
    let lock = DirLock::acquire(out)?;
    let mut notes = Vec::new();
    if let Some(holder) = &lock.took_over {
        notes.push(format!(
            "took over a stale lock ({holder}: no longer running)"
        ));
    }
    let points: Vec<Point> = sweep.points(engine).into_iter().map(|(_, p)| p).collect();
    let merged_csv = out.join("results.csv");
    let mut sources: Vec<PathBuf> = Vec::new();
    for input in inputs {
        let csv = csv_of(input);
        if sources.iter().any(|s| same_file(s, &csv)) {
            notes.push(format!("{} is given twice; read once", csv.display()));
            continue;
        }
        if input.is_dir() && !same_file(input, out) && input.join(LOCK_FILE).exists() {
            notes.push(format!(
                "{} is locked: a sweep may still be running there (its rows so far are merged)",
                input.display()
            ));
        }
        sources.push(csv);
    }
    if merged_csv.exists() && !sources.iter().any(|s| same_file(s, &merged_csv)) {
        notes.push(format!(
            "{} already existed: its rows are merged too",
            merged_csv.display()
        ));
        sources.push(merged_csv.clone());
    }

    // For each point, its row and the source it came from.
    let mut kept: Vec<Option<(Row, usize)>> = vec![None; points.len()];
    let mut conflicts = Vec::new();
    let (mut identical, mut retimed) = (0usize, 0usize);
    let mut stale_text = String::new();
    for (s, path) in sources.iter().enumerate() {
        let text = read_text(path, CSV_LIMIT)?;
        let r = plan(Some(&text), &points);
        if !r.aside.is_empty() {
            if same_file(path, &merged_csv) {
                // This file is about to be rewritten: its lines are saved, not dropped.
                stale_text.extend(r.aside.iter().map(|(_, l)| format!("{l}\n")));
                notes.push(format!(
                    "{} lines of {} moved to {} ({})",
                    r.aside.len(),
                    path.display(),
                    out.join("results.stale.csv").display(),
                    describe(&r.aside)
                ));
            } else {
                let hint = if r.aside.iter().any(|(a, _)| *a == Aside::NotInGrid) {
                    "; a row run on another --engine has another hash"
                } else {
                    ""
                };
                notes.push(format!(
                    "{} lines of {} not merged ({}{hint})",
                    r.aside.len(),
                    path.display(),
                    describe(&r.aside)
                ));
            }
        }
        for (i, row) in r.done.into_iter().enumerate() {
            let Some(row) = row else { continue };
            match &kept[i] {
                None => kept[i] = Some((row, s)),
                Some((k, _)) if k.to_csv() == row.to_csv() => identical += 1,
                Some((k, _)) if same_results(k, &row) => retimed += 1,
                Some((k, first)) => conflicts.push((i, *first, s, k.to_csv(), row.to_csv())),
            }
        }
    }
    if let Some((i, a, b, row_a, row_b)) = conflicts.first().cloned() {
        return Err(MergeError::Conflict(Box::new(Conflict {
            point: points[i].clone(),
            first: (sources[a].clone(), row_a),
            second: (sources[b].clone(), row_b),
            more: conflicts.len() - 1,
        })));
    }
    if identical > 0 {
        notes.push(format!(
            "{identical} points were in more than one file with identical rows: kept one of each"
        ));
    }
    if retimed > 0 {
        notes.push(format!(
            "{retimed} points were in more than one file with the same results but different \
             compute times: kept the first file's row of each"
        ));
    }
    if !stale_text.is_empty() {
        append(&out.join("results.stale.csv"), &stale_text)?;
    }

    // A repeated hash is one point, the first (as in a resume).
    let mut first: HashMap<&str, usize> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        first.entry(p.hash.as_str()).or_insert(i);
    }
    let missing: Vec<usize> = (0..points.len())
        .filter(|&i| kept[i].is_none() && first.get(points[i].hash.as_str()) == Some(&i))
        .collect();
    if let Some(note) = missing_shards(inputs, &missing) {
        notes.push(note);
    }
    let rows: Vec<Row> = kept.into_iter().flatten().map(|(r, _)| r).collect();
    write_rows(&merged_csv, rows.iter())?;
    let mut files = vec![merged_csv];
    files.extend(write_summary(sweep, &rows, out, true)?);
    drop(lock);
    Ok(MergeReport {
        rows,
        points: points.len(),
        missing: missing.into_iter().map(|i| points[i].clone()).collect(),
        notes,
        files,
    })
}

/// Equal in every column but the compute time.
fn same_results(a: &Row, b: &Row) -> bool {
    let strip = |r: &Row| {
        Row {
            mean_compute_ms: 0.0,
            ..r.clone()
        }
        .to_csv()
    };
    strip(a) == strip(b)
}

/// Which shards the missing points are of, when the inputs are `shard-i-of-n` directories of one
/// `n`: says which array tasks to rerun.
fn missing_shards(inputs: &[PathBuf], missing: &[usize]) -> Option<String> {
    if missing.is_empty() {
        return None;
    }
    let counts: BTreeSet<usize> = inputs
        .iter()
        .filter_map(|p| Shard::from_dir_name(p.file_name()?.to_str()?))
        .map(Shard::count)
        .collect();
    let [n] = counts.into_iter().collect::<Vec<_>>()[..] else {
        return None;
    };
    let shards: BTreeSet<usize> = missing.iter().map(|&j| Shard::of(j, n).index()).collect();
    let list: Vec<String> = shards.iter().map(|i| format!("{i}/{n}")).collect();
    Some(format!(
        "the missing points are those of shard{} {}",
        if list.len() == 1 { "" } else { "s" },
        list.join(", ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_one_based_and_refuse_the_rest_naming_the_flag() {
        assert_eq!("2/3".parse(), Ok(Shard { index: 2, count: 3 }));
        assert_eq!(
            " 1 / 1 ".parse::<Shard>().map(|s| s.to_string()),
            Ok("1/1".into())
        );
        for bad in [
            "0/3", "4/3", "1/0", "x", "", "1/", "/3", "-1/3", "1/3/5", "1.5/3",
        ] {
            let err = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(
                err.starts_with("--shard: expected i/n with 1 <= i <= n, got "),
                "{bad}: {err}"
            );
        }
        assert!(
            "0/4"
                .parse::<Shard>()
                .unwrap_err()
                .to_string()
                .ends_with("got 0/4")
        );
    }

    #[test]
    fn n_shards_cover_every_point_once() {
        for n in 1..=7 {
            for points in [0, 1, 5, 6, 7, 20] {
                let shards: Vec<Shard> = (1..=n).map(|i| Shard::new(i, n).unwrap()).collect();
                for j in 0..points {
                    assert_eq!(shards.iter().filter(|s| s.owns(j)).count(), 1);
                    assert!(Shard::of(j, n).owns(j));
                }
                let shares: usize = shards.iter().map(|s| s.share(points)).sum();
                assert_eq!(shares, points);
                for s in &shards {
                    assert_eq!(s.share(points), (0..points).filter(|&j| s.owns(j)).count());
                }
            }
        }
    }

    #[test]
    fn shard_directories_are_named_and_recognised() {
        let s = Shard::new(3, 8).unwrap();
        assert_eq!(s.dir_name(), "shard-3-of-8");
        assert_eq!(Shard::from_dir_name(&s.dir_name()), Some(s));
        assert_eq!(Shard::from_dir_name("shard-9-of-8"), None);
        assert_eq!(Shard::from_dir_name("out"), None);
    }
}
