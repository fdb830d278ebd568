//! Threaded CPU engines.
//!
//! - [`ThreadedEngine`]: any [`Dynamics`](mppi_core::Dynamics) + [`Cost`](mppi_core::Cost),
//!   rollouts spread over threads; each rollout is the core's reference rollout.
//!   [`ThreadedTeamEngine`] is its update per vehicle for a team plant.
//! - [`BatchEngine`]: models written for [`BatchModel`], rollouts in structure-of-arrays lanes
//!   of `L` so the compiler vectorises dynamics, costs and noise across rollouts; the widest
//!   instruction set the processor has is chosen at run time ([`Isa`]).
//!
//! Both are deterministic: chunks of rollouts ([`CHUNK`]; the batched engine's length grows
//! with `K`, [`chunk_len`]) are accumulated independently and merged in chunk order, so the
//! plan is the same bit for bit whatever the number of threads.

mod batch;
mod block;
mod isa;
pub mod lanes;
mod noise;
mod plant;
pub(crate) mod pool;
mod reduce;
mod stored;
mod threaded;

pub use batch::{BatchEngine, BatchModel, chunk_len, groups};
pub use block::{Block, BlockMask};
pub use isa::Isa;
pub use noise::LaneNormals;
pub use plant::Lane;
pub use pool::{CHUNK, CpuEngineError, Workers};
pub use threaded::{ThreadedEngine, ThreadedTeamEngine};
