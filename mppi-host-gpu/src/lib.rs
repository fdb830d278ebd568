//! Rollout engines for a host computer.
pub mod cpu;
pub mod gpu;
pub mod offload;
pub mod select;
