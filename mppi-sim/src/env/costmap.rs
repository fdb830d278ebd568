//! A costmap: values at the centres of a regular grid of cells, looked up bilinearly and
//! clamped at the border. It is an [`Environment`] with one [`Query`], written here once in
//! Rust and once in WGSL, so every engine reads the same map the same way.

use core::fmt;

use mppi_core::plant::{Environment, Query};

/// The WGSL of [`Costmap`]'s query. `grid` holds `[x0, y0, resolution, nx, ny, 1 / resolution,
/// 0, 0]` (`nx` and `ny` as `u32` bits) and then the `nx * ny` values, row-major in `y`.
const WGSL: &str = "fn costmap_at(x: f32, y: f32) -> f32 {
    let nx = bitcast<u32>(grid[3]);
    let ny = bitcast<u32>(grid[4]);
    let gx = clamp((x - grid[0]) * grid[5], 0.0, f32(nx - 1u));
    let gy = clamp((y - grid[1]) * grid[5], 0.0, f32(ny - 1u));
    let ix = u32(gx);
    let iy = u32(gy);
    let fx = gx - f32(ix);
    let fy = gy - f32(iy);
    let jx = min(ix + 1u, nx - 1u);
    let jy = min(iy + 1u, ny - 1u);
    let c00 = grid[8u + iy * nx + ix];
    let c10 = grid[8u + iy * nx + jx];
    let c01 = grid[8u + jy * nx + ix];
    let c11 = grid[8u + jy * nx + jx];
    let a = c00 + fx * (c10 - c00);
    let b = c01 + fx * (c11 - c01);
    return a + fy * (b - a);
}";

/// Why a costmap cannot be built.
#[derive(Clone, Debug, PartialEq)]
pub enum CostmapError {
    /// `resolution` is not finite and positive, or so small that its inverse is not finite.
    Resolution(f32),
    /// `origin` is not finite.
    Origin([f32; 2]),
    /// A side has no cells, or the map more than `u32::MAX` values.
    Cells([u32; 2]),
    /// `values.len()` is not `nx * ny`.
    Values {
        /// `nx * ny`.
        expected: usize,
        /// What was given.
        got: usize,
    },
    /// A value is not finite.
    NotFinite {
        /// Its index in `values`.
        index: usize,
    },
}

impl fmt::Display for CostmapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Resolution(r) => write!(
                f,
                "costmap resolution = {r}: must be finite and > 0, with a finite 1 / resolution"
            ),
            Self::Origin(o) => write!(f, "costmap origin = {o:?}: must be finite"),
            Self::Cells(c) => write!(
                f,
                "costmap cells = {c:?}: each side must have 1 to 65535 cells"
            ),
            Self::Values { expected, got } => write!(
                f,
                "costmap values: {got} given, the cells need {expected} (nx * ny)"
            ),
            Self::NotFinite { index } => write!(f, "costmap values[{index}] is not finite"),
        }
    }
}

impl std::error::Error for CostmapError {}

/// A square-celled costmap with values at the cell centres.
#[derive(Clone, Debug, PartialEq)]
pub struct Costmap {
    origin: [f32; 2],
    resolution: f32,
    /// `1 / resolution`: the lookup multiplies (a division per axis cost the SIMD engine's
    /// scalar lookup loop about 5%).
    inv_resolution: f32,
    cells: [u32; 2],
    values: Vec<f32>,
}

