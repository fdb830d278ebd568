//! One chunk of the batched engine's rollouts: the hot loop, compiled once per instruction set
//! (`#[target_feature]` wrappers around one `#[inline(always)]` body), then the chunk's update
//! sums or its totals.

use mppi_core::Weighting;
use mppi_core::update::Reduced;

use super::{BatchModel, Block, Ctx, Job, Prepared, Scratch};
use crate::cpu::isa::Isa;
use crate::cpu::lanes::{self, Arith, Fused};
use crate::cpu::noise::LaneNormals;
use crate::cpu::reduce::{mask_block, mean_finite_total, reduce};

pub(super) fn run_chunk<M, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    isa: Isa,
    ctx: &Ctx<'_, M, NX, NU, N>,
    job: Job<'_, NU, N, L>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
{
    // The colouring is a type chosen here, once per chunk, so that each instruction-set
    // wrapper holds one copy of the rollout loop: with both copies in one wrapper the
    // cart-pole's white rollouts ran 10% slower, even with the colouring out of line.
    if ctx.prep.corr == 0.0 {
        run_chunk_as::<M, White, NX, NU, N, L>(isa, ctx, job, chunk, scratch);
    } else {
        run_chunk_as::<M, Colour<NU, L>, NX, NU, N, L>(isa, ctx, job, chunk, scratch);
    }
}

