//! The team runs of Figs. 9-10 as a table that outgrows one machine:
//! `mppi-sim compare <fig9-10.toml> --shard i/n` flies one share of the grid, and
//! `mppi-sim merge <fig9-10.toml> <dir>...` joins the shards' `fig9-10_runs.csv` into the runs,
//! the summary and Fig. 10 of a single-machine run.
//!
//! Flight `j` of [`TeamExperiment::flights`] (0-based: team, then trunk speed, then `K`, then
//! seed) belongs to shard `j % n + 1`, as a sweep's points do
//! ([`Shard`](crate::experiment::Shard)). Each row records the
//! hash of the settings its result depends on (everything but the grid, the engine included), so
//! a merge takes a row only for a flight of the grid flown with the same settings. The same
//! flight in two files with different results is refused, naming both, before anything is
//! written; the same row twice is kept once. Fig. 9 (one flight's paths) is drawn by the shard
//! that flies it, and the merge copies it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::team::{FlightKey, TeamExperiment, summarize};
use super::{CompareError, write_file};
use crate::experiment::files::{CSV_LIMIT, read_text};

/// The runs table's file name.
pub const RUNS_FILE: &str = "fig9-10_runs.csv";
/// Its header.
pub const RUNS_HEADER: &str =
    "team,speed,rollouts,seed,success,time,end,vehicle,min_altitude,settings_hash";
/// The files of Fig. 9, which the shard that flies its flight draws.
const FIG9_FILES: [&str; 2] = ["fig9.png", "fig9.svg"];

/// One flight's row.
#[derive(Clone, Debug, PartialEq)]
pub struct RunRow {
    /// Which flight.
    pub key: FlightKey,
    /// Whether every vehicle got through uncrashed.
    pub success: bool,
    /// End time \[s\].
    pub time: f64,
    /// How it ended (`through`, `trunk`, `ground`, `collision`, `diverged`, `timed_out`).
    pub end: String,
    /// The vehicle that crashed, if one did (an empty field).
    pub vehicle: Option<usize>,
    /// The lowest altitude any vehicle reached \[m\] (an empty field for a diverged flight).
    pub min_altitude: Option<f64>,
    /// [`TeamExperiment::settings_hash`] of the settings it was flown with.
    pub hash: String,
}

impl RunRow {
    /// The CSV line (no newline); `f64` in shortest round-trip form, so [`RunRow::parse`] gives
    /// the same row back.
    pub fn line(&self) -> String {
        let k = &self.key;
        let vehicle = self.vehicle.map(|v| v.to_string()).unwrap_or_default();
        let min_altitude = self.min_altitude.map(|z| z.to_string()).unwrap_or_default();
        format!(
            "{},{},{},{},{},{},{},{vehicle},{min_altitude},{}",
            k.team, k.speed, k.rollouts, k.seed, self.success, self.time, self.end, self.hash
        )
    }

    /// A row of a runs CSV, or what is wrong with it.
    pub fn parse(line: &str) -> Result<Self, String> {
        let f: Vec<&str> = line.split(',').collect();
        let [
            team,
            speed,
            rollouts,
            seed,
            success,
            time,
            end,
            vehicle,
            min_altitude,
            hash,
        ] = f[..]
        else {
            return Err(format!("expected 10 fields, found {}", f.len()));
        };
        let bad = |name: &str, v: &str| format!("{name} `{v}` is not a number");
        // An empty field is `None`.
        fn optional<T: core::str::FromStr>(v: &str) -> Result<Option<T>, ()> {
            (!v.is_empty())
                .then(|| v.parse().map_err(|_| ()))
                .transpose()
        }
        Ok(Self {
            key: FlightKey {
                team: team.parse().map_err(|_| bad("team", team))?,
                speed: speed.parse().map_err(|_| bad("speed", speed))?,
                rollouts: rollouts.parse().map_err(|_| bad("rollouts", rollouts))?,
                seed: seed.parse().map_err(|_| bad("seed", seed))?,
            },
            success: success
                .parse()
                .map_err(|_| format!("success `{success}` is not true or false"))?,
            time: time.parse().map_err(|_| bad("time", time))?,
            end: end.to_string(),
            vehicle: optional(vehicle).map_err(|()| bad("vehicle", vehicle))?,
            min_altitude: optional(min_altitude).map_err(|()| bad("min_altitude", min_altitude))?,
            hash: hash.to_string(),
        })
    }
}

