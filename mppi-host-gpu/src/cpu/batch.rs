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

use mppi_core::nalgebra::SVector;
use mppi_core::{Config, Plan, RolloutEngine, UpdateStatus, Weighting};
use rayon::prelude::*;

use super::accumulate::{ChunkAccumulator, Slot, merge_in_order};
use super::isa::Isa;
use super::lanes;
use super::noise::LaneNormals;
use super::pool::{CHUNK, CpuEngineError, Workers, chunk_count};

/// A model (dynamics and state cost) evaluated on `L` rollouts at once.
///
/// State component `j` of rollout `l` is `x[j][l]`. Implementations must be the same model as a
/// scalar [`Dynamics`](mppi_core::Dynamics) + [`Cost`](mppi_core::Cost) (and should be tested
/// against it with [`ReferenceEngine`](mppi_core::ReferenceEngine)). Mark the methods
/// `#[inline(always)]` and keep them branch-free (selects, not `if` on lane values; the
/// [`lanes`](super::lanes) functions instead of libm; plain loops rather than
/// `core::array::from_fn`, whose closure is not inlined) so they are compiled into the
/// engine's vectorised loop for each instruction set.
pub trait BatchModel<const NX: usize, const NU: usize, const L: usize>: Sync {
    /// Whether [`terminated`](BatchModel::terminated) can ever hold (skips the freeze logic
    /// when `false`).
    const CAN_TERMINATE: bool = false;

    /// One explicit Euler step of length `dt` from `x` in place, under the (already
    /// perturbed and clamped) controls `v` (Algorithm 1, line 12).
    fn step(&self, x: &mut [[f32; L]; NX], v: &[[f32; L]; NU], t: f32, dt: f32);

    /// Running cost `q(x, step)` per unit time of the state reached at the end of `step`.
    fn running(&self, x: &[[f32; L]; NX], step: usize) -> [f32; L];

    /// Terminal cost `phi(x_N)`. Defaults to zero.
    #[inline(always)]
    fn terminal(&self, x: &[[f32; L]; NX]) -> [f32; L] {
        let _ = x;
        [0.0; L]
    }

    /// Whether each rollout ends at `x` (a crash; the state then stays frozen). Defaults to
    /// never.
    #[inline(always)]
    fn terminated(&self, x: &[[f32; L]; NX]) -> [bool; L] {
        let _ = x;
        [false; L]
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
}

/// The perturbations and cost-to-go of one block of `L` rollouts.
struct Block<const NU: usize, const N: usize, const L: usize> {
    du: [[[f32; L]; NU]; N],
    ctg: [[f32; L]; N],
}

/// The batched, threaded engine for a [`BatchModel`] (in `f32`).
#[derive(Debug)]
pub struct BatchEngine<M, const NU: usize, const N: usize, const L: usize = 16> {
    model: M,
    workers: Workers,
    isa: Isa,
    chunks: Vec<ChunkAccumulator<f32, NU, N>>,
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
        };
        let empty = ChunkAccumulator::for_config(config);
        self.chunks.clear();
        self.chunks.resize(chunk_count(ctx.rollouts), empty);
        let (chunks, isa) = (&mut self.chunks, self.isa);
        self.workers.install(|| {
            chunks
                .par_iter_mut()
                .enumerate()
                .for_each(|(c, acc)| run_chunk::<M, NX, NU, N, L>(isa, &ctx, acc, c));
        });
        Ok(match merge_in_order(&mut self.chunks) {
            Some(acc) => acc.apply(plan, config),
            None => UpdateStatus::degenerate(0, 0),
        })
    }
}

fn run_chunk<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    isa: Isa,
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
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
                run_chunk_avx2::<M, NX, NU, N, L>(ctx, acc, chunk)
            }
        }
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Isa::Avx512 => {
            // SAFETY: as above, `Isa::Avx512` is only held once AVX-512 F/VL/DQ/BW, AVX2 and
            // FMA were detected.
            #[allow(unsafe_code)]
            unsafe {
                run_chunk_avx512::<M, NX, NU, N, L>(ctx, acc, chunk)
            }
        }
        _ => run_chunk_impl::<M, NX, NU, N, L>(ctx, acc, chunk),
    }
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
fn run_chunk_avx512<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
) where
    M: BatchModel<NX, NU, L>,
{
    run_chunk_impl::<M, NX, NU, N, L>(ctx, acc, chunk)
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
#[target_feature(enable = "avx2,fma")]
fn run_chunk_avx2<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
) where
    M: BatchModel<NX, NU, L>,
{
    run_chunk_impl::<M, NX, NU, N, L>(ctx, acc, chunk)
}

