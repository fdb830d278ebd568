//! Environments: obstacles and their spatial index (`no_std`), forest generation and costmaps
//! (`std`).

#[cfg(feature = "std")]
pub mod costmap;
#[cfg(feature = "std")]
pub mod forest;
pub mod obstacles;
