//! The differential-drive robot of MPPI-Generic's CPU comparison (Vlahov et al. 2024), driving
//! to a goal across a [`Costmap`], written once for every engine.
//!
//! State `(x, y, theta)`, control `(v, omega)`: the unicycle `x_dot = v cos theta`,
//! `y_dot = v sin theta`, `theta_dot = omega`. (The protocol's wheel speeds
//! `w_{r,l} = (v +- omega b / 2) / r` map onto `(v, omega)` and back exactly, whatever the wheel
//! radius `r` and base `b`, so the plant is written in `(v, omega)`.) Running cost
//! `w_pos |p - p_goal|^2 + w_yaw (theta - theta_goal)^2 + w_obstacle map(x, y)`. The protocol:
//! `dt = 0.02`, `N = 100`, `lambda = 1`, control std `0.2`, `v in [-0.35, 0.5]`,
//! `omega in [-0.5, 0.5]`, the 11 m x 11 m [`Costmap::benchmark`].

use mppi_core::MppiParams;
use mppi_core::nalgebra::SVector;
use mppi_core::plant::{ModelScalar, Of, Plant, PlantCost, PlantParams};

use crate::env::costmap::Costmap;

mppi_core::parameters! {
    /// The diff-drive task's goal and cost weights (the protocol's: goal `(4, 4, 0)`, weights
    /// 5, 5 and 20).
    #[derive(serde::Deserialize, serde::Serialize)]
    #[serde(deny_unknown_fields, default)]
    pub struct DiffDriveParams / DiffDriveParamsOf {
        /// Goal `x` \[m\].
        pub goal_x = 4.0,
        /// Goal `y` \[m\].
        pub goal_y = 4.0,
        /// Goal heading \[rad\].
        pub goal_yaw = 0.0,
        /// Weight of the squared distance to the goal.
        pub w_position = 5.0,
        /// Weight of the squared heading error.
        pub w_yaw = 5.0,
        /// Weight of the costmap's value.
        pub w_obstacle = 20.0,
    }
}

/// The diff-drive robot, its goal and its costmap.
#[derive(Clone, Debug, PartialEq)]
pub struct DiffDriveToGoal {
    /// The goal and weights.
    pub params: DiffDriveParams,
    /// The map the cost reads.
    pub map: Costmap,
}

impl DiffDriveToGoal {
    /// The benchmark protocol's task: [`DiffDriveParams`]' defaults on [`Costmap::benchmark`].
    pub fn benchmark() -> Self {
        Self {
            params: DiffDriveParams::default(),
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

    /// The benchmark's start state.
    pub fn benchmark_start() -> SVector<f32, 3> {
        SVector::<f32, 3>::new(-3.0, -3.0, 0.7)
    }
}

impl PlantParams for DiffDriveToGoal {
    type Params = DiffDriveParams;
    type Env = Costmap;
    const NAME: &'static str = "diff-drive";
    fn params(&self) -> &DiffDriveParams {
        &self.params
    }
    fn env(&self) -> &Costmap {
        &self.map
    }
}

impl PlantCost<3> for DiffDriveToGoal {
    #[inline(always)]
    fn running<S: ModelScalar>(p: &Of<Self, S>, map: &Costmap, x: &[S; 3], _step: S) -> S {
        let (ex, ey, et) = (x[0] - p.goal_x, x[1] - p.goal_y, x[2] - p.goal_yaw);
        p.w_position * (ex * ex + ey * ey)
            + p.w_yaw * et * et
            + p.w_obstacle * S::query(map, [x[0], x[1]])
    }
}

impl Plant<3, 2> for DiffDriveToGoal {
    #[inline(always)]
    fn vector_field<S: ModelScalar>(_p: &Of<Self, S>, x: &[S; 3], u: &[S; 2], _t: S) -> [S; 3] {
        let (s, c) = x[2].sincos();
        [u[0] * c, u[0] * s, u[1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mppi_core::plant::PlantModel;
    use mppi_core::{Cost, Dynamics};

    /// Against the protocol's equations written out in f64.
    #[test]
    fn the_plant_is_the_unicycle_with_the_goal_and_map_cost() {
        let task = DiffDriveToGoal::benchmark();
        let model = PlantModel(task.clone());
        for k in 0..40 {
            let s = f64::from(k);
            let x = SVector::<f64, 3>::new(
                4.0 * (s * 0.31).sin(),
                4.0 * (s * 0.17).cos(),
                (s * 0.9).sin() * 3.0,
            );
            let u = SVector::<f64, 2>::new(0.3 * (s * 0.7).cos(), -0.4 * (s * 0.2).sin());
            let f = model.vector_field(&x, &u, 0.0);
            let want = [u[0] * x[2].cos(), u[0] * x[2].sin(), u[1]];
            for i in 0..3 {
                assert!(
                    (f[i] - want[i]).abs() < 1e-12,
                    "{i}: {} vs {}",
                    f[i],
                    want[i]
                );
            }
            let g = model.control_matrix(&x, 0.0);
            assert!((g[(0, 0)] - x[2].cos()).abs() < 1e-12 && g[(2, 1)] == 1.0);
            let map = f64::from(task.map.at(x[0] as f32, x[1] as f32));
            let q = 5.0 * ((x[0] - 4.0).powi(2) + (x[1] - 4.0).powi(2))
                + 5.0 * x[2].powi(2)
                + 20.0 * map;
            assert!((model.running(&x, 0) - q).abs() < 1e-12 * (1.0 + q));
        }
        // Inside the central obstacle the map adds its full weight.
        let at_centre = model.running(&SVector::<f64, 3>::new(0.0, 0.0, 0.0), 0);
        assert!((at_centre - (5.0 * 32.0 + 20.0)).abs() < 1e-4);
    }
}
