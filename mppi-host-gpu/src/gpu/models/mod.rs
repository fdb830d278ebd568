//! Hand-written WGSL versions of the paper's platforms not yet written once as plants (the
//! quadrotor and its teams), with their parameter block mirroring mppi-sim's defaults. The
//! tests (`tests/tests/gpu_*.rs`) cross-check them against mppi-sim's Rust model and cost. The
//! cart-pole swing-ups, the race car and the diff-drive robot are plants
//! (`mppi_sim::models::{swing_up, race_lap, diff_drive}`): the GPU runs their generated WGSL
//! ([`WgslPlant`](crate::gpu::WgslPlant)).

mod obstacles;
mod quadrotor;

pub use obstacles::{HostCylinder, ObstacleField, reflect};
pub use quadrotor::{MAX_TEAM, QuadParams, QuadTeam, Quadrotor};
