//! WGSL versions of the paper's platforms (and the diff-drive benchmark robot), each with its
//! parameter block mirroring mppi-sim's defaults. The tests (`tests/tests/gpu_*.rs`) cross-check
//! each against mppi-sim's Rust model and cost.

mod cartpole;
mod diffdrive;
mod obstacles;
mod quadrotor;
mod racecar;

pub use cartpole::{CartPole, CartPoleForce, CartPoleForceParams, CartPoleParams};
pub use diffdrive::{Costmap, DiffDrive, DiffDriveParams};
pub use obstacles::{HostCylinder, ObstacleField, reflect};
pub use quadrotor::{MAX_TEAM, QuadParams, QuadTeam, Quadrotor};
pub use racecar::{RaceCar, RaceCarParams};