/// All blocks of one chunk; inlined into each instruction-set wrapper.
///
/// Two phases: simulate every block of the chunk, then compute each slot's weights against
/// the chunk's minimum, with lane-wise sums across blocks (so the reductions vectorise) and
/// one fixed-order horizontal sum per slot.
#[inline(always)]
fn run_chunk_impl<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
) where
    M: BatchModel<NX, NU, L>,
{
    let start = chunk * CHUNK;
    let end = (start + CHUNK).min(ctx.rollouts as usize);
    let count = (end.saturating_sub(start)).div_ceil(L);
    let mut blocks: Vec<Block<NU, N, L>> = Vec::with_capacity(count);
    // Built in place (a block is `N (NU + 1) L` floats: no copies on the stack).
    blocks.resize_with(count, || Block {
        du: [[[0.0; L]; NU]; N],
        ctg: [[0.0; L]; N],
    });
    let mut non_finite = 0u32;
    for (b, block) in blocks.iter_mut().enumerate() {
        let k0 = start + b * L;
        let valid = (end - k0).min(L);
        simulate_block(ctx, k0 as u32, block);
        if let Some(first) = block.ctg.first() {
            let bad = first.iter().take(valid).filter(|c| !c.is_finite()).count();
            non_finite = non_finite.saturating_add(bad as u32);
        }
        // Lanes past K, and non-finite costs, take no part: `+inf` gets weight 0.
        for c in block.ctg.iter_mut() {
            for (l, v) in c.iter_mut().enumerate() {
                let keep = l < valid && v.is_finite();
                *v = if keep { *v } else { f32::INFINITY };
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
    match ctx.weighting {
        Weighting::Total => {
            let w = weights(&blocks, 0, inv_lambda, total);
            if let Some(w) = w {
                for (i, a) in sums.iter_mut().enumerate() {
                    weighted_sum(&blocks, &w, i, a);
                }
            }
        }
        Weighting::CostToGo => {
            let _ = weights(&blocks, 0, inv_lambda, total);
            let mut w = Vec::with_capacity(blocks.len());
            for (i, (slot, a)) in slots.iter_mut().zip(sums.iter_mut()).enumerate() {
                w.clear();
                if weights_into(&blocks, i, inv_lambda, slot, &mut w) {
                    weighted_sum(&blocks, &w, i, a);
                }
            }
        }
    }
}

/// Log-weights below this are treated as zero weight (see [`weights_into`]).
const WEIGHT_FLOOR: f32 = -40.0;

/// The weights of step `i`'s slot (see [`weights_into`]), allocated.
#[inline(always)]
fn weights<const NU: usize, const N: usize, const L: usize>(
    blocks: &[Block<NU, N, L>],
    i: usize,
    inv_lambda: f32,
    slot: &mut Slot<f32>,
) -> Option<Vec<[f32; L]>> {
    let mut w = Vec::with_capacity(blocks.len());
    weights_into(blocks, i, inv_lambda, slot, &mut w).then_some(w)
}

/// Sets `slot` to the chunk's log-sum-exp state for the costs `ctg[i]` of every block and
/// writes the lane weights `exp(-(c - min) / lambda)` (0 for non-finite costs) into `w`.
/// Returns `false` (slot left empty) when no cost was finite.
#[inline(always)]
fn weights_into<const NU: usize, const N: usize, const L: usize>(
    blocks: &[Block<NU, N, L>],
    i: usize,
    inv_lambda: f32,
    slot: &mut Slot<f32>,
    w: &mut Vec<[f32; L]>,
) -> bool {
    let mut lane_min = [f32::INFINITY; L];
    for b in blocks {
        if let Some(c) = b.ctg.get(i) {
            for (m, v) in lane_min.iter_mut().zip(c) {
                // NaN compares false and never becomes the minimum.
                *m = if *v < *m { *v } else { *m };
            }
        }
    }
    let min = lane_min
        .iter()
        .fold(f32::INFINITY, |m, v| if *v < m { *v } else { m });
    if !min.is_finite() {
        return false;
    }
    let mut sum = [0.0f32; L];
    let mut sum_sq = [0.0f32; L];
    for b in blocks {
        let mut wb = [0.0f32; L];
        if let Some(c) = b.ctg.get(i) {
            // Costs were made `+inf` where not finite, and `exp(-inf) = 0`: no mask, so the
            // loop has no branch and vectorises.
            for (wl, v) in wb.iter_mut().zip(c) {
                let x = -(*v - min) * inv_lambda;
                // Weights below e^-40 (4e-18, against a largest weight of 1) are dropped:
                // they change no f32 sum, and their squares and products would be subnormal,
                // which costs a microcode assist per operation (a 3x slowdown measured on
                // the diff-drive protocol).
                *wl = if x < WEIGHT_FLOOR { 0.0 } else { lanes::exp(x) };
            }
        }
        for ((s, q), wl) in sum.iter_mut().zip(sum_sq.iter_mut()).zip(&wb) {
            *s += *wl;
            *q += *wl * *wl;
        }
        w.push(wb);
    }
    *slot = Slot {
        min,
        sum: sum.iter().sum(),
        sum_sq: sum_sq.iter().sum(),
    };
    true
}

/// `a = sum over blocks and lanes of w du_i` (lane-wise across blocks, then horizontally).
#[inline(always)]
fn weighted_sum<const NU: usize, const N: usize, const L: usize>(
    blocks: &[Block<NU, N, L>],
    w: &[[f32; L]],
    i: usize,
    a: &mut SVector<f32, NU>,
) {
    let mut lanes_acc = [[0.0f32; L]; NU];
    for (b, wb) in blocks.iter().zip(w) {
        if let Some(du) = b.du.get(i) {
            for (acc, d) in lanes_acc.iter_mut().zip(du) {
                for ((s, wl), dl) in acc.iter_mut().zip(wb).zip(d) {
                    *s += wl * dl;
                }
            }
        }
    }
    for (aj, acc) in a.iter_mut().zip(lanes_acc.iter()) {
        *aj = acc.iter().sum();
    }
}

/// Simulates rollouts `k0 .. k0 + L` (Algorithm 1 lines 10-13, as the core's `simulate`).
#[inline(always)]
fn simulate_block<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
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
        for (f, t) in frozen.iter_mut().zip(model.terminated(&x)) {
            *f = u32::from(t).wrapping_neg();
        }
    }
    let mut normals = LaneNormals::<L>::new(p.seed, ctx.iteration, k0);
    let mut t = ctx.t0;
    for (i, (u, (du_out, c_out))) in ctx
        .plan
        .iter()
        .zip(out.du.iter_mut().zip(out.ctg.iter_mut()))
        .enumerate()
    {
        // A plain loop, not `array::from_fn`: its closure is not inlined into the
        // instruction-set wrapper and would run the noise at the baseline width.
        let mut eps = [[0.0f32; L]; NU];
        for e in eps.iter_mut() {
            *e = normals.next_normal();
        }
        let mut v = [[0.0f32; L]; NU];
        for (j, (vj, duj)) in v.iter_mut().zip(du_out.iter_mut()).enumerate() {
            for (l, (vl, dul)) in vj.iter_mut().zip(duj.iter_mut()).enumerate() {
                let mut raw = 0.0f32;
                for (cm, em) in p.chol[j].iter().zip(eps.iter()) {
                    raw += cm * em[l];
                }
                let s = (u[j] + raw * p.scale).max(p.lo[j]).min(p.hi[j]);
                *vl = s;
                *dul = s - u[j];
            }
        }
        if M::CAN_TERMINATE {
            let prev = x;
            model.step(&mut x, &v, t, p.dt);
            for (xj, pj) in x.iter_mut().zip(prev.iter()) {
                for ((xl, pl), f) in xj.iter_mut().zip(pj).zip(frozen.iter()) {
                    *xl = f32::from_bits((pl.to_bits() & f) | (xl.to_bits() & !f));
                }
            }
            let now = model.terminated(&x);
            for (f, n) in frozen.iter_mut().zip(now) {
                *f |= u32::from(n).wrapping_neg();
            }
        } else {
            model.step(&mut x, &v, t, p.dt);
        }
        // Control terms: coeff du^T R du + u^T R du + 1/2 u^T R u (u is shared by the lanes).
        let mut half_uru = 0.0f32;
        let mut ru = [0.0f32; NU];
        for (j, rj) in ru.iter_mut().enumerate() {
            for (m, um) in u.iter().enumerate() {
                *rj += p.r[j][m] * um;
            }
            half_uru += u[j] * *rj;
        }
        half_uru *= 0.5;
        let q = model.running(&x, i);
        for (l, c) in c_out.iter_mut().enumerate() {
            let mut ctrl = half_uru;
            for ((rj, duj), uj) in p.r.iter().zip(du_out.iter()).zip(u.iter()) {
                let mut r_du = 0.0f32;
                for (rjm, dum) in rj.iter().zip(du_out.iter()) {
                    r_du += rjm * dum[l];
                }
                ctrl += (p.coeff * duj[l] + uj) * r_du;
            }
            *c = p.dt * (q[l] + ctrl);
        }
        t += p.dt;
    }
    // Cost-to-go, backwards, compensated (the core's KahanSum as selects).
    let mut sum = model.terminal(&x);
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
