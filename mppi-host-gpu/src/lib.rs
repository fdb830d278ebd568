//! Rollout engines for a host computer.
