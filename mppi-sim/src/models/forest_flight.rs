//! The quadrotor of Appendix E flying the forest of Sec. VI.C, written once for every engine:
//! the dynamics of [`Quadrotor`](super::quadrotor::Quadrotor) and the cost of
//! [`ForestCost`](crate::costs::quadrotor::ForestCost) as a [`Plant`], and the one place their
//! constants live ([`ForestFlightParams`]).
//!
//! The trunks are the plant's environment: any [`Query`] of three arguments
//! `(x, y, elapsed)` giving the distance to the nearest trunk surface `elapsed` seconds after
//! the environment's own time (with `std`, `mppi_host_gpu::gpu::models::IndexedField`, whose ring
//! search is written in Rust and in WGSL). The state reached after `n` steps is dated
//! `field_age + n clock_dt` on that clock, so a forest that moves is checked where it is when
//! the rollout gets there, on every engine.
//!
//! `Quadrotor<T>`, `ForestWeights<T>` and `ForestScene` take their defaults from here.

use mppi_core::plant::{ModelScalar, Of, Plant, PlantCost, PlantParams, Query};

use super::GRAVITY;
use crate::costs::quadrotor::ForestWeights;

mppi_core::parameters! {
    /// The quadrotor's constants (Appendix E; the paper's Ref. 33), its forest cost's weights
    /// (Sec. VI.C), the crash geometry and the scene clock.
    #[cfg_attr(feature = "std", derive(serde::Deserialize, serde::Serialize))]
    #[cfg_attr(feature = "std", serde(deny_unknown_fields, default))]
    pub struct ForestFlightParams / ForestFlightParamsOf {
        /// Mass `m` \[kg\] (0.25).
        pub mass = 0.25,
        /// Arm length `L` \[m\] (0.1).
        pub arm_length = 0.1,
        /// `I_xx` \[kg m^2\] (2.5e-4).
        pub ixx = 2.5e-4,
        /// `I_yy` \[kg m^2\] (2.5e-4).
        pub iyy = 2.5e-4,
        /// `I_zz` \[kg m^2\] (1.2e-3).
        pub izz = 1.2e-3,
        /// Motor constant `k_m` \[1/s\] (20).
        pub motor_gain = 20.0,
        /// Thrust constant `k_F` \[N/rpm^2\] (6.11e-8; design note, erratum 6).
        pub thrust_constant = 6.11e-8,
        /// Rotor drag-moment constant `k_M` \[N m/rpm^2\] (1.5e-9).
        pub moment_constant = 1.5e-9,
        /// Gravitational acceleration \[m/s^2\].
        pub gravity = GRAVITY,
        /// Control offset `Omega_0` \[rpm\]: the rotors are commanded `u + Omega_0` (0: the
        /// paper's absolute speeds).
        pub control_offset = 0.0,
        /// Weight on the horizontal position error, each axis (2.5) \[1/m^2\].
        pub w_horizontal = 2.5,
        /// Weight on the altitude error (150) \[1/m^2\].
        pub w_altitude = 150.0,
        /// Weight on `psi^2` (50) \[1/rad^2\].
        pub w_yaw = 50.0,
        /// Weight on `|v|^2` (1) \[s^2/m^2\].
        pub w_velocity = 1.0,
        /// Amplitude of the soft obstacle term `exp(-d / scale)` (350).
        pub w_obstacle = 350.0,
        /// Length scale of the soft obstacle term (12) \[m\].
        pub obstacle_scale = 12.0,
        /// Weight on the crash indicator `C` (1000).
        pub w_crash = 1000.0,
        /// Radius of the vehicle's bounding cylinder \[m\] (0.1 m arms plus propellers):
        /// closer than this to a trunk is a crash.
        pub vehicle_radius = 0.15,
        /// Altitude of the ground \[m\]: at or below it is a crash.
        pub ground_height = 0.0,
        /// Goal `x` \[m\].
        pub goal_x = 43.0,
        /// Goal `y` \[m\].
        pub goal_y = 0.0,
        /// Goal altitude \[m\].
        pub goal_z = 2.0,
        /// Seconds from the trunks' own time to the rollouts' initial state (0 when the
        /// trunks are dated at each replan, as the simulator does).
        pub field_age = 0.0,
        /// The scene's step \[s\] (50 Hz).
        pub clock_dt = 0.02,
    }
}

