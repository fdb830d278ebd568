//! The device-side obstacle grid: vertical cylinders, static or moving at constant velocity and
//! reflecting off the walls of a rectangle, bucketed in a uniform grid at one reference time.
//!
//! This mirrors mppi-sim's `ObstacleGrid`: the buckets hold each centre at the field's
//! [`time`](ObstacleField::time); a query `s` seconds later computes every visited cylinder's
//! centre at that instant in closed form and widens the ring search's stopping bound by the
//! farthest any cylinder can have moved (`max speed * |s|`), so the answer is the exact nearest
//! surface, not a cell-sized approximation. A moving centre is stored as its position and its
//! *direction of travel* at the reference time, so the device's triangle wave starts from a
//! small elapsed time (at most the horizon) rather than from the absolute time: the `f32`
//! positions stay within a few `1e-6` m of mppi-sim's `f64` ones however long the episode.

/// `s` folded into `[lo, hi]` by mirror reflection, and the sign of its slope there (`+1` while
/// the fold runs up, `-1` while it runs back down): mppi-sim's reflection (a triangle wave of
/// period `2 (hi - lo)`), with its derivative. A degenerate span gives `(lo, 0)`.
pub fn reflect(s: f64, lo: f64, hi: f64) -> (f64, f64) {
    let span = hi - lo;
    if span.partial_cmp(&0.0) != Some(core::cmp::Ordering::Greater) {
        return (lo, 0.0);
    }
    let period = span + span;
    let u = s - lo;
    let u = u - (u / period).floor() * period;
    if u > span {
        (lo + period - u, -1.0)
    } else {
        (lo + u, 1.0)
    }
}

/// A cylinder as the host describes it (mppi-sim's `Cylinder`): centre at time zero, radius,
/// constant velocity (zero: static).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HostCylinder {
    /// Centre `x` at time zero \[m\].
    pub x: f64,
    /// Centre `y` at time zero \[m\].
    pub y: f64,
    /// Radius \[m\].
    pub radius: f64,
    /// Velocity `x` \[m/s\].
    pub vx: f64,
    /// Velocity `y` \[m/s\].
    pub vy: f64,
}

impl HostCylinder {
    /// Centre and (reflected) velocity at time `t`: straight-line motion folded into `bounds`
    /// `[x_min, x_max, y_min, y_max]` (`None`: unbounded). A static cylinder never moves.
    pub fn state_at(&self, t: f64, bounds: Option<[f64; 4]>) -> ([f64; 2], [f64; 2]) {
        let (x, y) = (self.x + self.vx * t, self.y + self.vy * t);
        match bounds {
            Some(b) if self.vx != 0.0 || self.vy != 0.0 => {
                let (px, sx) = reflect(x, b[0], b[1]);
                let (py, sy) = reflect(y, b[2], b[3]);
                ([px, py], [self.vx * sx, self.vy * sy])
            }
            _ => ([x, y], [self.vx, self.vy]),
        }
    }
}

/// Vertical cylinders (the forest's trunks) bucketed in a uniform grid at [`time`], laid out
/// for the WGSL `grid` array (see `obstacles.wgsl`). Queries outside the grid clamp into the
/// border cells and stay exact, as in mppi-sim's `ObstacleGrid`.
///
/// [`time`]: ObstacleField::time
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObstacleField {
    /// Lower-left corner `(x, y)` of the grid \[m\].
    pub origin: [f32; 2],
    /// Cell side \[m\].
    pub cell: f32,
    /// Cells along `x` and `y`.
    pub cells: [u32; 2],
    /// Cylinders `(x, y, radius)` \[m\], centres at [`time`](Self::time).
    pub cylinders: Vec<[f32; 3]>,
    /// Velocities `(vx, vy)` \[m/s\] at [`time`](Self::time), one per cylinder (empty: all
    /// static). A cylinder with zero velocity never moves.
    pub velocities: Vec<[f32; 2]>,
    /// The walls `[x_min, x_max, y_min, y_max]` moving cylinders reflect off (`None`: they
    /// move in straight lines).
    pub bounds: Option<[f32; 4]>,
    /// The time the centres and velocities are for \[s\] (the device dates a query by its
    /// time since this one).
    pub time: f32,
}

