//! MPPI-Generic's diff-drive benchmark robot with a bilinear costmap.

use crate::gpu::GpuModel;

/// Parameters of the diff-drive benchmark (MPPI-Generic's protocol).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct DiffDriveParams {
    /// Wheel radius `r` (1 m).
    pub wheel_radius: f32,
    /// Wheel base `b` (1 m).
    pub wheel_base: f32,
    /// Goal `x` \[m\].
    pub goal_x: f32,
    /// Goal `y` \[m\].
    pub goal_y: f32,
    /// Goal heading \[rad\].
    pub goal_yaw: f32,
    /// Goal position weight (5).
    pub w_pos: f32,
    /// Goal angle weight (5).
    pub w_yaw: f32,
    /// Costmap weight (20).
    pub w_obstacle: f32,
}

impl Default for DiffDriveParams {
    fn default() -> Self {
        Self {
            wheel_radius: 1.0,
            wheel_base: 1.0,
            goal_x: 4.0,
            goal_y: 4.0,
            goal_yaw: 0.0,
            w_pos: 5.0,
            w_yaw: 5.0,
            w_obstacle: 20.0,
        }
    }
}

/// A costmap: values at the centres of a regular grid of cells, looked up bilinearly
/// (clamped at the border).
#[derive(Clone, Debug, PartialEq)]
pub struct Costmap {
    /// Centre of cell `(0, 0)` \[m\].
    pub origin: [f32; 2],
    /// Cell size \[m\] (0.1).
    pub resolution: f32,
    /// Cells along `x` and `y` (at least 2 each).
    pub cells: [u32; 2],
    /// `values[j * nx + i]`.
    pub values: Vec<f32>,
}

impl Costmap {
    /// The benchmark's 11 m x 11 m map at 0.1 m per cell, centred on the origin, with circular
    /// obstacles (value 1 inside, a linear fall-off over 0.5 m outside): the same map as the
    /// CPU engine's `batch::diffdrive::Costmap::benchmark`, so the two engines' figures compare.
    pub fn benchmark() -> Self {
        let n = 110u32;
        let res = 0.1f32;
        let origin = [-5.5 + 0.05, -5.5 + 0.05];
        let blobs = [
            (0.0f32, 0.0f32, 1.0f32),
            (-1.5, 1.8, 0.6),
            (1.8, -1.2, 0.7),
            (2.5, 2.0, 0.5),
        ];
        let mut values = Vec::with_capacity((n * n) as usize);
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (origin[0] + i as f32 * res, origin[1] + j as f32 * res);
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
            resolution: res,
            cells: [n, n],
            values,
        }
    }

    /// The bilinear lookup between cell centres, clamped to the border cells, written as the
    /// WGSL (the Rust reference of the tests).
    pub fn at(&self, x: f32, y: f32) -> f32 {
        let [nx, ny] = self.cells;
        if nx < 2 || ny < 2 || self.values.len() < (nx * ny) as usize {
            return 0.0;
        }
        let gx = ((x - self.origin[0]) / self.resolution).clamp(0.0, (nx - 1) as f32);
        let gy = ((y - self.origin[1]) / self.resolution).clamp(0.0, (ny - 1) as f32);
        let (ix, iy) = (gx as u32, gy as u32);
        let (fx, fy) = (gx - ix as f32, gy - iy as f32);
        let (jx, jy) = ((ix + 1).min(nx - 1), (iy + 1).min(ny - 1));
        let v = |i: u32, j: u32| self.values[(j * nx + i) as usize];
        let a = v(ix, iy) + fx * (v(jx, iy) - v(ix, iy));
        let b = v(ix, jy) + fx * (v(jx, jy) - v(ix, jy));
        a + fy * (b - a)
    }

    fn to_grid(&self) -> Vec<f32> {
        let mut g = vec![
            self.origin[0],
            self.origin[1],
            self.resolution,
            f32::from_bits(self.cells[0].max(2)),
            f32::from_bits(self.cells[1].max(2)),
            0.0,
            0.0,
            0.0,
        ];
        g.extend_from_slice(&self.values);
        let want = 8 + (self.cells[0].max(2) * self.cells[1].max(2)) as usize;
        g.resize(want, 0.0);
        g
    }
}

/// The diff-drive robot on the GPU: `x = (p_x, p_y, yaw)`, `u = (v, omega)`.
#[derive(Clone, Debug, PartialEq)]
pub struct DiffDrive {
    /// Parameters.
    pub params: DiffDriveParams,
    /// The costmap.
    pub costmap: Costmap,
}

impl Default for DiffDrive {
    fn default() -> Self {
        Self {
            params: DiffDriveParams::default(),
            costmap: Costmap::benchmark(),
        }
    }
}

impl GpuModel<3, 2> for DiffDrive {
    type Params = DiffDriveParams;
    fn name(&self) -> &str {
        "diff-drive"
    }
    fn wgsl(&self) -> String {
        include_str!("diffdrive.wgsl").into()
    }
    fn params(&self) -> DiffDriveParams {
        self.params
    }
    fn grid(&self) -> Vec<f32> {
        self.costmap.to_grid()
    }
}
