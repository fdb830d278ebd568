//! Vertical cylindrical obstacles (the "trees" of Sec. VI.C-D) and a uniform-grid spatial index
//! over them that works without a heap: the index borrows its obstacle slice and two `u32`
//! buffers the caller provides (see [`ObstacleGrid::build`]; with `std`,
//! [`crate::env::forest::OwnedGrid`] owns them).
//!
//! Cylinders are infinitely tall: only horizontal distance matters. Moving obstacles (Sec. VI.D,
//! 3 m/s) travel in straight lines at constant velocity and reflect off the walls of a bounding
//! rectangle, so positions are a closed-form function of time ([`Cylinder::position_at`]) and
//! the forest keeps its density.
//!
//! The grid is built for the positions at one time `t_b`. A query at time `t` is still exact:
//! an obstacle can have moved at most `speed |t - t_b|` since, and the search widens its stopping
//! bound by that much.

use core::cmp::Ordering;
use core::fmt;

use mppi_core::Real;

/// A vertical cylinder (infinitely tall) with an optional constant velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder<T> {
    /// Centre `x` at time zero \[m\].
    pub x: T,
    /// Centre `y` at time zero \[m\].
    pub y: T,
    /// Radius \[m\].
    pub radius: T,
    /// Velocity `x` component \[m/s\] (zero for a static forest).
    pub vx: T,
    /// Velocity `y` component \[m/s\].
    pub vy: T,
}

/// An axis-aligned rectangle `[x_min, x_max] x [y_min, y_max]` \[m\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect<T> {
    /// Lower `x` bound.
    pub x_min: T,
    /// Upper `x` bound.
    pub x_max: T,
    /// Lower `y` bound.
    pub y_min: T,
    /// Upper `y` bound.
    pub y_max: T,
}

impl<T: Real> Rect<T> {
    /// Whether `(x, y)` lies inside (bounds included).
    pub fn contains(&self, x: T, y: T) -> bool {
        x >= self.x_min && x <= self.x_max && y >= self.y_min && y <= self.y_max
    }
}

/// `s` folded into `[lo, hi]` by mirror reflection (a triangle wave of period `2 (hi - lo)`).
fn reflect<T: Real>(s: T, lo: T, hi: T) -> T {
    let span = hi - lo;
    if span.partial_cmp(&T::zero()) != Some(Ordering::Greater) {
        return lo;
    }
    let period = span + span;
    let u = s - lo;
    let u = u - (u / period).floor() * period;
    if u > span { lo + period - u } else { lo + u }
}

impl<T: Real> Cylinder<T> {
    /// A static cylinder.
    pub fn fixed(x: T, y: T, radius: T) -> Self {
        Self {
            x,
            y,
            radius,
            vx: T::zero(),
            vy: T::zero(),
        }
    }

    /// Speed `|v|` \[m/s\].
    pub fn speed(&self) -> T {
        (self.vx * self.vx + self.vy * self.vy).sqrt()
    }

    /// Centre at time `t` \[s\]: straight-line motion reflected off the walls of `bounds`
    /// (`None`: unbounded straight-line motion). A static cylinder never moves.
    pub fn position_at(&self, t: T, bounds: Option<&Rect<T>>) -> (T, T) {
        let (x, y) = (self.x + self.vx * t, self.y + self.vy * t);
        match bounds {
            Some(b) if self.vx != T::zero() || self.vy != T::zero() => {
                (reflect(x, b.x_min, b.x_max), reflect(y, b.y_min, b.y_max))
            }
            _ => (x, y),
        }
    }
}

/// Why an [`ObstacleGrid`] could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum GridError {
    /// The cell size is not a positive finite number, or the grid has no cells.
    BadGeometry,
    /// `cell_start` must hold exactly `nx * ny + 1` entries.
    CellBufferSize {
        /// Entries needed.
        needed: usize,
        /// Entries given.
        given: usize,
    },
    /// `items` must hold at least one entry per obstacle.
    ItemBufferSize {
        /// Entries needed.
        needed: usize,
        /// Entries given.
        given: usize,
    },
    /// More obstacles than a `u32` index can name.
    TooManyObstacles,
}

impl fmt::Display for GridError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadGeometry => write!(
                f,
                "grid cell size must be positive and finite, with at least one cell"
            ),
            Self::CellBufferSize { needed, given } => {
                write!(
                    f,
                    "cell buffer needs {needed} entries (cells + 1), got {given}"
                )
            }
            Self::ItemBufferSize { needed, given } => {
                write!(
                    f,
                    "item buffer needs {needed} entries (one per obstacle), got {given}"
                )
            }
            Self::TooManyObstacles => write!(f, "more obstacles than u32 can index"),
        }
    }
}

impl core::error::Error for GridError {}

