//! The benchmark platforms written for the batched CPU engine
//! ([`mppi_host_gpu::cpu::BatchEngine`]), each with its scalar
//! [`Dynamics`](mppi_core::Dynamics) + [`Cost`](mppi_core::Cost) form that the agreement tests
//! run through the core's reference engine.
//!
//! - [`CartPole`]: Appendix C's cart-pole with the swing-up cost of Sec. VI.A, the plant
//!   [`CartPoleForceSwingUp`] written once for every engine.
//! - [`Flight`]: Appendix E's quadrotor in a forest (Sec. VI.C), the plant [`ForestFlight`]
//!   written once for every engine.
//! - [`DiffDrive`]: the differential-drive robot on a costmap of MPPI-Generic's CPU
//!   comparison protocol, the plant [`DiffDriveToGoal`] written once for every engine.
//! - [`bench`](mod@bench): the whole-control-step benchmark suite (CSV and plots).

use mppi_host_gpu::gpu::models::IndexedField;

pub mod bench;
pub mod quadrotor;

pub use crate::models::swing_up::CartPoleForceSwingUp;

/// The benchmark's cart-pole: [`CartPoleForceSwingUp`] as the model of every engine.
pub type CartPole = mppi_core::plant::PlantModel<CartPoleForceSwingUp>;
pub use crate::env::costmap::Costmap;
pub use crate::models::diff_drive::DiffDriveToGoal;

/// The benchmark's diff-drive robot: [`DiffDriveToGoal`] as the model of every engine.
pub type DiffDrive = mppi_core::plant::PlantModel<DiffDriveToGoal>;
pub use crate::models::forest_flight::ForestFlight;
pub use quadrotor::BenchQuadrotor;

/// The benchmark's quadrotor: [`ForestFlight`] among [`IndexedField`] trunks as the model of
/// every engine.
pub type Flight = mppi_core::plant::PlantModel<ForestFlight<IndexedField>>;
