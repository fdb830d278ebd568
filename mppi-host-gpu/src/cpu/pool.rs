//! Which threads run the rollout chunks.

use std::sync::Arc;

use rayon::ThreadPool;

/// Rollouts per chunk. Fixed, and independent of the thread count, so the order of every
/// floating-point operation (and hence the plan) does not depend on how many threads run.
/// A multiple of every lane width the batched engine uses.
pub const CHUNK: usize = 64;

/// Why a CPU engine could not be built.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CpuEngineError {
    /// `threads` must be at least 1.
    ZeroThreads,
    /// The operating system refused to start the worker threads.
    ThreadPool(String),
    /// The requested instruction set is not available on this processor.
    IsaUnavailable(&'static str),
}

impl core::fmt::Display for CpuEngineError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::ZeroThreads => write!(f, "threads must be at least 1, got 0"),
            Self::ThreadPool(e) => write!(f, "could not start the worker threads: {e}"),
            Self::IsaUnavailable(isa) => {
                write!(
                    f,
                    "instruction set {isa} is not available on this processor"
                )
            }
        }
    }
}

impl std::error::Error for CpuEngineError {}

/// The worker threads: rayon's global pool, or a pool of a fixed size owned by the engine.
#[derive(Clone, Debug, Default)]
pub struct Workers {
    pool: Option<Arc<ThreadPool>>,
}

impl Workers {
    /// Rayon's global pool (one thread per core unless `RAYON_NUM_THREADS` says otherwise).
    pub fn global() -> Self {
        Self { pool: None }
    }

    /// A dedicated pool of `threads` threads.
    pub fn with_threads(threads: usize) -> Result<Self, CpuEngineError> {
        if threads == 0 {
            return Err(CpuEngineError::ZeroThreads);
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("mppi-cpu-{i}"))
            .build()
            .map_err(|e| CpuEngineError::ThreadPool(e.to_string()))?;
        Ok(Self {
            pool: Some(Arc::new(pool)),
        })
    }

    /// The number of threads that run the chunks.
    pub fn threads(&self) -> usize {
        match &self.pool {
            Some(p) => p.current_num_threads(),
            None => rayon::current_num_threads(),
        }
    }

    /// Runs `f` inside the pool.
    pub(crate) fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(p) => p.install(f),
            None => f(),
        }
    }
}

/// The number of chunks of [`CHUNK`] rollouts that cover `rollouts`.
pub(crate) fn chunk_count(rollouts: u32) -> usize {
    (rollouts as usize).div_ceil(CHUNK)
}

/// Merges the chunks' accumulators into the first, in chunk order (so the result does not
/// depend on which thread ran which chunk).
pub(crate) fn merge_in_order<T: mppi_core::Real, const NU: usize, const N: usize>(
    chunks: &mut [mppi_core::Accumulator<T, NU, N>],
) -> Option<&mppi_core::Accumulator<T, NU, N>> {
    let (first, rest) = chunks.split_first_mut()?;
    for c in rest.iter() {
        // Same configuration for every chunk: the merge cannot be refused.
        first.merge(c);
    }
    Some(first)
}

/// The update per group of one iteration from its stored shares (`rows[k][g]`, group `g` at
/// `temperatures[g]`), in chunks of `chunk` rollouts over `workers`: each chunk's
/// [`GroupedAccumulator`](mppi_core::update::groups::GroupedAccumulator) regenerates its
/// perturbations from the seed, and the chunks are merged in order, so the plan does not depend
/// on the thread count (with one chunk it is
/// [`update_from_group_costs`](mppi_core::update::groups::update_from_group_costs)'s bit for bit).
pub(crate) fn update_groups_in_chunks<
    T: mppi_core::Real + Send + Sync,
    const NU: usize,
    const W: usize,
    const N: usize,
    const G: usize,
>(
    workers: &Workers,
    chunk: usize,
    config: &mppi_core::Config<T, NU>,
    plan: &mut mppi_core::Plan<T, NU, N>,
    iteration: u64,
    rows: &[[[T; N]; G]],
    temperatures: [T; G],
) -> mppi_core::UpdateStatus<T> {
    use mppi_core::update::groups::{GroupedAccumulator, accumulate_group_costs};
    use rayon::prelude::*;
    let weighting = config.params().weighting;
    let current = *plan;
    let parts: Vec<GroupedAccumulator<T, W, N, G>> = workers.install(|| {
        rows.par_chunks(chunk.max(1))
            .enumerate()
            .map(|(c, part)| {
                let mut acc = GroupedAccumulator::new(weighting, temperatures);
                let first = (c * chunk) as u32;
                // The seeded source cannot fail.
                let _ = accumulate_group_costs(
                    &mut acc,
                    config,
                    &mppi_core::SeededNoise,
                    &current,
                    iteration,
                    first,
                    part,
                );
                acc
            })
            .collect()
    });
    let mut parts = parts.into_iter();
    let mut merged = parts
        .next()
        .unwrap_or_else(|| GroupedAccumulator::new(weighting, temperatures));
    for part in parts {
        // The same weighting and temperatures in every chunk: the merge cannot be refused.
        merged.merge(&part);
    }
    merged.apply(plan, config)
}
