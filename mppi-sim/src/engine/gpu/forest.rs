//! The forest scenes (Sec. VI.C-D) on the GPU engine: mppi-sim's quadrotor and its forest cost
//! as the [`ForestFlight`] plant and a team with its cost as the [`TeamFlight`] plant (their WGSL
//! generated from the Rust, the trunks an [`IndexedField`] built from an [`ObstacleField`]), and
//! the per-iteration syncs that keep the device scene where the host cost's is.
//!
//! The device sees the trunks exactly where the host cost does at each step's time: the host
//! re-buckets its grid at the rollout start time before each replan; the sync copies that grid
//! (centres and directions of travel at its build time, computed in `f64` with the host's
//! reflection) and the scene's clock into the device model, whose ring search evaluates every
//! trunk's position in closed form at each step's time with the same widened stopping bound as
//! [`ObstacleGrid::nearest`]. So the device's clearance is the host's exact nearest surface to
//! `f32` rounding (no cell-sized approximation).

use mppi_core::MppiParams;
use mppi_host_gpu::gpu::models::{HostCylinder, IndexedField, ObstacleField};
use mppi_host_gpu::gpu::{Launch, WgslPlant};

use crate::costs::quadrotor::{ForestCost, ForestScene};
use crate::costs::team::TeamForestCost;
use crate::env::forest::OwnedGrid;
use crate::env::obstacles::ObstacleGrid;
use crate::models::forest_flight::{ForestFlight, ForestFlightParams};
use crate::models::quadrotor::{QUAD_NU, Quadrotor};
use crate::models::team_flight::{TeamFlight, TeamFlightParams};
use nalgebra::Vector3;

/// The one quadrotor on the GPU: the plant's generated WGSL.
pub type GpuFlight = WgslPlant<ForestFlight<IndexedField>>;

/// A team of `M` quadrotors on the GPU: the plant's generated WGSL, per rollout and per vehicle.
pub type GpuTeam<const M: usize, const NX: usize, const NU: usize> =
    WgslPlant<TeamFlight<IndexedField, M, NX, NU>>;

/// An obstacle index the device can copy: anything that lends an [`ObstacleGrid`].
pub trait DeviceGrid {
    /// The grid (its layout, obstacles, build time and bounds).
    fn obstacle_grid(&self) -> ObstacleGrid<'_, f64>;
}

impl DeviceGrid for OwnedGrid<f64> {
    fn obstacle_grid(&self) -> ObstacleGrid<'_, f64> {
        self.view()
    }
}

impl DeviceGrid for ObstacleGrid<'_, f64> {
    fn obstacle_grid(&self) -> ObstacleGrid<'_, f64> {
        *self
    }
}

