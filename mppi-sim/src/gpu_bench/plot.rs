//! The benchmark's log-log plot: measured series, reference points, a real-time line.

use std::path::Path;

use crate::plot::chart::{COLORS, color};
use crate::plot::{Chart, Mark, PlotResult, Series};

/// Draws `series` (lines with markers), `references` (crosses) and the real-time line at
/// `realtime_ms` into `<stem>.png` and `<stem>.svg`; nothing when no point is positive.
pub(super) fn plot(
    stem: &Path,
    title: &str,
    series: &[(String, Vec<(f64, f64)>)],
    references: &[(String, Vec<(f64, f64)>)],
    realtime_ms: Option<f64>,
) -> PlotResult<()> {
    let all = || series.iter().chain(references).flat_map(|(_, p)| p.iter());
    let xs = all().map(|p| p.0).filter(|x| *x > 0.0);
    let (x_lo, x_hi) = xs.fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
    if x_hi <= 0.0 {
        return Ok(());
    }
    let points = |p: &[(f64, f64)]| p.iter().map(|&(x, y)| (x, y, 0.0)).collect();
    let mut chart = Chart {
        title: title.into(),
        xlabel: "rollouts K".into(),
        ylabel: "time per iteration [ms]".into(),
        log_x: true,
        log_y: true,
        legend_left: true,
        ..Chart::default()
    };
    for (i, (name, pts)) in series.iter().enumerate() {
        chart.series.push(Series {
            name: name.clone(),
            color: color(i),
            points: points(pts),
            mark: Mark::Points,
        });
    }
    for (name, pts) in references {
        chart.series.push(Series {
            name: name.clone(),
            color: crate::plot::Rgb::BLACK,
            points: points(pts),
            mark: Mark::Markers,
        });
    }
    if let Some(rt) = realtime_ms {
        chart.series.push(Series {
            name: format!("real time ({rt} ms)"),
            color: COLORS[7],
            points: vec![(x_lo, rt, 0.0), (x_hi, rt, 0.0)],
            mark: Mark::Line,
        });
    }
    crate::plot::render(&chart, stem).map(drop)
}
