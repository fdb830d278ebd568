//! The benchmark platforms written for the batched CPU engine
//! ([`mppi_host_gpu::cpu::BatchEngine`]), each with its scalar
//! [`Dynamics`](mppi_core::Dynamics) + [`Cost`](mppi_core::Cost) form that the agreement tests
//! run through the core's reference engine.
//!
//! - [`CartPole`]: Appendix C's cart-pole with the swing-up cost of Sec. VI.A, the plant
//!   [`CartPoleForceSwingUp`] written once for every engine.
//! - [`quadrotor`]: Appendix E's quadrotor in a forest (Sec. VI.C).
//! - [`diffdrive`]: the differential-drive robot on a costmap of MPPI-Generic's CPU
//!   comparison protocol.
//! - [`bench`](mod@bench): the whole-control-step benchmark suite (CSV and plots).

pub mod bench;
pub mod diffdrive;
pub mod quadrotor;

pub use crate::models::swing_up::CartPoleForceSwingUp;

/// The benchmark's cart-pole: [`CartPoleForceSwingUp`] as the model of every engine.
pub type CartPole = mppi_core::plant::PlantModel<CartPoleForceSwingUp>;
pub use diffdrive::{Costmap, DiffDrive};
pub use quadrotor::Quadrotor;
