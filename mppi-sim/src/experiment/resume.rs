//! The results CSV of a sweep and how a rerun resumes from it.
//!
//! Each row ends with the hash of the fully resolved experiment it ran
//! ([`experiment_hash`](super::hash::experiment_hash)); a rerun keeps a row only if that hash is
//! one of the grid's points and its `rollouts, nu, seed` agree with the point. Everything else
//! (rows of an edited experiment or of points no longer in the grid, repeats of a kept row,
//! damaged lines, a file in another format) is set aside verbatim, never dropped.

use std::collections::HashMap;

/// The header of the results CSV.
pub const HEADER: &str = "rollouts,nu,seed,mean_cost,total_cost,time_to_goal,success,crashed,\
                          mean_compute_ms,experiment_hash";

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
    /// The hash of the resolved experiment (16 hex digits).
    pub hash: String,
}

impl Row {
    /// The row as one CSV line (no newline).
    pub fn to_csv(&self) -> String {
        format!(
            "{},{},{},{:.4},{:.4},{:.3},{},{},{:.3},{}",
            self.rollouts,
            self.nu,
            self.seed,
            self.mean_cost,
            self.total_cost,
            self.time_to_goal,
            self.success,
            self.crashed,
            self.mean_compute_ms,
            self.hash
        )
    }

    /// Parses one CSV line; `None` unless every field is well-formed.
    pub fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        let [k, nu, seed, mean, total, goal, success, crashed, ms, hash] = f.as_slice() else {
            return None;
        };
        let hash_ok = hash.len() == 16 && hash.bytes().all(|b| b.is_ascii_hexdigit());
        Some(Self {
            rollouts: k.parse().ok()?,
            nu: nu.parse().ok()?,
            seed: seed.parse().ok()?,
            mean_cost: mean.parse().ok()?,
            total_cost: total.parse().ok()?,
            time_to_goal: goal.parse().ok()?,
            success: success.parse().ok()?,
            crashed: crashed.parse().ok()?,
            mean_compute_ms: ms.parse().ok()?,
            hash: hash_ok.then(|| hash.to_ascii_lowercase())?,
        })
    }
}

/// One point of the grid, identified by its experiment hash.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// Rollouts `K`.
    pub rollouts: usize,
    /// Exploration factor.
    pub nu: f64,
    /// Seed.
    pub seed: u64,
    /// Hash of the resolved experiment.
    pub hash: String,
}

/// Why a line of the old CSV was set aside.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Aside {
    /// The first line is not [`HEADER`] (another version's file): every line is set aside.
    OtherFormat,
    /// Not a well-formed row.
    Unreadable,
    /// Its hash is no point of the grid (the experiment was edited, or the point removed).
    NotInGrid,
    /// Its `rollouts, nu, seed` disagree with the point of its hash.
    Inconsistent,
    /// A repeat of a row already kept.
    Duplicate,
}

/// What a rerun does with an old CSV.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Resume {
    /// For each grid point, its kept row (if any).
    pub done: Vec<Option<Row>>,
    /// Indices of the points to run, in grid order (each once).
    pub todo: Vec<usize>,
    /// Lines set aside, verbatim, with the reason.
    pub aside: Vec<(Aside, String)>,
}

/// Plans a resume from the old CSV's text (`None`: no file) for `points`.
pub fn plan(old: Option<&str>, points: &[Point]) -> Resume {
    let mut index: HashMap<&str, usize> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        index.entry(p.hash.as_str()).or_insert(i);
    }
    let mut done: Vec<Option<Row>> = vec![None; points.len()];
    let mut aside = Vec::new();
    // Blank lines carry nothing, anywhere (before the header too).
    let mut lines = old.unwrap_or("").lines().filter(|l| !l.trim().is_empty());
    match lines.next() {
        Some(h) if h.trim_end() == HEADER => {
            for line in lines {
                let reason = match Row::parse(line.trim_end()) {
                    None => Some(Aside::Unreadable),
                    Some(row) => match index.get(row.hash.as_str()) {
                        None => Some(Aside::NotInGrid),
                        Some(&i) => {
                            let p = &points[i];
                            if (row.rollouts, row.nu.to_bits(), row.seed)
                                != (p.rollouts, p.nu.to_bits(), p.seed)
                            {
                                Some(Aside::Inconsistent)
                            } else if done[i].is_some() {
                                Some(Aside::Duplicate)
                            } else {
                                done[i] = Some(row);
                                None
                            }
                        }
                    },
                };
                if let Some(r) = reason {
                    aside.push((r, line.to_string()));
                }
            }
        }
        Some(first) => {
            aside.push((Aside::OtherFormat, first.to_string()));
            aside.extend(lines.map(|l| (Aside::OtherFormat, l.to_string())));
        }
        None => {}
    }
    let todo = (0..points.len())
        .filter(|&i| done[i].is_none() && index.get(points[i].hash.as_str()) == Some(&i))
        .collect();
    Resume { done, todo, aside }
}

