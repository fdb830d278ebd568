//! The forest's trunks as an environment ([`IndexedField`]: its ring search in Rust and in
//! WGSL, over the device layout of an [`ObstacleField`]). Every platform of the paper is a plant
//! (`mppi_sim::models::{swing_up, race_lap, diff_drive, forest_flight, team_flight}`): the GPU
//! runs their generated WGSL ([`WgslPlant`](crate::gpu::WgslPlant), per vehicle for the teams).

mod obstacles;
mod trunks;

pub use obstacles::{HostCylinder, ObstacleField, reflect};
pub use trunks::{FieldError, IndexedField};