/// Where a grid lies and how fine it is: `nx * ny` square cells of side `cell` starting at
/// `(x0, y0)`. Points outside are clamped into the border cells, which keeps every query exact
/// (clamping is a projection onto a convex set, hence distance non-increasing).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridLayout<T> {
    /// Lower-left corner `x` \[m\].
    pub x0: T,
    /// Lower-left corner `y` \[m\].
    pub y0: T,
    /// Cell side \[m\].
    pub cell: T,
    /// Cells along `x`.
    pub nx: usize,
    /// Cells along `y`.
    pub ny: usize,
}

impl<T: Real> GridLayout<T> {
    /// The layout covering `area` with cells of side `cell`: `ceil(width / cell)` by
    /// `ceil(height / cell)` cells, at least one each.
    pub fn covering(area: &Rect<T>, cell: T) -> Self {
        let count = |span: T| -> usize {
            let n = (span / cell).ceil().to_f64();
            if n.is_finite() && n >= 1.0 {
                n as usize
            } else {
                1
            }
        };
        Self {
            x0: area.x_min,
            y0: area.y_min,
            cell,
            nx: count(area.x_max - area.x_min),
            ny: count(area.y_max - area.y_min),
        }
    }

    /// Number of cells `nx * ny`; `cell_start` buffers need one more entry.
    pub fn cells(&self) -> usize {
        self.nx.saturating_mul(self.ny)
    }

    fn axis_index(&self, v: T, origin: T, n: usize) -> usize {
        let f = ((v - origin) / self.cell).floor().to_f64();
        if f >= 0.0 {
            // NaN fails the comparison above and lands in cell 0.
            (f as usize).min(n.saturating_sub(1))
        } else {
            0
        }
    }

    /// The (clamped) cell `(i, j)` holding point `(x, y)`.
    pub fn cell_of(&self, x: T, y: T) -> (usize, usize) {
        (
            self.axis_index(x, self.x0, self.nx),
            self.axis_index(y, self.y0, self.ny),
        )
    }
}

/// Result of a nearest-obstacle query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest<T> {
    /// Index of the obstacle in the slice the grid was built on.
    pub index: usize,
    /// Horizontal distance from the query point to the cylinder surface \[m\]; negative inside.
    pub distance: T,
}

/// What the costs need from an obstacle set: nearest-surface and range queries at a time.
///
/// Implemented by the borrowed [`ObstacleGrid`] (`no_std`) and, with `std`, by the owning
/// [`OwnedGrid`](crate::env::forest::OwnedGrid), which a simulator can re-bucket as obstacles
/// move while a cost holds it.
pub trait ObstacleIndex<T> {
    /// The obstacle whose surface is closest to `(x, y)` at time `t` (`None` without obstacles).
    fn nearest(&self, x: T, y: T, t: T) -> Option<Nearest<T>>;
    /// Calls `visit(index, surface_distance)` for every obstacle whose surface lies within
    /// `radius` of `(x, y)` at time `t`.
    fn for_each_within(&self, x: T, y: T, t: T, radius: T, visit: &mut dyn FnMut(usize, T));
    /// Obstacle `index`'s centre at time `t`.
    fn position_of(&self, index: usize, t: T) -> Option<(T, T)>;
}

impl<T: Real> ObstacleIndex<T> for ObstacleGrid<'_, T> {
    fn nearest(&self, x: T, y: T, t: T) -> Option<Nearest<T>> {
        ObstacleGrid::nearest(self, x, y, t)
    }
    fn for_each_within(&self, x: T, y: T, t: T, radius: T, visit: &mut dyn FnMut(usize, T)) {
        ObstacleGrid::for_each_within(self, x, y, t, radius, visit);
    }
    fn position_of(&self, index: usize, t: T) -> Option<(T, T)> {
        ObstacleGrid::position_of(self, index, t)
    }
}

impl<T, I: ObstacleIndex<T> + ?Sized> ObstacleIndex<T> for &I {
    fn nearest(&self, x: T, y: T, t: T) -> Option<Nearest<T>> {
        (**self).nearest(x, y, t)
    }
    fn for_each_within(&self, x: T, y: T, t: T, radius: T, visit: &mut dyn FnMut(usize, T)) {
        (**self).for_each_within(x, y, t, radius, visit);
    }
    fn position_of(&self, index: usize, t: T) -> Option<(T, T)> {
        (**self).position_of(index, t)
    }
}

/// A uniform grid over a set of cylinders, borrowing the obstacles and the bucket arrays
/// (compressed rows: cell `c` holds `items[cell_start[c]..cell_start[c + 1]]`).
#[derive(Clone, Copy, Debug)]
pub struct ObstacleGrid<'a, T> {
    layout: GridLayout<T>,
    obstacles: &'a [Cylinder<T>],
    cell_start: &'a [u32],
    items: &'a [u32],
    built_at: T,
    bounds: Option<Rect<T>>,
    max_speed: T,
    max_radius: T,
}