impl ForestFlightParams {
    /// Rotor speed at which the four rotors carry the weight, `sqrt(m g / (4 k_F))` \[rpm\]
    /// (about 3168 rpm with the paper's values).
    pub fn hover_rpm(&self) -> f64 {
        libm::sqrt(self.mass * self.gravity / (4.0 * self.thrust_constant))
    }

    /// The same parameters with controls measured from hover: `control_offset = hover_rpm()`.
    pub fn hover_relative(self) -> Self {
        Self {
            control_offset: self.hover_rpm(),
            ..self
        }
    }
}

/// One quadrotor flying through trunks `E` to the goal of its [`ForestFlightParams`].
#[derive(Clone, Debug, PartialEq)]
pub struct ForestFlight<E> {
    /// The constants, weights and clock.
    pub params: ForestFlightParams,
    /// The trunks.
    pub trunks: E,
}

impl<E: Query<3>> PlantParams for ForestFlight<E> {
    type Params = ForestFlightParams;
    type Env = E;
    const NAME: &'static str = "quadrotor in the forest";
    fn params(&self) -> &ForestFlightParams {
        &self.params
    }
    fn env(&self) -> &E {
        &self.trunks
    }
}

#[cfg(feature = "std")]
impl ForestFlight<mppi_host_gpu::gpu::models::IndexedField> {
    /// The CPU benchmark's task: the paper's quadrotor with hover-relative controls, a goal
    /// 20 m ahead at 2 m, and a 4 m grid of 16 trunks (radius 0.25 m) between start and goal,
    /// each offset by a fixed jitter. A crash is inside a trunk (no vehicle radius) or on the
    /// ground.
    pub fn benchmark() -> Self {
        use mppi_host_gpu::gpu::models::{HostCylinder, IndexedField, ObstacleField};
        let mut trunks = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                let jitter = f64::from((i * 7 + j * 13) % 10) * 0.1 - 0.5;
                let (x, y) = (
                    4.0 + 4.0 * f64::from(i) + jitter,
                    -6.0 + 4.0 * f64::from(j) - jitter,
                );
                trunks.push(HostCylinder {
                    x,
                    y,
                    radius: 0.25,
                    vx: 0.0,
                    vy: 0.0,
                });
            }
        }
        let field = ObstacleField::at_time([0.0, -8.0], 4.0, [6, 4], &trunks, None, 0.0);
        let params = ForestFlightParams {
            goal_x: 20.0,
            goal_y: 0.0,
            goal_z: 2.0,
            vehicle_radius: 0.0,
            ..ForestFlightParams::default().hover_relative()
        };
        Self {
            params,
            // A valid static field: the geometry above is fixed.
            trunks: IndexedField::new(&field).unwrap_or_else(|_| IndexedField::empty()),
        }
    }

    /// The benchmark's controller parameters for `K` rollouts: `dt = 0.02`, `lambda = 100`,
    /// rotor-speed noise `Sigma_u = (10 rpm)^2 I` (`nu = 1`), rotor commands within
    /// `0..8000` rpm. The paper gives none of these.
    pub fn benchmark_params(&self, rollouts: usize) -> mppi_core::MppiParams<f32, 4> {
        use mppi_core::nalgebra::SVector;
        let mut p = mppi_core::MppiParams::isotropic(100.0, 1.0, 0.02, rollouts, 10.0);
        let h = self.params.hover_rpm() as f32;
        p.u_min = SVector::<f32, 4>::repeat(-h);
        p.u_max = SVector::<f32, 4>::repeat(8000.0 - h);
        p.seed = 1;
        p
    }

    /// Hovering at 2 m at the origin, the rotors at hover speed.
    pub fn benchmark_start(&self) -> mppi_core::nalgebra::SVector<f32, 16> {
        let mut x = mppi_core::nalgebra::SVector::<f32, 16>::zeros();
        x[2] = 2.0;
        let h = self.params.hover_rpm() as f32;
        for i in 12..16 {
            x[i] = h;
        }
        x
    }
}

/// The crash indicator `C` at altitude `z` and clearance `clearance`: at or below the ground
/// (`!(z > ground)`, so a NaN altitude counts as on the ground) or closer to a trunk than the
/// vehicle's radius. The one definition, for the plants and the scalar
/// [`ForestScene`](crate::costs::quadrotor::ForestScene).
#[inline(always)]
pub(crate) fn crashed<S: ModelScalar>(z: S, clearance: S, ground: S, radius: S) -> S::Mask {
    !z.gt(ground) | clearance.lt(radius)
}

