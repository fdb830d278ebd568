//! [`Chart`]: lines and markers with error bars, and circles in data units (trunks), on linear
//! or logarithmic axes. The comparison figures (Figs. 3-10) and the benchmarks' plots are drawn
//! with it.

#[cfg(feature = "plot")]
use plotters::coord::Shift;
#[cfg(feature = "plot")]
use plotters::coord::ranged1d::ValueFormatter;
#[cfg(feature = "plot")]
use plotters::prelude::*;

#[cfg(feature = "plot")]
use super::PlotResult;
use super::{Figure, Rgb};

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mark {
    /// A polyline.
    Line,
    /// A polyline with markers and error bars.
    Points,
    /// Crosses only (published figures, targets).
    Markers,
}

/// One series of `(x, y, y error)` points.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry (empty: none).
    pub name: String,
    /// Colour.
    pub color: Rgb,
    /// Points `(x, y, half-width of the error bar)`; non-finite ones are not drawn.
    pub points: Vec<(f64, f64, f64)>,
    /// How it is drawn.
    pub mark: Mark,
}

/// A chart: axes, series, circles `(x, y, r)` in data units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Chart {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub xlabel: String,
    /// y-axis label.
    pub ylabel: String,
    /// The series.
    pub series: Vec<Series>,
    /// Circles drawn in grey (obstacles).
    pub circles: Vec<(f64, f64, f64)>,
    /// Logarithmic x axis.
    pub log_x: bool,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// The same data units per pixel on both axes (paths).
    pub equal_aspect: bool,
    /// Fixed y range.
    pub y_range: Option<(f64, f64)>,
    /// The legend in the upper left corner instead of the upper right.
    pub legend_left: bool,
}

/// A qualitative palette (matplotlib's first eight).
pub const COLORS: [Rgb; 8] = [
    Rgb(0x1f, 0x77, 0xb4),
    Rgb(0xd6, 0x27, 0x28),
    Rgb(0x2c, 0xa0, 0x2c),
    Rgb(0xff, 0x7f, 0x0e),
    Rgb(0x94, 0x67, 0xbd),
    Rgb(0x8c, 0x56, 0x4b),
    Rgb(0xe3, 0x77, 0xc2),
    Rgb(0x17, 0xbe, 0xcf),
];

/// Colour `i` of [`COLORS`], cycling.
pub fn color(i: usize) -> Rgb {
    COLORS[i % COLORS.len()]
}

const MARGIN: u32 = 10;
const CAPTION: u32 = 18;
const X_LABELS: u32 = 36;
const Y_LABELS: u32 = 56;

/// The plotting area's size in pixels, as the chart is laid out (caption, margins and label
/// areas taken off the figure).
fn plot_pixels() -> (f64, f64) {
    let w = super::SIZE.0 - 2 * MARGIN - Y_LABELS;
    let h = super::SIZE.1 - 2 * MARGIN - X_LABELS - 2 * CAPTION;
    (f64::from(w), f64::from(h))
}

/// `(x0, x1, y0, y1)` widened about its centre so that one data unit spans as many pixels on
/// both axes of a `pixels` plotting area.
fn equal_aspect(r: (f64, f64, f64, f64), pixels: (f64, f64)) -> (f64, f64, f64, f64) {
    let (x0, x1, y0, y1) = r;
    let scale = ((x1 - x0) / pixels.0).max((y1 - y0) / pixels.1);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (hw, hh) = (scale * pixels.0 / 2.0, scale * pixels.1 / 2.0);
    (cx - hw, cx + hw, cy - hh, cy + hh)
}

/// `[lo, hi]` padded by 4% so points on the data's edge stay visible; `[0, 1]` when empty.
fn padded(lo: f64, hi: f64, log: bool) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) || hi < lo || (log && lo <= 0.0) {
        return if log { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        let f = if hi > lo { (hi / lo).powf(0.04) } else { 2.0 };
        (lo / f, hi * f)
    } else {
        let pad = if hi > lo { (hi - lo) * 0.04 } else { 0.5 };
        (lo - pad, hi + pad)
    }
}