/// Words of the `grid` header.
const HEADER: usize = 16;

impl ObstacleField {
    /// No obstacles (the clearance is then 1e6 m everywhere).
    pub fn empty() -> Self {
        Self {
            origin: [0.0, 0.0],
            cell: 1.0,
            cells: [1, 1],
            ..Self::default()
        }
    }

    /// The field of `cylinders` at time `t` (positions and directions of travel computed in
    /// `f64`, then rounded), on the grid `origin`, `cell`, `cells`.
    pub fn at_time(
        origin: [f64; 2],
        cell: f64,
        cells: [u32; 2],
        cylinders: &[HostCylinder],
        bounds: Option<[f64; 4]>,
        t: f64,
    ) -> Self {
        let mut f = Self {
            origin: origin.map(|v| v as f32),
            cell: cell as f32,
            cells,
            cylinders: Vec::with_capacity(cylinders.len()),
            velocities: Vec::with_capacity(cylinders.len()),
            bounds: bounds.map(|b| b.map(|v| v as f32)),
            time: t as f32,
        };
        for c in cylinders {
            let (p, v) = c.state_at(t, bounds);
            f.cylinders
                .push([p[0] as f32, p[1] as f32, c.radius as f32]);
            f.velocities.push(v.map(|x| x as f32));
        }
        if f.velocities.iter().all(|v| v[0] == 0.0 && v[1] == 0.0) {
            f.velocities.clear();
        }
        f
    }

    /// The cell holding `v` along one axis, clamped into `0..n` (`grid_axis` of the WGSL).
    #[inline(always)]
    pub(super) fn axis(v: f32, origin: f32, cell: f32, n: u32) -> u32 {
        let f = ((v - origin) / cell).floor();
        if f >= 0.0 {
            (f.min(4.0e9) as u32).min(n.saturating_sub(1))
        } else {
            0
        }
    }

    fn velocity(&self, k: usize) -> [f32; 2] {
        self.velocities.get(k).copied().unwrap_or([0.0, 0.0])
    }

