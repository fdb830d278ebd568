//! Closed loop of this project's controller (`mppi_core::Mppi` on the single-threaded
//! `ReferenceEngine`) on the diff-drive protocol, for comparison with the peers' closed loops.
//! The model below is copied verbatim from `mppi-sim/src/batch/diffdrive.rs` (scalar part only),
//! so that this needs only `mppi-core` to build.
//!
//! Usage: `peers-rust-ref map` (the costmap's checksum and a few lookups), or
//! `peers-rust-ref K STEPS [cost-to-go|total]`, which prints one CSV line:
//! `K,steps,weighting,final_goal_distance,final_heading,first_step_within_0.2m,max_map_value,distance_at_200`.

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics, Mppi, MppiParams, Real, ReferenceEngine, Weighting};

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

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("map") {
        // Cross-check of bench/peers/protocol.py's map: the f64 sum of the cell values and the
        // lookups at fixed points (`check_models.py` prints the same).
        let m = Costmap::benchmark();
        let sum: f64 = m.values.iter().map(|&v| f64::from(v)).sum();
        let weighted: f64 = m
            .values
            .iter()
            .enumerate()
            .map(|(i, &v)| f64::from(v) * (i + 1) as f64)
            .sum();
        println!("sum {sum:.10}");
        println!("weighted {weighted:.6}");
        for (x, y) in [
            (0.0f32, 0.0f32),
            (0.93, -0.41),
            (1.2, 0.3),
            (-0.9, 2.6),
            (2.1, -2.2),
            (2.9, 2.31),
            (-6.0, 7.0),
        ] {
            println!("lookup {x} {y} {:.9}", m.lookup(x, y));
        }
        return;
    }
    let k: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(256);
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2000);
    let weighting = match args.get(3).map(String::as_str) {
        Some("total") => Weighting::Total,
        _ => Weighting::CostToGo,
    };
    let model = DiffDrive::benchmark();
    let mut params = DiffDrive::benchmark_params(k);
    params.weighting = weighting;
    let mut mppi = match Mppi::<f32, 3, 2, 100>::new(params) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("bad parameters: {e:?}");
            std::process::exit(2);
        }
    };
    let mut engine = ReferenceEngine::<_, _, f32, 2, 100>::new(&model, &model);
    let mut x = DiffDrive::benchmark_start();
    let mut t = 0.0f32;
    let dist = |x: &SVector<f32, 3>| ((x[0] - 4.0).powi(2) + (x[1] - 4.0).powi(2)).sqrt();
    let mut worst = model.map.lookup(x[0], x[1]);
    let mut reached = None;
    let mut at200 = f32::NAN;
    for i in 0..steps {
        let out = match mppi.step(&mut engine, &x, t) {
            Ok(o) => o,
            Err(e) => {
                eprintln!("step {i}: {e:?}");
                std::process::exit(1);
            }
        };
        x = model.step(&x, &out.control, t, 0.02);
        t += 0.02;
        worst = worst.max(model.map.lookup(x[0], x[1]));
        if reached.is_none() && dist(&x) < 0.2 {
            reached = Some(i + 1);
        }
        if i + 1 == 200 {
            at200 = dist(&x);
        }
    }
    let w = match weighting {
        Weighting::Total => "total",
        Weighting::CostToGo => "cost-to-go",
    };
    let r = reached.map(|s| s.to_string()).unwrap_or_default();
    println!(
        "{k},{steps},{w},{:.4},{:.4},{r},{worst:.3},{at200:.4}",
        dist(&x),
        x[2]
    );
}
