//! The update per vehicle of a team plant ([`mppi_core::update::groups`]) on the batched engine:
//! the rollouts once, each vehicle's share of every rollout's cost-to-go recorded beside the
//! team's by the same rollout loop, each vehicle's temperature fitted to its own totals, and
//! the chunks' accumulators merged in order.
//!
//! A vehicle's share is its [`TeamPlant::vehicle_running`] and
//! [`vehicle_terminal`](TeamPlant::vehicle_terminal) cost plus the control terms of its own
//! channels (the `u^T R du` terms, the control-rate penalty and the time-correlation term,
//! each over its block of `R`): with `Sigma_u` block diagonal over the vehicles
//! ([`check_team`]) the shares sum to the team's cost, to rounding.

use mppi_core::nalgebra::SVector;
use mppi_core::plant::{PlantModel, TeamPlant, check_team, team_positions, vehicle_state};
use mppi_core::update::groups::group_temperatures;
use mppi_core::{Config, ParamError, Plan, UpdateStatus};
use rayon::prelude::*;

use super::chunk::{BaselineArith, Colour, Colouring, Record, White, simulate_recorded};
use super::{BatchEngine, Block, Ctx, Prepared, with_scratch};
use crate::cpu::block::Block as Lanes;
use crate::cpu::isa::Isa;
use crate::cpu::lanes::{Arith, Fused};
use crate::cpu::plant::{block, lifted_block};
use crate::cpu::pool::{Workers, update_groups_in_chunks};

/// Rollouts per chunk of the update per group (each chunk's accumulators merged in order, so
/// the plan does not depend on the thread count).
const UPDATE_CHUNK: usize = 256;

/// Each vehicle's share of one block's step costs, recorded as the rollout runs (vehicles of
/// `NXV` states and `NUV` controls).
struct Shares<
    'a,
    P,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
    const NU: usize,
    const N: usize,
    const L: usize,
> {
    plant: &'a P,
    /// `cost[i][g]`: group `g`'s cost of step `i`, per lane.
    cost: [[[f32; L]; G]; N],
    terminal: [[f32; L]; G],
    /// The previous step's controls and perturbations (rate and correlation terms).
    prev_v: [[f32; L]; NU],
    prev_du: [[f32; L]; NU],
}

impl<
    'a,
    P,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
    const NU: usize,
    const N: usize,
    const L: usize,
> Shares<'a, P, G, NXV, NUV, NU, N, L>
{
    fn new(plant: &'a P) -> Self {
        Self {
            plant,
            cost: [[[0.0; L]; G]; N],
            terminal: [[0.0; L]; G],
            prev_v: [[0.0; L]; NU],
            prev_du: [[0.0; L]; NU],
        }
    }

    /// Writes each lane's cost-to-go per group (`rows[l][g][i]`, the terminal share included).
    fn write(&self, rows: &mut [[[f32; N]; G]]) {
        for (l, row) in rows.iter_mut().enumerate().take(L) {
            for (g, r) in row.iter_mut().enumerate() {
                let mut s = self.terminal[g][l];
                for (i, c) in r.iter_mut().enumerate().rev() {
                    s += self.cost[i][g][l];
                    *c = s;
                }
            }
        }
    }

    /// Group channels `lo..hi`'s control terms of step `i`, per lane: the joint rollout's
    /// `coeff du^T R du + u^T R du + 1/2 u^T R u` over the group's block of `R`, and beside it
    /// the rate and time-correlation terms over the same channels.
    // The block's row and column ranges index `R`, `u` and `du` together.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn control<A: Arith>(
        &self,
        p: &Prepared<NU>,
        i: usize,
        u: &[f32; NU],
        du: &[[f32; L]; NU],
        (lo, hi): (usize, usize),
    ) -> ([f32; L], [f32; L]) {
        let mut half_uru = 0.0f32;
        for a in lo..hi {
            let mut ru = 0.0f32;
            for b in lo..hi {
                ru += p.r[a][b] * u[b];
            }
            half_uru += u[a] * ru;
        }
        half_uru *= 0.5;
        let (mut ctrl, mut extra) = ([half_uru; L], [0.0f32; L]);
        for (l, (c, e)) in ctrl.iter_mut().zip(extra.iter_mut()).enumerate() {
            for a in lo..hi {
                let mut r_du = 0.0f32;
                for b in lo..hi {
                    r_du = A::madd(p.r[a][b], du[b][l], r_du);
                }
                *c = A::madd(A::madd(p.coeff, du[a][l], u[a]), r_du, *c);
            }
            if i >= 1 && p.rate != 0.0 {
                let mut sq = 0.0f32;
                for a in lo..hi {
                    let diff = (u[a] + du[a][l]) - self.prev_v[a][l];
                    sq += diff * diff;
                }
                *e += p.rate * sq;
            }
            if i >= 1 && p.corr != 0.0 {
                let (mut own, mut innov) = (0.0f32, 0.0f32);
                for a in lo..hi {
                    let (mut rd, mut re) = (0.0f32, 0.0f32);
                    for b in lo..hi {
                        rd += p.r[a][b] * du[b][l];
                        re += p.r[a][b] * (du[b][l] - self.prev_du[b][l] * p.corr);
                    }
                    own += du[a][l] * rd;
                    innov += (du[a][l] - self.prev_du[a][l] * p.corr) * re;
                }
                *e += p.dt * ((own - innov * p.corr_inv_b2) * p.half_inv_nu);
            }
        }
        (ctrl, extra)
    }
}

