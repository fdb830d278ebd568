//! The experiment runner's figures: an episode's states and controls, its updates, a path on
//! the track, paths through a forest, and a sweep's cost against `nu`.

#[cfg(feature = "plot")]
use plotters::coord::Shift;
#[cfg(feature = "plot")]
use plotters::prelude::*;

use super::Figure;
#[cfg(feature = "plot")]
use super::{PlotResult, SIZE, range};

/// Cart-pole: pole angle and control against time, one panel each.
pub struct CartPoleFigure<'a> {
    /// Times of the states \[s\].
    pub times: &'a [f64],
    /// Pole angles \[rad\] (one per time).
    pub angles: &'a [f64],
    /// Commands \[m/s\] (one per period, applied from `times[k]`).
    pub controls: &'a [f64],
    /// Title.
    pub title: String,
}

impl Figure for CartPoleFigure<'_> {
    #[cfg(feature = "plot")]
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> PlotResult<()>
    where
        DB::ErrorType: 'static,
    {
        let (top, bottom) = root.split_vertically(SIZE.1 / 2);
        let t_max = self.times.last().copied().unwrap_or(1.0).max(1e-6);
        let (a_lo, a_hi) = range(
            self.angles
                .iter()
                .copied()
                .chain([0.0, std::f64::consts::PI]),
        );
        let mut c = ChartBuilder::on(&top)
            .caption(&self.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, a_lo..a_hi)?;
        c.configure_mesh()
            .max_light_lines(0)
            .y_desc("theta [rad]")
            .draw()?;
        c.draw_series(LineSeries::new(
            [(0.0, std::f64::consts::PI), (t_max, std::f64::consts::PI)],
            BLACK.mix(0.3),
        ))?;
        c.draw_series(LineSeries::new(
            self.times.iter().copied().zip(self.angles.iter().copied()),
            &BLUE,
        ))?;
        let (u_lo, u_hi) = range(self.controls.iter().copied());
        let mut c = ChartBuilder::on(&bottom)
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, u_lo..u_hi)?;
        c.configure_mesh()
            .max_light_lines(0)
            .x_desc("time [s]")
            .y_desc("u [m/s]")
            .draw()?;
        c.draw_series(LineSeries::new(
            self.times
                .iter()
                .copied()
                .zip(self.controls.iter().copied()),
            &RED,
        ))?;
        Ok(())
    }
}

/// The updates over an episode: the weights' temperature (log scale) and the effective
/// sample size, one panel each.
pub struct UpdateFigure<'a> {
    /// Time of each update \[s\].
    pub times: &'a [f64],
    /// The temperature of each update (0 when degenerate: not drawn).
    pub temperatures: &'a [f64],
    /// The effective sample size of each update.
    pub effective_samples: &'a [f64],
    /// Title.
    pub title: String,
}

impl Figure for UpdateFigure<'_> {
    #[cfg(feature = "plot")]
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> PlotResult<()>
    where
        DB::ErrorType: 'static,
    {
        let (top, bottom) = root.split_vertically(SIZE.1 / 2);
        let t_max = self.times.last().copied().unwrap_or(1.0).max(1e-6);
        let live = || {
            self.times
                .iter()
                .copied()
                .zip(self.temperatures.iter().copied())
                .filter(|(_, tau)| tau.is_finite() && *tau > 0.0)
        };
        let (lo, hi) = live().fold((f64::INFINITY, 0.0f64), |(a, b), (_, v)| {
            (a.min(v), b.max(v))
        });
        let (lo, hi) = if lo.is_finite() && hi > 0.0 {
            (lo / 1.5, hi * 1.5)
        } else {
            (0.1, 10.0)
        };
        let mut c = ChartBuilder::on(&top)
            .caption(&self.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_max, (lo..hi).log_scale())?;
        c.configure_mesh()
            .max_light_lines(0)
            .y_desc("temperature")
            .draw()?;
        c.draw_series(LineSeries::new(live(), &BLUE))?;
        let (_, e_hi) = range(self.effective_samples.iter().copied().chain([1.0]));
        let mut c = ChartBuilder::on(&bottom)
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_max, 0.0..e_hi)?;
        c.configure_mesh()
            .max_light_lines(0)
            .x_desc("time [s]")
            .y_desc("effective samples")
            .draw()?;
        c.draw_series(LineSeries::new(
            self.times
                .iter()
                .copied()
                .zip(self.effective_samples.iter().copied()),
            &RED,
        ))?;
        Ok(())
    }
}

/// A top-down path coloured by a scalar (speed), with an optional reference curve.
pub struct PathFigure<'a> {
    /// Path points `(x, y)` \[m\].
    pub path: &'a [(f64, f64)],
    /// Colour value per point (speed \[m/s\]).
    pub value: &'a [f64],
    /// Reference curve (the track centre line).
    pub reference: &'a [(f64, f64)],
    /// Title.
    pub title: String,
}

/// Blue (low) to red (high).
#[cfg(feature = "plot")]
fn heat(v: f64, lo: f64, hi: f64) -> RGBColor {
    let s = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    RGBColor(
        (255.0 * s) as u8,
        (80.0 * (1.0 - (2.0 * s - 1.0).abs())) as u8,
        (255.0 * (1.0 - s)) as u8,
    )
}

