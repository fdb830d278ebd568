//! Rollout engines for a host computer.
pub mod cpu;
pub mod gpu;
pub mod select;