impl Costmap {
    /// A map whose cell `(0, 0)` is centred at `origin`, with cells of side `resolution`,
    /// `cells = [nx, ny]` of them, and `values[iy * nx + ix]` at the centre of cell `(ix, iy)`.
    pub fn new(
        origin: [f32; 2],
        resolution: f32,
        cells: [u32; 2],
        values: Vec<f32>,
    ) -> Result<Self, CostmapError> {
        if !(resolution.is_finite() && resolution > 0.0 && (1.0 / resolution).is_finite()) {
            return Err(CostmapError::Resolution(resolution));
        }
        if !origin.iter().all(|o| o.is_finite()) {
            return Err(CostmapError::Origin(origin));
        }
        if !cells
            .iter()
            .all(|&n| (1..=u32::from(u16::MAX)).contains(&n))
        {
            return Err(CostmapError::Cells(cells));
        }
        let expected = cells[0] as usize * cells[1] as usize;
        if values.len() != expected {
            return Err(CostmapError::Values {
                expected,
                got: values.len(),
            });
        }
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(CostmapError::NotFinite { index });
        }
        Ok(Self {
            origin,
            resolution,
            inv_resolution: 1.0 / resolution,
            cells,
            values,
        })
    }

    /// MPPI-Generic's CPU-comparison map: 11 m x 11 m at 0.1 m per cell, centred on the origin,
    /// with four circular obstacles (value 1 inside, a linear fall-off over 0.5 m outside).
    pub fn benchmark() -> Self {
        let n = 110u32;
        let resolution = 0.1f32;
        let origin = [-5.5 + 0.05, -5.5 + 0.05];
        let blobs = [
            (0.0f32, 0.0f32, 1.0f32),
            (-1.5, 1.8, 0.6),
            (1.8, -1.2, 0.7),
            (2.5, 2.0, 0.5),
        ];
        let mut values = Vec::with_capacity((n * n) as usize);
        for iy in 0..n {
            for ix in 0..n {
                let (x, y) = (
                    origin[0] + ix as f32 * resolution,
                    origin[1] + iy as f32 * resolution,
                );
                let v = blobs
                    .iter()
                    .map(|&(cx, cy, r)| {
                        let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() - r;
                        (1.0 - d / 0.5).clamp(0.0, 1.0)
                    })
                    .fold(0.0f32, f32::max);
                values.push(v);
            }
        }
        Self {
            origin,
            resolution,
            inv_resolution: 1.0 / resolution,
            cells: [n, n],
            values,
        }
    }

    /// The centre of cell `(0, 0)`.
    pub fn origin(&self) -> [f32; 2] {
        self.origin
    }

    /// The cell size.
    pub fn resolution(&self) -> f32 {
        self.resolution
    }

    /// Cells along `x` and `y`.
    pub fn cells(&self) -> [u32; 2] {
        self.cells
    }

    /// The values, row-major in `y`.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    #[inline(always)]
    fn value(&self, ix: u32, iy: u32) -> f32 {
        let i = iy as usize * self.cells[0] as usize + ix as usize;
        self.values.get(i).copied().unwrap_or(0.0)
    }

    /// The value at `(x, y)`, bilinear between the cell centres; outside the map, the nearest
    /// border's. The WGSL computes the same operations in the same order.
    #[inline(always)]
    pub fn at(&self, x: f32, y: f32) -> f32 {
        let [nx, ny] = self.cells;
        let gx = ((x - self.origin[0]) * self.inv_resolution).clamp(0.0, (nx - 1) as f32);
        let gy = ((y - self.origin[1]) * self.inv_resolution).clamp(0.0, (ny - 1) as f32);
        // gx, gy >= 0 (or NaN, which casts to 0): truncation is floor.
        let (ix, iy) = (gx as u32, gy as u32);
        let (fx, fy) = (gx - ix as f32, gy - iy as f32);
        let (jx, jy) = ((ix + 1).min(nx - 1), (iy + 1).min(ny - 1));
        let a = self.value(ix, iy) + fx * (self.value(jx, iy) - self.value(ix, iy));
        let b = self.value(ix, jy) + fx * (self.value(jx, jy) - self.value(ix, jy));
        a + fy * (b - a)
    }
}

impl Environment for Costmap {
    const WGSL: &'static str = WGSL;

    fn grid(&self, push: &mut dyn FnMut(f32)) {
        let header = [
            self.origin[0],
            self.origin[1],
            self.resolution,
            f32::from_bits(self.cells[0]),
            f32::from_bits(self.cells[1]),
            self.inv_resolution,
            0.0,
            0.0,
        ];
        for v in header.into_iter().chain(self.values.iter().copied()) {
            push(v);
        }
    }
}

impl Query<2> for Costmap {
    const WGSL_NAME: &'static str = "costmap_at";

