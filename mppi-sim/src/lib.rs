#![cfg_attr(not(feature = "std"), no_std)]
//! The paper's platforms, environments and experiments.

#[cfg(feature = "ddp")]
pub mod ddp;