impl<'a, T: Real> ObstacleGrid<'a, T> {
    /// Buckets `obstacles` at their positions at time `t` (with reflecting `bounds` for moving
    /// ones) into `layout`'s cells, writing the buckets into `cell_start` (exactly
    /// `layout.cells() + 1` entries) and `items` (at least `obstacles.len()` entries).
    /// A counting sort: `O(cells + obstacles)`, no allocation.
    pub fn build(
        layout: GridLayout<T>,
        obstacles: &'a [Cylinder<T>],
        t: T,
        bounds: Option<Rect<T>>,
        cell_start: &'a mut [u32],
        items: &'a mut [u32],
    ) -> Result<Self, GridError> {
        if layout.cell.partial_cmp(&T::zero()) != Some(Ordering::Greater)
            || !layout.cell.is_finite()
            || layout.cells() == 0
        {
            return Err(GridError::BadGeometry);
        }
        let cells = layout.cells();
        if cell_start.len() != cells + 1 {
            return Err(GridError::CellBufferSize {
                needed: cells + 1,
                given: cell_start.len(),
            });
        }
        if items.len() < obstacles.len() {
            return Err(GridError::ItemBufferSize {
                needed: obstacles.len(),
                given: items.len(),
            });
        }
        if u32::try_from(obstacles.len()).is_err() {
            return Err(GridError::TooManyObstacles);
        }
        let cell_index = |o: &Cylinder<T>| {
            let (x, y) = o.position_at(t, bounds.as_ref());
            let (i, j) = layout.cell_of(x, y);
            j * layout.nx + i
        };
        // Count per cell (shifted by one), prefix-sum, then place.
        cell_start.fill(0);
        for o in obstacles {
            if let Some(c) = cell_start.get_mut(cell_index(o) + 1) {
                *c += 1;
            }
        }
        for c in 1..cell_start.len() {
            let prev = cell_start.get(c - 1).copied().unwrap_or(0);
            if let Some(cur) = cell_start.get_mut(c) {
                *cur += prev;
            }
        }
        // `cell_start[c]` is now the start of cell c; place each obstacle using it as a cursor.
        let mut max_speed = T::zero();
        let mut max_radius = T::zero();
        for (k, o) in obstacles.iter().enumerate() {
            let c = cell_index(o);
            if let Some(cursor) = cell_start.get_mut(c) {
                if let Some(slot) = items.get_mut(*cursor as usize) {
                    // `k` fits: checked against u32 above.
                    *slot = k as u32;
                }
                *cursor += 1;
            }
            max_speed = max_speed.max(o.speed());
            max_radius = max_radius.max(o.radius);
        }
        // The cursors advanced each start to the next cell's start: shift back by one cell.
        for c in (1..cell_start.len()).rev() {
            let prev = cell_start.get(c - 1).copied().unwrap_or(0);
            if let Some(cur) = cell_start.get_mut(c) {
                *cur = prev;
            }
        }
        if let Some(first) = cell_start.first_mut() {
            *first = 0;
        }
        Ok(Self {
            layout,
            obstacles,
            cell_start,
            items,
            built_at: t,
            bounds,
            max_speed,
            max_radius,
        })
    }

