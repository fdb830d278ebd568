//! The device-side obstacle grid: static vertical cylinders in a uniform grid of buckets.

/// Static vertical cylinders (the forest's trunks) bucketed in a uniform grid, laid out for the
/// WGSL `grid` array (see `obstacles.wgsl`). Queries outside the grid clamp into the border
/// cells and stay exact, as in mppi-sim's `ObstacleGrid`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObstacleField {
    /// Lower-left corner `(x, y)` of the grid \[m\].
    pub origin: [f32; 2],
    /// Cell side \[m\].
    pub cell: f32,
    /// Cells along `x` and `y`.
    pub cells: [u32; 2],
    /// Cylinders `(x, y, radius)` \[m\].
    pub cylinders: Vec<[f32; 3]>,
}

impl ObstacleField {
    /// No obstacles (the clearance is then 1e6 m everywhere).
    pub fn empty() -> Self {
        Self {
            origin: [0.0, 0.0],
            cell: 1.0,
            cells: [1, 1],
            cylinders: Vec::new(),
        }
    }

    fn axis(v: f32, origin: f32, cell: f32, n: u32) -> u32 {
        let f = ((v - origin) / cell).floor();
        if f >= 0.0 {
            (f.min(4.0e9) as u32).min(n.saturating_sub(1))
        } else {
            0
        }
    }

    /// The flat `grid` words (CSR buckets), or `None` for a bad geometry (non-positive cell,
    /// no cells).
    pub fn to_grid(&self) -> Option<Vec<f32>> {
        let [nx, ny] = self.cells;
        if !(self.cell > 0.0 && self.cell.is_finite()) || nx == 0 || ny == 0 {
            return None;
        }
        let n_cells = (nx as usize).checked_mul(ny as usize)?;
        let count = u32::try_from(self.cylinders.len()).ok()?;
        let cell_of = |c: &[f32; 3]| {
            let i = Self::axis(c[0], self.origin[0], self.cell, nx);
            let j = Self::axis(c[1], self.origin[1], self.cell, ny);
            (j * nx + i) as usize
        };
        let mut start = vec![0u32; n_cells + 1];
        for c in &self.cylinders {
            start[cell_of(c) + 1] += 1;
        }
        for i in 1..start.len() {
            start[i] += start[i - 1];
        }
        let mut cursor = start.clone();
        let mut items = vec![0u32; self.cylinders.len()];
        for (k, c) in self.cylinders.iter().enumerate() {
            let cell = cell_of(c);
            items[cursor[cell] as usize] = k as u32;
            cursor[cell] += 1;
        }
        let max_radius = self.cylinders.iter().fold(0.0f32, |m, c| m.max(c[2]));
        let mut g = vec![
            self.origin[0],
            self.origin[1],
            self.cell,
            f32::from_bits(nx),
            f32::from_bits(ny),
            f32::from_bits(count),
            max_radius,
            0.0,
        ];
        g.extend(start.iter().map(|v| f32::from_bits(*v)));
        g.extend(items.iter().map(|v| f32::from_bits(*v)));
        for c in &self.cylinders {
            g.extend_from_slice(c);
        }
        Some(g)
    }

    /// The exact clearance (distance to the nearest surface, 1e6 without cylinders) by a scan
    /// of every cylinder: what the device's grid search must return.
    pub fn clearance_scan(&self, x: f32, y: f32) -> f32 {
        self.cylinders
            .iter()
            .map(|c| ((x - c[0]) * (x - c[0]) + (y - c[1]) * (y - c[1])).sqrt() - c[2])
            .fold(None, |b: Option<f32>, d| Some(b.map_or(d, |b| b.min(d))))
            .unwrap_or(1e6)
    }
}
