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
/// [`lanes`](super::lanes) functions instead of libm) so they are compiled into the engine's
/// vectorised loop for each instruction set.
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
pub struct BatchEngine<M, const NU: usize, const N: usize, const L: usize = 8> {
    model: M,
    workers: Workers,
    isa: Isa,
    chunks: Vec<ChunkAccumulator<f32, NU, N>>,
}

impl<M, const NU: usize, const N: usize, const L: usize> BatchEngine<M, NU, N, L> {
    /// An engine on rayon's global pool, with the widest instruction set available.
    pub fn new(model: M) -> Self {
        Self::with_workers(model, Workers::global())
    }

    /// An engine on the given workers, with the widest instruction set available.
    pub fn with_workers(model: M, workers: Workers) -> Self {
        Self {
            model,
            workers,
            isa: Isa::detect(),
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
        _ => run_chunk_impl::<M, NX, NU, N, L>(ctx, acc, chunk),
    }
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
#[inline(always)]
fn run_chunk_impl<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    acc: &mut ChunkAccumulator<f32, NU, N>,
    chunk: usize,
) where
    M: BatchModel<NX, NU, L>,
{
    let mut block = Block::<NU, N, L> {
        du: [[[0.0; L]; NU]; N],
        ctg: [[0.0; L]; N],
    };
    let start = chunk * CHUNK;
    let end = (start + CHUNK).min(ctx.rollouts as usize);
    let mut k0 = start;
    while k0 < end {
        let valid = (end - k0).min(L);
        simulate_block(ctx, k0 as u32, &mut block);
        add_block(acc, &block, valid, ctx.weighting);
        k0 += L;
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
    let mut x: [[f32; L]; NX] = core::array::from_fn(|j| [ctx.x0[j]; L]);
    let mut frozen = if M::CAN_TERMINATE {
        model.terminated(&x)
    } else {
        [false; L]
    };
    let mut normals = LaneNormals::<L>::new(p.seed, ctx.iteration, k0);
    let mut t = ctx.t0;
    for (i, (u, (du_out, c_out))) in ctx
        .plan
        .iter()
        .zip(out.du.iter_mut().zip(out.ctg.iter_mut()))
        .enumerate()
    {
        let eps: [[f32; L]; NU] = core::array::from_fn(|_| normals.next_normal());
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
                    *xl = if *f { *pl } else { *xl };
                }
            }
            let now = model.terminated(&x);
            for (f, n) in frozen.iter_mut().zip(now) {
                *f |= n;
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
            for j in 0..NU {
                let mut r_du = 0.0f32;
                for m in 0..NU {
                    r_du += p.r[j][m] * du_out[m][l];
                }
                ctrl += (p.coeff * du_out[j][l] + u[j]) * r_du;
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

/// Pushes the first `valid` lanes of `c` into `slot` (finite costs only). Returns the
/// lane weights relative to the slot's (new) minimum and the factor rescaling earlier sums,
/// or `None` when no valid lane was finite.
#[inline(always)]
fn push_lanes<const L: usize>(
    slot: &mut Slot<f32>,
    c: &[f32; L],
    valid: usize,
    inv_lambda: f32,
) -> Option<([f32; L], f32)> {
    let mut mask = [false; L];
    let mut bmin = f32::INFINITY;
    for (l, (m, v)) in mask.iter_mut().zip(c).enumerate() {
        *m = l < valid && v.is_finite();
        bmin = if *m && *v < bmin { *v } else { bmin };
    }
    if !bmin.is_finite() {
        return None;
    }
    let mut rescale = 1.0f32;
    if slot.sum == 0.0 {
        *slot = Slot {
            min: bmin,
            sum: 0.0,
            sum_sq: 0.0,
        };
    } else if bmin < slot.min {
        rescale = lanes::exp(-(slot.min - bmin) * inv_lambda);
        slot.min = bmin;
        slot.sum *= rescale;
        slot.sum_sq = slot.sum_sq * rescale * rescale;
    }
    let mut w = [0.0f32; L];
    for ((w, v), m) in w.iter_mut().zip(c).zip(mask) {
        let e = lanes::exp(-(*v - slot.min) * inv_lambda);
        *w = if m { e } else { 0.0 };
    }
    for w in &w {
        slot.sum += w;
        slot.sum_sq += w * w;
    }
    Some((w, rescale))
}

/// Adds a weighted block to the perturbation sum of one step.
#[inline(always)]
fn add_weighted<const NU: usize, const L: usize>(
    a: &mut SVector<f32, NU>,
    w: &[f32; L],
    rescale: f32,
    du: &[[f32; L]; NU],
) {
    if rescale != 1.0 {
        *a *= rescale;
    }
    for (aj, duj) in a.iter_mut().zip(du) {
        let mut s = 0.0f32;
        for (wl, dl) in w.iter().zip(duj) {
            s += wl * dl;
        }
        *aj += s;
    }
}

/// Feeds the first `valid` rollouts of a block into the chunk's accumulator.
#[inline(always)]
fn add_block<const NU: usize, const N: usize, const L: usize>(
    acc: &mut ChunkAccumulator<f32, NU, N>,
    block: &Block<NU, N, L>,
    valid: usize,
    weighting: Weighting,
) {
    let inv_lambda = acc.inv_lambda();
    let (slots, total, sums, rollouts, non_finite) = acc.parts_mut();
    *rollouts = rollouts.saturating_add(valid as u32);
    let first = block.ctg.first().copied().unwrap_or([f32::NAN; L]);
    let bad = first.iter().take(valid).filter(|c| !c.is_finite()).count();
    *non_finite = non_finite.saturating_add(bad as u32);
    match weighting {
        Weighting::Total => {
            if let Some((w, rescale)) = push_lanes(total, &first, valid, inv_lambda) {
                for (a, du) in sums.iter_mut().zip(block.du.iter()) {
                    add_weighted(a, &w, rescale, du);
                }
            }
        }
        Weighting::CostToGo => {
            let _ = push_lanes(total, &first, valid, inv_lambda);
            for ((slot, a), (c, du)) in slots
                .iter_mut()
                .zip(sums.iter_mut())
                .zip(block.ctg.iter().zip(block.du.iter()))
            {
                if let Some((w, rescale)) = push_lanes(slot, c, valid, inv_lambda) {
                    add_weighted(a, &w, rescale, du);
                }
            }
        }
    }
}
