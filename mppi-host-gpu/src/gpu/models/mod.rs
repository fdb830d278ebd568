//! Hand-written WGSL versions of the paper's platforms not yet written once as plants (the
//! quadrotor and its teams, and the diff-drive benchmark robot), each with its parameter block
//! mirroring mppi-sim's defaults. The tests (`tests/tests/gpu_*.rs`) cross-check each against
//! mppi-sim's Rust model and cost. The cart-pole swing-ups and the race car are plants
//! (`mppi_sim::models::{swing_up, race_lap}`): the GPU runs their generated WGSL
//! ([`WgslPlant`](crate::gpu::WgslPlant)).

mod diffdrive;
mod obstacles;
mod quadrotor;

pub use diffdrive::{Costmap, DiffDrive, DiffDriveParams};
pub use obstacles::{HostCylinder, ObstacleField, reflect};
pub use quadrotor::{MAX_TEAM, QuadParams, QuadTeam, Quadrotor};
