//! The benchmark's plots: time against `K` per suite, log-log, with the published peers and the
//! targets.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{BenchError, BenchRecord, Machine, NAV2_PUBLISHED_MS, TARGETS_MS};

type Series = (String, Vec<(f64, f64)>);

fn plot_log_log(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[Series],
) -> Result<(), BenchError> {
    let pts = series.iter().flat_map(|(_, p)| p.iter().copied());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in pts.filter(|(x, y)| *x > 0.0 && *y > 0.0) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return Ok(());
    }
    let e = |e: &dyn std::fmt::Display| BenchError::Plot(e.to_string());
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(
            (x0 / 1.3..x1 * 1.3).log_scale(),
            (y0 / 1.5..y1 * 1.5).log_scale(),
        )
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("ms per control step")
        .draw()
        .map_err(|x| e(&x))?;
    for (i, (name, points)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let dashed = name.starts_with("published") || name.starts_with("target");
        if dashed {
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|p| Cross::new(*p, 7, color.stroke_width(2))),
                )
                .map_err(|x| e(&x))?
                .label(name.as_str())
                .legend(move |(x, y)| Cross::new((x + 10, y), 6, color.stroke_width(2)));
        } else {
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(|x| e(&x))?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart
                .draw_series(points.iter().map(|p| Circle::new(*p, 3, color.filled())))
                .map_err(|x| e(&x))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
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

/// Draws the plots (SVG) into `dir`; returns their paths.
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
        let p = dir.join(format!("{suite}_vs_k.svg"));
        plot_log_log(
            &p,
            &format!("{suite}: time vs K ({})", machine.cpu),
            "rollouts K",
            &s,
        )?;
        written.push(p);
    }
    let s = series_by_engine(records, "scaling-n", |r| r.horizon as f64);
    if !s.is_empty() {
        let p = dir.join("scaling_n.svg");
        plot_log_log(&p, "diff-drive: time vs horizon N", "horizon N", &s)?;
        written.push(p);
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
        let p = dir.join("scaling_threads.svg");
        plot_log_log(&p, "diff-drive: time vs threads", "threads", &s)?;
        written.push(p);
    }
    Ok(written)
}
