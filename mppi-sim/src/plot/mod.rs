//! Plots: every figure is drawn twice, as PNG and as SVG, 800 x 500 px, with plotters.
//!
//! A figure's data (the structs here) is always built; drawing it needs the `plot` feature
//! (on by default). Without it [`render`] writes nothing, so a library user who needs no plots
//! does not build plotters and its font and image stack.

use std::error::Error;
use std::path::{Path, PathBuf};

#[cfg(feature = "plot")]
use plotters::coord::Shift;
#[cfg(feature = "plot")]
use plotters::prelude::*;

pub mod chart;
pub mod episode;

pub use chart::{Chart, Mark, Series};
pub use episode::{CartPoleFigure, ForestFigure, PathFigure, SweepFigure, UpdateFigure};

/// An sRGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// Black.
    pub const BLACK: Self = Self(0, 0, 0);
}

/// A result whose error is any boxed error.
pub type PlotResult<T> = Result<T, Box<dyn Error>>;

const SIZE: (u32, u32) = (800, 500);

/// Min and max of `values` padded by 5% (and never empty).
#[cfg(feature = "plot")]
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

/// A drawable figure: implemented once, rendered by [`render`] on both backends.
pub trait Figure {
    /// Draws the figure on `root`.
    #[cfg(feature = "plot")]
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> PlotResult<()>
    where
        DB::ErrorType: 'static;
}

/// Renders `fig` into `<stem>.png` and `<stem>.svg`; returns their paths.
#[cfg(feature = "plot")]
pub fn render(fig: &impl Figure, stem: &Path) -> PlotResult<Vec<PathBuf>> {
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    {
        let root = BitMapBackend::new(&png, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        fig.draw(&root)?;
        root.present()?;
    }
    {
        let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        fig.draw(&root)?;
        root.present()?;
    }
    Ok(vec![png, svg])
}

/// Without the `plot` feature: draws nothing and returns no paths.
#[cfg(not(feature = "plot"))]
pub fn render(_fig: &impl Figure, _stem: &Path) -> PlotResult<Vec<PathBuf>> {
    Ok(Vec::new())
}
