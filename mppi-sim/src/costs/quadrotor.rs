//! The forest-navigation costs of Sec. VI.C: MPPI's cost with the crash indicator, and MPC-DDP's
//! smooth obstacle term.
//!
//! Obstacles are looked up through the uniform grid of [`crate::env::obstacles`], never by a scan
//! of every cylinder. Distances are horizontal, to the cylinder *surface*, in metres.

use mppi_core::{Cost, Real};
use nalgebra::{SVector, Vector3};

use crate::env::obstacles::ObstacleIndex;
use crate::models::forest_flight::{self, ForestFlightParams};
use crate::models::quadrotor::QUAD_NX;

/// The weights of the MPPI forest cost (Sec. VI.C), per unit time:
///
/// ```text
/// q(x) = 2.5 (p_x - p_x^des)^2 + 2.5 (p_y - p_y^des)^2 + 150 (p_z - p_z^des)^2 + 50 psi^2
///        + |v|^2 + 350 exp(-d / 12) + 1000 C
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForestWeights<T> {
    /// Weight on horizontal position error, each axis (2.5) \[1/m^2\].
    pub horizontal: T,
    /// Weight on altitude error (150) \[1/m^2\].
    pub altitude: T,
    /// Weight on yaw `psi^2` (50) \[1/rad^2\].
    pub yaw: T,
    /// Weight on speed `|v|^2` (1) \[s^2/m^2\].
    pub velocity: T,
    /// Amplitude of the soft obstacle term `exp(-d / scale)` (350).
    pub obstacle: T,
    /// Length scale of the soft obstacle term (12) \[m\].
    pub obstacle_scale: T,
    /// Weight on the crash indicator `C` (1000).
    pub crash: T,
}

impl<T: Real> Default for ForestWeights<T> {
    /// The paper's weights, from [`ForestFlightParams`]' defaults.
    fn default() -> Self {
        let p = ForestFlightParams::default();
        Self {
            horizontal: T::c(p.w_horizontal),
            altitude: T::c(p.w_altitude),
            yaw: T::c(p.w_yaw),
            velocity: T::c(p.w_velocity),
            obstacle: T::c(p.w_obstacle),
            obstacle_scale: T::c(p.obstacle_scale),
            crash: T::c(p.w_crash),
        }
    }
}

/// What a vehicle's cost needs to know about the world: the obstacle index, the crash geometry
/// and the clock that maps a rollout step to a time (for moving obstacles).
#[derive(Clone, Copy, Debug)]
pub struct ForestScene<T, G> {
    /// The obstacle index (a borrowed [`ObstacleGrid`](crate::env::obstacles::ObstacleGrid)
    /// or, with `std`, an owning grid the simulator re-buckets).
    pub grid: G,
    /// The cost weights.
    pub weights: ForestWeights<T>,
    /// Radius of the vehicle's bounding cylinder \[m\]: closer than this to a trunk is a crash.
    pub vehicle_radius: T,
    /// Altitude of the ground \[m\]: at or below it is a crash.
    pub ground_height: T,
    /// Time of the rollout's initial state \[s\] (set by the simulator before each replan).
    pub start_time: T,
    /// Rollout step \[s\], to date step `i`'s state at `start_time + (i + 1) dt`.
    pub dt: T,
}

impl<T: Real, G: ObstacleIndex<T>> ForestScene<T, G> {
    /// A scene over `grid` with the paper's weights, a 0.15 m vehicle radius (0.1 m arms plus
    /// propellers), the ground at zero, the clock at zero and `dt = 0.02 s` (50 Hz).
    pub fn new(grid: G) -> Self {
        let p = ForestFlightParams::default();
        Self {
            grid,
            weights: ForestWeights::default(),
            vehicle_radius: T::c(p.vehicle_radius),
            ground_height: T::c(p.ground_height),
            start_time: T::zero(),
            dt: T::c(p.clock_dt),
        }
    }

    /// Time of the state reached at the end of rollout step `step`.
    pub fn time_of(&self, step: usize) -> T {
        self.start_time + T::of_usize(step + 1) * self.dt
    }

    /// Distance from horizontal position `(x, y)` to the nearest trunk surface at time `t` \[m\]
    /// (negative inside a trunk; 1e6 m when there are no obstacles).
    pub fn clearance(&self, x: T, y: T, t: T) -> T {
        self.grid
            .nearest(x, y, t)
            .map_or_else(|| T::c(1e6), |n| n.distance)
    }

    /// The crash indicator `C`: at or below the ground (a NaN altitude included) or inside a
    /// trunk inflated by the vehicle radius, at time `t`; the plants' test
    /// ([`ForestFlight`](crate::models::forest_flight::ForestFlight)).
    pub fn crashed(&self, p: &Vector3<T>, t: T) -> bool {
        let clearance = self.clearance(p.x, p.y, t);
        forest_flight::crashed(p.z, clearance, self.ground_height, self.vehicle_radius)
    }