/// The crash indicator and the clearance at the state `x` dated `elapsed` on the trunks' clock.
#[inline(always)]
pub(crate) fn crash_and_clearance<S: ModelScalar, E: Query<3>>(
    p: &ForestFlightParamsOf<S>,
    trunks: &E,
    x: &[S; 16],
    elapsed: S,
) -> (S::Mask, S) {
    let clearance = S::query(trunks, [x[0], x[1], elapsed]);
    let crash = crashed(x[2], clearance, p.ground_height, p.vehicle_radius);
    (crash, clearance)
}

impl<E: Query<3>> PlantCost<16> for ForestFlight<E> {
    const CAN_TERMINATE: bool = true;

    /// `q = 2.5 (dx^2 + dy^2) + 150 dz^2 + 50 psi^2 + |v|^2 + 350 exp(-d / 12) + 1000 C`
    /// (Sec. VI.C), the trunks where they are at the end of step `step`.
    #[inline(always)]
    fn running<S: ModelScalar>(p: &Of<Self, S>, trunks: &E, x: &[S; 16], step: S) -> S {
        let elapsed = p.field_age + (step + S::constant(1.0)) * p.clock_dt;
        let (crash, clearance) = crash_and_clearance(p, trunks, x, elapsed);
        cost_at(p, x, crash, clearance, [p.goal_x, p.goal_y, p.goal_z])
    }

    /// Below the ground or inside a trunk inflated by the vehicle radius, with the trunks
    /// where they are after `steps` steps.
    #[inline(always)]
    fn terminated<S: ModelScalar>(p: &Of<Self, S>, trunks: &E, x: &[S; 16], steps: S) -> S::Mask {
        let elapsed = p.field_age + steps * p.clock_dt;
        crash_and_clearance(p, trunks, x, elapsed).0
    }

    /// One lookup for both: the cost of step `step` and the crash test after it date the
    /// trunks at the same time.
    #[inline(always)]
    fn running_and_terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        trunks: &E,
        x: &[S; 16],
        step: S,
    ) -> (S, S::Mask) {
        let elapsed = p.field_age + (step + S::constant(1.0)) * p.clock_dt;
        let (crash, clearance) = crash_and_clearance(p, trunks, x, elapsed);
        (
            cost_at(p, x, crash, clearance, [p.goal_x, p.goal_y, p.goal_z]),
            crash,
        )
    }
}

/// `q` at `x` heading for `goal`, given the crash indicator and the clearance.
#[inline(always)]
pub(crate) fn cost_at<S: ModelScalar>(
    p: &ForestFlightParamsOf<S>,
    x: &[S; 16],
    crash: S::Mask,
    clearance: S,
    goal: [S; 3],
) -> S {
    let w = ForestWeights {
        horizontal: p.w_horizontal,
        altitude: p.w_altitude,
        yaw: p.w_yaw,
        velocity: p.w_velocity,
        obstacle: p.w_obstacle,
        obstacle_scale: p.obstacle_scale,
        crash: p.w_crash,
    };
    vehicle_cost(
        &w,
        [x[0], x[1], x[2]],
        [x[3], x[4], x[5]],
        x[8],
        goal,
        crash,
        clearance,
    )
}

/// One vehicle's `q` (Sec. VI.C, [`ForestWeights`]) at position `r`, velocity `v` and yaw
/// `psi`, heading for `goal`, given the crash indicator and the clearance (clamped at zero
/// here). The one definition of the forest cost, for the plants and the scalar
/// [`ForestScene`](crate::costs::quadrotor::ForestScene).
#[inline(always)]
pub(crate) fn vehicle_cost<S: ModelScalar>(
    w: &ForestWeights<S>,
    r: [S; 3],
    v: [S; 3],
    psi: S,
    goal: [S; 3],
    crash: S::Mask,
    clearance: S,
) -> S {
    let (ex, ey, ez) = (r[0] - goal[0], r[1] - goal[1], r[2] - goal[2]);
    let d = clearance.max(S::constant(0.0));
    let speed_sq = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    w.horizontal * (ex * ex + ey * ey)
        + w.altitude * ez * ez
        + w.yaw * psi * psi
        + w.velocity * speed_sq
        + w.obstacle * (-d / w.obstacle_scale).exp()
        + S::select(crash, w.crash, S::constant(0.0))
}

