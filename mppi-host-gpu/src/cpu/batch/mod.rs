//! The batched engine: rollouts in structure-of-arrays lanes of `L`, chunks over threads.
//!
//! A model implements [`BatchModel`] on lane arrays `[f32; L]` (state component `j` of lane `l`
//! is `x[j][l]`). Writing the dynamics and costs as loops over lanes of branch-free code lets
//! the compiler turn each into SIMD instructions across `L` rollouts. Per block of `L`
//! rollouts the engine regenerates the core's noise streams in the same layout
//! ([`LaneNormals`]), applies the same clamping, integrates, charges the same cost terms as
//! [`mppi_core::rollout::simulate`] (compensated cost-to-go, crash freeze), and weighs each
//! lane with the core's [`Weights::relative_with`] against the chunk's minimum; the lane sums go to
//! the chunk's core [`Accumulator`] through its lane API ([`Accumulator::add_reduced`]), and the
//! chunks are merged in order with [`Accumulator::merge`].
//!
//! The noise is the contract's bits and each weight the core's (bit for bit on the unfused
//! baseline path, within an ulp where the lane exponential fuses); the plan agrees with
//! the reference engine within rounding, because the lane sums add in another order and the
//! model's batch code may order its operations differently from its scalar code.

use core::convert::Infallible;
use std::sync::Mutex;

use mppi_core::nalgebra::SVector;
#[cfg(doc)]
use mppi_core::update::Weights;
use mppi_core::update::{Reduced, fit_temperature};
use mppi_core::{Accumulator, Config, Plan, RolloutEngine, Sampler, UpdateStatus, Weighting};
use rayon::prelude::*;

mod chunk;
pub mod groups;

pub(crate) use chunk::BaselineArith;

use super::isa::Isa;
use super::lanes::Arith;
use super::pool::{CHUNK, CpuEngineError, Workers, merge_in_order};
use chunk::run_chunk;

/// A model (dynamics and state cost) evaluated on `L` rollouts at once.
///
/// State component `j` of rollout `l` is `x[j][l]`. Implementations must be the same model as a
/// scalar [`Dynamics`](mppi_core::Dynamics) + [`Cost`](mppi_core::Cost) (and should be tested
/// against it with [`ReferenceEngine`](mppi_core::ReferenceEngine)). Mark the methods
/// `#[inline(always)]` and keep them branch-free (selects, not `if` on lane values; the
/// [`lanes`](super::lanes) functions instead of libm; plain loops rather than
/// `core::array::from_fn`, whose closure is not inlined) so they are compiled into the
/// engine's vectorised loop for each instruction set.
///
/// Every method takes the engine path's [`Arith`]: pass it on to the [`lanes`](super::lanes)
/// functions (`lanes::sin_cos::<A>(x)`), and use [`Arith::madd`] for `a * b + c` where a
/// fused multiply-add is welcome. Code that ignores it is still correct; it just does not
/// fuse.
///
/// # Example
///
/// A pendulum (angle from upright-down, rate; torque input) with a swing-up cost:
///
/// ```
/// use mppi_core::nalgebra::SVector;
/// use mppi_core::{Mppi, MppiParams};
/// use mppi_host_gpu::cpu::lanes::{self, Arith};
/// use mppi_host_gpu::cpu::{BatchEngine, BatchModel};
///
/// struct Pendulum;
///
/// impl<const L: usize> BatchModel<2, 1, L> for Pendulum {
///     #[inline(always)]
///     fn step<A: Arith>(&self, x: &mut [[f32; L]; 2], v: &[[f32; L]; 1], _t: f32, dt: f32) {
///         for l in 0..L {
///             let (s, _) = lanes::sin_cos::<A>(x[0][l]);
///             let acc = A::madd(-9.81, s, v[0][l]);
///             x[0][l] = A::madd(x[1][l], dt, x[0][l]);
///             x[1][l] = A::madd(acc, dt, x[1][l]);
///         }
///     }
///
///     #[inline(always)]
///     fn running<A: Arith>(&self, x: &[[f32; L]; 2], _step: usize) -> [f32; L] {
///         let mut q = [0.0; L];
///         for (l, q) in q.iter_mut().enumerate() {
///             let up = 1.0 + lanes::cos::<A>(x[0][l]);
///             *q = A::madd(10.0 * up, up, 0.1 * x[1][l] * x[1][l]);
///         }
///         q
///     }
/// }
///
/// let params = MppiParams::<f32, 1>::isotropic(1.0, 10.0, 0.02, 1024, 1.0);
/// let mut mppi = Mppi::<f32, 2, 1, 50>::new(params)?;
/// let mut engine = BatchEngine::<_, 1, 50>::new(Pendulum);
/// let x0 = SVector::<f32, 2>::new(0.1, 0.0);
/// let out = mppi.step(&mut engine, &x0, 0.0).unwrap();
/// assert!(out.control[0].is_finite());
/// # Ok::<(), mppi_core::ParamError>(())
/// ```
///
/// Write the same model as a scalar `Dynamics + Cost` too and compare the two engines'
/// plans ([`ReferenceEngine`](mppi_core::ReferenceEngine) against `BatchEngine`), as
/// `tests/tests/cpu_batch.rs` does for the built-in models.
pub trait BatchModel<const NX: usize, const NU: usize, const L: usize>: Sync {
    /// Whether [`terminated`](BatchModel::terminated) can ever hold (skips the freeze logic
    /// when `false`).
    const CAN_TERMINATE: bool = false;

