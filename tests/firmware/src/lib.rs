//! MPPI on a Cortex-M4F: the portable part of the firmware (scenario, offload client, parity),
//! which also builds for the host so the same code is tested there, and the board support
//! (`board`, only for `target_os = "none"` with the default feature `mps2-an386`).
#![no_std]
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing
)]
#![warn(missing_docs)]

pub mod client;
pub mod parity;
pub mod scenario;

#[cfg(all(target_os = "none", feature = "mps2-an386"))]
pub mod board;