impl Figure for PathFigure<'_> {
    #[cfg(feature = "plot")]
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> PlotResult<()>
    where
        DB::ErrorType: 'static,
    {
        let pts = self.path.iter().chain(self.reference.iter());
        let (x_lo, x_hi) = range(pts.clone().map(|p| p.0));
        let (y_lo, y_hi) = range(pts.map(|p| p.1));
        let (v_lo, v_hi) = range(self.value.iter().copied());
        let mut c = ChartBuilder::on(root)
            .caption(
                format!(
                    "{} (blue {:.1} .. red {:.1} m/s)",
                    self.title,
                    v_lo.max(0.0),
                    v_hi
                ),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(40)
            .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;
        c.configure_mesh()
            .max_light_lines(0)
            .x_desc("x [m]")
            .y_desc("y [m]")
            .draw()?;
        c.draw_series(LineSeries::new(
            self.reference.iter().copied(),
            BLACK.mix(0.3),
        ))?;
        for (seg, v) in self.path.windows(2).zip(self.value.iter()) {
            c.draw_series(LineSeries::new(
                seg.iter().copied(),
                heat(*v, v_lo, v_hi).stroke_width(2),
            ))?;
        }
        Ok(())
    }
}

/// Top-down paths through a forest of circles.
pub struct ForestFigure<'a> {
    /// Trunks `(x, y, r)` at the end of the episode \[m\].
    pub trunks: &'a [(f64, f64, f64)],
    /// One path per vehicle.
    pub paths: &'a [Vec<(f64, f64)>],
    /// Start and goal.
    pub start: (f64, f64),
    /// Goal.
    pub goal: (f64, f64),
    /// Title.
    pub title: String,
}

impl Figure for ForestFigure<'_> {
    #[cfg(feature = "plot")]
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> PlotResult<()>
    where
        DB::ErrorType: 'static,
    {
        let xs = self
            .trunks
            .iter()
            .map(|t| t.0)
            .chain(self.paths.iter().flatten().map(|p| p.0));
        let ys = self
            .trunks
            .iter()
            .map(|t| t.1)
            .chain(self.paths.iter().flatten().map(|p| p.1));
        let (x_lo, x_hi) = range(xs.chain([self.start.0, self.goal.0]));
        let (y_lo, y_hi) = range(ys.chain([self.start.1, self.goal.1]));
        let mut c = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(40)
            .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;
        c.configure_mesh()
            .max_light_lines(0)
            .x_desc("x [m]")
            .y_desc("y [m]")
            .draw()?;
        // Circles in data units: polygons, so they scale with the axes.
        for &(x, y, r) in self.trunks {
            let poly: Vec<(f64, f64)> = (0..=16)
                .map(|k| {
                    let a = f64::from(k) / 16.0 * std::f64::consts::TAU;
                    (x + r * a.cos(), y + r * a.sin())
                })
                .collect();
            c.draw_series(std::iter::once(Polygon::new(
                poly,
                RGBColor(90, 140, 60).filled(),
            )))?;
        }
        for (i, path) in self.paths.iter().enumerate() {
            c.draw_series(LineSeries::new(
                path.iter().copied(),
                Palette99::pick(i).stroke_width(2),
            ))?;
        }
        c.draw_series([
            Circle::new(self.start, 5, BLACK.filled()),
            Circle::new(self.goal, 5, RED.filled()),
        ])?;
        Ok(())
    }
}

/// Fig. 2: mean running cost against `nu` (log axis), one line per rollout count.
pub struct SweepFigure<'a> {
    /// `(rollouts, [(nu, cost)])` per line.
    pub lines: &'a [(usize, Vec<(f64, f64)>)],
    /// Title.
    pub title: String,
}

impl Figure for SweepFigure<'_> {
    #[cfg(feature = "plot")]
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> PlotResult<()>
    where
        DB::ErrorType: 'static,
    {
        let pts = self.lines.iter().flat_map(|l| l.1.iter());
        let (nu_lo, nu_hi) = pts
            .clone()
            .map(|p| p.0)
            .filter(|v| *v > 0.0)
            .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let (nu_lo, nu_hi) = if nu_lo.is_finite() {
            (nu_lo * 0.8, nu_hi * 1.25)
        } else {
            (1.0, 10.0)
        };
        let (_, c_hi) = range(pts.map(|p| p.1).chain([0.0]));
        let mut c = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d((nu_lo..nu_hi).log_scale(), 0.0..c_hi)?;
        c.configure_mesh()
            .max_light_lines(0)
            .x_desc("exploration variance nu")
            .y_desc("mean running cost")
            .draw()?;
        for (i, (k, line)) in self.lines.iter().enumerate() {
            let color = Palette99::pick(i);
            c.draw_series(LineSeries::new(line.iter().copied(), color.stroke_width(2)))?
                .label(format!("K = {k}"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], Palette99::pick(i)));
            c.draw_series(
                line.iter()
                    .map(|p| Circle::new(*p, 3, Palette99::pick(i).filled())),
            )?;
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        Ok(())
    }
}

#[cfg(all(test, feature = "plot"))]
mod tests {
    use super::*;
    use crate::plot::render;

    #[test]
    fn sweep_figure_renders_small_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("mppi-sim-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let lines = vec![(100, vec![(1.0, 2000.0), (100.0, 300.0), (1000.0, 50.0)])];
        let files = render(
            &SweepFigure {
                lines: &lines,
                title: "test".into(),
            },
            &dir.join("sweep"),
        )
        .unwrap();
        for f in &files {
            let len = std::fs::metadata(f).unwrap().len();
            assert!(len > 500 && len < 300_000, "{} is {len} bytes", f.display());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
