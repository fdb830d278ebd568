//! Rollout engines for a host computer.
pub mod gpu;
pub mod select;