    #[inline(always)]
    fn query(&self, [x, y]: [f32; 2]) -> f32 {
        self.at(x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_by_two() -> Costmap {
        Costmap::new([0.0, 0.0], 0.5, [2, 2], vec![0.0, 1.0, 2.0, 3.0]).unwrap()
    }

    #[test]
    fn the_lookup_interpolates_between_cell_centres_and_clamps_outside() {
        let map = two_by_two();
        assert_eq!(map.at(0.0, 0.0), 0.0);
        assert_eq!(map.at(0.5, 0.5), 3.0);
        // Halfway along x on row 0: 0.5; at the middle: the mean of the four.
        assert!((map.at(0.25, 0.0) - 0.5).abs() < 1e-6);
        assert!((map.at(0.25, 0.25) - 1.5).abs() < 1e-6);
        assert_eq!(map.at(-10.0, 10.0), 2.0);
        assert_eq!(map.at(10.0, -10.0), 1.0);
        assert_eq!(map.query([0.5, 0.0]), 1.0);
    }

    /// Against the bilinear formula written out in f64 on a map whose values are a function
    /// of position, at points all over it.
    #[test]
    fn the_lookup_is_the_bilinear_interpolant_of_the_cell_centres() {
        let (nx, ny) = (7u32, 5u32);
        let f = |ix: u32, iy: u32| (ix as f32 * 0.3).sin() + 0.1 * (iy * iy) as f32;
        let values = (0..ny)
            .flat_map(|iy| (0..nx).map(move |ix| f(ix, iy)))
            .collect();
        let map = Costmap::new([-1.0, 2.0], 0.25, [nx, ny], values).unwrap();
        for k in 0..200 {
            let s = f64::from(k);
            let x = -1.2 + 1.9 * (s * 0.37).sin().abs();
            let y = 1.9 + 1.3 * (s * 0.53).cos().abs();
            let gx = ((x - -1.0) / 0.25).clamp(0.0, 6.0);
            let gy = ((y - 2.0) / 0.25).clamp(0.0, 4.0);
            let (ix, iy) = (gx.floor() as u32, gy.floor() as u32);
            let (jx, jy) = ((ix + 1).min(6), (iy + 1).min(4));
            let (fx, fy) = (gx - gx.floor(), gy - gy.floor());
            let v = |i, j| f64::from(f(i, j));
            let want = (1.0 - fx) * (1.0 - fy) * v(ix, iy)
                + fx * (1.0 - fy) * v(jx, iy)
                + (1.0 - fx) * fy * v(ix, jy)
                + fx * fy * v(jx, jy);
            let got = f64::from(map.at(x as f32, y as f32));
            assert!((got - want).abs() < 2e-5, "({x}, {y}): {got} vs {want}");
        }
    }

    #[test]
    fn the_grid_is_the_header_then_the_values() {
        let mut grid = Vec::new();
        two_by_two().grid(&mut |v| grid.push(v));
        assert_eq!(grid.len(), 12);
        assert_eq!(&grid[..3], &[0.0, 0.0, 0.5]);
        assert_eq!((grid[3].to_bits(), grid[4].to_bits(), grid[5]), (2, 2, 2.0));
        assert_eq!(&grid[8..], &[0.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn a_bad_map_is_refused_naming_what_is_wrong() {
        let new = |o, r, c, v| Costmap::new(o, r, c, v);
        assert_eq!(
            new([0.0; 2], 0.0, [1, 1], vec![0.0]),
            Err(CostmapError::Resolution(0.0))
        );
        assert_eq!(
            new([0.0; 2], 1e-39, [1, 1], vec![0.0]),
            Err(CostmapError::Resolution(1e-39))
        );
        assert!(matches!(
            new([f32::NAN, 0.0], 1.0, [1, 1], vec![0.0]),
            Err(CostmapError::Origin(_))
        ));
        assert_eq!(
            new([0.0; 2], 1.0, [0, 3], vec![]),
            Err(CostmapError::Cells([0, 3]))
        );
        assert_eq!(
            new([0.0; 2], 1.0, [2, 3], vec![0.0; 5]),
            Err(CostmapError::Values {
                expected: 6,
                got: 5
            })
        );
        assert_eq!(
            new([0.0; 2], 1.0, [2, 1], vec![0.0, f32::INFINITY]),
            Err(CostmapError::NotFinite { index: 1 })
        );
        let one = new([0.0; 2], 1.0, [1, 1], vec![4.0]).unwrap();
        assert_eq!(one.at(3.0, -2.0), 4.0);
        assert!(
            CostmapError::Values {
                expected: 6,
                got: 5
            }
            .to_string()
            .contains("nx * ny")
        );
    }

    #[test]
    fn the_benchmark_map_is_the_protocols_size_and_marks_obstacles() {
        let m = Costmap::benchmark();
        assert_eq!(m.cells(), [110, 110]);
        assert!((m.cells()[0] as f32 * m.resolution() - 11.0).abs() < 1e-5);
        assert!((m.at(0.0, 0.0) - 1.0).abs() < 1e-6);
        assert_eq!(m.at(-4.5, 4.5), 0.0);
        assert_eq!(
            Costmap::new(m.origin(), m.resolution(), m.cells(), m.values().to_vec()),
            Ok(m)
        );
    }
}
