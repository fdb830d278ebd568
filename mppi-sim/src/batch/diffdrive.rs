//! The differential-drive robot of MPPI-Generic's CPU comparison (Vlahov et al. 2024), with a
//! bilinearly interpolated costmap, in scalar form and in lanes.
//!
//! State `(x, y, theta)`, control `(v, omega)`. With wheel radius 1 m and wheel base 1 m the
//! wheel speeds map onto `(v, omega)` with unit factors, so the model is the unicycle
//! `x_dot = v cos theta, y_dot = v sin theta, theta_dot = omega`. The protocol: `dt = 0.02`,
//! `N = 100`, `lambda = 1`, control std `0.2`, `v in [-0.35, 0.5]`, `omega in [-0.5, 0.5]`,
//! running cost `5 |p - p_goal|^2 + 5 (theta - theta_goal)^2 + 20 map(x, y)`, with an
//! 11 m x 11 m map at 0.1 m per cell (values in `[0, 1]`, bilinear between cell centres).

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics, MppiParams, Real};
use mppi_host_gpu::cpu::BatchModel;
use mppi_host_gpu::cpu::lanes::{self, Arith};

/// A square costmap with values at cell centres, interpolated bilinearly.
#[derive(Clone, Debug, PartialEq)]
pub struct Costmap {
    /// World coordinates of the centre of cell `(0, 0)`.
    pub origin: [f32; 2],
    /// Cell size (m).
    pub resolution: f32,
    /// Cells per side.
    pub cells: usize,
    /// Row-major values: cell `(ix, iy)` is `values[iy * cells + ix]`.
    pub values: Vec<f32>,
}

impl Costmap {
    /// The benchmark's map: 11 m x 11 m at 0.1 m, centred on the origin, with circular
    /// obstacles (value 1 inside, a linear fall-off over 0.5 m outside).
    pub fn benchmark() -> Self {
        let cells = 110;
        let resolution = 0.1f32;
        let origin = [-5.5 + 0.05, -5.5 + 0.05];
        let obstacles = [
            (0.0f32, 0.0f32, 1.0f32),
            (-1.5, 1.8, 0.6),
            (1.8, -1.2, 0.7),
            (2.5, 2.0, 0.5),
        ];
        let mut values = vec![0.0f32; cells * cells];
        for iy in 0..cells {
            for ix in 0..cells {
                let (x, y) = (
                    origin[0] + ix as f32 * resolution,
                    origin[1] + iy as f32 * resolution,
                );
                let v = obstacles
                    .iter()
                    .map(|&(ox, oy, r)| {
                        let d = ((x - ox).powi(2) + (y - oy).powi(2)).sqrt() - r;
                        (1.0 - d / 0.5).clamp(0.0, 1.0)
                    })
                    .fold(0.0f32, f32::max);
                values[iy * cells + ix] = v;
            }
        }
        Self {
            origin,
            resolution,
            cells,
            values,
        }
    }

    fn at(&self, ix: usize, iy: usize) -> f32 {
        self.values
            .get(iy * self.cells + ix)
            .copied()
            .unwrap_or(0.0)
    }

    /// The interpolated value at `(x, y)`; outside the map the border cell's value.
    #[inline(always)]
    pub fn lookup(&self, x: f32, y: f32) -> f32 {
        let top = self.cells.saturating_sub(1) as f32;
        let gx = ((x - self.origin[0]) / self.resolution).clamp(0.0, top);
        let gy = ((y - self.origin[1]) / self.resolution).clamp(0.0, top);
        // gx, gy >= 0: truncation is floor.
        let (ix, iy) = (gx as usize, gy as usize);
        let (fx, fy) = (gx - ix as f32, gy - iy as f32);
        let last = self.cells.saturating_sub(1);
        let (jx, jy) = ((ix + 1).min(last), (iy + 1).min(last));
        let a = self.at(ix, iy) + fx * (self.at(jx, iy) - self.at(ix, iy));
        let b = self.at(ix, jy) + fx * (self.at(jx, jy) - self.at(ix, jy));
        a + fy * (b - a)
    }
}

/// The diff-drive robot with the goal-and-costmap cost of the protocol.
#[derive(Clone, Debug, PartialEq)]
pub struct DiffDrive {
    /// Goal `(x, y, theta)`.
    pub goal: [f32; 3],
    /// Weight of the squared position error.
    pub position_weight: f32,
    /// Weight of the squared heading error.
    pub angle_weight: f32,
    /// Weight of the costmap value.
    pub obstacle_weight: f32,
    /// The costmap.
    pub map: Costmap,
}

impl DiffDrive {
    /// The benchmark protocol's robot: goal `(4, 4, 0)`, weights 5, 5 and 20, the benchmark map.
    pub fn benchmark() -> Self {
        Self {
            goal: [4.0, 4.0, 0.0],
            position_weight: 5.0,
            angle_weight: 5.0,
            obstacle_weight: 20.0,
            map: Costmap::benchmark(),
        }
    }