/// A tick label: at most two decimals, trailing zeros dropped; exponent notation outside
/// `[0.01, 10^4)`.
#[cfg(any(feature = "plot", test))]
fn tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-2 {
        format!("{v:.0e}")
    } else {
        let r = format!("{v:.2}");
        r.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

impl Chart {
    /// The axes' ranges `(x0, x1, y0, y1)`: the data's (points with their error bars, circles)
    /// padded, or `y_range`, then widened for `equal_aspect`.
    pub fn ranges(&self) -> (f64, f64, f64, f64) {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y, e) in self.series.iter().flat_map(|s| self.shown(s)) {
            let e = if e.is_finite() { e.abs() } else { 0.0 };
            let low = if self.log_y { y } else { y - e };
            (x0, x1) = (x0.min(x), x1.max(x));
            (y0, y1) = (y0.min(low), y1.max(y + e));
        }
        for &(x, y, r) in &self.circles {
            (x0, x1) = (x0.min(x - r), x1.max(x + r));
            (y0, y1) = (y0.min(y - r), y1.max(y + r));
        }
        let (x0, x1) = padded(x0, x1, self.log_x);
        let (y0, y1) = self.y_range.unwrap_or_else(|| padded(y0, y1, self.log_y));
        if self.equal_aspect && !self.log_x && !self.log_y {
            equal_aspect((x0, x1, y0, y1), plot_pixels())
        } else {
            (x0, x1, y0, y1)
        }
    }

    /// The points of `s` a chart on these axes can draw: finite, and positive on a log axis.
    fn shown<'s>(&self, s: &'s Series) -> impl Iterator<Item = &'s (f64, f64, f64)> + Clone {
        let (log_x, log_y) = (self.log_x, self.log_y);
        s.points.iter().filter(move |p| {
            p.0.is_finite() && p.1.is_finite() && (!log_x || p.0 > 0.0) && (!log_y || p.1 > 0.0)
        })
    }

    #[cfg(feature = "plot")]
    fn draw_on<'a, DB, X, Y>(
        &self,
        chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    ) -> PlotResult<()>
    where
        DB: DrawingBackend + 'a,
        DB::ErrorType: 'static,
        X: Ranged<ValueType = f64> + ValueFormatter<f64>,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        chart
            .configure_mesh()
            .max_light_lines(0)
            .x_labels(10)
            .y_labels(10)
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .x_desc(self.xlabel.as_str())
            .y_desc(self.ylabel.as_str())
            .draw()?;
        // Circles in data units: polygons, so they scale with the axes.
        for &(x, y, r) in &self.circles {
            let poly: Vec<(f64, f64)> = (0..=24)
                .map(|k| {
                    let a = f64::from(k) / 24.0 * std::f64::consts::TAU;
                    (x + r * a.cos(), y + r * a.sin())
                })
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(
                poly,
                RGBColor(0x99, 0x99, 0x99).filled(),
            )))?;
        }
        let mut labelled = false;
        for s in &self.series {
            let finite = || self.shown(s);
            let color = RGBColor(s.color.0, s.color.1, s.color.2);
            if s.mark == Mark::Markers {
                let crosses = chart.draw_series(
                    finite().map(|p| Cross::new((p.0, p.1), 6, color.stroke_width(2))),
                )?;
                if !s.name.is_empty() {
                    labelled = true;
                    crosses
                        .label(s.name.as_str())
                        .legend(move |(x, y)| Cross::new((x + 10, y), 5, color.stroke_width(2)));
                }
                continue;
            }
            let line = chart.draw_series(LineSeries::new(
                finite().map(|p| (p.0, p.1)),
                color.stroke_width(2),
            ))?;
            if !s.name.is_empty() {
                labelled = true;
                line.label(s.name.as_str()).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
            if s.mark == Mark::Points {
                chart.draw_series(finite().map(|p| Circle::new((p.0, p.1), 3, color.filled())))?;
                chart.draw_series(
                    finite()
                        .filter(|p| p.2.is_finite() && p.2 > 0.0)
                        .map(|p| ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, color, 8)),
                )?;
            }
        }
        if labelled {
            let position = if self.legend_left {
                SeriesLabelPosition::UpperLeft
            } else {
                SeriesLabelPosition::UpperRight
            };
            chart
                .configure_series_labels()
                .position(position)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
        }
        Ok(())
    }
}

