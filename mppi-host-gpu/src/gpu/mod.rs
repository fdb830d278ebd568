//! The wgpu rollout engine: one compute invocation per rollout (or one per vehicle of a
//! rollout), noise regenerated on the device from the core's seed derivation, and the
//! importance-weighted update as parallel reductions on the device. See `docs/gpu.md`.

mod context;
mod error;
pub mod noise;

pub use context::{AdapterPolicy, GpuContext, is_software};
pub use error::GpuError;

mod engine;
mod model;
pub mod models;
pub mod plant;

pub use engine::{GpuEngine, GpuEngineOptions, Launch, PerVehicleWeights, RolloutData};
pub use model::{GpuModel, VehicleBlock};
pub use plant::{Wgsl, WgslMask, WgslPlant};