    /// The protocol's controller parameters for `K` rollouts (`nu = 1`).
    pub fn benchmark_params(rollouts: usize) -> MppiParams<f32, 2> {
        let mut p = MppiParams::isotropic(1.0, 1.0, 0.02, rollouts, 0.2);
        p.u_min = SVector::<f32, 2>::new(-0.35, -0.5);
        p.u_max = SVector::<f32, 2>::new(0.5, 0.5);
        p.seed = 1;
        p
    }

    /// The start state of the benchmark.
    pub fn benchmark_start() -> SVector<f32, 3> {
        SVector::<f32, 3>::new(-3.0, -3.0, 0.7)
    }
}

impl<T: Real> Dynamics<T, 3, 2> for DiffDrive {
    fn drift(&self, _x: &SVector<T, 3>, _t: T) -> SVector<T, 3> {
        SVector::<T, 3>::zeros()
    }
    fn control_matrix(&self, x: &SVector<T, 3>, _t: T) -> SMatrix<T, 3, 2> {
        let (s, c) = (x[2].sin(), x[2].cos());
        SMatrix::<T, 3, 2>::new(c, T::zero(), s, T::zero(), T::zero(), T::one())
    }
    fn control_effect(&self, x: &SVector<T, 3>, u: &SVector<T, 2>, _t: T) -> SVector<T, 3> {
        SVector::<T, 3>::new(u[0] * x[2].cos(), u[0] * x[2].sin(), u[1])
    }
}

impl<T: Real> Cost<T, 3> for DiffDrive {
    fn running(&self, x: &SVector<T, 3>, _step: usize) -> T {
        let g = self.goal.map(|v| T::c(v.into()));
        let (ex, ey, et) = (x[0] - g[0], x[1] - g[1], x[2] - g[2]);
        let map = self.map.lookup(x[0].to_f64() as f32, x[1].to_f64() as f32);
        T::c(self.position_weight.into()) * (ex * ex + ey * ey)
            + T::c(self.angle_weight.into()) * et * et
            + T::c(self.obstacle_weight.into()) * T::c(map.into())
    }
}

impl<const L: usize> BatchModel<3, 2, L> for DiffDrive {
    #[inline(always)]
    fn step<A: Arith>(&self, x: &mut [[f32; L]; 3], v: &[[f32; L]; 2], _t: f32, dt: f32) {
        let [px, py, th] = x;
        for i in 0..L {
            let (s, c) = lanes::sin_cos::<A>(th[i]);
            let vdt = v[0][i] * dt;
            px[i] = A::madd(vdt, c, px[i]);
            py[i] = A::madd(vdt, s, py[i]);
            th[i] = A::madd(v[1][i], dt, th[i]);
        }
    }

    #[inline(always)]
    fn running<A: Arith>(&self, x: &[[f32; L]; 3], _step: usize) -> [f32; L] {
        let mut q = [0.0; L];
        for (i, q) in q.iter_mut().enumerate() {
            let (ex, ey, et) = (
                x[0][i] - self.goal[0],
                x[1][i] - self.goal[1],
                x[2][i] - self.goal[2],
            );
            *q = self.position_weight * (ex * ex + ey * ey) + self.angle_weight * et * et;
        }
        // The gathers do not vectorise on AVX2; keep them out of the arithmetic loop.
        for (i, q) in q.iter_mut().enumerate() {
            *q += self.obstacle_weight * self.map.lookup(x[0][i], x[1][i]);
        }
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_lookup_interpolates_between_cell_centres_and_clamps_outside() {
        let map = Costmap {
            origin: [0.0, 0.0],
            resolution: 0.5,
            cells: 2,
            values: vec![0.0, 1.0, 2.0, 3.0],
        };
        assert_eq!(map.lookup(0.0, 0.0), 0.0);
        assert_eq!(map.lookup(0.5, 0.5), 3.0);
        // Halfway along x on row 0: 0.5; at the middle: mean of the four.
        assert!((map.lookup(0.25, 0.0) - 0.5).abs() < 1e-6);
        assert!((map.lookup(0.25, 0.25) - 1.5).abs() < 1e-6);
        assert_eq!(map.lookup(-10.0, 10.0), 2.0);
        assert_eq!(map.lookup(10.0, -10.0), 1.0);
    }

    #[test]
    fn benchmark_map_is_the_protocols_size_and_marks_obstacles() {
        let m = Costmap::benchmark();
        assert_eq!(m.cells, 110);
        assert!((m.cells as f32 * m.resolution - 11.0).abs() < 1e-5);
        assert!((m.lookup(0.0, 0.0) - 1.0).abs() < 1e-6);
        assert_eq!(m.lookup(-4.5, 4.5), 0.0);
    }
}
