//! The paper's platforms as control-affine [`mppi_core::Dynamics`] (Eq. 1-2), generic over the
//! scalar type.

pub mod cartpole;
#[cfg(feature = "std")]
pub mod diff_drive;
pub mod forest_flight;
pub mod quadrotor;
pub mod race_lap;
pub mod racecar;
pub mod swing_up;
pub mod team;
pub mod team_flight;

/// Standard gravity used throughout the paper \[m/s^2\].
pub const GRAVITY: f64 = 9.81;