/// The runs CSV of `rows`.
pub fn runs_csv(rows: &[RunRow]) -> String {
    let mut s = format!("{RUNS_HEADER}\n");
    for r in rows {
        s.push_str(&r.line());
        s.push('\n');
    }
    s
}

/// What a merge did.
#[derive(Clone, Debug, PartialEq)]
pub struct TeamMerge {
    /// The summary CSV of the complete points (every seed present).
    pub summary: String,
    /// Flights of the grid.
    pub flights: usize,
    /// Flights merged.
    pub merged: usize,
    /// The grid's flights no input held, in grid order.
    pub missing: Vec<FlightKey>,
    /// Rows read but not merged, and inputs read twice.
    pub notes: Vec<String>,
}

impl TeamMerge {
    /// Whether every flight of the grid is in the merge.
    pub fn is_complete(&self) -> bool {
        self.missing.is_empty()
    }
}

/// The runs CSV an input names: the file itself, or `fig9-10_runs.csv` in a directory.
fn csv_of(input: &Path) -> PathBuf {
    if input.is_dir() {
        input.join(RUNS_FILE)
    } else {
        input.to_path_buf()
    }
}

/// Joins the runs CSVs of `inputs` (shard directories or CSV files) into `out`: the runs, the
/// summary and Fig. 10 of the complete points, and Fig. 9 copied from the input that drew it.
/// A flight with two different results is refused before anything is written; rows of other
/// settings, of flights outside the grid, and duplicates are noted and left out.
pub fn merge(
    exp: &TeamExperiment,
    inputs: &[PathBuf],
    out: &Path,
) -> Result<TeamMerge, CompareError> {
    if inputs.is_empty() {
        return Err(CompareError::Run("merge: no inputs given".into()));
    }
    let flights = exp.flights();
    let hash = exp.settings_hash();
    let index = |k: &FlightKey| flights.iter().position(|f| f == k);
    let mut found: HashMap<usize, (RunRow, PathBuf)> = HashMap::new();
    let mut notes = Vec::new();
    let mut read: Vec<PathBuf> = Vec::new();
    for input in inputs {
        let csv = csv_of(input);
        let canonical = std::fs::canonicalize(&csv).unwrap_or_else(|_| csv.clone());
        if read.contains(&canonical) {
            notes.push(format!("{} is given twice; read once", csv.display()));
            continue;
        }
        read.push(canonical);
        let text = read_text(&csv, CSV_LIMIT)?;
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, h)) if h == RUNS_HEADER => {}
            other => {
                return Err(CompareError::Run(format!(
                    "{}: not a team runs table (header `{}`, expected `{RUNS_HEADER}`)",
                    csv.display(),
                    other.map_or("", |(_, h)| h)
                )));
            }
        }
        let (mut foreign, mut outside) = (0, 0);
        for (n, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
            let row = RunRow::parse(line)
                .map_err(|e| CompareError::Run(format!("{}:{}: {e}", csv.display(), n + 1)))?;
            if row.hash != hash {
                foreign += 1;
                continue;
            }
            let Some(j) = index(&row.key) else {
                outside += 1;
                continue;
            };
            match found.get(&j) {
                Some((first, _)) if *first == row => {}
                Some((first, file)) => {
                    return Err(CompareError::Run(format!(
                        "merge: flight {} has two results: `{}` in {} and `{}` in {}; nothing \
                         was written",
                        row.key,
                        first.line(),
                        file.display(),
                        row.line(),
                        csv.display()
                    )));
                }
                None => {
                    found.insert(j, (row, csv.clone()));
                }
            }
        }
        if foreign > 0 {
            notes.push(format!(
                "{}: {foreign} rows flown with other settings (settings_hash is not {hash}), not \
                 merged",
                csv.display()
            ));
        }
        if outside > 0 {
            notes.push(format!(
                "{}: {outside} rows of flights outside this grid, not merged",
                csv.display()
            ));
        }
    }
    let mut rows = Vec::with_capacity(found.len());
    let mut missing = Vec::new();
    for (j, key) in flights.iter().enumerate() {
        match found.remove(&j) {
            Some((row, _)) => rows.push(row),
            None => missing.push(*key),
        }
    }
    write_file(&out.join(RUNS_FILE), &runs_csv(&rows))?;
    let summary = summarize(exp, &rows, out)?;
    copy_fig9(exp, inputs, out, &rows)?;
    Ok(TeamMerge {
        summary,
        flights: flights.len(),
        merged: rows.len(),
        missing,
        notes,
    })
}