    /// The flat `grid` words (CSR buckets of the centres at [`time`](Self::time), then
    /// `(x, y, radius, vx, vy)` per cylinder), or `None` for a bad geometry (non-positive cell,
    /// no cells) or a velocity list that is neither empty nor one per cylinder.
    pub fn to_grid(&self) -> Option<Vec<f32>> {
        let [nx, ny] = self.cells;
        if !(self.cell > 0.0 && self.cell.is_finite()) || nx == 0 || ny == 0 {
            return None;
        }
        if !self.velocities.is_empty() && self.velocities.len() != self.cylinders.len() {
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
        let max_speed = (0..self.cylinders.len()).fold(0.0f32, |m, k| {
            let v = self.velocity(k);
            m.max((v[0] * v[0] + v[1] * v[1]).sqrt())
        });
        let b = self.bounds.unwrap_or([0.0; 4]);
        let mut g = vec![
            self.origin[0],
            self.origin[1],
            self.cell,
            f32::from_bits(nx),
            f32::from_bits(ny),
            f32::from_bits(count),
            max_radius,
            max_speed,
            self.time,
            f32::from_bits(u32::from(self.bounds.is_some())),
            b[0],
            b[1],
            b[2],
            b[3],
            0.0,
            0.0,
        ];
        debug_assert_eq!(g.len(), HEADER);
        g.extend(start.iter().map(|v| f32::from_bits(*v)));
        g.extend(items.iter().map(|v| f32::from_bits(*v)));
        for (k, c) in self.cylinders.iter().enumerate() {
            g.extend_from_slice(c);
            g.extend_from_slice(&self.velocity(k));
        }
        Some(g)
    }

    /// Cylinder `k`'s centre `elapsed` seconds after [`time`](Self::time), in `f32` as the
    /// device computes it.
    pub fn centre_after(&self, k: usize, elapsed: f32) -> Option<[f32; 2]> {
        let c = self.cylinders.get(k)?;
        let v = self.velocity(k);
        if v[0] == 0.0 && v[1] == 0.0 {
            return Some([c[0], c[1]]);
        }
        let (x, y) = (c[0] + v[0] * elapsed, c[1] + v[1] * elapsed);
        Some(match self.bounds {
            Some(b) => [fold(x, b[0], b[1]), fold(y, b[2], b[3])],
            None => [x, y],
        })
    }

    /// The exact clearance `elapsed` seconds after [`time`](Self::time) (distance to the
    /// nearest surface, 1e6 without cylinders) by a scan of every cylinder: what the device's
    /// grid search must return.
    pub fn clearance_scan(&self, x: f32, y: f32, elapsed: f32) -> f32 {
        (0..self.cylinders.len())
            .filter_map(|k| {
                let p = self.centre_after(k, elapsed)?;
                let r = self.cylinders.get(k)?[2];
                Some(((x - p[0]) * (x - p[0]) + (y - p[1]) * (y - p[1])).sqrt() - r)
            })
            .fold(None, |b: Option<f32>, d| Some(b.map_or(d, |b| b.min(d))))
            .unwrap_or(1e6)
    }
}

/// The `f32` fold of `obstacles.wgsl` (`obstacle_fold`).
#[inline(always)]
pub(super) fn fold(s: f32, lo: f32, hi: f32) -> f32 {
    let span = hi - lo;
    if span.partial_cmp(&0.0) != Some(core::cmp::Ordering::Greater) {
        return lo;
    }
    let period = span + span;
    let u = s - lo;
    let u = u - (u / period).floor() * period;
    if u > span { lo + period - u } else { lo + u }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect_is_a_triangle_wave_with_its_slope() {
        let (lo, hi) = (0.0, 10.0);
        assert_eq!(reflect(3.0, lo, hi), (3.0, 1.0));
        assert_eq!(reflect(12.0, lo, hi), (8.0, -1.0));
        assert_eq!(reflect(-2.0, lo, hi), (2.0, -1.0));
        assert_eq!(reflect(23.0, lo, hi), (3.0, 1.0));
        assert_eq!(reflect(5.0, 1.0, 1.0), (1.0, 0.0));
    }

    /// Restarting the wave from the state at any time `t` (position and direction of travel)
    /// gives the same positions later as the wave from time zero: what lets the device fold a
    /// short elapsed time instead of the absolute one.
    #[test]
    fn the_state_at_a_time_continues_the_motion() {
        let c = HostCylinder {
            x: 9.0,
            y: 1.0,
            radius: 0.3,
            vx: 2.9,
            vy: -1.7,
        };
        let b = Some([0.0, 10.0, -2.0, 4.0]);
        for t in [0.0, 0.37, 1.0, 5.5, 17.25] {
            let f = ObstacleField::at_time([0.0, -2.0], 1.0, [10, 6], &[c], b, t);
            for s in [0.0f32, 0.02, 0.5, 1.5] {
                let got = f.centre_after(0, s).unwrap();
                let (want, _) = c.state_at(t + f64::from(s), b);
                for a in 0..2 {
                    assert!(
                        (f64::from(got[a]) - want[a]).abs() < 1e-5,
                        "t {t} s {s}: {got:?} vs {want:?}"
                    );
                }
            }
        }
        let fixed = HostCylinder {
            vx: 0.0,
            vy: 0.0,
            ..c
        };
        let f = ObstacleField::at_time([0.0, -2.0], 1.0, [10, 6], &[fixed], b, 3.0);
        assert!(f.velocities.is_empty());
        assert_eq!(f.centre_after(0, 100.0), Some([9.0, 1.0]));
    }

    #[test]
    fn grids_need_a_geometry_and_one_velocity_per_cylinder() {
        let mut f = ObstacleField::empty();
        f.cylinders = vec![[0.5, 0.5, 0.1], [0.2, 0.2, 0.1]];
        assert!(f.to_grid().is_some());
        f.velocities = vec![[1.0, 0.0]];
        assert!(f.to_grid().is_none());
        f.velocities.push([0.0, 0.0]);
        let g = f.to_grid().unwrap();
        assert_eq!(g.len(), HEADER + 2 + 2 + 5 * 2);
        assert_eq!(g[7], 1.0, "max speed");
        f.cell = 0.0;
        assert!(f.to_grid().is_none());
    }
}
