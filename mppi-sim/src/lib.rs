#![cfg_attr(not(feature = "std"), no_std)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::todo,
        clippy::unimplemented
    )
)]
#![doc = include_str!("../README.md")]
//!
//! Without the default `std` feature this crate is `no_std` and heap-free: the models
//! ([`models`]), the costs ([`costs`]), the obstacle index ([`env::obstacles`]) and the RK4
//! integrator ([`integrate`]) link into Cortex-M firmware.
//!
//! With `std` (the default) come the closed-loop simulator (`sim`), rollout engines by name
//! (`engine`), experiment files, scenarios and sweeps (`experiment`), plots (`plot`) and the
//! `mppi-sim` binary.

// Unit tests use `std` (formatting) even when the library is `no_std`.
#[cfg(all(test, not(feature = "std")))]
extern crate std;

pub mod costs;
#[cfg(feature = "std")]
pub mod engine;
pub mod env;
#[cfg(feature = "std")]
pub mod experiment;
#[cfg(feature = "std")]
pub mod gpu_bench;
pub mod integrate;
pub mod models;
#[cfg(feature = "std")]
pub mod plot;
#[cfg(feature = "std")]
pub mod sim;
#[cfg(feature = "std")]
pub mod smoothing;

#[cfg(feature = "std")]
pub mod batch;

#[cfg(feature = "ddp")]
pub mod ddp;

#[cfg(feature = "ddp")]
pub mod compare;
