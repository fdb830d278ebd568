//! The forest's trunks as an environment ([`IndexedField`]: its ring search in Rust and in
//! WGSL), and the hand-written WGSL of the one platform not yet written once as a plant, the
//! quadrotor team, with its parameter block mirroring mppi-sim's defaults. The tests
//! (`tests/tests/gpu_*.rs`) cross-check the team against mppi-sim's Rust model and cost. The
//! cart-pole swing-ups, the race car, the diff-drive robot and one quadrotor in the forest are
//! plants (`mppi_sim::models::{swing_up, race_lap, diff_drive, forest_flight}`): the GPU runs
//! their generated WGSL ([`WgslPlant`](crate::gpu::WgslPlant)).

mod obstacles;
mod quadrotor;
mod trunks;

pub use obstacles::{HostCylinder, ObstacleField, reflect};
pub use quadrotor::{MAX_TEAM, QuadParams, QuadTeam};
pub use trunks::{FieldError, IndexedField};