fn count(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// The device field of `grid`: the same cells, the trunks at the grid's build time.
pub fn obstacle_field(grid: &ObstacleGrid<'_, f64>) -> ObstacleField {
    let l = grid.layout();
    let trunks: Vec<HostCylinder> = grid
        .obstacles()
        .iter()
        .map(|c| HostCylinder {
            x: c.x,
            y: c.y,
            radius: c.radius,
            vx: c.vx,
            vy: c.vy,
        })
        .collect();
    let bounds = grid.bounds().map(|b| [b.x_min, b.x_max, b.y_min, b.y_max]);
    ObstacleField::at_time(
        [l.x0, l.y0],
        l.cell,
        [count(l.nx), count(l.ny)],
        &trunks,
        bounds,
        grid.built_at(),
    )
}

/// The plant parameters of `quad` flying `cost` (dynamics, control offset, weights, crash
/// geometry, goal), its clock dated from `built_at`, the trunks' time.
fn flight_params<G>(
    quad: &Quadrotor<f64>,
    scene: &ForestScene<f64, G>,
    goal: &Vector3<f64>,
    built_at: f64,
) -> ForestFlightParams {
    let w = &scene.weights;
    ForestFlightParams {
        mass: quad.mass,
        arm_length: quad.arm_length,
        ixx: quad.inertia.x,
        iyy: quad.inertia.y,
        izz: quad.inertia.z,
        motor_gain: quad.motor_gain,
        thrust_constant: quad.thrust_constant,
        moment_constant: quad.moment_constant,
        gravity: quad.gravity,
        control_offset: quad.control_offset,
        w_horizontal: w.horizontal,
        w_altitude: w.altitude,
        w_yaw: w.yaw,
        w_velocity: w.velocity,
        w_obstacle: w.obstacle,
        obstacle_scale: w.obstacle_scale,
        w_crash: w.crash,
        vehicle_radius: scene.vehicle_radius,
        ground_height: scene.ground_height,
        goal_x: goal.x,
        goal_y: goal.y,
        goal_z: goal.z,
        // In f64, then rounded once: zero when the grid is dated at the rollouts' start.
        field_age: scene.start_time - built_at,
        clock_dt: scene.dt,
    }
}

/// The GPU quadrotor for `quad` flying `cost`; `Err` when the trunks cannot be indexed or the
/// WGSL not generated.
pub fn gpu_quadrotor<G: DeviceGrid>(
    quad: &Quadrotor<f64>,
    cost: &ForestCost<f64, G>,
) -> Result<GpuFlight, String> {
    let grid = cost.scene.grid.obstacle_grid();
    let trunks = IndexedField::new(&obstacle_field(&grid)).map_err(|e| e.to_string())?;
    let params = flight_params(quad, &cost.scene, &cost.goal, grid.built_at());
    WgslPlant::new(ForestFlight { params, trunks }).map_err(|e| e.to_string())
}

/// `GpuSupport::sync` of the quadrotor: the goal, the clock and the (re-bucketed) trunks. The
/// dynamics and weights stay as built.
pub fn sync_quadrotor<G: DeviceGrid>(cost: &ForestCost<f64, G>, m: &mut GpuFlight) -> bool {
    let grid = cost.scene.grid.obstacle_grid();
    let old = m.plant();
    let rebucket = old.trunks.time() != grid.built_at() as f32;
    let mut params = old.params;
    params.goal_x = cost.goal.x;
    params.goal_y = cost.goal.y;
    params.goal_z = cost.goal.z;
    params.field_age = cost.scene.start_time - grid.built_at();
    params.clock_dt = cost.scene.dt;
    if !rebucket && params == old.params {
        return false;
    }
    let trunks = if rebucket {
        // The field indexed the same grid's layout and trunks before: only the time moved.
        IndexedField::new(&obstacle_field(&grid)).unwrap_or_else(|_| old.trunks.clone())
    } else {
        old.trunks.clone()
    };
    m.set_plant(ForestFlight { params, trunks }).is_ok()
}

/// The team plant of `M` copies of `quad` flying `cost`: one vehicle's parameters from `quad`
/// and the scene, the separation penalty and every vehicle's goal from `cost`, the trunks
/// bucketed at the grid's time. `Err` when the trunks cannot be indexed or the team is larger
/// than [`MAX_TEAM`](crate::models::team_flight::MAX_TEAM).
pub fn team_flight<G: DeviceGrid, const M: usize, const NX: usize, const NU: usize>(
    quad: &Quadrotor<f64>,
    cost: &TeamForestCost<f64, G, M, NX>,
) -> Result<TeamFlight<IndexedField, M, NX, NU>, String> {
    let grid = cost.scene.grid.obstacle_grid();
    let trunks = IndexedField::new(&obstacle_field(&grid)).map_err(|e| e.to_string())?;
    // The vehicle's own goal is not read by the team; each vehicle's is below.
    let first = cost.goals.first().copied().unwrap_or_default();
    let vehicle = flight_params(quad, &cost.scene, &first, grid.built_at());
    let mut params = TeamFlightParams::formation(vehicle, M);
    params.separation_weight = cost.separation_weight;
    params.separation_distance = cost.separation_distance;
    let mut plant = TeamFlight::new(params, trunks).map_err(|e| e.to_string())?;
    sync_team_flight(cost, &mut plant);
    Ok(plant)
}

/// Copies the goals and the scene's clock of `cost` into a [`team_flight`] and re-buckets its
/// trunks when the grid was rebuilt (a moving forest); `true` when anything changed.
pub fn sync_team_flight<G: DeviceGrid, const M: usize, const NX: usize, const NU: usize>(
    cost: &TeamForestCost<f64, G, M, NX>,
    plant: &mut TeamFlight<IndexedField, M, NX, NU>,
) -> bool {
    let grid = cost.scene.grid.obstacle_grid();
    let before = plant.params;
    for (d, g) in plant.params.goals.iter_mut().zip(&cost.goals) {
        *d = [g.x, g.y, g.z];
    }
    plant.params.vehicle.field_age = cost.scene.start_time - grid.built_at();
    plant.params.vehicle.clock_dt = cost.scene.dt;
    let rebucket = plant.trunks.time() != grid.built_at() as f32;
    if rebucket {
        // The field indexed the same grid's layout and trunks before: only the time moved.
        if let Ok(trunks) = IndexedField::new(&obstacle_field(&grid)) {
            plant.trunks = trunks;
        }
    }
    rebucket || plant.params != before
}

/// The GPU team for `M` copies of `quad` under `cost` ([`team_flight`]'s plant, its WGSL
/// generated for both launches); `Err` as there, or when the WGSL cannot be generated.
pub fn gpu_team<G: DeviceGrid, const M: usize, const NX: usize, const NU: usize>(
    quad: &Quadrotor<f64>,
    cost: &TeamForestCost<f64, G, M, NX>,
) -> Result<GpuTeam<M, NX, NU>, String> {
    WgslPlant::team(team_flight(quad, cost)?).map_err(|e| e.to_string())
}

/// `GpuSupport::sync` of a team ([`sync_team_flight`] on the device model's plant).
pub fn sync_team<G: DeviceGrid, const M: usize, const NX: usize, const NU: usize>(
    cost: &TeamForestCost<f64, G, M, NX>,
    m: &mut GpuTeam<M, NX, NU>,
) -> bool {
    let mut plant = m.plant().clone();
    sync_team_flight(cost, &mut plant) && m.set_plant(plant).is_ok()
}

/// The launch of a team's rollouts: per vehicle (Sec. V.A) when each vehicle's noise is
/// independent of the others' (any covariance within a vehicle's four rotors), else per rollout.
pub fn team_launch<const NU: usize>(params: &MppiParams<f64, NU>) -> Launch {
    let cov = &params.noise_cov;
    let coupled =
        (0..NU).any(|r| (0..NU).any(|c| r / QUAD_NU != c / QUAD_NU && cov[(r, c)] != 0.0));
    if coupled {
        Launch::PerRollout
    } else {
        Launch::PerVehicle
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::forest::{Forest, ForestConfig};
    use nalgebra::Vector3;

    #[test]
    fn teams_launch_per_vehicle_unless_the_noise_couples_vehicles() {
        let mut p = MppiParams::<f64, 12>::isotropic(1.0, 2.0, 0.02, 8, 5.0);
        // Coupling inside one vehicle's block is fine.
        p.noise_cov[(0, 3)] = 0.5;
        p.noise_cov[(3, 0)] = 0.5;
        assert_eq!(team_launch(&p), Launch::PerVehicle);
        p.noise_cov[(0, 4)] = 0.5;
        p.noise_cov[(4, 0)] = 0.5;
        assert_eq!(team_launch(&p), Launch::PerRollout);
    }

    #[test]
    fn the_field_holds_the_trunks_where_the_host_grid_has_them() {
        let forest = Forest::generate(ForestConfig {
            speed: 3.0,
            ..ForestConfig::default()
        });
        let mut grid = forest.grid::<f64>(0.0).unwrap();
        for t in [0.0, 4.3, 11.9] {
            grid.rebuild(t).unwrap();
            let view = grid.view();
            let f = obstacle_field(&view);
            assert_eq!(f.time, t as f32);
            assert_eq!(f.cylinders.len(), forest.trunks.len());
            for s in [0.0f32, 0.02, 1.5] {
                for k in 0..forest.trunks.len() {
                    let (hx, hy) = view.position_of(k, t + f64::from(s)).unwrap();
                    let d = f.centre_after(k, s).unwrap();
                    assert!((f64::from(d[0]) - hx).abs() < 2e-5, "t {t} s {s} k {k}");
                    assert!((f64::from(d[1]) - hy).abs() < 2e-5, "t {t} s {s} k {k}");
                }
                // The device's scan equals the host's grid query.
                for (x, y) in [(3.0, 1.0), (20.0, -7.5), (45.0, 0.0)] {
                    let want = view.nearest(x, y, t + f64::from(s)).unwrap().distance;
                    let got = f.clearance_scan(x as f32, y as f32, s);
                    assert!((f64::from(got) - want).abs() < 1e-4, "{got} vs {want}");
                }
            }
        }
    }

    #[test]
    fn syncs_copy_goals_clock_and_the_rebucketed_trunks() {
        let forest = Forest::generate(ForestConfig {
            speed: 3.0,
            ..ForestConfig::default()
        });
        let quad = Quadrotor::<f64>::default().hover_relative();
        let mut cost = ForestCost {
            scene: ForestScene::new(forest.grid::<f64>(0.0).unwrap()),
            goal: Vector3::new(43.0, 1.0, 2.0),
        };
        let mut m = gpu_quadrotor(&quad, &cost).unwrap();
        let p = m.plant().params;
        assert_eq!(p.control_offset, quad.hover_rpm());
        assert_eq!((p.goal_x, p.goal_y, p.goal_z), (43.0, 1.0, 2.0));
        assert!(!sync_quadrotor(&cost, &mut m), "nothing changed");
        // The clock moves on in a static grid: the field ages.
        cost.scene.start_time = 0.25;
        assert!(sync_quadrotor(&cost, &mut m));
        assert_eq!(m.plant().params.field_age, 0.25);
        assert_eq!(m.plant().trunks.time(), 0.0);
        // Re-bucketed at the replan's time: the field is young again.
        cost.scene.start_time = 0.5;
        cost.scene.grid.rebuild(0.5).unwrap();
        cost.goal.y = -2.0;
        assert!(sync_quadrotor(&cost, &mut m));
        let p = m.plant().params;
        assert_eq!((p.field_age, m.plant().trunks.time()), (0.0, 0.5));
        assert_eq!(p.goal_y, -2.0);
        let want = IndexedField::new(&obstacle_field(&cost.scene.grid.view())).unwrap();
        assert_eq!(m.plant().trunks, want);

        let goals = [Vector3::new(43.0, -1.5, 2.0), Vector3::new(43.0, 1.5, 2.5)];
        let mut team = TeamForestCost::<f64, _, 2, 32>::new(cost.scene.clone(), goals).unwrap();
        team.separation_weight = 800.0;
        let mut t = gpu_team::<_, 2, 32, 8>(&quad, &team).unwrap();
        let p = t.plant().params;
        assert_eq!(&p.goals[..2], &[[43.0, -1.5, 2.0], [43.0, 1.5, 2.5]]);
        assert_eq!((p.separation_weight, p.separation_distance), (800.0, 1.0));
        assert_eq!(p.vehicle.control_offset, quad.hover_rpm());
        assert_eq!(t.plant().trunks.time(), 0.5);
        assert!(!sync_team(&team, &mut t), "nothing changed");
        // A carrot moves one goal; the clock moves on.
        team.goals[1].y = 0.5;
        team.scene.start_time = 0.75;
        assert!(sync_team(&team, &mut t));
        let p = t.plant().params;
        assert_eq!(p.goals[1], [43.0, 0.5, 2.5]);
        assert_eq!(p.vehicle.field_age, 0.25);
    }
}