    /// Reassembles a grid from buffers that [`build`](Self::build) filled earlier, with the
    /// obstacles' largest speed and radius it found (used by the owning wrapper in `std`
    /// builds). Inconsistent buffers give wrong answers, never a panic.
    #[cfg(feature = "std")]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn from_parts(
        layout: GridLayout<T>,
        obstacles: &'a [Cylinder<T>],
        cell_start: &'a [u32],
        items: &'a [u32],
        built_at: T,
        bounds: Option<Rect<T>>,
        max_speed: T,
        max_radius: T,
    ) -> Self {
        Self {
            layout,
            obstacles,
            cell_start,
            items,
            built_at,
            bounds,
            max_speed,
            max_radius,
        }
    }

    /// The time the buckets were built for \[s\].
    pub fn built_at(&self) -> T {
        self.built_at
    }

    /// The grid's layout.
    pub fn layout(&self) -> &GridLayout<T> {
        &self.layout
    }

    /// The obstacles the grid indexes.
    pub fn obstacles(&self) -> &'a [Cylinder<T>] {
        self.obstacles
    }

    /// The largest speed and the largest radius of the obstacles (the search's slack).
    #[cfg(feature = "std")]
    pub(crate) fn extremes(&self) -> (T, T) {
        (self.max_speed, self.max_radius)
    }

    /// The reflecting bounds of moving obstacles.
    pub fn bounds(&self) -> Option<&Rect<T>> {
        self.bounds.as_ref()
    }

    /// Obstacle `k`'s centre at time `t`.
    pub fn position_of(&self, k: usize, t: T) -> Option<(T, T)> {
        self.obstacles
            .get(k)
            .map(|o| o.position_at(t, self.bounds.as_ref()))
    }

    fn bucket(&self, i: usize, j: usize) -> &'a [u32] {
        let c = j * self.layout.nx + i;
        let start = self.cell_start.get(c).copied().unwrap_or(0) as usize;
        let end = self.cell_start.get(c + 1).copied().unwrap_or(0) as usize;
        self.items.get(start..end).unwrap_or(&[])
    }

    /// Calls `visit(i, j)` for every cell of Chebyshev ring `r` around `(ci, cj)` inside the grid.
    fn for_ring(&self, ci: usize, cj: usize, r: usize, mut visit: impl FnMut(usize, usize)) {
        let (nx, ny) = (self.layout.nx, self.layout.ny);
        if r == 0 {
            visit(ci, cj);
            return;
        }
        let i_lo = ci.checked_sub(r);
        let i_hi = ci.checked_add(r).filter(|&i| i < nx);
        let j_lo = cj.checked_sub(r);
        let j_hi = cj.checked_add(r).filter(|&j| j < ny);
        let i_from = ci.saturating_sub(r);
        let i_to = (ci + r).min(nx - 1);
        // Bottom and top rows, full width.
        for j in [j_lo, j_hi].into_iter().flatten() {
            for i in i_from..=i_to {
                visit(i, j);
            }
        }
        // Left and right columns, without the corners already visited.
        let j_from = cj.saturating_sub(r - 1);
        let j_to = (cj + r - 1).min(ny - 1);
        for i in [i_lo, i_hi].into_iter().flatten() {
            for j in j_from..=j_to {
                visit(i, j);
            }
        }
    }

    fn drift(&self, t: T) -> T {
        self.max_speed * (t - self.built_at).abs()
    }

    /// The obstacle whose surface is closest to `(x, y)` at time `t`, searching rings of cells
    /// outwards until no unvisited cell can hold anything closer. `None` only without obstacles.
    pub fn nearest(&self, x: T, y: T, t: T) -> Option<Nearest<T>> {
        if self.obstacles.is_empty() {
            return None;
        }
        let (ci, cj) = self.layout.cell_of(x, y);
        let slack = self.drift(t) + self.max_radius;
        let rings = self.layout.nx.max(self.layout.ny);
        let mut best: Option<Nearest<T>> = None;
        for r in 0..rings {
            // Every centre bucketed in ring r was within the ring's cells at build time, at
            // least (r - 1) cells from the query's clamped cell.
            let lower = self.layout.cell * T::of_usize(r.saturating_sub(1)) - slack;
            if best.is_some_and(|b| b.distance <= lower) {
                break;
            }
            self.for_ring(ci, cj, r, |i, j| {
                for &k in self.bucket(i, j) {
                    let k = k as usize;
                    if let Some(o) = self.obstacles.get(k) {
                        let (ox, oy) = o.position_at(t, self.bounds.as_ref());
                        let d = ((x - ox) * (x - ox) + (y - oy) * (y - oy)).sqrt() - o.radius;
                        if best.is_none_or(|b| d < b.distance) {
                            best = Some(Nearest {
                                index: k,
                                distance: d,
                            });
                        }
                    }
                }
            });
        }
        best
    }

    /// Calls `visit(index, surface_distance)` for every obstacle whose surface lies within
    /// `radius` of `(x, y)` at time `t` (and possibly a few just outside it: callers that need
    /// the cut exactly compare the distance).
    pub fn for_each_within(&self, x: T, y: T, t: T, radius: T, mut visit: impl FnMut(usize, T)) {
        let reach = radius + self.drift(t) + self.max_radius;
        let cells = (reach / self.layout.cell).ceil().to_f64();
        let r_max = if cells.is_finite() && cells >= 0.0 {
            (cells as usize + 1).min(self.layout.nx.max(self.layout.ny))
        } else {
            self.layout.nx.max(self.layout.ny)
        };
        let (ci, cj) = self.layout.cell_of(x, y);
        for r in 0..=r_max {
            self.for_ring(ci, cj, r, |i, j| {
                for &k in self.bucket(i, j) {
                    let k = k as usize;
                    if let Some(o) = self.obstacles.get(k) {
                        let (ox, oy) = o.position_at(t, self.bounds.as_ref());
                        let d = ((x - ox) * (x - ox) + (y - oy) * (y - oy)).sqrt() - o.radius;
                        if d <= radius {
                            visit(k, d);
                        }
                    }
                }
            });
        }
    }
}

#[cfg(test)]
mod tests;
