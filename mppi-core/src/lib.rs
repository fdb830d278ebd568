#![no_std]
#![doc = include_str!("../README.md")]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing,
        clippy::unreachable,
        clippy::todo,
        clippy::unimplemented
    )
)]

#[cfg(test)]
#[macro_use]
extern crate std;

pub mod colored;
pub mod controller;
pub mod engine;
pub mod error;
pub mod fastmath;
pub mod likelihood;
pub mod link;
pub mod model;
pub mod noise;
pub mod params;
pub mod plan;
pub mod plant;
pub mod rollout;
pub mod scalar;
pub mod smooth;
pub mod team;
pub mod theorem1;
pub mod update;

pub use controller::{FeedSet, Mppi, StepOutput, Ticket};
pub use engine::{ReferenceEngine, RolloutEngine, Sampler};
pub use error::{FeedError, LikelihoodError, NoiseError, ParamError};
pub use model::{Cost, Dynamics};
pub use noise::{NoiseSource, NoiseTensor, SeededNoise};
pub use params::{Config, MppiParams, Weighting};
pub use plan::Plan;
pub use scalar::Real;
pub use smooth::SavitzkyGolay;
pub use update::{Accumulator, UpdateStatus};

/// Re-export of the nalgebra version the public API uses.
pub use nalgebra;