impl<
    P,
    const NX: usize,
    const NU: usize,
    const G: usize,
    const NXV: usize,
    const NUV: usize,
    const N: usize,
    const L: usize,
> Record<NX, NU, L> for Shares<'_, P, G, NXV, NUV, NU, N, L>
where
    P: TeamPlant<NX, NU, NXV, NUV>,
{
    const ACTIVE: bool = true;

    #[inline(always)]
    fn step<A: Arith>(
        &mut self,
        p: &Prepared<NU>,
        i: usize,
        x: &[[f32; L]; NX],
        u: &[f32; NU],
        du: &[[f32; L]; NU],
    ) {
        let pb = lifted_block::<P, A, L>(self.plant);
        let xb = block::<A, NX, L>(x);
        let mut team = [[Lanes::<A, L>::splat(0.0); 3]; G];
        team_positions::<P, Lanes<A, L>, NX, NU, NXV, NUV>(&xb, &mut team);
        for g in 0..G {
            let xv = vehicle_state::<P, Lanes<A, L>, NX, NU, NXV, NUV>(&xb, g);
            let q = P::vehicle_running(
                &pb,
                self.plant.env(),
                Lanes::splat(g as f32),
                &xv,
                &team,
                Lanes::splat(i as f32),
            );
            let (ctrl, extra) = self.control::<A>(p, i, u, du, (g * NUV, (g * NUV + NUV).min(NU)));
            let Some(step) = self.cost.get_mut(i).and_then(|c| c.get_mut(g)) else {
                continue;
            };
            for (((c, ql), k), e) in step.iter_mut().zip(q.0).zip(ctrl).zip(extra) {
                *c = p.dt * (ql + k) + e;
            }
        }
        for ((pv, pd), (uj, dj)) in self
            .prev_v
            .iter_mut()
            .zip(self.prev_du.iter_mut())
            .zip(u.iter().zip(du))
        {
            for ((v, d), dl) in pv.iter_mut().zip(pd.iter_mut()).zip(dj) {
                *v = uj + dl;
                *d = *dl;
            }
        }
    }

    #[inline(always)]
    fn end<A: Arith>(&mut self, x: &[[f32; L]; NX]) {
        let pb = lifted_block::<P, A, L>(self.plant);
        let xb = block::<A, NX, L>(x);
        for (g, t) in self.terminal.iter_mut().enumerate() {
            let xv = vehicle_state::<P, Lanes<A, L>, NX, NU, NXV, NUV>(&xb, g);
            *t = P::vehicle_terminal(&pb, self.plant.env(), Lanes::splat(g as f32), &xv).0;
        }
    }
}

/// The buffers of the update per group, kept between iterations: each rollout's shares and one
/// group's totals for the temperature's fit (the SIMD engine's).
#[derive(Debug, Default)]
pub struct GroupBuffers<const N: usize, const G: usize> {
    pub(crate) rows: Vec<[[f32; N]; G]>,
    pub(crate) totals: Vec<f32>,
}

impl<const N: usize, const G: usize> GroupBuffers<N, G> {
    /// The last iteration's shares: `rows()[k][g]` is rollout `k`'s group `g` cost-to-go.
    pub fn rows(&self) -> &[[[f32; N]; G]] {
        &self.rows
    }