/// Copies Fig. 9 from the input directory whose shard flew its flight, when that flight is
/// merged.
fn copy_fig9(
    exp: &TeamExperiment,
    inputs: &[PathBuf],
    out: &Path,
    rows: &[RunRow],
) -> Result<(), CompareError> {
    let Some(shown) = exp.shown_flight() else {
        return Ok(());
    };
    if !rows.iter().any(|r| r.key == shown) {
        return Ok(());
    }
    let same = |a: &Path, b: &Path| {
        std::fs::canonicalize(a)
            .ok()
            .is_some_and(|a| std::fs::canonicalize(b).ok() == Some(a))
    };
    for dir in inputs.iter().filter(|d| d.is_dir() && !same(d, out)) {
        if dir.join(FIG9_FILES[1]).is_file() {
            for name in FIG9_FILES {
                let from = dir.join(name);
                if from.is_file() {
                    std::fs::copy(&from, out.join(name)).map_err(|e| {
                        CompareError::Run(format!("{} -> {}: {e}", from.display(), out.display()))
                    })?;
                }
            }
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compare::team::fig9_10_part;
    use crate::experiment::Shard;

    fn tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("mppi-team-runs-{}-{name}", std::process::id()))
    }

    /// Eight one-vehicle flights of three ticks: two speeds, two `K`, two seeds.
    fn tiny() -> TeamExperiment {
        let text = "comparison = \"fig9-10\"\n[grid]\nteams = [1]\nrollouts = [4, 6]\n\
                    speeds = [0.0, 3.0]\nseeds = 2\n[sim]\nduration = 0.06\n";
        match crate::compare::ComparisonFile::parse(text)
            .unwrap()
            .settings
        {
            crate::compare::Comparison::Team(t) => t,
            other => panic!("{other:?}"),
        }
    }

    fn read(path: &Path) -> String {
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    #[test]
    fn three_shards_merged_give_the_whole_run_and_a_missing_one_a_partial_merge() {
        let exp = tiny();
        let root = tmp("shards");
        let whole = root.join("whole");
        let summary = fig9_10_part(&exp, &whole, None).unwrap();
        let dirs: Vec<PathBuf> = (1..=3)
            .map(|i| {
                let s = Shard::new(i, 3).unwrap();
                let dir = root.join(s.dir_name());
                let said = fig9_10_part(&exp, &dir, Some(s)).unwrap();
                assert!(
                    said.contains(&format!("{} of the grid's 8 flights", s.share(8))),
                    "{said}"
                );
                dir
            })
            .collect();
        // Each flight is flown by exactly one shard.
        let shard_rows: usize = dirs
            .iter()
            .map(|d| read(&d.join(RUNS_FILE)).lines().count() - 1)
            .sum();
        assert_eq!(shard_rows, 8);
        let merged = root.join("merged");
        let report = merge(&exp, &dirs, &merged).unwrap();
        assert!(
            report.is_complete() && report.notes.is_empty(),
            "{report:?}"
        );
        assert_eq!((report.merged, report.flights), (8, 8));
        assert_eq!(report.summary, summary);
        for f in [RUNS_FILE, "fig10_summary.csv"] {
            assert_eq!(read(&merged.join(f)), read(&whole.join(f)), "{f}");
        }
        if cfg!(feature = "plot") {
            // Fig. 9's flight (K = 6, static, seed 0) is flight 2: shard 3 draws it.
            assert!(dirs[2].join("fig9.svg").is_file() && !dirs[0].join("fig9.svg").is_file());
            assert_eq!(
                read(&merged.join("fig9.svg")),
                read(&whole.join("fig9.svg"))
            );
        }
        // Without shard 2: its flights are listed, their points left out of the summary.
        let partial = merge(
            &exp,
            &[dirs[0].clone(), dirs[2].clone()],
            &root.join("partial"),
        )
        .unwrap();
        let flights = exp.flights();
        let want: Vec<FlightKey> = (0..8).filter(|j| j % 3 == 1).map(|j| flights[j]).collect();
        assert_eq!(partial.missing, want);
        assert_eq!(partial.merged, 8 - want.len());
        assert!(partial.summary.lines().count() < summary.lines().count());
        // The same directory twice is read once.
        let twice = merge(
            &exp,
            &[dirs[0].clone(), dirs[0].clone()],
            &root.join("twice"),
        )
        .unwrap();
        assert!(
            twice.notes.iter().any(|n| n.contains("given twice")),
            "{:?}",
            twice.notes
        );
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn two_results_for_one_flight_are_refused_and_other_settings_are_left_out() {
        let exp = tiny();
        let root = tmp("conflict");
        let a = root.join("a");
        fig9_10_part(&exp, &a, None).unwrap();
        let text = read(&a.join(RUNS_FILE));
        let first = text.lines().nth(1).unwrap().to_string();
        let flipped = if first.contains(",true,") {
            first.replacen(",true,", ",false,", 1)
        } else {
            first.replacen(",false,", ",true,", 1)
        };
        let b = root.join("b.csv");
        std::fs::write(&b, format!("{RUNS_HEADER}\n{flipped}\n")).unwrap();
        let out = root.join("out");
        let err = merge(&exp, &[a.clone(), b.clone()], &out)
            .unwrap_err()
            .to_string();
        let key = exp.flights()[0].to_string();
        for part in [
            key.as_str(),
            "a/fig9-10_runs.csv",
            "b.csv",
            "nothing was written",
        ] {
            assert!(err.contains(part), "{part}: {err}");
        }
        assert!(!out.exists());
        // Rows flown with another lambda are noted, not merged.
        let other = TeamExperiment {
            lambda: 0.5,
            ..exp.clone()
        };
        let c = root.join("c");
        fig9_10_part(&other, &c, None).unwrap();
        let report = merge(&exp, &[c], &out).unwrap();
        assert_eq!(report.merged, 0);
        assert!(
            report
                .notes
                .iter()
                .any(|n| n.contains("8 rows flown with other settings"))
        );
        // Not a runs table at all.
        let err = merge(&exp, &[out.join("fig10_summary.csv")], &root.join("x")).unwrap_err();
        assert!(err.to_string().contains("not a team runs table"), "{err}");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_row_prints_and_parses_back_to_itself() {
        let row = RunRow {
            key: FlightKey {
                team: 9,
                speed: 3.0,
                rollouts: 6000,
                seed: 17,
            },
            success: false,
            time: 0.1 + 0.2,
            end: "trunk".into(),
            vehicle: Some(4),
            min_altitude: Some(0.1 + 0.7),
            hash: "0123456789abcdef".into(),
        };
        assert_eq!(RunRow::parse(&row.line()).unwrap(), row);
        // A diverged flight has neither a crashed vehicle nor kept paths.
        let diverged = RunRow {
            end: "diverged".into(),
            vehicle: None,
            min_altitude: None,
            ..row.clone()
        };
        assert!(
            diverged.line().contains(",diverged,,,"),
            "{}",
            diverged.line()
        );
        assert_eq!(RunRow::parse(&diverged.line()).unwrap(), diverged);
        for (bad, says) in [
            ("3,0,100,1,true,1.5,through,,2,h,x", "10 fields"),
            ("x,0,100,1,true,1.5,through,,2,h", "team `x`"),
            ("3,0,100,1,yes,1.5,through,,2,h", "success `yes`"),
            ("3,0,100,1,false,1.5,trunk,two,2,h", "vehicle `two`"),
            ("3,0,100,1,true,1.5,through,,low,h", "min_altitude `low`"),
        ] {
            let err = RunRow::parse(bad).unwrap_err();
            assert!(err.contains(says), "{bad}: {err}");
        }
    }
}
