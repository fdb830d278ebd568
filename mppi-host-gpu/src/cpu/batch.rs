//! The batched engine: rollouts in structure-of-arrays lanes of `L`, chunks over threads.
//!
//! A model implements [`BatchModel`] on lane arrays `[f32; L]` (state component `j` of lane `l`
//! is `x[j][l]`). Writing the dynamics and costs as loops over lanes of branch-free code lets
//! the compiler turn each into SIMD instructions across `L` rollouts. Per block of `L`
//! rollouts the engine regenerates the core's noise streams in the same layout
//! ([`LaneNormals`]), applies the same clamping, integrates, charges the same cost terms as
//! [`mppi_core::rollout::simulate`] (compensated cost-to-go, crash freeze), and feeds the
//! chunk's log-sum-exp accumulator with lane-wise weights.
//!
//! Agreement with the reference engine is within rounding: the noise and the weights use the
//! branch-free [`lanes`](super::lanes) functions (a few ulp from libm's), and the model's batch
//! code may order its operations differently from its scalar code.

use core::convert::Infallible;
use std::sync::Mutex;

use mppi_core::nalgebra::SVector;
use mppi_core::{Config, Plan, RolloutEngine, UpdateStatus, Weighting};
use rayon::prelude::*;

use super::accumulate::{ChunkAccumulator, Slot, merge_in_order};
use super::isa::Isa;
use super::lanes::{self, Arith, Fused};
use super::noise::LaneNormals;
use super::pool::{CHUNK, CpuEngineError, Workers};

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
    rollouts: u32,
    /// Rollouts per chunk ([`chunk_len`]).
    chunk: u32,
}

/// The perturbations and cost-to-go of one block of `L` rollouts.
struct Block<const NU: usize, const N: usize, const L: usize> {
    du: [[[f32; L]; NU]; N],
    ctg: [[f32; L]; N],
}

/// One thread's working memory, reused across chunks and iterations (allocating it per chunk
/// cost page faults and cache misses on every control step).
struct Scratch<const NU: usize, const N: usize, const L: usize> {
    blocks: Vec<Block<NU, N, L>>,
    /// The total-cost weights of the blocks that carry any, by block index.
    weights: Vec<(usize, [f32; L])>,
    /// Per time slot, the lane-wise minimum cost-to-go over the chunk's blocks.
    mins: Vec<[f32; L]>,
}