    /// One explicit Euler step of length `dt` from `x` in place, under the (already
    /// perturbed and clamped) controls `v` (Algorithm 1, line 12).
    fn step<A: Arith>(&self, x: &mut [[f32; L]; NX], v: &[[f32; L]; NU], t: f32, dt: f32);

    /// Running cost `q(x, step)` per unit time of the state reached at the end of `step`.
    fn running<A: Arith>(&self, x: &[[f32; L]; NX], step: usize) -> [f32; L];

    /// Terminal cost `phi(x_N)`. Defaults to zero.
    #[inline(always)]
    fn terminal<A: Arith>(&self, x: &[[f32; L]; NX]) -> [f32; L] {
        let _ = x;
        [0.0; L]
    }

    /// Whether each rollout ends at `x` (a crash; the state then stays frozen). Defaults to
    /// never.
    #[inline(always)]
    fn terminated<A: Arith>(&self, x: &[[f32; L]; NX]) -> [bool; L] {
        let _ = x;
        [false; L]
    }

    /// [`running`](BatchModel::running) and [`terminated`](BatchModel::terminated) at the
    /// same state, for models that share work between them (the engine calls this after every
    /// step when [`CAN_TERMINATE`](BatchModel::CAN_TERMINATE)).
    #[inline(always)]
    fn running_and_terminated<A: Arith>(
        &self,
        x: &[[f32; L]; NX],
        step: usize,
    ) -> ([f32; L], [bool; L]) {
        (self.running::<A>(x, step), self.terminated::<A>(x))
    }

    /// [`running`](BatchModel::running) at `x` and then [`step`](BatchModel::step) from the
    /// same `x`, for models whose cost and dynamics share work at a state (the cart-pole's
    /// sine and cosine of the pole angle). Models that cannot terminate get this call after
    /// every step but the last, in place of `running`; an override must give the same values
    /// as the default.
    #[inline(always)]
    fn running_then_step<A: Arith>(
        &self,
        x: &mut [[f32; L]; NX],
        v: &[[f32; L]; NU],
        step: usize,
        t: f32,
        dt: f32,
    ) -> [f32; L] {
        let q = self.running::<A>(x, step);
        self.step::<A>(x, v, t, dt);
        q
    }
}

/// The configuration in the flat form the hot loop reads.
#[derive(Clone, Copy, Debug)]
struct Prepared<const NU: usize> {
    chol: [[f32; NU]; NU],
    r: [[f32; NU]; NU],
    lo: [f32; NU],
    hi: [f32; NU],
    scale: f32,
    coeff: f32,
    dt: f32,
    /// `w / dt` of the control-rate penalty.
    rate: f32,
    /// The noise's time correlation `a` (0: white), `sqrt(1 - a^2)`, `1 / (1 - a^2)` and
    /// `1 / (2 nu)` (mppi_core::colored).
    corr: f32,
    corr_b: f32,
    corr_inv_b2: f32,
    half_inv_nu: f32,
    seed: u64,
}

impl<const NU: usize> Prepared<NU> {
    fn new(config: &Config<f32, NU>) -> Self {
        let p = config.params();
        Self {
            chol: core::array::from_fn(|j| core::array::from_fn(|m| config.noise_chol()[(j, m)])),
            r: core::array::from_fn(|j| core::array::from_fn(|m| config.control_weight()[(j, m)])),
            lo: core::array::from_fn(|j| p.u_min[j]),
            hi: core::array::from_fn(|j| p.u_max[j]),
            scale: config.sample_scale(),
            coeff: config.exploration_coeff(),
            dt: p.dt,
            rate: config.rate_coeff(),
            corr: config.colored().ou().a(),
            corr_b: config.colored().ou().b(),
            corr_inv_b2: config.colored().ou().inv_b2(),
            half_inv_nu: config.colored().half_inv_nu(),
            seed: p.seed,
        }
    }
}

