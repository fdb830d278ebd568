//! Rollout engines for a host computer.

pub mod offload;