/// A one-line account of the set-aside lines, e.g. `2 not in the grid, 1 duplicate`.
pub fn describe(aside: &[(Aside, String)]) -> String {
    let mut counts: std::collections::BTreeMap<Aside, usize> = Default::default();
    for (r, _) in aside {
        *counts.entry(*r).or_default() += 1;
    }
    counts
        .into_iter()
        .map(|(r, n)| {
            let what = match r {
                Aside::OtherFormat => "in another format",
                Aside::Unreadable => "unreadable",
                Aside::NotInGrid => "of an edited experiment or a point no longer in the grid",
                Aside::Inconsistent => "disagreeing with their hash",
                Aside::Duplicate => "duplicate",
            };
            format!("{n} {what}")
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(k: usize, nu: f64, seed: u64, hash: &str) -> Row {
        Row {
            rollouts: k,
            nu,
            seed,
            mean_cost: 123.4567,
            total_cost: 1234.5,
            time_to_goal: f64::NAN,
            success: false,
            crashed: false,
            mean_compute_ms: 1.25,
            hash: hash.into(),
        }
    }

    fn point(k: usize, nu: f64, seed: u64, hash: &str) -> Point {
        Point {
            rollouts: k,
            nu,
            seed,
            hash: hash.into(),
        }
    }

    const H1: &str = "00000000000000a1";
    const H2: &str = "00000000000000b2";
    const H3: &str = "00000000000000c3";

    #[test]
    fn rows_round_trip_through_csv() {
        let r = row(100, 1500.0, 3, H1);
        let back = Row::parse(&r.to_csv()).unwrap();
        assert_eq!((back.rollouts, back.nu, back.seed), (100, 1500.0, 3));
        assert_eq!(back.hash, H1);
        assert!(back.time_to_goal.is_nan());
        assert!((back.mean_cost - 123.4567).abs() < 1e-9);
        assert!(Row::parse("1,2,3").is_none());
        assert!(Row::parse(&r.to_csv().replace(H1, "xyz")).is_none());
    }

    #[test]
    fn resume_keeps_one_row_per_point_and_sets_the_rest_aside() {
        let points = [point(4, 1.0, 0, H1), point(4, 2.0, 0, H2)];
        let kept = row(4, 1.0, 0, H1).to_csv();
        let stale = row(4, 9.0, 0, H3).to_csv();
        let wrong = row(5, 2.0, 0, H2).to_csv();
        let text = format!("{HEADER}\n{kept}\n{kept}\n{stale}\n{wrong}\nbroken\n\n");
        let r = plan(Some(&text), &points);
        assert_eq!(r.done[0].as_ref().map(Row::to_csv), Some(kept.clone()));
        assert_eq!(r.done[1], None);
        assert_eq!(r.todo, [1]);
        let reasons: Vec<Aside> = r.aside.iter().map(|a| a.0).collect();
        assert_eq!(
            reasons,
            [
                Aside::Duplicate,
                Aside::NotInGrid,
                Aside::Inconsistent,
                Aside::Unreadable
            ]
        );
        assert_eq!(r.aside[1].1, stale);
        let d = describe(&r.aside);
        assert!(
            d.contains("1 duplicate") && d.contains("1 unreadable"),
            "{d}"
        );
    }

    #[test]
    fn another_format_is_set_aside_whole_and_no_file_runs_everything() {
        let points = [point(4, 1.0, 0, H1), point(4, 1.0, 0, H1)];
        let old = "rollouts,nu,seed\n4,1,0\n";
        let r = plan(Some(old), &points);
        assert_eq!(r.aside.len(), 2);
        assert!(r.aside.iter().all(|a| a.0 == Aside::OtherFormat));
        // A repeated hash runs once.
        assert_eq!(r.todo, [0]);
        assert_eq!(plan(None, &points[..1]).todo, [0]);
    }

    #[test]
    fn blank_lines_are_ignored_before_the_header_too() {
        // Found by fuzz/sweep_resume: a blank first line set the whole file aside, and the
        // blank line with it.
        let points = [point(4, 1.0, 0, H1)];
        let kept = row(4, 1.0, 0, H1).to_csv();
        let r = plan(Some(&format!("\n  \n{HEADER}\n\n{kept}\n")), &points);
        assert!(r.done[0].is_some());
        assert!(r.aside.is_empty(), "{:?}", r.aside);
        let r = plan(Some("\nrollouts,nu\n"), &points);
        assert_eq!(r.aside, [(Aside::OtherFormat, "rollouts,nu".to_string())]);
    }
}