    /// Sized for `k` rollouts.
    pub(crate) fn resize(&mut self, k: usize) {
        self.rows.resize(k, [[0.0; N]; G]);
        self.totals.resize(k, 0.0);
    }

    /// The update per group from the shares held: each group's temperature
    /// ([`group_temperatures`]), then the chunked update on `workers`.
    pub(crate) fn update<const NU: usize, const W: usize>(
        &mut self,
        workers: &Workers,
        config: &Config<f32, NU>,
        plan: &mut Plan<f32, NU, N>,
        iteration: u64,
    ) -> UpdateStatus<f32> {
        let temps = group_temperatures(config, &self.rows, &mut self.totals);
        update_groups_in_chunks::<f32, NU, W, N, G>(
            workers,
            UPDATE_CHUNK,
            config,
            plan,
            iteration,
            &self.rows,
            temps,
        )
    }
}

impl<P, const NU: usize, const N: usize, const L: usize> BatchEngine<PlantModel<P>, NU, N, L> {
    /// Each vehicle's cost-to-go of rollouts `first .. first + rows.len()` of `iteration`
    /// (`rows[j][g][i]`: vehicle `g`'s share of `S~_{i,k}`, `k = first + j`), sampled as
    /// [`Sampler::sample_cost_to_go`](mppi_core::Sampler::sample_cost_to_go) samples the
    /// team's: the same rollouts, whose shares sum to its cost-to-go.
    ///
    /// # Errors
    /// [`ParamError::GroupLayout`] unless the plant has `G` vehicles of `NUV` controls
    /// (`G NUV = NU`), [`ParamError::NotBlockDiagonal`] when `Sigma_u` couples two vehicles.
    #[allow(clippy::too_many_arguments)]
    pub fn sample_group_cost_to_go<
        const NX: usize,
        const NXV: usize,
        const NUV: usize,
        const G: usize,
    >(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        first: u32,
        rows: &mut [[[f32; N]; G]],
    ) -> Result<(), ParamError>
    where
        P: TeamPlant<NX, NU, NXV, NUV> + Sync,
    {
        check_team::<P, f32, NX, NU, NXV, NUV, G>(config)?;
        self.ensure_scratch();
        let len = u32::try_from(rows.len()).unwrap_or(u32::MAX);
        let rows = rows.get_mut(..len as usize).unwrap_or_default();
        let ctx = self.ctx(config, x0, t0, plan, iteration, first, len);
        let (scratch, isa) = (&self.scratch, self.isa);
        let chunk = ctx.chunk as usize;
        self.workers.install(|| {
            rows.par_chunks_mut(chunk).enumerate().for_each(|(c, out)| {
                with_scratch(scratch, |s| {
                    if s.blocks.is_empty() {
                        s.blocks.push(Block {
                            du: [[[0.0; L]; NU]; N],
                            ctg: [[0.0; L]; N],
                        });
                    }
                    if let Some(block) = s.blocks.first_mut() {
                        shares_chunk::<P, NX, NU, NXV, NUV, G, N, L>(
                            isa,
                            &ctx,
                            c * chunk,
                            out,
                            block,
                        );
                    }
                });
            });
        });
        Ok(())
    }

    /// One iteration of the update per vehicle ([`mppi_core::update::groups`]): the rollouts'
    /// shares ([`sample_group_cost_to_go`](Self::sample_group_cost_to_go)), each vehicle's
    /// temperature ([`group_temperatures`]: its own fit under an adaptive temperature), and the
    /// update from each vehicle's own costs on its own channels. One rollout pass.
    ///
    /// # Errors
    /// As [`sample_group_cost_to_go`](Self::sample_group_cost_to_go).
    #[allow(clippy::too_many_arguments)]
    pub fn improve_groups<const NX: usize, const NXV: usize, const NUV: usize, const G: usize>(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &mut Plan<f32, NU, N>,
        iteration: u64,
        buffers: &mut GroupBuffers<N, G>,
    ) -> Result<UpdateStatus<f32>, ParamError>
    where
        P: TeamPlant<NX, NU, NXV, NUV> + Sync,
    {
        buffers.resize(config.rollouts() as usize);
        self.sample_group_cost_to_go::<NX, NXV, NUV, G>(
            config,
            x0,
            t0,
            plan,
            iteration,
            0,
            &mut buffers.rows,
        )?;
        Ok(buffers.update::<NU, NUV>(&self.workers, config, plan, iteration))
    }
}

