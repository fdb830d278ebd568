//! The batched engine's update: lane weights from the core's [`Weights::relative_with`], summed
//! lane-wise over a chunk's blocks into the core's [`Reduced`] form, which the chunk's
//! [`Accumulator`](mppi_core::Accumulator) takes through [`add_reduced`].
//!
//! Per slot the weights are taken against the chunk's minimum (two passes: the minima while
//! simulating, then the weights) with the core's exponent, clamp and cutoff
//! ([`Weights::relative_with`]) and the lane exponential, which is the core's bits on the unfused
//! baseline path and within an ulp of them with FMA; the sums add in lane order, then one
//! fixed-order horizontal sum per slot.
//!
//! [`add_reduced`]: mppi_core::Accumulator::add_reduced

use mppi_core::Weighting;
use mppi_core::nalgebra::SVector;
use mppi_core::update::{LogSumExp, Reduced, Weights};

use super::batch::Block;
use super::lanes::{self, Arith};

/// Makes every cost of `block` that takes no part `+inf` (lanes at or past `valid`, non-finite
/// costs, and every step of a rollout whose total is not finite, as in the core), lowers the
/// lane-wise minima `mins` of the slots the weighting reads, and returns how many of the
/// `valid` rollouts had a non-finite total.
#[inline(always)]
pub(super) fn mask_block<const NU: usize, const N: usize, const L: usize>(
    block: &mut Block<NU, N, L>,
    valid: usize,
    mins: &mut [[f32; L]],
) -> u32 {
    let mut total_ok = [false; L];
    let mut non_finite = 0u32;
    if let Some(first) = block.ctg.first() {
        for (l, (ok, c)) in total_ok.iter_mut().zip(first).enumerate() {
            *ok = l < valid && c.is_finite();
            non_finite += u32::from(l < valid && !c.is_finite());
        }
    }
    for (c, m) in block.ctg.iter_mut().zip(mins.iter_mut()) {
        for ((v, m), ok) in c.iter_mut().zip(m.iter_mut()).zip(&total_ok) {
            let keep = *ok && v.is_finite();
            *v = if keep { *v } else { f32::INFINITY };
            *m = if *v < *m { *v } else { *m };
        }
    }
    non_finite
}

/// The mean of the masked blocks' finite totals (step 0's cost-to-go; the mask made every other
/// `+inf`), taken against their minimum so that no sum of costs overflows first; `0` when none.
pub(super) fn mean_finite_total<const NU: usize, const N: usize, const L: usize>(
    blocks: &[Block<NU, N, L>],
) -> f32 {
    let totals = || blocks.iter().flat_map(|b| b.ctg.first()).flatten();
    let min = totals().fold(f32::INFINITY, |m, c| m.min(*c));
    let (sum, count) = totals()
        .filter(|c| c.is_finite())
        .fold((0.0f64, 0u32), |(s, n), c| (s + f64::from(*c - min), n + 1));
    if count == 0 {
        return 0.0;
    }
    (f64::from(min) + sum / f64::from(count)) as f32
}

