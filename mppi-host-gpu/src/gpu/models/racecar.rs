//! The Appendix D race car on the elliptical track of Sec. VI.B.

use crate::gpu::GpuModel;

/// Parameters of mppi-sim's `RaceCar` (1:5-scale rally car) and `RaceTrackCost`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RaceCarParams {
    /// Mass `M` \[kg\] (21.7).
    pub mass: f32,
    /// Yaw inertia `I_z` \[kg m^2\] (1.1).
    pub yaw_inertia: f32,
    /// Centre of mass to front axle `a` \[m\] (0.3).
    pub front_axle: f32,
    /// Centre of mass to rear axle `b` \[m\] (0.3).
    pub rear_axle: f32,
    /// Cornering stiffness `C` \[N/rad\] (1200).
    pub cornering_stiffness: f32,
    /// Friction `mu` (0.55).
    pub friction: f32,
    /// Steering lag gain \[1/s\] (10).
    pub steer_gain: f32,
    /// Drive-force lag gain \[1/s\] (10).
    pub force_gain: f32,
    /// Floor on `v_x` in the slip angles \[m/s\] (0.5).
    pub min_speed: f32,
    /// `g` \[m/s^2\] (9.81).
    pub gravity: f32,
    /// Track semi-axis along `x` \[m\] (13).
    pub semi_axis_x: f32,
    /// Track semi-axis along `y` \[m\] (6).
    pub semi_axis_y: f32,
    /// Weight on `d^2` (100).
    pub w_track: f32,
    /// Target speed \[m/s\] (7).
    pub target_speed: f32,
    /// Weight on the speed error (1).
    pub w_speed: f32,
    /// Padding.
    pub pad: f32,
}

impl Default for RaceCarParams {
    fn default() -> Self {
        Self {
            mass: 21.7,
            yaw_inertia: 1.1,
            front_axle: 0.3,
            rear_axle: 0.3,
            cornering_stiffness: 1200.0,
            friction: 0.55,
            steer_gain: 10.0,
            force_gain: 10.0,
            min_speed: 0.5,
            gravity: 9.81,
            semi_axis_x: 13.0,
            semi_axis_y: 6.0,
            w_track: 100.0,
            target_speed: 7.0,
            w_speed: 1.0,
            pad: 0.0,
        }
    }
}

/// The race car on the GPU: `x = (x, y, psi, v_x, v_y, r, delta, F_x)`,
/// `u = (delta_des, F_x_des)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RaceCar {
    /// Parameters.
    pub params: RaceCarParams,
}

impl GpuModel<8, 2> for RaceCar {
    type Params = RaceCarParams;
    fn name(&self) -> &str {
        "race car"
    }
    fn wgsl(&self) -> String {
        include_str!("racecar.wgsl").into()
    }
    fn params(&self) -> RaceCarParams {
        self.params
    }
}