    /// One vehicle's `q` (see [`ForestWeights`]) at position `p`, velocity `v`, yaw `psi`, time
    /// `t`, heading for `goal`: the plants' cost with the clearance from this scene's grid.
    pub fn vehicle_cost(
        &self,
        p: &Vector3<T>,
        v: &Vector3<T>,
        psi: T,
        goal: &Vector3<T>,
        t: T,
    ) -> T {
        let clearance = self.clearance(p.x, p.y, t);
        let crash = forest_flight::crashed(p.z, clearance, self.ground_height, self.vehicle_radius);
        forest_flight::vehicle_cost(
            &self.weights,
            [p.x, p.y, p.z],
            [v.x, v.y, v.z],
            psi,
            [goal.x, goal.y, goal.z],
            crash,
            clearance,
        )
    }
}

/// Position, velocity and yaw of a quadrotor state laid out as in
/// [`crate::models::quadrotor`] starting at `offset` (12 body states).
pub(crate) fn body_terms<T: Real, const NX: usize>(
    x: &SVector<T, NX>,
    offset: usize,
) -> (Vector3<T>, Vector3<T>, T) {
    let at = |k: usize| x.get(offset + k).copied().unwrap_or_else(T::zero);
    (
        Vector3::new(at(0), at(1), at(2)),
        Vector3::new(at(3), at(4), at(5)),
        at(8),
    )
}

/// The MPPI cost of one quadrotor flying through the forest to `goal` (Sec. VI.C).
///
/// [`terminated_at`](Cost::terminated_at) reports a crash (ground or trunk) with the trunks
/// where they are at that step's time, which freezes the rollout; the frozen state keeps paying
/// `1000 C` every step. [`terminated`](Cost::terminated) (no step) checks at `start_time`.
#[derive(Clone, Copy, Debug)]
pub struct ForestCost<T, G> {
    /// The world.
    pub scene: ForestScene<T, G>,
    /// Desired position `(p_x, p_y, p_z)^des` \[m\].
    pub goal: Vector3<T>,
}

impl<T: Real, G: ObstacleIndex<T>> Cost<T, QUAD_NX> for ForestCost<T, G> {
    fn running(&self, x: &SVector<T, QUAD_NX>, step: usize) -> T {
        let (p, v, psi) = body_terms(x, 0);
        self.scene
            .vehicle_cost(&p, &v, psi, &self.goal, self.scene.time_of(step))
    }

    fn terminated(&self, x: &SVector<T, QUAD_NX>) -> bool {
        let (p, _, _) = body_terms(x, 0);
        self.scene.crashed(&p, self.scene.start_time)
    }

    fn terminated_at(&self, x: &SVector<T, QUAD_NX>, step: usize) -> bool {
        let (p, _, _) = body_terms(x, 0);
        self.scene.crashed(&p, self.scene.time_of(step))
    }
}

/// MPC-DDP's smooth obstacle term (Sec. VI.C): `weight * sum_i exp(-d_i^2 / 2)` over the
/// obstacles whose surface lies within `cutoff` of the vehicle (`d_i` = clearance to obstacle
/// `i`, clamped at zero), with its gradient in the horizontal position. Defaults: weight 2000,
/// cutoff 6 m (beyond it each term is below `2000 e^{-18} < 3e-5`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DdpObstacleTerm<T> {
    /// Amplitude (2000).
    pub weight: T,
    /// Obstacles farther than this are ignored \[m\].
    pub cutoff: T,
}

impl<T: Real> Default for DdpObstacleTerm<T> {
    fn default() -> Self {
        Self {
            weight: T::c(2000.0),
            cutoff: T::c(6.0),
        }
    }
}