/// What every block of an iteration shares.
struct Ctx<'a, M, const NX: usize, const NU: usize, const N: usize> {
    model: &'a M,
    prep: Prepared<NU>,
    weighting: Weighting,
    x0: [f32; NX],
    t0: f32,
    plan: [[f32; NU]; N],
    iteration: u64,
    /// The first rollout's index (0 for an iteration; a sampled range may start elsewhere).
    first: u32,
    rollouts: u32,
    /// Rollouts per chunk ([`chunk_len`]).
    chunk: u32,
}

/// What a chunk's rollouts are for.
enum Job<'a, const NU: usize, const N: usize, const L: usize> {
    /// The update: the chunk's sums into its accumulator.
    Update(&'a mut Accumulator<f32, NU, N>),
    /// The rollouts of an adaptive temperature's iteration, kept for [`Job::Reduce`].
    Keep(&'a mut Vec<Block<NU, N, L>>),
    /// The update of kept rollouts, at the accumulator's (fitted) temperature.
    Reduce(
        &'a mut Accumulator<f32, NU, N>,
        &'a mut Vec<Block<NU, N, L>>,
    ),
    /// The sampler: each rollout's total cost into the chunk's slice.
    Totals(&'a mut [f32]),
    /// The sampler: each rollout's cost-to-go profile into the chunk's slice.
    CostToGo(&'a mut [[f32; N]]),
}

/// The perturbations and cost-to-go of one block of `L` rollouts.
#[derive(Debug)]
pub(super) struct Block<const NU: usize, const N: usize, const L: usize> {
    pub(super) du: [[[f32; L]; NU]; N],
    pub(super) ctg: [[f32; L]; N],
}

/// One thread's working memory, reused across chunks and iterations (allocating it per chunk
/// cost page faults and cache misses on every control step).
struct Scratch<const NU: usize, const N: usize, const L: usize> {
    blocks: Vec<Block<NU, N, L>>,
    /// The total-cost weights of the blocks that carry any, by block index.
    weights: Vec<(usize, [f32; L])>,
    /// Per time slot, the lane-wise minimum cost-to-go over the chunk's blocks.
    mins: Vec<[f32; L]>,
    /// The chunk's sums, handed to its accumulator.
    reduced: Reduced<f32, NU, N>,
}

impl<const NU: usize, const N: usize, const L: usize> Default for Scratch<NU, N, L> {
    fn default() -> Self {
        Self {
            blocks: Vec::new(),
            weights: Vec::new(),
            mins: Vec::new(),
            reduced: Reduced::empty(),
        }
    }
}

impl<const NU: usize, const N: usize, const L: usize> core::fmt::Debug for Scratch<NU, N, L> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Scratch")
            .field("blocks", &self.blocks.len())
            .finish_non_exhaustive()
    }
}

/// The batched, threaded engine for a [`BatchModel`] (in `f32`).
///
/// `L` is the block width. The default, 32, measured fastest on AVX-512 (cart-pole 213, 170
/// and 142 M rollout-steps/s per core at `L` = 32, 16, 64): two registers per value give the
/// dependent polynomial chains a second independent stream without spilling. It must divide
/// [`CHUNK`].
#[derive(Debug)]
pub struct BatchEngine<M, const NU: usize, const N: usize, const L: usize = 32> {
    model: M,
    workers: Workers,
    isa: Isa,
    chunks: Vec<Accumulator<f32, NU, N>>,
    /// One per worker thread, plus one for a caller outside the pool.
    scratch: Vec<Mutex<Scratch<NU, N, L>>>,
    /// Each chunk's rollouts, kept under an adaptive temperature.
    kept: Vec<Vec<Block<NU, N, L>>>,
    /// The kept rollouts' totals, for the temperature's fit.
    totals: Vec<f32>,
}

impl<M, const NU: usize, const N: usize, const L: usize> BatchEngine<M, NU, N, L> {
    /// An engine on rayon's global pool, with the widest instruction set available (or the
    /// one `MPPI_CPU_ISA` names, see [`Isa::from_env_or_detect`]).
    pub fn new(model: M) -> Self {
        Self::with_workers(model, Workers::global())
    }

    /// An engine on the given workers, with the widest instruction set available (or the one
    /// `MPPI_CPU_ISA` names).
    pub fn with_workers(model: M, workers: Workers) -> Self {
        Self {
            model,
            workers,
            isa: Isa::from_env_or_detect(),
            chunks: Vec::new(),
            scratch: Vec::new(),
            kept: Vec::new(),
            totals: Vec::new(),
        }
    }

    /// Chooses the instruction set of the hot loop (e.g. to test every path).
    pub fn set_isa(&mut self, isa: Isa) -> Result<(), CpuEngineError> {
        if !isa.is_available() {
            return Err(CpuEngineError::IsaUnavailable(isa.name()));
        }
        self.isa = isa;
        Ok(())
    }

    /// The instruction set in use.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The model, mutably (e.g. to move the goal between iterations).
    pub fn model_mut(&mut self) -> &mut M {
        &mut self.model
    }

    /// The worker threads.
    pub fn workers(&self) -> &Workers {
        &self.workers
    }
}

impl<M, const NU: usize, const N: usize, const L: usize> BatchEngine<M, NU, N, L> {
    /// What every block of rollouts `first .. first + rollouts` of `iteration` shares.
    #[allow(clippy::too_many_arguments)]
    fn ctx<const NX: usize>(
        &self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        first: u32,
        rollouts: u32,
    ) -> Ctx<'_, M, NX, NU, N> {
        Ctx {
            model: &self.model,
            prep: Prepared::new(config),
            weighting: config.params().weighting,
            x0: core::array::from_fn(|j| x0[j]),
            t0,
            plan: core::array::from_fn(|i| core::array::from_fn(|j| plan.steps()[i][j])),
            iteration,
            first,
            rollouts,
            chunk: chunk_len(rollouts),
        }
    }

    /// Makes sure there is one scratch slot per worker thread and one for a caller outside
    /// the pool.
    fn ensure_scratch(&mut self) {
        let threads = self.workers.threads();
        if self.scratch.len() <= threads {
            self.scratch.resize_with(threads + 1, Default::default);
        }
    }
}