impl<const NU: usize, const N: usize, const L: usize> Default for Scratch<NU, N, L> {
    fn default() -> Self {
        Self {
            blocks: Vec::new(),
            weights: Vec::new(),
            mins: Vec::new(),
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
    chunks: Vec<ChunkAccumulator<f32, NU, N>>,
    /// One per worker thread, plus one for a caller outside the pool.
    scratch: Vec<Mutex<Scratch<NU, N, L>>>,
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
        let ctx = Ctx {
            model: &self.model,
            prep: Prepared::new(config),
            weighting: config.params().weighting,
            x0: core::array::from_fn(|j| x0[j]),
            t0,
            plan: core::array::from_fn(|i| core::array::from_fn(|j| plan.steps()[i][j])),
            iteration,
            rollouts: config.rollouts(),
            chunk: chunk_len(config.rollouts()),
        };
        let empty = ChunkAccumulator::for_config(config);
        self.chunks.clear();
        self.chunks
            .resize(ctx.rollouts.div_ceil(ctx.chunk) as usize, empty);
        let threads = self.workers.threads();
        if self.scratch.len() <= threads {
            self.scratch.resize_with(threads + 1, Default::default);
        }
        let (chunks, scratch, isa) = (&mut self.chunks, &self.scratch, self.isa);
        self.workers.install(|| {
            chunks.par_iter_mut().enumerate().for_each(|(c, acc)| {
                // A thread only takes its own slot, so the lock is never contended; should
                // it be (or poisoned), the chunk runs on fresh memory instead.
                let slot = rayon::current_thread_index().map_or(threads, |i| i.min(threads));
                let mut fresh = Scratch::default();
                let mut held = scratch.get(slot).and_then(|m| m.try_lock().ok());
                let s = match held.as_deref_mut() {
                    Some(s) => s,
                    None => &mut fresh,
                };
                run_chunk::<M, NX, NU, N, L>(isa, &ctx, acc, c, s);
            });
        });
        Ok(match merge_in_order(&mut self.chunks) {
            Some(acc) => acc.apply(plan, config),
            None => UpdateStatus::degenerate(0, 0),
        })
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

fn run_chunk<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    isa: Isa,
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
{
    match isa {
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Isa::Avx2 => {
            // SAFETY: an engine only holds `Isa::Avx2` after `Isa::is_available` confirmed
            // AVX2 and FMA on this processor (`Isa::detect`, `BatchEngine::set_isa`).
            #[allow(unsafe_code)]
            unsafe {
                run_chunk_avx2::<M, NX, NU, N, L>(ctx, acc, chunk, scratch)
            }
        }
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Isa::Avx512 => {
            // SAFETY: as above, `Isa::Avx512` is only held once AVX-512 F/VL/DQ/BW, AVX2 and
            // FMA were detected.
            #[allow(unsafe_code)]
            unsafe {
                run_chunk_avx512::<M, NX, NU, N, L>(ctx, acc, chunk, scratch)
            }
        }
        _ => run_chunk_impl::<M, BaselineArith, NX, NU, N, L>(ctx, acc, chunk, scratch),
    }
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
fn run_chunk_avx512<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
{
    run_chunk_impl::<M, Fused, NX, NU, N, L>(ctx, acc, chunk, scratch)
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
#[target_feature(enable = "avx2,fma")]
fn run_chunk_avx2<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
{
    run_chunk_impl::<M, Fused, NX, NU, N, L>(ctx, acc, chunk, scratch)
}

/// The multiply-add of the baseline path: fused where the build target itself has FMA
/// (aarch64, or x86-64 built with `fma`), separate on plain x86-64 (SSE2), where `mul_add`
/// would be a library call.
#[cfg(any(target_arch = "aarch64", target_feature = "fma"))]
pub(crate) type BaselineArith = Fused;
/// The multiply-add of the baseline path (see the other definition).
#[cfg(not(any(target_arch = "aarch64", target_feature = "fma")))]
pub(crate) type BaselineArith = lanes::Unfused;

/// All blocks of one chunk; inlined into each instruction-set wrapper.
///
/// Two phases: simulate every block of the chunk, then compute each slot's weights against
/// the chunk's minimum, with lane-wise sums across blocks (so the reductions vectorise) and
/// one fixed-order horizontal sum per slot.
#[inline(always)]
fn run_chunk_impl<M, A: Arith, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
{
    let len = ctx.chunk as usize;
    let start = chunk * len;
    let end = (start + len).min(ctx.rollouts as usize);
    let count = (end.saturating_sub(start)).div_ceil(L);
    if scratch.blocks.len() < count {
        // Built in place (a block is `N (NU + 1) L` floats: no copies on the stack).
        scratch.blocks.resize_with(count, || Block {
            du: [[[0.0; L]; NU]; N],
            ctg: [[0.0; L]; N],
        });
    }
    // Every entry is overwritten by `simulate_block`.
    let (blocks, w, mins) = (
        &mut scratch.blocks[..count],
        &mut scratch.weights,
        &mut scratch.mins,
    );
    // Total-cost weighting reads only step 0's cost-to-go (the rollout's total).
    let slots_read = match ctx.weighting {
        Weighting::Total => 1,
        Weighting::CostToGo => N,
    };
    mins.clear();
    mins.resize(slots_read, [f32::INFINITY; L]);
    let mut non_finite = 0u32;
    for (b, block) in blocks.iter_mut().enumerate() {
        let k0 = start + b * L;
        let valid = (end - k0).min(L);
        simulate_block::<M, A, NX, NU, N, L>(ctx, k0 as u32, block);
        if let Some(first) = block.ctg.first() {
            let bad = first.iter().take(valid).filter(|c| !c.is_finite()).count();
            non_finite = non_finite.saturating_add(bad as u32);
        }
        // Lanes past K, and non-finite costs, take no part: `+inf` gets weight 0. The same
        // pass keeps the lane-wise minima the weights are taken against (`mins` covers the
        // slots the weighting reads).
        for (c, m) in block.ctg.iter_mut().zip(mins.iter_mut()) {
            for (l, (v, m)) in c.iter_mut().zip(m.iter_mut()).enumerate() {
                let keep = l < valid && v.is_finite();
                *v = if keep { *v } else { f32::INFINITY };
                *m = if *v < *m { *v } else { *m };
            }
        }
    }
    let inv_lambda = acc.inv_lambda();
    let parts = acc.parts_mut();
    let (slots, total, sums) = (parts.slots, parts.total, parts.sums);
    *parts.rollouts = parts
        .rollouts
        .saturating_add((end.saturating_sub(start)) as u32);
    *parts.non_finite = parts.non_finite.saturating_add(non_finite);
    // The total cost is step 0's cost-to-go; its slot carries the status for both weightings.
    let Some(first_min) = mins.first() else {
        return;
    };
    match ctx.weighting {
        Weighting::Total => {
            w.clear();
            let any = weigh::<A, NU, N, L>(blocks, 0, first_min, inv_lambda, total, |bi, _, wb| {
                w.push((bi, *wb))
            });
            if any {
                for (i, a) in sums.iter_mut().enumerate() {
                    let mut acc = [[0.0f32; L]; NU];
                    for (bi, wb) in w.iter() {
                        if let Some(b) = blocks.get(*bi) {
                            add_weighted::<A, NU, N, L>(&mut acc, b, wb, i);
                        }
                    }
                    store_sums(&acc, a);
                }
            }
        }
        Weighting::CostToGo => {
            let per_slot = slots.iter_mut().zip(sums.iter_mut()).zip(mins.iter());
            for (i, ((slot, a), m)) in per_slot.enumerate() {
                // The weighted sums in the same pass as the weights: no weights stored.
                let mut acc = [[0.0f32; L]; NU];
                let any = weigh::<A, NU, N, L>(blocks, i, m, inv_lambda, slot, |_, b, wb| {
                    add_weighted::<A, NU, N, L>(&mut acc, b, wb, i)
                });
                if any {
                    store_sums(&acc, a);
                }
            }
            if let Some(s0) = slots.first() {
                *total = *s0;
            }
        }
    }
}

/// Log-weights below this are treated as zero weight (see [`weigh`]).
const WEIGHT_FLOOR: f32 = -40.0;

/// Sets `slot` to the chunk's log-sum-exp state for the costs `ctg[i]` of every block (whose
/// lane-wise minimum is `lane_min`) and hands the lane weights `exp(-(c - min) / lambda)` (0 for
/// non-finite costs) of each block that carries any to `each(index, block, weights)`. Returns
/// `false` (slot left empty) when no cost was finite.
#[inline(always)]
fn weigh<A: Arith, const NU: usize, const N: usize, const L: usize>(
    blocks: &[Block<NU, N, L>],
    i: usize,
    lane_min: &[f32; L],
    inv_lambda: f32,
    slot: &mut Slot<f32>,
    mut each: impl FnMut(usize, &Block<NU, N, L>, &[f32; L]),
) -> bool {
    let min = lanes::min(lane_min);
    if !min.is_finite() {
        return false;
    }
    let mut sum = [0.0f32; L];
    let mut sum_sq = [0.0f32; L];
    for (bi, b) in blocks.iter().enumerate() {
        let Some(c) = b.ctg.get(i) else {
            continue;
        };
        let mut x = [0.0f32; L];
        let mut live = false;
        for (xl, v) in x.iter_mut().zip(c) {
            *xl = -(*v - min) * inv_lambda;
            live |= *xl >= WEIGHT_FLOOR;
        }
        // At small temperatures most blocks carry no weight at all: skip their `exp` and
        // their sums (adding zeros changes no bit).
        if !live {
            continue;
        }
        let mut wb = [0.0f32; L];
        // Costs were made `+inf` where not finite, and `exp(-inf) = 0`: no mask, so the
        // loop has no branch and vectorises.
        for (wl, xl) in wb.iter_mut().zip(&x) {
            // Weights below e^-40 (4e-18, against a largest weight of 1) are dropped: they
            // change no f32 sum, and their squares and products would be subnormal, which
            // costs a microcode assist per operation (a 3x slowdown measured on the
            // diff-drive protocol).
            *wl = if *xl < WEIGHT_FLOOR {
                0.0
            } else {
                lanes::exp::<A>(*xl)
            };
        }
        for ((s, q), wl) in sum.iter_mut().zip(sum_sq.iter_mut()).zip(&wb) {
            *s += *wl;
            *q = A::madd(*wl, *wl, *q);
        }
        each(bi, b, &wb);
    }
    *slot = Slot {
        min,
        sum: lanes::sum(&sum),
        sum_sq: lanes::sum(&sum_sq),
    };
    true
}

/// Adds `w du_i` of one block to the lane sums `acc`.
#[inline(always)]
fn add_weighted<A: Arith, const NU: usize, const N: usize, const L: usize>(
    acc: &mut [[f32; L]; NU],
    b: &Block<NU, N, L>,
    w: &[f32; L],
    i: usize,
) {
    if let Some(du) = b.du.get(i) {
        for (acc, d) in acc.iter_mut().zip(du) {
            for ((s, wl), dl) in acc.iter_mut().zip(w).zip(d) {
                *s = A::madd(*wl, *dl, *s);
            }
        }
    }
}

/// `a` = the horizontal sums of the lane sums `acc`.
#[inline(always)]
fn store_sums<const NU: usize, const L: usize>(acc: &[[f32; L]; NU], a: &mut SVector<f32, NU>) {
    for (aj, acc) in a.iter_mut().zip(acc.iter()) {
        *aj = lanes::sum(acc);
    }
}

/// The perturbed, clamped controls of one step (Algorithm 1 line 11) for plan entry `u`,
/// with `du = v - u` stored in `du_out`.
#[inline(always)]
fn sample<A: Arith, const NU: usize, const L: usize>(
    p: &Prepared<NU>,
    u: &[f32; NU],
    normals: &mut LaneNormals<L>,
    du_out: &mut [[f32; L]; NU],
) -> [[f32; L]; NU] {
    // A plain loop, not `array::from_fn`: its closure is not inlined into the
    // instruction-set wrapper and would run the noise at the baseline width.
    let mut eps = [[0.0f32; L]; NU];
    for e in eps.iter_mut() {
        *e = normals.next_normal::<A>();
    }
    let mut v = [[0.0f32; L]; NU];
    for (j, (vj, duj)) in v.iter_mut().zip(du_out.iter_mut()).enumerate() {
        for (l, (vl, dul)) in vj.iter_mut().zip(duj.iter_mut()).enumerate() {
            let mut raw = 0.0f32;
            for (cm, em) in p.chol[j].iter().zip(eps.iter()) {
                raw = A::madd(*cm, em[l], raw);
            }
            let s = A::madd(raw, p.scale, u[j]).max(p.lo[j]).min(p.hi[j]);
            *vl = s;
            *dul = s - u[j];
        }
    }
    v
}

/// One step's cost `c_i = dt (q_i + coeff du^T R du + u^T R du + 1/2 u^T R u)` per lane (`u` is
/// shared by the lanes).
#[inline(always)]
fn charge<A: Arith, const NU: usize, const L: usize>(
    p: &Prepared<NU>,
    u: &[f32; NU],
    q: &[f32; L],
    du: &[[f32; L]; NU],
    c_out: &mut [f32; L],
) {
    let mut half_uru = 0.0f32;
    let mut ru = [0.0f32; NU];
    for (j, rj) in ru.iter_mut().enumerate() {
        for (m, um) in u.iter().enumerate() {
            *rj += p.r[j][m] * um;
        }
        half_uru += u[j] * *rj;
    }
    half_uru *= 0.5;
    for (l, c) in c_out.iter_mut().enumerate() {
        let mut ctrl = half_uru;
        for ((rj, duj), uj) in p.r.iter().zip(du.iter()).zip(u.iter()) {
            let mut r_du = 0.0f32;
            for (rjm, dum) in rj.iter().zip(du.iter()) {
                r_du = A::madd(*rjm, dum[l], r_du);
            }
            ctrl = A::madd(A::madd(p.coeff, duj[l], *uj), r_du, ctrl);
        }
        *c = p.dt * (q[l] + ctrl);
    }
}

/// Simulates rollouts `k0 .. k0 + L` (Algorithm 1 lines 10-13, as the core's `simulate`).
#[inline(always)]
fn simulate_block<M, A: Arith, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    k0: u32,
    out: &mut Block<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
{
    let p = &ctx.prep;
    let model = ctx.model;
    let mut x = [[0.0f32; L]; NX];
    for (xj, x0) in x.iter_mut().zip(ctx.x0.iter()) {
        *xj = [*x0; L];
    }
    // Crash freeze as bit masks (all ones = frozen): selects on `bool` lanes do not
    // vectorise, bitwise selects do.
    let mut frozen = [0u32; L];
    if M::CAN_TERMINATE {
        for (f, t) in frozen.iter_mut().zip(model.terminated::<A>(&x)) {
            *f = u32::from(t).wrapping_neg();
        }
    }
    let mut normals = LaneNormals::<L>::new(p.seed, ctx.iteration, k0);
    let mut t = ctx.t0;
    if M::CAN_TERMINATE {
        for i in 0..N {
            let v = sample::<A, NU, L>(p, &ctx.plan[i], &mut normals, &mut out.du[i]);
            let prev = x;
            model.step::<A>(&mut x, &v, t, p.dt);
            for (xj, pj) in x.iter_mut().zip(prev.iter()) {
                for ((xl, pl), f) in xj.iter_mut().zip(pj).zip(frozen.iter()) {
                    *xl = f32::from_bits((pl.to_bits() & f) | (xl.to_bits() & !f));
                }
            }
            let (q, now) = model.running_and_terminated::<A>(&x, i);
            for (f, n) in frozen.iter_mut().zip(now) {
                *f |= u32::from(n).wrapping_neg();
            }
            charge::<A, NU, L>(p, &ctx.plan[i], &q, &out.du[i], &mut out.ctg[i]);
            t += p.dt;
        }
    } else if N > 0 {
        // Step `i + 1`'s controls are drawn before step `i`'s cost, so the cost at `x_{i+1}`
        // and the step from it are one call: the same values in the same order as
        // `step` then `running` per step.
        let v = sample::<A, NU, L>(p, &ctx.plan[0], &mut normals, &mut out.du[0]);
        model.step::<A>(&mut x, &v, t, p.dt);
        t += p.dt;
        for i in 0..N - 1 {
            let v = sample::<A, NU, L>(p, &ctx.plan[i + 1], &mut normals, &mut out.du[i + 1]);
            let q = model.running_then_step::<A>(&mut x, &v, i, t, p.dt);
            t += p.dt;
            charge::<A, NU, L>(p, &ctx.plan[i], &q, &out.du[i], &mut out.ctg[i]);
        }
        let q = model.running::<A>(&x, N - 1);
        charge::<A, NU, L>(p, &ctx.plan[N - 1], &q, &out.du[N - 1], &mut out.ctg[N - 1]);
    }
    // Cost-to-go, backwards, compensated (the core's KahanSum as selects).
    let mut sum = model.terminal::<A>(&x);
    let mut comp = [0.0f32; L];
    for c in out.ctg.iter_mut().rev() {
        for ((s, k), v) in sum.iter_mut().zip(comp.iter_mut()).zip(c.iter_mut()) {
            let t = *s + *v;
            *k += if s.abs() >= v.abs() {
                (*s - t) + *v
            } else {
                (*v - t) + *s
            };
            *s = t;
            *v = *s + *k;
        }
    }
}
