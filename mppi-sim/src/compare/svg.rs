//! A small SVG plotter: line/marker series with error bars, and circles (for trunks). Enough
//! for the comparison figures without a plotting dependency.

use std::fmt::Write;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// A polyline.
    Line,
    /// A polyline with markers and error bars.
    Points,
}

/// One series of `(x, y, y error)` points.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Colour (any SVG colour).
    pub color: String,
    /// Points `(x, y, half-width of the error bar)`.
    pub points: Vec<(f64, f64, f64)>,
    /// How it is drawn.
    pub style: Style,
}

/// A plot: axes, series, optional circles `(x, y, r)` in data units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plot {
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
    /// Same scale on both axes (paths).
    pub equal_aspect: bool,
    /// Fixed y range.
    pub y_range: Option<(f64, f64)>,
}

fn nice_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + 1e-9 * span {
        out.push(t);
        t += step;
    }
    out
}

impl Plot {
    /// Renders the plot as an SVG document.
    pub fn render(&self) -> String {
        let (w, h) = (700.0, 420.0);
        let (ml, mr, mt, mb) = (70.0, 200.0, 35.0, 50.0);
        let tx = |x: f64| if self.log_x { x.max(1e-12).log10() } else { x };
        let mut xs = Vec::new();
        let mut ys = Vec::new();
        for s in &self.series {
            for &(x, y, e) in &s.points {
                if x.is_finite() && y.is_finite() {
                    xs.push(tx(x));
                    ys.push(y - e.abs().min(1e9));
                    ys.push(y + e.abs().min(1e9));
                }
            }
        }
        for &(x, y, r) in &self.circles {
            xs.push(x - r);
            xs.push(x + r);
            ys.push(y - r);
            ys.push(y + r);
        }
        let fold = |v: &[f64], f: fn(f64, f64) -> f64, init: f64| v.iter().copied().fold(init, f);
        let (mut x0, mut x1) = (
            fold(&xs, f64::min, f64::INFINITY),
            fold(&xs, f64::max, f64::NEG_INFINITY),
        );
        let (mut y0, mut y1) = (
            fold(&ys, f64::min, f64::INFINITY),
            fold(&ys, f64::max, f64::NEG_INFINITY),
        );
        if let Some((a, b)) = self.y_range {
            y0 = a;
            y1 = b;
        }
        if !(x0.is_finite() && x1.is_finite()) || x1 <= x0 {
            x0 = 0.0;
            x1 = 1.0;
        }
        if !(y0.is_finite() && y1.is_finite()) || y1 <= y0 {
            y0 = 0.0;
            y1 = y0 + 1.0;
        }
        // 4% padding so points, error bars and lines on the data's edge stay visible.
        if !self.equal_aspect {
            let (dx, dy) = ((x1 - x0) * 0.04, (y1 - y0) * 0.04);
            x0 -= dx;
            x1 += dx;
            if self.y_range.is_none() {
                y0 -= dy;
                y1 += dy;
            }
        }
        let (pw, ph) = (w - ml - mr, h - mt - mb);
        if self.equal_aspect {
            let scale = ((x1 - x0) / pw).max((y1 - y0) / ph);
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            x0 = cx - scale * pw / 2.0;
            x1 = cx + scale * pw / 2.0;
            y0 = cy - scale * ph / 2.0;
            y1 = cy + scale * ph / 2.0;
        }
        let px = |x: f64| ml + (tx(x) - x0) / (x1 - x0) * pw;
        let pxr = |x: f64| ml + (x - x0) / (x1 - x0) * pw;
        let py =
            |y: f64| mt + (1.0 - (y.clamp(y0 - (y1 - y0), y1 + (y1 - y0)) - y0) / (y1 - y0)) * ph;
        let mut s = String::new();
        let _ = write!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="white"/>"#
        );
        let _ = write!(
            s,
            r#"<text x="{}" y="20" text-anchor="middle" font-size="14">{}</text>"#,
            ml + pw / 2.0,
            esc(&self.title)
        );
        let _ = write!(
            s,
            r#"<rect x="{ml}" y="{mt}" width="{pw}" height="{ph}" fill="none" stroke="black"/>"#
        );
        // On a log axis, ticks at whole decades (nice_ticks in the exponent).
        let xticks: Vec<f64> = if self.log_x {
            (x0.ceil() as i32..=x1.floor() as i32)
                .map(f64::from)
                .collect()
        } else {
            nice_ticks(x0, x1)
        };
        for t in xticks {
            let label = if self.log_x {
                fmt_num(10f64.powf(t))
            } else {
                fmt_num(t)
            };
            let sx = pxr(t);
            let _ = write!(
                s,
                r##"<line x1="{sx:.1}" y1="{}" x2="{sx:.1}" y2="{}" stroke="#ddd"/><text x="{sx:.1}" y="{}" text-anchor="middle">{label}</text>"##,
                mt,
                mt + ph,
                mt + ph + 16.0
            );
        }
        for t in nice_ticks(y0, y1) {
            let sy = py(t);
            let _ = write!(
                s,
                r##"<line x1="{ml}" y1="{sy:.1}" x2="{}" y2="{sy:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##,
                ml + pw,
                ml - 5.0,
                sy + 4.0,
                fmt_num(t)
            );
        }
        let _ = write!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            ml + pw / 2.0,
            h - 12.0,
            esc(&self.xlabel)
        );
        let _ = write!(
            s,
            r#"<text x="16" y="{}" text-anchor="middle" transform="rotate(-90 16 {})">{}</text>"#,
            mt + ph / 2.0,
            mt + ph / 2.0,
            esc(&self.ylabel)
        );
        let _ = write!(
            s,
            r#"<clipPath id="c"><rect x="{ml}" y="{mt}" width="{pw}" height="{ph}"/></clipPath><g clip-path="url(#c)">"#
        );
        for &(x, y, r) in &self.circles {
            let rr = r / (x1 - x0) * pw;
            let _ = write!(
                s,
                r##"<circle cx="{:.1}" cy="{:.1}" r="{rr:.1}" fill="#999"/>"##,
                pxr(x),
                py(y)
            );
        }
        for se in &self.series {
            let pts: Vec<String> = se
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|&(x, y, _)| format!("{:.1},{:.1}", px(x), py(y)))
                .collect();
            let _ = write!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="1.5"/>"#,
                pts.join(" "),
                se.color
            );
            if se.style == Style::Points {
                for &(x, y, e) in se
                    .points
                    .iter()
                    .filter(|p| p.0.is_finite() && p.1.is_finite())
                {
                    let (sx, sy) = (px(x), py(y));
                    let _ = write!(
                        s,
                        r#"<circle cx="{sx:.1}" cy="{sy:.1}" r="3" fill="{}"/>"#,
                        se.color
                    );
                    if e > 0.0 && e.is_finite() {
                        let _ = write!(
                            s,
                            r#"<line x1="{sx:.1}" y1="{:.1}" x2="{sx:.1}" y2="{:.1}" stroke="{}"/>"#,
                            py(y - e),
                            py(y + e),
                            se.color
                        );
                    }
                }
            }
        }
        s.push_str("</g>");
        for (i, se) in self
            .series
            .iter()
            .filter(|se| !se.name.is_empty())
            .enumerate()
        {
            let sy = mt + 10.0 + 16.0 * i as f64;
            let _ = write!(
                s,
                r#"<line x1="{}" y1="{sy}" x2="{}" y2="{sy}" stroke="{}" stroke-width="2"/><text x="{}" y="{}">{}</text>"#,
                ml + pw + 8.0,
                ml + pw + 24.0,
                se.color,
                ml + pw + 28.0,
                sy + 4.0,
                esc(&se.name)
            );
        }
        s.push_str("</svg>\n");
        s
    }
}

fn fmt_num(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-2 {
        format!("{v:.0e}")
    } else {
        let r = format!("{v:.2}");
        r.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A qualitative palette.
pub const COLORS: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_well_formed_document() {
        let p = Plot {
            title: "t <1>".into(),
            series: vec![Series {
                name: "a".into(),
                color: COLORS[0].into(),
                points: vec![(10.0, 1.0, 0.5), (100.0, 2.0, 0.1), (1000.0, f64::NAN, 0.0)],
                style: Style::Points,
            }],
            circles: vec![(50.0, 1.5, 0.2)],
            log_x: true,
            ..Plot::default()
        };
        let svg = p.render();
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
        assert!(svg.contains("t &lt;1&gt;") && !svg.contains("NaN"));
        assert_eq!(nice_ticks(0.0, 10.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
    }
}