impl<M, const NU: usize, const N: usize, const L: usize> BatchEngine<M, NU, N, L> {
    /// An iteration at the temperature fitted to its own costs: every chunk's blocks are
    /// simulated and kept (`K N (NU + 1)` floats), the totals fitted, and each chunk reduced
    /// from its kept blocks as [`RolloutEngine::improve`] reduces its fresh ones. One rollout
    /// pass, and the same lane reduction.
    #[allow(clippy::too_many_arguments)]
    fn improve_adaptive<const NX: usize>(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &mut Plan<f32, NU, N>,
        iteration: u64,
        target: f32,
    ) -> UpdateStatus<f32>
    where
        M: BatchModel<NX, NU, L>,
    {
        self.ensure_scratch();
        let (mut kept, mut chunks, mut totals) = (
            core::mem::take(&mut self.kept),
            core::mem::take(&mut self.chunks),
            core::mem::take(&mut self.totals),
        );
        let ctx = self.ctx(config, x0, t0, plan, iteration, 0, config.rollouts());
        let (k, len) = (ctx.rollouts as usize, ctx.chunk as usize);
        kept.resize_with(k.div_ceil(len), Vec::new);
        let (scratch, isa) = (&self.scratch, self.isa);
        self.workers.install(|| {
            kept.par_iter_mut().enumerate().for_each(|(c, blocks)| {
                with_scratch(scratch, |s| {
                    run_chunk::<M, NX, NU, N, L>(isa, &ctx, Job::Keep(blocks), c, s)
                });
            });
        });
        totals.clear();
        for (c, blocks) in kept.iter().enumerate() {
            for (b, block) in blocks.iter().enumerate() {
                let k0 = c * len + b * L;
                let valid = k.min(k0 + L).saturating_sub(k0).min(len - b * L);
                if let Some(total) = block.ctg.first() {
                    totals.extend(total.iter().take(valid));
                }
            }
        }
        let tau = fit_temperature(&totals, target)
            .map_or(config.weight_temperature(), |fit| fit.temperature);
        chunks.clear();
        chunks.resize(kept.len(), Accumulator::new(config.params().weighting, tau));
        self.workers.install(|| {
            chunks
                .par_iter_mut()
                .zip(kept.par_iter_mut())
                .enumerate()
                .for_each(|(c, (acc, blocks))| {
                    with_scratch(scratch, |s| {
                        run_chunk::<M, NX, NU, N, L>(isa, &ctx, Job::Reduce(acc, blocks), c, s)
                    });
                });
        });
        let status = match merge_in_order(&mut chunks) {
            Some(acc) => acc.apply(plan, config),
            None => UpdateStatus::degenerate(0, 0),
        };
        (self.kept, self.chunks, self.totals) = (kept, chunks, totals);
        status
    }
}

