//! Teams of Appendix E quadrotors in the Sec. VI.C forest (Sec. VI.D), hand-written until the
//! team is a plant (one quadrotor is: `mppi_sim::models::forest_flight`).

use super::ObstacleField;
use crate::gpu::{GpuModel, VehicleBlock};

/// Most vehicles a [`QuadTeam`] parameter block holds goals for.
pub const MAX_TEAM: usize = 9;

/// Parameters of the quadrotor, its forest cost and the team coupling, mirroring mppi-sim's
/// `Quadrotor`, `ForestWeights`, `ForestScene` and `TeamForestCost` defaults.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct QuadParams {
    /// Mass `m` \[kg\] (0.25).
    pub mass: f32,
    /// Arm length `L` \[m\] (0.1).
    pub arm_length: f32,
    /// `I_xx` \[kg m^2\] (2.5e-4).
    pub ixx: f32,
    /// `I_yy` \[kg m^2\] (2.5e-4).
    pub iyy: f32,
    /// `I_zz` \[kg m^2\] (1.2e-3).
    pub izz: f32,
    /// Motor constant `k_m` \[1/s\] (20).
    pub motor_gain: f32,
    /// `k_F` \[N/rpm^2\] (6.11e-8).
    pub thrust_constant: f32,
    /// `k_M` \[N m/rpm^2\] (1.5e-9).
    pub moment_constant: f32,
    /// `g` \[m/s^2\] (9.81).
    pub gravity: f32,
    /// Weight on the horizontal position error, per axis (2.5).
    pub w_horizontal: f32,
    /// Weight on the altitude error (150).
    pub w_altitude: f32,
    /// Weight on `psi^2` (50).
    pub w_yaw: f32,
    /// Weight on `|v|^2` (1).
    pub w_velocity: f32,
    /// Amplitude of `exp(-d / scale)` (350).
    pub w_obstacle: f32,
    /// Length scale of the obstacle term (12 m).
    pub obstacle_scale: f32,
    /// Crash indicator weight (1000).
    pub w_crash: f32,
    /// Vehicle radius: closer to a trunk is a crash (0.15 m).
    pub vehicle_radius: f32,
    /// Ground altitude: at or below is a crash (0 m).
    pub ground_height: f32,
    /// Team separation penalty weight (1000).
    pub separation_weight: f32,
    /// Team separation distance (1 m).
    pub separation_distance: f32,
    /// Control offset `Omega_0` \[rpm\]: the rotors are commanded `u + Omega_0` (mppi-sim's
    /// `Quadrotor::control_offset`; 0: absolute rpm, `hover_rpm()`: controls relative to hover).
    pub control_offset: f32,
    /// The scene's clock at the rollouts' initial state \[s\] (mppi-sim's
    /// `ForestScene::start_time`): step `i`'s state is dated `start_time + (i + 1) clock_dt`.
    pub start_time: f32,
    /// The scene's step \[s\] (`ForestScene::dt`, 0.02).
    pub clock_dt: f32,
    /// Goal `(x, y, z)` of vehicle `j` at `[3 j .. 3 j + 3]`.
    pub goals: [f32; 3 * MAX_TEAM],
}

impl Default for QuadParams {
    fn default() -> Self {
        let mut goals = [0.0; 3 * MAX_TEAM];
        for j in 0..MAX_TEAM {
            goals[3 * j] = 43.0;
            goals[3 * j + 2] = 2.0;
        }
        Self {
            mass: 0.25,
            arm_length: 0.1,
            ixx: 2.5e-4,
            iyy: 2.5e-4,
            izz: 1.2e-3,
            motor_gain: 20.0,
            thrust_constant: 6.11e-8,
            moment_constant: 1.5e-9,
            gravity: 9.81,
            w_horizontal: 2.5,
            w_altitude: 150.0,
            w_yaw: 50.0,
            w_velocity: 1.0,
            w_obstacle: 350.0,
            obstacle_scale: 12.0,
            w_crash: 1000.0,
            vehicle_radius: 0.15,
            ground_height: 0.0,
            separation_weight: 1000.0,
            separation_distance: 1.0,
            control_offset: 0.0,
            start_time: 0.0,
            clock_dt: 0.02,
            goals,
        }
    }
}

impl QuadParams {
    /// Rotor speed that carries the weight, `sqrt(m g / (4 k_F))` \[rpm\].
    pub fn hover_rpm(&self) -> f32 {
        (self.mass * self.gravity / (4.0 * self.thrust_constant)).sqrt()
    }

    /// The same parameters with controls measured from hover: `control_offset = hover_rpm()`
    /// (mppi-sim's `Quadrotor::hover_relative`).
    pub fn hover_relative(self) -> Self {
        Self {
            control_offset: self.hover_rpm(),
            ..self
        }
    }

    /// The control that holds the rotors at hover speed, `hover_rpm() - control_offset`.
    pub fn hover_control(&self) -> f32 {
        self.hover_rpm() - self.control_offset
    }
}

fn quad_source(tail: &str) -> String {
    [
        include_str!("quad_params.wgsl"),
        include_str!("obstacles.wgsl"),
        include_str!("quadrotor_body.wgsl"),
        tail,
    ]
    .join("\n")
}

fn grid_of(forest: &ObstacleField) -> Vec<f32> {
    forest
        .to_grid()
        .or_else(|| ObstacleField::empty().to_grid())
        .unwrap_or_default()
}

/// A team of `NX / 16` quadrotors in mppi-sim's partitioned layout (bodies, then rotors),
/// coupled by the separation cost; runs per rollout or per vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct QuadTeam {
    /// Parameters (goal of vehicle `j` in `goals[3 j..]`).
    pub params: QuadParams,
    /// The trunks.
    pub forest: ObstacleField,
}

impl Default for QuadTeam {
    fn default() -> Self {
        Self {
            params: QuadParams::default(),
            forest: ObstacleField::empty(),
        }
    }
}

impl<const NX: usize, const NU: usize> GpuModel<NX, NU> for QuadTeam {
    type Params = QuadParams;
    fn name(&self) -> &str {
        "quadrotor team"
    }
    fn wgsl(&self) -> String {
        quad_source(&format!(
            "{}\n{}",
            include_str!("team_vehicle.wgsl"),
            include_str!("team_full.wgsl")
        ))
    }
    fn params(&self) -> QuadParams {
        self.params
    }
    fn grid(&self) -> Vec<f32> {
        grid_of(&self.forest)
    }
    fn vehicles(&self) -> Option<VehicleBlock> {
        Some(VehicleBlock {
            vehicles: NX / 16,
            nxv: 16,
            nuv: 4,
            wgsl: quad_source(include_str!("team_vehicle.wgsl")),
        })
    }
}
