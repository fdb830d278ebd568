//! MPPI on a Cortex-M4F: the portable part of the firmware (model, scenario, offload client),
//! which also builds for the host so the same code is tested there, and the board support
//! (`board`, only for `target_os = "none"`).
#![no_std]
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing
)]
#![warn(missing_docs)]

pub mod cartpole;
pub mod client;
pub mod fastmath;
pub mod parity;
pub mod scenario;

#[cfg(target_os = "none")]
pub mod board;
