//! The benchmark's plots: time against `K` per suite, log-log, with the published peers and the
//! targets.

use std::path::{Path, PathBuf};

use super::{BenchError, BenchRecord, Machine, NAV2_PUBLISHED_MS, TARGETS_MS};
use crate::plot::chart::color;
use crate::plot::{Chart, Mark};

type Series = (String, Vec<(f64, f64)>);

/// A log-log chart of `series` into `<stem>.png` and `<stem>.svg`: the measured ones as lines
/// with markers, the published peers and the targets as crosses. Nothing when no point is
/// positive.
fn plot_log_log(
    stem: &Path,
    title: &str,
    x_label: &str,
    series: &[Series],
) -> Result<Vec<PathBuf>, BenchError> {
    let positive = |p: &(f64, f64)| p.0 > 0.0 && p.1 > 0.0;
    if !series.iter().flat_map(|(_, p)| p.iter()).any(positive) {
        return Ok(Vec::new());
    }
    let chart = Chart {
        title: title.into(),
        xlabel: x_label.into(),
        ylabel: "ms per control step".into(),
        series: series
            .iter()
            .enumerate()
            .map(|(i, (name, points))| crate::plot::Series {
                name: name.clone(),
                color: color(i),
                points: points.iter().map(|&(x, y)| (x, y, 0.0)).collect(),
                mark: if name.starts_with("published") || name.starts_with("target") {
                    Mark::Markers
                } else {
                    Mark::Points
                },
            })
            .collect(),
        log_x: true,
        log_y: true,
        legend_left: true,
        ..Chart::default()
    };
    crate::plot::render(&chart, stem).map_err(|e| BenchError::Plot(e.to_string()))
}

fn series_by_engine(
    records: &[BenchRecord],
    suite: &str,
    x: impl Fn(&BenchRecord) -> f64,
) -> Vec<Series> {
    let mut names: Vec<(&str, &str)> = Vec::new();
    for r in records.iter().filter(|r| r.suite == suite) {
        if !names.contains(&(r.engine, r.isa)) {
            names.push((r.engine, r.isa));
        }
    }
    names
        .into_iter()
        .map(|(engine, isa)| {
            let pts = records
                .iter()
                .filter(|r| r.suite == suite && r.engine == engine && r.isa == isa)
                .map(|r| (x(r), r.median_ms))
                .collect();
            (format!("{engine} ({isa})"), pts)
        })
        .collect()
}

fn targets(suite: &str) -> Option<Series> {
    let pts: Vec<(f64, f64)> = TARGETS_MS
        .iter()
        .filter(|(s, _, _)| *s == suite)
        .map(|(_, k, ms)| (f64::from(*k), *ms))
        .collect();
    (!pts.is_empty()).then(|| ("target (2 cores)".to_string(), pts))
}

/// Draws the plots (PNG and SVG) into `dir`; returns their paths.
pub fn plot(
    dir: &Path,
    machine: &Machine,
    records: &[BenchRecord],
) -> Result<Vec<PathBuf>, BenchError> {
    let mut written = Vec::new();
    for suite in ["diffdrive", "quadrotor", "quadrotor-plant", "cartpole"] {
        let mut s = series_by_engine(records, suite, |r| f64::from(r.rollouts));
        if s.is_empty() {
            continue;
        }
        if suite == "diffdrive" {
            s.push((
                "published: ROS 2 nav2 MPPI, i9-13900K".to_string(),
                NAV2_PUBLISHED_MS
                    .iter()
                    .map(|(k, ms)| (f64::from(*k), *ms))
                    .collect(),
            ));
        }
        s.extend(targets(suite));
        written.extend(plot_log_log(
            &dir.join(format!("{suite}_vs_k")),
            &format!("{suite}: time vs K ({})", machine.cpu),
            "rollouts K",
            &s,
        )?);
    }
    let s = series_by_engine(records, "scaling-n", |r| r.horizon as f64);
    if !s.is_empty() {
        written.extend(plot_log_log(
            &dir.join("scaling_n"),
            "diff-drive: time vs horizon N",
            "horizon N",
            &s,
        )?);
    }
    let mut s = Vec::new();
    let mut ks: Vec<u32> = records
        .iter()
        .filter(|r| r.suite == "scaling-threads")
        .map(|r| r.rollouts)
        .collect();
    ks.dedup();
    for k in ks {
        let pts = records
            .iter()
            .filter(|r| r.suite == "scaling-threads" && r.rollouts == k)
            .map(|r| (r.threads as f64, r.median_ms))
            .collect();
        s.push((format!("batch, K = {k}"), pts));
    }
    if !s.is_empty() {
        written.extend(plot_log_log(
            &dir.join("scaling_threads"),
            "diff-drive: time vs threads",
            "threads",
            &s,
        )?);
    }
    Ok(written)
}