impl<T: Real> DdpObstacleTerm<T> {
    /// `(value, d value / d x, d value / d y)` at horizontal position `(x, y)` and time `t`.
    pub fn value_and_gradient<G: ObstacleIndex<T> + ?Sized>(
        &self,
        grid: &G,
        x: T,
        y: T,
        t: T,
    ) -> (T, T, T) {
        let (mut value, mut gx, mut gy) = (T::zero(), T::zero(), T::zero());
        grid.for_each_within(x, y, t, self.cutoff, &mut |k, d| {
            let Some((ox, oy)) = grid.position_of(k, t) else {
                return;
            };
            let d = d.max(T::zero());
            let e = self.weight * (-(d * d) * T::c(0.5)).exp();
            value += e;
            let (dx, dy) = (x - ox, y - oy);
            let r = (dx * dx + dy * dy).sqrt();
            if d > T::zero() && r > T::zero() {
                // d/dp exp(-d^2/2) = -d exp(-d^2/2) grad d, grad d = (p - c) / |p - c|.
                gx -= e * d * dx / r;
                gy -= e * d * dy / r;
            }
        });
        (value, gx, gy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::obstacles::{Cylinder, GridLayout, ObstacleGrid, Rect};
    use crate::models::quadrotor::Quadrotor;

    const AREA: Rect<f64> = Rect {
        x_min: 0.0,
        x_max: 20.0,
        y_min: -5.0,
        y_max: 5.0,
    };

    fn with_grid<R>(obs: &[Cylinder<f64>], f: impl FnOnce(ObstacleGrid<'_, f64>) -> R) -> R {
        let layout = GridLayout::covering(&AREA, 2.0);
        let mut starts = [0u32; 51];
        let mut items = [0u32; 16];
        let grid = ObstacleGrid::build(
            layout,
            obs,
            0.0,
            Some(AREA),
            &mut starts,
            &mut items[..obs.len()],
        )
        .unwrap();
        f(grid)
    }

    #[test]
    fn hand_computed_forest_cost() {
        let obs = [
            Cylinder::fixed(10.0, 0.0, 0.5),
            Cylinder::fixed(3.0, 4.0, 0.5),
        ];
        with_grid(&obs, |grid| {
            let q = Quadrotor::<f64>::default();
            let cost = ForestCost {
                scene: ForestScene::new(grid),
                goal: Vector3::new(20.0, 0.0, 2.0),
            };
            // At (10, 2.5, 1.5), moving (1, 2, 2), yaw 0.1: the nearest surface is 2.0 m away.
            let mut x = q.hover_state(10.0, 2.5, 1.5);
            x[3] = 1.0;
            x[4] = 2.0;
            x[5] = 2.0;
            x[8] = 0.1;
            let expected = 2.5 * (100.0 + 6.25)
                + 150.0 * 0.25
                + 50.0 * 0.01
                + 9.0
                + 350.0 * (-2.0f64 / 12.0).exp();
            assert!((cost.running(&x, 3) - expected).abs() < 1e-9);
            assert!(!cost.terminated(&x));
            // Inside the inflated trunk (clearance 0.1 m < 0.15 m): crash, +1000.
            let x = q.hover_state(10.0, 0.6, 2.0);
            assert!(cost.terminated(&x));
            let expected = 2.5 * (100.0 + 0.36) + 350.0 * (-0.1f64 / 12.0).exp() + 1000.0;
            assert!((cost.running(&x, 0) - expected).abs() < 1e-9);
            // Inside the trunk itself d clamps at zero.
            let x = q.hover_state(10.0, 0.2, 2.0);
            let expected = 2.5 * (100.0 + 0.04) + 350.0 + 1000.0;
            assert!((cost.running(&x, 0) - expected).abs() < 1e-9);
            // On the ground: crash; a NaN altitude too, as on the plant engines.
            assert!(cost.terminated(&q.hover_state(5.0, -3.0, 0.0)));
            assert!(cost.terminated(&q.hover_state(5.0, -3.0, f64::NAN)));
            assert!(!cost.terminated(&q.hover_state(5.0, -3.0, 1e-9)));
        });
    }

    #[test]
    fn moving_obstacles_are_dated_by_the_step() {
        let obs = [Cylinder {
            x: 5.0,
            y: 0.0,
            radius: 0.5,
            vx: 3.0,
            vy: 0.0,
        }];
        with_grid(&obs, |grid| {
            let q = Quadrotor::<f64>::default();
            let mut scene = ForestScene::new(grid);
            scene.start_time = 1.0;
            let cost = ForestCost {
                scene,
                goal: Vector3::new(0.0, 0.0, 2.0),
            };
            // At t = 1 + 50 * 0.02 = 2 the trunk is at x = 11: a vehicle there is crashing.
            let x = q.hover_state(11.0, 0.0, 2.0);
            assert!(cost.running(&x, 49) > 1000.0);
            assert!(cost.running(&x, 0) < 1000.0);
            // The crash that freezes a rollout is dated the same way.
            assert!(cost.terminated_at(&x, 49));
            assert!(!cost.terminated_at(&x, 0));
            assert!(
                !cost.terminated(&x),
                "at start_time the trunk is still at x = 8"
            );
        });
    }

    #[test]
    fn ddp_term_matches_brute_force_and_finite_differences() {
        let obs = [
            Cylinder::fixed(10.0, 0.0, 0.5),
            Cylinder::fixed(11.5, 1.0, 0.3),
            Cylinder::fixed(2.0, 4.0, 0.5),
        ];
        with_grid(&obs, |grid| {
            let term = DdpObstacleTerm::<f64>::default();
            let (px, py) = (9.0, 1.2);
            let (v, gx, gy) = term.value_and_gradient(&grid, px, py, 0.0);
            let brute: f64 = obs
                .iter()
                .map(|o| {
                    let d = (((px - o.x).powi(2) + (py - o.y).powi(2)).sqrt() - o.radius).max(0.0);
                    if d <= 6.0 {
                        2000.0 * (-d * d / 2.0).exp()
                    } else {
                        0.0
                    }
                })
                .sum();
            assert!((v - brute).abs() < 1e-9);
            let h = 1e-6;
            let fx = (term.value_and_gradient(&grid, px + h, py, 0.0).0
                - term.value_and_gradient(&grid, px - h, py, 0.0).0)
                / (2.0 * h);
            let fy = (term.value_and_gradient(&grid, px, py + h, 0.0).0
                - term.value_and_gradient(&grid, px, py - h, 0.0).0)
                / (2.0 * h);
            assert!((fx - gx).abs() < 1e-4 * gx.abs().max(1.0), "{fx} vs {gx}");
            assert!((fy - gy).abs() < 1e-4 * gy.abs().max(1.0), "{fy} vs {gy}");
        });
    }
}