fn run_chunk_as<M, C, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    isa: Isa,
    ctx: &Ctx<'_, M, NX, NU, N>,
    job: Job<'_, NU, N, L>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
    C: Colouring<NU, L>,
{
    match isa {
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Isa::Avx2 => {
            // SAFETY: an engine only holds `Isa::Avx2` after `Isa::is_available` confirmed
            // AVX2 and FMA on this processor (`Isa::detect`, `BatchEngine::set_isa`).
            #[allow(unsafe_code)]
            unsafe {
                run_chunk_avx2::<M, C, NX, NU, N, L>(ctx, job, chunk, scratch)
            }
        }
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Isa::Avx512 => {
            // SAFETY: as above, `Isa::Avx512` is only held once AVX-512 F/VL/DQ/BW, AVX2 and
            // FMA were detected.
            #[allow(unsafe_code)]
            unsafe {
                run_chunk_avx512::<M, C, NX, NU, N, L>(ctx, job, chunk, scratch)
            }
        }
        _ => run_chunk_impl::<M, BaselineArith, C, NX, NU, N, L>(ctx, job, chunk, scratch),
    }
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
fn run_chunk_avx512<M, C, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    job: Job<'_, NU, N, L>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
    C: Colouring<NU, L>,
{
    run_chunk_impl::<M, Fused, C, NX, NU, N, L>(ctx, job, chunk, scratch)
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
#[target_feature(enable = "avx2,fma")]
fn run_chunk_avx2<M, C, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    job: Job<'_, NU, N, L>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
    C: Colouring<NU, L>,
{
    run_chunk_impl::<M, Fused, C, NX, NU, N, L>(ctx, job, chunk, scratch)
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
fn run_chunk_impl<M, A, C, const NX: usize, const NU: usize, const N: usize, const L: usize>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    job: Job<'_, NU, N, L>,
    chunk: usize,
    scratch: &mut Scratch<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
    A: Arith,
    C: Colouring<NU, L>,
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
    let (acc, kept) = match job {
        Job::Update(acc) => (acc, None),
        Job::Keep(kept) => {
            kept.resize_with(count, || Block {
                du: [[[0.0; L]; NU]; N],
                ctg: [[0.0; L]; N],
            });
            for (b, block) in kept.iter_mut().enumerate() {
                simulate_block::<M, A, C, NX, NU, N, L>(ctx, (start + b * L) as u32, block);
            }
            return;
        }
        Job::Reduce(acc, kept) => (acc, Some(kept)),
        Job::Totals(out) => {
            for (b, (block, out)) in scratch.blocks[..count]
                .iter_mut()
                .zip(out.chunks_mut(L))
                .enumerate()
            {
                let k0 = ctx.first.wrapping_add((start + b * L) as u32);
                simulate_block::<M, A, C, NX, NU, N, L>(ctx, k0, block);
                if let Some(total) = block.ctg.first() {
                    for (o, c) in out.iter_mut().zip(total) {
                        *o = *c;
                    }
                }
            }
            return;
        }
        Job::CostToGo(out) => {
            for (b, (block, out)) in scratch.blocks[..count]
                .iter_mut()
                .zip(out.chunks_mut(L))
                .enumerate()
            {
                let k0 = ctx.first.wrapping_add((start + b * L) as u32);
                simulate_block::<M, A, C, NX, NU, N, L>(ctx, k0, block);
                for (l, row) in out.iter_mut().enumerate() {
                    for (dst, step) in row.iter_mut().zip(&block.ctg) {
                        *dst = step[l];
                    }
                }
            }
            return;
        }
    };
    // Every entry is overwritten by `simulate_block`, or was by a `Keep` of this chunk.
    let simulate = kept.is_none();
    let blocks = match kept {
        Some(kept) => {
            let n = count.min(kept.len());
            &mut kept[..n]
        }
        None => &mut scratch.blocks[..count],
    };
    let (w, mins) = (&mut scratch.weights, &mut scratch.mins);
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
        if simulate {
            simulate_block::<M, A, C, NX, NU, N, L>(ctx, k0 as u32, block);
        }
        non_finite = non_finite.saturating_add(mask_block(block, valid, mins));
    }
    let weights = *acc.weights();
    let r = &mut scratch.reduced;
    *r = Reduced::empty();
    r.rollouts = (end.saturating_sub(start)) as u32;
    r.non_finite = non_finite;
    r.mean_cost = mean_finite_total(blocks);
    // The total cost is step 0's cost-to-go; its slot carries the status for both weightings.
    if let Some(first_min) = mins.first() {
        reduce::<A, NU, N, L>(ctx.weighting, blocks, mins, first_min, &weights, w, r);
    }
    acc.add_reduced(r);
}

/// What a block does to its normals before they are scaled: nothing ([`White`]), or the AR(1)
/// colouring ([`Colour`]). A type, not a flag, so that the white rollout carries no state and
/// no test.
pub(super) trait Colouring<const NU: usize, const L: usize> {
    /// Whether the rollout is charged the likelihood ratio of time-correlated noise.
    const CORRELATED: bool;
    fn start() -> Self;
    fn apply(&mut self, p: &Prepared<NU>, eps: &mut [[f32; L]; NU]);
}

/// White noise: the normals as they are.
pub(super) struct White;

impl<const NU: usize, const L: usize> Colouring<NU, L> for White {
    const CORRELATED: bool = false;
    #[inline(always)]
    fn start() -> Self {
        White
    }
    #[inline(always)]
    fn apply(&mut self, _: &Prepared<NU>, _: &mut [[f32; L]; NU]) {}
}

/// The AR(1) colouring of a block's normals (the core's `Ou::step`, unfused as there):
/// `z_0 = eps_0`, `z_i = a z_{i-1} + b eps_i`.
pub(super) struct Colour<const NU: usize, const L: usize> {
    prev: [[f32; L]; NU],
    started: bool,
}

impl<const NU: usize, const L: usize> Colouring<NU, L> for Colour<NU, L> {
    const CORRELATED: bool = true;
    #[inline(always)]
    fn start() -> Self {
        Self {
            prev: [[0.0; L]; NU],
            started: false,
        }
    }

    #[inline(always)]
    fn apply(&mut self, p: &Prepared<NU>, eps: &mut [[f32; L]; NU]) {
        if self.started {
            for (e, z) in eps.iter_mut().zip(self.prev.iter()) {
                for (el, zl) in e.iter_mut().zip(z) {
                    *el = *zl * p.corr + *el * p.corr_b;
                }
            }
        }
        self.prev = *eps;
        self.started = true;
    }
}

/// The perturbed, clamped controls of one step (Algorithm 1 line 11) for plan entry `u`,
/// with `du = v - u` stored in `du_out`.
#[inline(always)]
fn sample<A: Arith, C: Colouring<NU, L>, const NU: usize, const L: usize>(
    p: &Prepared<NU>,
    u: &[f32; NU],
    normals: &mut LaneNormals<L>,
    colour: &mut C,
    du_out: &mut [[f32; L]; NU],
) -> [[f32; L]; NU] {
    // A plain loop, not `array::from_fn`: its closure is not inlined into the
    // instruction-set wrapper and would run the noise at the baseline width.
    let mut eps = [[0.0f32; L]; NU];
    for e in eps.iter_mut() {
        *e = normals.next_normal::<A>();
    }
    colour.apply(p, &mut eps);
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

/// What a rollout records beside its cost-to-go: nothing ([`Joint`]), or each group's share
/// of it (`super::groups`). A type, not a flag, so that the joint rollout does no extra work.
pub(super) trait Record<const NX: usize, const NU: usize, const L: usize> {
    /// Whether the recorder does anything (it then gets every step, terminating or not).
    const ACTIVE: bool;
    /// After step `i`'s cost: the state reached, `x`, under plan entry `u` and perturbations
    /// `du`.
    fn step<A: Arith>(
        &mut self,
        p: &Prepared<NU>,
        i: usize,
        x: &[[f32; L]; NX],
        u: &[f32; NU],
        du: &[[f32; L]; NU],
    );
    /// The final state.
    fn end<A: Arith>(&mut self, x: &[[f32; L]; NX]);
}

/// The joint rollout: records nothing.
pub(super) struct Joint;

impl<const NX: usize, const NU: usize, const L: usize> Record<NX, NU, L> for Joint {
    const ACTIVE: bool = false;
    #[inline(always)]
    fn step<A: Arith>(
        &mut self,
        _: &Prepared<NU>,
        _: usize,
        _: &[[f32; L]; NX],
        _: &[f32; NU],
        _: &[[f32; L]; NU],
    ) {
    }
    #[inline(always)]
    fn end<A: Arith>(&mut self, _: &[[f32; L]; NX]) {}
}

/// Simulates rollouts `k0 .. k0 + L` (Algorithm 1 lines 10-13, as the core's `simulate`), with
/// the normals coloured by `C`.
#[inline(always)]
fn simulate_block<
    M,
    A: Arith,
    C: Colouring<NU, L>,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const L: usize,
>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    k0: u32,
    out: &mut Block<NU, N, L>,
) where
    M: BatchModel<NX, NU, L>,
{
    simulate_recorded::<M, A, C, Joint, NX, NU, N, L>(ctx, k0, out, &mut Joint);
}

/// [`simulate_block`], with recorder `R` shown every step.
#[inline(always)]
pub(super) fn simulate_recorded<
    M,
    A: Arith,
    C: Colouring<NU, L>,
    R: Record<NX, NU, L>,
    const NX: usize,
    const NU: usize,
    const N: usize,
    const L: usize,
>(
    ctx: &Ctx<'_, M, NX, NU, N>,
    k0: u32,
    out: &mut Block<NU, N, L>,
    rec: &mut R,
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
    let mut colour = C::start();
    let mut t = ctx.t0;
    if M::CAN_TERMINATE || R::ACTIVE {
        for i in 0..N {
            let v =
                sample::<A, C, NU, L>(p, &ctx.plan[i], &mut normals, &mut colour, &mut out.du[i]);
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
            rec.step::<A>(p, i, &x, &ctx.plan[i], &out.du[i]);
            t += p.dt;
        }
    } else if N > 0 {
        // Step `i + 1`'s controls are drawn before step `i`'s cost, so the cost at `x_{i+1}`
        // and the step from it are one call: the same values in the same order as
        // `step` then `running` per step.
        let v = sample::<A, C, NU, L>(p, &ctx.plan[0], &mut normals, &mut colour, &mut out.du[0]);
        model.step::<A>(&mut x, &v, t, p.dt);
        t += p.dt;
        for i in 0..N - 1 {
            let v = sample::<A, C, NU, L>(
                p,
                &ctx.plan[i + 1],
                &mut normals,
                &mut colour,
                &mut out.du[i + 1],
            );
            let q = model.running_then_step::<A>(&mut x, &v, i, t, p.dt);
            t += p.dt;
            charge::<A, NU, L>(p, &ctx.plan[i], &q, &out.du[i], &mut out.ctg[i]);
        }
        let q = model.running::<A>(&x, N - 1);
        charge::<A, NU, L>(p, &ctx.plan[N - 1], &q, &out.du[N - 1], &mut out.ctg[N - 1]);
    }
    if p.rate != 0.0 {
        charge_rate::<NU, N, L>(p, &ctx.plan, out);
    }
    if C::CORRELATED {
        charge_correlation::<NU, N, L>(p, out);
    }
    rec.end::<A>(&x);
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

/// The likelihood ratio of time-correlated noise beyond the white terms (the core's
/// `ColoredTerms::correction`): step `i >= 1` gets `dt (du^T R du - e^T R e / (1 - a^2)) / (2 nu)`
/// with `e = du_i - a du_{i-1}`, in the core's order of operations.
#[inline(always)]
fn charge_correlation<const NU: usize, const N: usize, const L: usize>(
    p: &Prepared<NU>,
    out: &mut Block<NU, N, L>,
) {
    for i in 1..N {
        let (du, du_prev) = (&out.du[i], &out.du[i - 1]);
        let mut e = [[0.0f32; L]; NU];
        for ((ej, d), dp) in e.iter_mut().zip(du).zip(du_prev) {
            for ((el, dl), pl) in ej.iter_mut().zip(d).zip(dp) {
                *el = *dl - *pl * p.corr;
            }
        }
        let own = quadratic::<NU, L>(&p.r, du);
        let innov = quadratic::<NU, L>(&p.r, &e);
        for ((c, o), m) in out.ctg[i].iter_mut().zip(own).zip(innov) {
            *c += p.dt * ((o - m * p.corr_inv_b2) * p.half_inv_nu);
        }
    }
}

/// `v^T R v` per lane, as nalgebra's `v.dot(&(r * v))`: `(R v)_j = sum_m R_jm v_m`, then the
/// dot product in channel order.
#[inline(always)]
fn quadratic<const NU: usize, const L: usize>(r: &[[f32; NU]; NU], v: &[[f32; L]; NU]) -> [f32; L] {
    let mut out = [0.0f32; L];
    for (l, o) in out.iter_mut().enumerate() {
        let mut dot = 0.0f32;
        for (rj, vj) in r.iter().zip(v) {
            let mut rv = 0.0f32;
            for (rjm, vm) in rj.iter().zip(v) {
                rv += rjm * vm[l];
            }
            dot += vj[l] * rv;
        }
        *o = dot;
    }
    out
}

/// The control-rate penalty `(w / dt) |v_i - v_{i-1}|^2` of steps `i >= 1`, added to each
/// lane's step cost as the core's rollout does (the squares summed over channels in order).
#[inline(always)]
fn charge_rate<const NU: usize, const N: usize, const L: usize>(
    p: &Prepared<NU>,
    plan: &[[f32; NU]; N],
    out: &mut Block<NU, N, L>,
) {
    for i in 1..N {
        let mut sq = [0.0f32; L];
        let steps = (&plan[i], &plan[i - 1], &out.du[i], &out.du[i - 1]);
        for (((u, u_prev), du), du_prev) in steps.0.iter().zip(steps.1).zip(steps.2).zip(steps.3) {
            for ((s, d), dp) in sq.iter_mut().zip(du).zip(du_prev) {
                let diff = (u + d) - (u_prev + dp);
                *s += diff * diff;
            }
        }
        for (c, s) in out.ctg[i].iter_mut().zip(sq) {
            *c += p.rate * s;
        }
    }
}