/// One chunk's shares, on the engine's instruction set and colouring.
fn shares_chunk<
    P,
    const NX: usize,
    const NU: usize,
    const NXV: usize,
    const NUV: usize,
    const G: usize,
    const N: usize,
    const L: usize,
>(
    isa: Isa,
    ctx: &Ctx<'_, PlantModel<P>, NX, NU, N>,
    start: usize,
    rows: &mut [[[f32; N]; G]],
    block: &mut Block<NU, N, L>,
) where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    if ctx.prep.corr == 0.0 {
        shares_as::<P, White, NX, NU, NXV, NUV, G, N, L>(isa, ctx, start, rows, block);
    } else {
        shares_as::<P, Colour<NU, L>, NX, NU, NXV, NUV, G, N, L>(isa, ctx, start, rows, block);
    }
}

#[allow(clippy::too_many_arguments)]
fn shares_as<
    P,
    C: Colouring<NU, L>,
    const NX: usize,
    const NU: usize,
    const NXV: usize,
    const NUV: usize,
    const G: usize,
    const N: usize,
    const L: usize,
>(
    isa: Isa,
    ctx: &Ctx<'_, PlantModel<P>, NX, NU, N>,
    start: usize,
    rows: &mut [[[f32; N]; G]],
    block: &mut Block<NU, N, L>,
) where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    match isa {
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Isa::Avx2 => {
            // SAFETY: an engine only holds `Isa::Avx2` once AVX2 and FMA were detected.
            #[allow(unsafe_code)]
            unsafe {
                shares_avx2::<P, C, NX, NU, NXV, NUV, G, N, L>(ctx, start, rows, block)
            }
        }
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        Isa::Avx512 => {
            // SAFETY: `Isa::Avx512` is only held once AVX-512 F/VL/DQ/BW, AVX2 and FMA were
            // detected.
            #[allow(unsafe_code)]
            unsafe {
                shares_avx512::<P, C, NX, NU, NXV, NUV, G, N, L>(ctx, start, rows, block)
            }
        }
        _ => shares_impl::<P, BaselineArith, C, NX, NU, NXV, NUV, G, N, L>(ctx, start, rows, block),
    }
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
fn shares_avx512<
    P,
    C: Colouring<NU, L>,
    const NX: usize,
    const NU: usize,
    const NXV: usize,
    const NUV: usize,
    const G: usize,
    const N: usize,
    const L: usize,
>(
    ctx: &Ctx<'_, PlantModel<P>, NX, NU, N>,
    start: usize,
    rows: &mut [[[f32; N]; G]],
    block: &mut Block<NU, N, L>,
) where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    shares_impl::<P, Fused, C, NX, NU, NXV, NUV, G, N, L>(ctx, start, rows, block)
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
#[target_feature(enable = "avx2,fma")]
fn shares_avx2<
    P,
    C: Colouring<NU, L>,
    const NX: usize,
    const NU: usize,
    const NXV: usize,
    const NUV: usize,
    const G: usize,
    const N: usize,
    const L: usize,
>(
    ctx: &Ctx<'_, PlantModel<P>, NX, NU, N>,
    start: usize,
    rows: &mut [[[f32; N]; G]],
    block: &mut Block<NU, N, L>,
) where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    shares_impl::<P, Fused, C, NX, NU, NXV, NUV, G, N, L>(ctx, start, rows, block)
}

/// Every block of one chunk: the joint rollout loop with the shares recorded.
#[inline(always)]
fn shares_impl<
    P,
    A: Arith,
    C: Colouring<NU, L>,
    const NX: usize,
    const NU: usize,
    const NXV: usize,
    const NUV: usize,
    const G: usize,
    const N: usize,
    const L: usize,
>(
    ctx: &Ctx<'_, PlantModel<P>, NX, NU, N>,
    start: usize,
    rows: &mut [[[f32; N]; G]],
    block: &mut Block<NU, N, L>,
) where
    P: TeamPlant<NX, NU, NXV, NUV> + Sync,
{
    for (b, out) in rows.chunks_mut(L).enumerate() {
        let k0 = ctx.first.wrapping_add((start + b * L) as u32);
        let mut shares = Shares::<P, G, NXV, NUV, NU, N, L>::new(&ctx.model.0);
        simulate_recorded::<PlantModel<P>, A, C, _, NX, NU, N, L>(ctx, k0, block, &mut shares);
        shares.write(out);
    }
}
