//! Environments: obstacles and their spatial index (`no_std`), forest generation (`std`).

#[cfg(feature = "std")]
pub mod forest;
pub mod obstacles;