/// The chunk's slots and weighted sums (see [`Reduced`]) from its blocks, whose lane-wise
/// minima per slot are `mins` (`first_min` for the totals).
#[inline(always)]
pub(super) fn reduce<A: Arith, const NU: usize, const N: usize, const L: usize>(
    weighting: Weighting,
    blocks: &[Block<NU, N, L>],
    mins: &[[f32; L]],
    first_min: &[f32; L],
    weights: &Weights<f32>,
    w: &mut Vec<(usize, [f32; L])>,
    r: &mut Reduced<f32, NU, N>,
) {
    match weighting {
        Weighting::Total => {
            w.clear();
            let any =
                weigh::<A, NU, N, L>(blocks, 0, first_min, weights, &mut r.total, |bi, _, wb| {
                    w.push((bi, *wb))
                });
            if any {
                for (i, a) in r.weighted.iter_mut().enumerate() {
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
            let per_slot = r
                .steps
                .iter_mut()
                .zip(r.weighted.iter_mut())
                .zip(mins.iter());
            for (i, ((slot, a), m)) in per_slot.enumerate() {
                // The weighted sums in the same pass as the weights: no weights stored.
                let mut acc = [[0.0f32; L]; NU];
                let any = weigh::<A, NU, N, L>(blocks, i, m, weights, slot, |_, b, wb| {
                    add_weighted::<A, NU, N, L>(&mut acc, b, wb, i)
                });
                if any {
                    store_sums(&acc, a);
                }
            }
            if let Some(s0) = r.steps.first() {
                r.total = *s0;
            }
        }
    }
}

/// Sets `slot` to the chunk's log-sum-exp state for the costs `ctg[i]` of every block (whose
/// lane-wise minimum is `lane_min`) and hands the lane weights [`Weights::relative_with`] (0 for
/// non-finite costs and beyond the cutoff) of each block that carries any to
/// `each(index, block, weights)`. Returns `false` (slot left empty) when no cost was finite.
#[inline(always)]
fn weigh<A: Arith, const NU: usize, const N: usize, const L: usize>(
    blocks: &[Block<NU, N, L>],
    i: usize,
    lane_min: &[f32; L],
    weights: &Weights<f32>,
    slot: &mut LogSumExp<f32>,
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
        let mut live = false;
        for v in c {
            live |= weights.exponent(*v, min) <= weights.cutoff();
        }
        // At small temperatures most blocks carry no weight at all: skip their `exp` and
        // their sums (adding zeros changes no bit).
        if !live {
            continue;
        }
        let mut wb = [0.0f32; L];
        // Costs were made `+inf` where not finite, and their weight is 0: no mask, so the loop
        // has no branch and vectorises. Beyond the cutoff the weight is exactly 0: such
        // weights change no f32 sum, and their squares and products would be subnormal, a
        // microcode assist per operation (a 3x slowdown measured on the diff-drive protocol).
        // The lane exponential fuses its multiply-adds where the path has FMA (within an ulp
        // of the core's; its unfused form is the core's bits).
        for (wl, v) in wb.iter_mut().zip(c) {
            *wl = weights.relative_with(*v, min, lanes::exp::<A>);
        }
        for ((s, q), wl) in sum.iter_mut().zip(sum_sq.iter_mut()).zip(&wb) {
            *s += *wl;
            *q = A::madd(*wl, *wl, *q);
        }
        each(bi, b, &wb);
    }
    *slot = LogSumExp::from_sums(min, lanes::sum(&sum), lanes::sum(&sum_sq));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::lanes::Unfused;
    use mppi_core::{Accumulator, Config, MppiParams};

    const L: usize = 8;
    const N: usize = 3;
    const NU: usize = 2;
    const K: usize = 21; // three blocks, the last one partial

    fn cfg(weighting: Weighting, lambda: f32) -> Config<f32, NU> {
        let mut p = MppiParams::<f32, NU>::isotropic(lambda, 2.0, 0.1, K, 1.0);
        p.weighting = weighting;
        p.validate(N).unwrap()
    }

    /// Cost-to-go and perturbations of rollout `k`: spread costs, a NaN total with finite later
    /// steps (k = 4), an infinite later step (k = 9), a NaN step-1 cost (k = 13).
    fn rollout(k: usize, spread: f32) -> ([f32; N], [SVector<f32, NU>; N]) {
        let f = k as f32;
        let mut ctg = [
            5.0 + spread * (f * 1.37).sin().abs(),
            2.0 + 0.25 * spread * (f * 0.71).cos().abs(),
            1.0 + 0.0125 * spread * f,
        ];
        match k {
            4 => ctg[0] = f32::NAN,
            9 => ctg[2] = f32::INFINITY,
            13 => ctg[1] = f32::NAN,
            _ => {}
        }
        let du = core::array::from_fn(|i| {
            SVector::<f32, NU>::new((f + i as f32).sin(), (0.3 * f).cos() - 0.5)
        });
        (ctg, du)
    }

    fn blocks(spread: f32) -> Vec<Block<NU, N, L>> {
        (0..K.div_ceil(L))
            .map(|b| {
                let mut block = Block {
                    du: [[[0.0; L]; NU]; N],
                    ctg: [[0.0; L]; N],
                };
                for l in 0..L {
                    // Lanes past K hold garbage, finite or not (the total of rollout K + 1 is
                    // NaN): the mask must drop them and count none as non-finite.
                    let k = b * L + l;
                    let (mut ctg, du) = rollout(k.min(K + 3), spread);
                    if k == K + 1 {
                        ctg[0] = f32::NAN;
                    }
                    for (i, (c, d)) in ctg.iter().zip(&du).enumerate() {
                        block.ctg[i][l] = *c;
                        for (j, dj) in d.iter().enumerate() {
                            block.du[i][j][l] = *dj;
                        }
                    }
                }
                block
            })
            .collect()
    }

    /// The core's accumulator fed one rollout at a time, and one fed the lane sums.
    fn both(weighting: Weighting, lambda: f32, spread: f32) -> [Accumulator<f32, NU, N>; 2] {
        let c = cfg(weighting, lambda);
        let mut core = Accumulator::for_config(&c);
        for k in 0..K {
            let (ctg, du) = rollout(k, spread);
            match weighting {
                Weighting::Total => core.add_total(ctg[0], du),
                Weighting::CostToGo => core.add_cost_to_go(&ctg, du),
            }
        }
        let mut bl = blocks(spread);
        let slots = if weighting == Weighting::Total { 1 } else { N };
        let mut mins = vec![[f32::INFINITY; L]; slots];
        let mut r = Reduced::<f32, NU, N>::empty();
        r.rollouts = K as u32;
        for (b, block) in bl.iter_mut().enumerate() {
            r.non_finite += mask_block(block, (K - b * L).min(L), &mut mins);
        }
        r.mean_cost = mean_finite_total(&bl);
        let weights = Weights::new(lambda);
        reduce::<Unfused, NU, N, L>(
            weighting,
            &bl,
            &mins,
            &mins[0],
            &weights,
            &mut vec![],
            &mut r,
        );
        let mut lanes = Accumulator::for_config(&c);
        lanes.add_reduced(&r);
        [core, lanes]
    }

    #[test]
    fn the_lane_sums_agree_with_the_core_fed_one_rollout_at_a_time() {
        for weighting in [Weighting::Total, Weighting::CostToGo] {
            for lambda in [0.3f32, 3.0, 30.0] {
                let [core, lanes] = both(weighting, lambda, 4.0);
                let (a, b) = (core.status(), lanes.status());
                assert_eq!(a.min_cost.to_bits(), b.min_cost.to_bits(), "{weighting:?}");
                let mean_err = (a.mean_cost - b.mean_cost).abs() / a.mean_cost.abs();
                assert!(mean_err < 1e-6, "{weighting:?}: mean {a:?} {b:?}");
                assert_eq!((a.rollouts, a.non_finite), (b.rollouts, b.non_finite));
                assert_eq!((a.rollouts, a.non_finite), (K as u32, 1));
                let rel = (a.effective_samples - b.effective_samples).abs() / a.effective_samples;
                assert!(rel < 1e-5, "{weighting:?} lambda {lambda}: ESS {a:?} {b:?}");
                for i in 0..N {
                    let (x, y) = (core.mean_perturbation(i), lanes.mean_perturbation(i));
                    let (x, y) = (x.unwrap(), y.unwrap());
                    assert!(
                        (x - y).norm() < 1e-5,
                        "{weighting:?} lambda {lambda} step {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_mask_drops_the_lanes_past_the_valid_ones_and_counts_only_theirs() {
        let (nan, inf) = (f32::NAN, f32::INFINITY);
        // Three valid lanes: totals 1, NaN, 3. Lane 3, the first past them, is finite in one
        // block and NaN in the other; the rest is garbage of both kinds.
        for first_invalid in [7.0f32, nan] {
            let mut block = Block::<NU, 2, L> {
                du: [[[0.0; L]; NU]; 2],
                ctg: [
                    [1.0, nan, 3.0, first_invalid, nan, 6.0, 7.0, inf],
                    [0.5, 0.25, nan, 2.0, 3.0, nan, 4.0, 5.0],
                ],
            };
            let mut mins = vec![[inf; L]; 2];
            let non_finite = mask_block(&mut block, 3, &mut mins);
            assert_eq!(
                non_finite, 1,
                "only lane 1's total ({first_invalid} past the end)"
            );
            // What is left is the valid lanes' finite costs; everything else is `+inf`.
            let kept = |row: &[f32; L]| row.map(|c| c.is_finite());
            let (t, f) = (true, false);
            assert_eq!(kept(&block.ctg[0]), [t, f, t, f, f, f, f, f], "totals");
            // Step 1: lane 1's rollout is dropped whole (its total), lane 2's cost is NaN.
            assert_eq!(kept(&block.ctg[1]), [t, f, f, f, f, f, f, f], "step 1");
            assert!(
                block
                    .ctg
                    .iter()
                    .flatten()
                    .all(|c| c.is_finite() || *c == inf)
            );
            assert_eq!(mins[0], [1.0, inf, 3.0, inf, inf, inf, inf, inf]);
            assert_eq!(mins[1], [0.5, inf, inf, inf, inf, inf, inf, inf]);
        }
    }

    #[test]
    fn the_lane_exponential_is_the_cores_unfused_and_within_an_ulp_fused() {
        let w = Weights::new(1.0f32);
        let mut worst = 0u32;
        for bits in (0x8000_0000u32..=(-w.cutoff()).to_bits()).step_by(101) {
            let x = -f32::from_bits(bits); // the exponent, in [0, cutoff]
            let core = w.relative(x, 0.0);
            let unfused = w.relative_with(x, 0.0, lanes::exp::<Unfused>);
            assert_eq!(unfused.to_bits(), core.to_bits(), "exponent {x}");
            let fused = w.relative_with(x, 0.0, lanes::exp::<crate::cpu::lanes::Fused>);
            worst = worst.max(fused.to_bits().abs_diff(core.to_bits()));
        }
        assert!(worst <= 1, "fused lanes differ by {worst} ulp");
    }

    #[test]
    fn one_rollout_carrying_the_weight_gives_the_cores_bits() {
        // lambda = 0.01 and every slot's costs at least 0.4 above its minimum: every weight but
        // the minimum's is beyond the cutoff, so no sum depends on the order of addition.
        for weighting in [Weighting::Total, Weighting::CostToGo] {
            let [core, lanes] = both(weighting, 0.01, 400.0);
            assert_eq!(core.status(), lanes.status(), "{weighting:?}");
            for i in 0..N {
                let (x, y) = (core.mean_perturbation(i), lanes.mean_perturbation(i));
                assert_eq!(
                    x.map(|v| v.map(f32::to_bits)),
                    y.map(|v| v.map(f32::to_bits))
                );
            }
        }
    }
}