impl<E: Query<3>> Plant<16, 4> for ForestFlight<E> {
    const ACTUATED_START: usize = 12;

    /// Appendix E: `Phi_dot = W(Phi)^{-1} omega`, `r_ddot = R(Phi) e_3 sum F_i / m - g e_3`,
    /// `omega_dot = I^{-1} (tau - omega x I omega)`, `Omega_dot = k_m (u + Omega_0 - Omega)`.
    /// `cos(phi)` is floored in magnitude at `1e-6` (a select).
    #[inline(always)]
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 16], u: &[S; 4], _t: S) -> [S; 16] {
        let (sf, cf) = x[6].sincos();
        let (st, ct) = x[7].sincos();
        let (sp, cp) = x[8].sincos();
        let (wp, wq, wr) = (x[9], x[10], x[11]);
        let w = [x[12], x[13], x[14], x[15]];
        let thrust = w.map(|wi| p.thrust_constant * wi * wi);
        let drag = w.map(|wi| p.moment_constant * wi * wi);
        // Reciprocals of the constants: one division each, out of the engines' loops.
        let one = S::constant(1.0);
        let (inv_mass, inv_ixx, inv_iyy, inv_izz) =
            (one / p.mass, one / p.ixx, one / p.iyy, one / p.izz);
        let total = (thrust[0] + thrust[1] + thrust[2] + thrust[3]) * inv_mass;
        // R(Phi) e_3 (Z-X-Y Euler angles).
        let ax = (cp * st + ct * sf * sp) * total;
        let ay = (sp * st - cp * ct * sf) * total;
        let az = cf * ct * total - p.gravity;
        let floor = S::constant(1e-6);
        let signed_floor = S::select(cf.lt(S::constant(0.0)), -floor, floor);
        let cf_safe = S::select(cf.abs().lt(floor), signed_floor, cf);
        let phi_dot = ct * wp + st * wr;
        let psi_dot = (ct * wr - st * wp) / cf_safe;
        let theta_dot = wq - sf * psi_dot;
        let tx = p.arm_length * (thrust[1] - thrust[3]);
        let ty = p.arm_length * (thrust[2] - thrust[0]);
        let tz = drag[0] - drag[1] + drag[2] - drag[3];
        let (ix, iy, iz) = (p.ixx * wp, p.iyy * wq, p.izz * wr);
        // omega x I omega.
        let (cx, cy, cz) = (wq * iz - wr * iy, wr * ix - wp * iz, wp * iy - wq * ix);
        let k = p.motor_gain;
        [
            x[3],
            x[4],
            x[5],
            ax,
            ay,
            az,
            phi_dot,
            theta_dot,
            psi_dot,
            (tx - cx) * inv_ixx,
            (ty - cy) * inv_iyy,
            (tz - cz) * inv_izz,
            k * (p.control_offset - w[0]) + k * u[0],
            k * (p.control_offset - w[1]) + k * u[1],
            k * (p.control_offset - w[2]) + k * u[2],
            k * (p.control_offset - w[3]) + k * u[3],
        ]
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::costs::quadrotor::{ForestCost, ForestScene};
    use crate::env::obstacles::{Cylinder, GridLayout, ObstacleGrid, Rect};
    use crate::models::quadrotor::Quadrotor;
    use mppi_core::plant::{Environment, PlantModel};
    use mppi_core::{Cost, Dynamics};
    use nalgebra::{SVector, Vector3};

    /// Trunks as a plain list, scanned: an environment independent of both the f64 grid and
    /// the WGSL's ring search.
    pub(crate) struct Scan(pub(crate) Vec<Cylinder<f64>>);

    impl Environment for Scan {
        const WGSL: &'static str = "";
        fn grid(&self, _push: &mut dyn FnMut(f32)) {}
    }

    impl Query<3> for Scan {
        const WGSL_NAME: &'static str = "";
        fn query(&self, [x, y, _]: [f32; 3]) -> f32 {
            let (x, y) = (f64::from(x), f64::from(y));
            self.0
                .iter()
                .map(|c| ((x - c.x).powi(2) + (y - c.y).powi(2)).sqrt() - c.radius)
                .fold(1e6, f64::min) as f32
        }
    }

    pub(crate) fn trunks() -> Vec<Cylinder<f64>> {
        (0..12)
            .map(|k| {
                let s = f64::from(k);
                Cylinder::fixed(2.0 + 3.0 * s, 3.0 * (s * 1.7).sin(), 0.2 + 0.05 * (s % 3.0))
            })
            .collect()
    }

    pub(crate) fn state(s: f64) -> SVector<f64, 16> {
        let q = Quadrotor::<f64>::default();
        let mut x = q.hover_state(
            8.0 * (s * 0.31).sin() + 15.0,
            3.0 * (s * 0.23).cos(),
            2.0 + (s * 0.7).sin(),
        );
        for i in 3..12 {
            x[i] = 0.6 * (s * (0.1 + 0.07 * i as f64)).sin();
        }
        for i in 12..16 {
            x[i] += 150.0 * (s * 0.3 + i as f64).cos();
        }
        x
    }

    /// The plant is the scalar model: `Quadrotor<f64>`'s vector field, and `ForestCost`'s cost
    /// and crash test over the f64 grid (the same `vehicle_cost` and `crashed`, reached through
    /// the plant's goal, clock and `f32` trunk query), for the paper's and hover-relative
    /// controls.
    #[test]
    fn the_plant_is_the_quadrotor_and_its_forest_cost() {
        let list = trunks();
        let area = Rect {
            x_min: 0.0,
            x_max: 40.0,
            y_min: -6.0,
            y_max: 6.0,
        };
        let layout = GridLayout::covering(&area, 2.0);
        let mut starts = vec![0u32; layout.cells() + 1];
        let mut items = vec![0u32; list.len()];
        let grid = ObstacleGrid::build(layout, &list, 0.0, None, &mut starts, &mut items).unwrap();
        for offset in [false, true] {
            let params = if offset {
                ForestFlightParams::default().hover_relative()
            } else {
                ForestFlightParams::default()
            };
            let quad = if offset {
                Quadrotor::<f64>::default().hover_relative()
            } else {
                Quadrotor::<f64>::default()
            };
            let goal = Vector3::new(params.goal_x, params.goal_y, params.goal_z);
            let cost = ForestCost {
                scene: ForestScene::new(grid),
                goal,
            };
            let model = PlantModel(ForestFlight {
                params,
                trunks: Scan(list.clone()),
            });
            for k in 0..60 {
                let s = f64::from(k);
                let x = state(s);
                let u = SVector::<f64, 4>::from_fn(|i, _| 40.0 * (s + i as f64).sin());
                let f = model.vector_field(&x, &u, 0.0);
                let want = quad.vector_field(&x, &u, 0.0);
                for i in 0..16 {
                    let tol = 1e-12 * (1.0 + want[i].abs());
                    assert!(
                        (f[i] - want[i]).abs() <= tol,
                        "{i}: {} vs {}",
                        f[i],
                        want[i]
                    );
                }
                // The clearance is looked up in f32: the cost agrees to its rounding.
                let step = k as usize % 7;
                let (got, want) = (model.running(&x, step), cost.running(&x, step));
                assert!(
                    (got - want).abs() <= 1e-4 * (1.0 + want.abs()),
                    "{got} vs {want}"
                );
                assert_eq!(model.terminated(&x), cost.terminated(&x), "{x:?}");
            }
        }
        // Into the ground, and into a trunk.
        let model = PlantModel(ForestFlight {
            params: ForestFlightParams::default(),
            trunks: Scan(list.clone()),
        });
        let mut x = state(1.0);
        x[2] = -0.01;
        assert!(model.terminated(&x) && model.terminated_at(&x, 3));
        let mut x = state(1.0);
        (x[0], x[1]) = (list[4].x + 0.1, list[4].y);
        assert!(model.terminated(&x));
        let crashed = model.running(&x, 0);
        x[0] = list[4].x + 2.0;
        assert!(!model.terminated(&x));
        assert!(crashed - model.running(&x, 0) > 900.0);
    }

    /// Past `phi = pi / 2` the floor on `cos(phi)` keeps the field finite and signed.
    #[test]
    fn gimbal_lock_stays_finite() {
        let model = PlantModel(ForestFlight {
            params: ForestFlightParams::default(),
            trunks: Scan(Vec::new()),
        });
        let mut x = state(0.0);
        x[11] = 1.0;
        for phi in [core::f64::consts::FRAC_PI_2, -core::f64::consts::FRAC_PI_2] {
            x[6] = phi;
            let f = model.drift(&x, 0.0);
            assert!(f.iter().all(|v| v.is_finite()));
            assert!(f[8].abs() > 1e5, "psi_dot {}", f[8]);
        }
    }
}