impl Figure for Chart {
    #[cfg(feature = "plot")]
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> PlotResult<()>
    where
        DB::ErrorType: 'static,
    {
        let (x0, x1, y0, y1) = self.ranges();
        let mut builder = ChartBuilder::on(root);
        builder
            .caption(&self.title, ("sans-serif", CAPTION))
            .margin(MARGIN)
            .x_label_area_size(X_LABELS)
            .y_label_area_size(Y_LABELS);
        match (self.log_x, self.log_y) {
            (false, false) => self.draw_on(&mut builder.build_cartesian_2d(x0..x1, y0..y1)?),
            (true, false) => {
                self.draw_on(&mut builder.build_cartesian_2d((x0..x1).log_scale(), y0..y1)?)
            }
            (false, true) => {
                self.draw_on(&mut builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale())?)
            }
            (true, true) => self.draw_on(
                &mut builder.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?,
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_short() {
        let labels: Vec<String> = [0.0, 10.0, 2.5, 0.126, 0.001, 30000.0, -4.0]
            .into_iter()
            .map(tick)
            .collect();
        assert_eq!(labels, ["0", "10", "2.5", "0.13", "1e-3", "3e4", "-4"]);
    }

    #[test]
    fn equal_aspect_gives_both_axes_one_scale_and_keeps_the_data() {
        let px = (700.0, 400.0);
        for r in [
            (0.0, 40.0, -5.0, 5.0),
            (-1.0, 1.0, -30.0, 30.0),
            (2.0, 3.0, 2.0, 3.0),
        ] {
            let (x0, x1, y0, y1) = equal_aspect(r, px);
            let (sx, sy) = ((x1 - x0) / px.0, (y1 - y0) / px.1);
            assert!((sx - sy).abs() <= 1e-12 * sx, "{sx} {sy}");
            assert!(x0 <= r.0 && x1 >= r.1 && y0 <= r.2 && y1 >= r.3);
            // The binding axis is not widened.
            assert!((x1 - x0 - (r.1 - r.0)).abs() < 1e-9 || (y1 - y0 - (r.3 - r.2)).abs() < 1e-9);
        }
    }

    #[test]
    fn ranges_cover_points_error_bars_and_circles_and_skip_non_finite_ones() {
        let c = Chart {
            series: vec![Series {
                name: "a".into(),
                color: color(0),
                points: vec![
                    (10.0, 1.0, 0.5),
                    (1000.0, 2.0, 0.25),
                    (100.0, f64::NAN, 0.0),
                ],
                mark: Mark::Points,
            }],
            circles: vec![(50.0, 3.0, 1.0)],
            log_x: true,
            ..Chart::default()
        };
        let (x0, x1, y0, y1) = c.ranges();
        assert!(
            x0 < 10.0 && x0 > 5.0 && x1 > 1000.0 && x1 < 2000.0,
            "{x0} {x1}"
        );
        assert!(y0 < 0.5 && y1 > 4.0 && y1 < 5.0, "{y0} {y1}");
        let fixed = Chart {
            y_range: Some((-0.05, 1.05)),
            ..c
        };
        let (_, _, y0, y1) = fixed.ranges();
        assert_eq!((y0, y1), (-0.05, 1.05));
        assert_eq!(Chart::default().ranges(), (0.0, 1.0, 0.0, 1.0));
    }

    #[cfg(feature = "plot")]
    #[test]
    fn renders_png_and_svg_with_log_axis_circles_and_equal_aspect() {
        let dir = std::env::temp_dir().join(format!("mppi-sim-chart-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let series = vec![
            Series {
                name: "t <1>".into(),
                color: color(1),
                points: vec![(10.0, 1.0, 0.5), (100.0, 2.0, 0.1), (1000.0, f64::NAN, 0.0)],
                mark: Mark::Points,
            },
            Series {
                name: "target".into(),
                color: color(2),
                points: vec![(30.0, 0.0, 0.0), (300.0, 3.0, 0.0)],
                mark: Mark::Markers,
            },
        ];
        let cases = [
            (true, false, false),
            (false, false, true),
            (true, true, false),
        ];
        for (i, (log_x, log_y, equal_aspect)) in cases.into_iter().enumerate() {
            let chart = Chart {
                title: "test".into(),
                series: series.clone(),
                circles: vec![(50.0, 1.5, 0.2)],
                log_x,
                log_y,
                equal_aspect,
                legend_left: log_y,
                ..Chart::default()
            };
            let files = crate::plot::render(&chart, &dir.join(format!("chart{i}"))).unwrap();
            for f in &files {
                let len = std::fs::metadata(f).unwrap().len();
                assert!(len > 500 && len < 300_000, "{} is {len} bytes", f.display());
            }
            let svg = std::fs::read_to_string(dir.join(format!("chart{i}.svg"))).unwrap();
            assert!(svg.contains("t &lt;1&gt;") && !svg.contains("NaN"));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