/// Runs `f` on the calling thread's scratch slot. A thread only takes its own slot, so the lock
/// is never contended; should it be (or poisoned), `f` runs on fresh memory instead.
fn with_scratch<const NU: usize, const N: usize, const L: usize>(
    scratch: &[Mutex<Scratch<NU, N, L>>],
    f: impl FnOnce(&mut Scratch<NU, N, L>),
) {
    let outside = scratch.len().saturating_sub(1);
    let slot = rayon::current_thread_index().map_or(outside, |i| i.min(outside));
    let mut fresh = Scratch::default();
    let mut held = scratch.get(slot).and_then(|m| m.try_lock().ok());
    f(match held.as_deref_mut() {
        Some(s) => s,
        None => &mut fresh,
    });
}

impl<M, const NX: usize, const NU: usize, const N: usize, const L: usize>
    RolloutEngine<f32, NX, NU, N> for BatchEngine<M, NU, N, L>
where
    M: BatchModel<NX, NU, L>,
{
    type Error = Infallible;

    fn improve(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &mut Plan<f32, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<f32>, Infallible> {
        if let Some(target) = config.ess_target() {
            return Ok(self.improve_adaptive(config, x0, t0, plan, iteration, target));
        }
        self.ensure_scratch();
        let mut chunks = core::mem::take(&mut self.chunks);
        let ctx = self.ctx(config, x0, t0, plan, iteration, 0, config.rollouts());
        chunks.clear();
        chunks.resize(
            ctx.rollouts.div_ceil(ctx.chunk) as usize,
            Accumulator::for_config(config),
        );
        let (scratch, isa) = (&self.scratch, self.isa);
        self.workers.install(|| {
            chunks.par_iter_mut().enumerate().for_each(|(c, acc)| {
                with_scratch(scratch, |s| {
                    run_chunk::<M, NX, NU, N, L>(isa, &ctx, Job::Update(acc), c, s)
                });
            });
        });
        let status = match merge_in_order(&mut chunks) {
            Some(acc) => acc.apply(plan, config),
            None => UpdateStatus::degenerate(0, 0),
        };
        self.chunks = chunks;
        Ok(status)
    }
}

impl<M, const NX: usize, const NU: usize, const N: usize, const L: usize> Sampler<f32, NX, NU, N>
    for BatchEngine<M, NU, N, L>
where
    M: BatchModel<NX, NU, L>,
{
    type Error = Infallible;

    fn sample_totals(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        first: u32,
        costs: &mut [f32],
    ) -> Result<(), Infallible> {
        self.ensure_scratch();
        let len = u32::try_from(costs.len()).unwrap_or(u32::MAX);
        let costs = costs.get_mut(..len as usize).unwrap_or_default();
        let ctx = self.ctx(config, x0, t0, plan, iteration, first, len);
        let (scratch, isa) = (&self.scratch, self.isa);
        self.workers.install(|| {
            costs
                .par_chunks_mut(ctx.chunk as usize)
                .enumerate()
                .for_each(|(c, out)| {
                    with_scratch(scratch, |s| {
                        run_chunk::<M, NX, NU, N, L>(isa, &ctx, Job::Totals(out), c, s)
                    });
                });
        });
        Ok(())
    }

    fn sample_cost_to_go(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        first: u32,
        rows: &mut [[f32; N]],
    ) -> Result<(), Infallible> {
        self.ensure_scratch();
        let len = u32::try_from(rows.len()).unwrap_or(u32::MAX);
        let rows = rows.get_mut(..len as usize).unwrap_or_default();
        let ctx = self.ctx(config, x0, t0, plan, iteration, first, len);
        let (scratch, isa) = (&self.scratch, self.isa);
        self.workers.install(|| {
            rows.par_chunks_mut(ctx.chunk as usize)
                .enumerate()
                .for_each(|(c, out)| {
                    with_scratch(scratch, |s| {
                        run_chunk::<M, NX, NU, N, L>(isa, &ctx, Job::CostToGo(out), c, s)
                    });
                });
        });
        Ok(())
    }
}

/// Rollouts per chunk of the batched engine: [`CHUNK`] up to `K = 32 CHUNK`, then growing
/// with `K` up to four times that, keeping at least 16 chunks for the threads.
///
/// A function of `K` alone, so the plan still does not depend on the thread count. Longer
/// chunks amortise the per-chunk work (a horizontal minimum and sums per time slot, and one
/// log-sum-exp merge per slot, all `O(N L)` against the chunk's `O(N K_chunk)` rollout work).
pub fn chunk_len(rollouts: u32) -> u32 {
    let chunk = CHUNK as u32;
    chunk * (rollouts / (16 * chunk)).clamp(1, 4)
}
