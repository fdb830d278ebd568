//! The benchmark's log-log plot: measured series, reference points, a real-time line.

use std::path::Path;

use plotters::prelude::*;

type PlotResult = Result<(), Box<dyn std::error::Error>>;

pub(super) fn plot(
    path: &Path,
    title: &str,
    series: &[(String, Vec<(f64, f64)>)],
    references: &[(String, Vec<(f64, f64)>)],
    realtime_ms: Option<f64>,
) -> PlotResult {
    let all = series.iter().chain(references).flat_map(|(_, p)| p.iter());
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (f64::MAX, 0.0f64, f64::MAX, 0.0f64);
    for &(x, y) in all {
        x_lo = x_lo.min(x);
        x_hi = x_hi.max(x);
        y_lo = y_lo.min(y);
        y_hi = y_hi.max(y);
    }
    if let Some(rt) = realtime_ms {
        y_hi = y_hi.max(rt);
        y_lo = y_lo.min(rt);
    }
    if x_hi <= 0.0 {
        return Ok(());
    }
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(
            ((x_lo * 0.8)..(x_hi * 1.25)).log_scale(),
            ((y_lo * 0.5).max(1e-4)..(y_hi * 2.0)).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("rollouts K")
        .y_desc("time per iteration [ms]")
        .draw()?;
    let colors = [RED, BLUE, GREEN, MAGENTA, CYAN];
    for (i, (name, pts)) in series.iter().enumerate() {
        let c = colors[i % colors.len()];
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
    }
    for (name, pts) in references {
        chart
            .draw_series(
                pts.iter()
                    .map(|&p| TriangleMarker::new(p, 7, BLACK.filled())),
            )?
            .label(name.as_str())
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
    }
    if let Some(rt) = realtime_ms {
        let dashes = (0..40).map(|i| {
            let f = |t: f64| x_lo * 0.8 * ((x_hi * 1.25) / (x_lo * 0.8)).powf(t);
            PathElement::new(
                vec![(f(i as f64 / 40.0), rt), (f((i as f64 + 0.5) / 40.0), rt)],
                BLACK,
            )
        });
        chart
            .draw_series(dashes)?
            .label(format!("real time ({rt} ms)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}
