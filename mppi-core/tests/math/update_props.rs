//! Invariants of the streaming importance-weighted update (Eq. 34).

use crate::common::*;
use mppi_core::update::{Accumulator, softmin_weights};
use mppi_core::{MppiParams, Plan, Weighting};
use nalgebra::SVector;
use proptest::prelude::*;

const N: usize = 4;
type V = SVector<f64, 1>;

/// Runs the accumulator over `(cost, du)` rollouts (one control channel) and returns the mean
/// perturbation of every step.
fn mean_total(costs: &[f64], dus: &[[f64; N]], lambda: f64) -> [f64; N] {
    let mut acc = Accumulator::<f64, 1, N>::new(Weighting::Total, lambda);
    for (c, du) in costs.iter().zip(dus) {
        acc.add_total(*c, du.map(V::new));
    }
    core::array::from_fn(|i| acc.mean_perturbation(i).map_or(f64::NAN, |v| v[0]))
}

fn rollouts(k: std::ops::Range<usize>) -> impl Strategy<Value = (Vec<f64>, Vec<[f64; N]>)> {
    k.prop_flat_map(|k| {
        (
            prop::collection::vec(-50.0f64..50.0, k),
            prop::collection::vec(prop::array::uniform4(-2.0f64..2.0), k),
        )
    })
}

fn close(a: &[f64; N], b: &[f64; N], tol: f64) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= tol * (1.0 + y.abs()))
}

proptest! {
    #![proptest_config(config())]

    /// The weights against the reference's softmin, element by element (sign and temperature),
    /// for `softmin_weights` and for the weights the streaming accumulator implies: rollout `k`
    /// feeds the unit perturbation of step `k`, so step `k`'s mean is `w_k`. Costs include
    /// non-finite ones.
    #[test]
    fn weights_match_the_reference(
        (mut costs, _) in rollouts(1..64), lambda in 0.01f64..100.0,
        bad in prop::collection::vec((any::<prop::sample::Index>(), 0u8..3), 0..3),
    ) {
        for (idx, kind) in bad {
            let b = idx.index(costs.len());
            costs[b] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][kind as usize];
        }
        let want = crate::reference::weights(&costs, lambda);
        let finite = costs.iter().filter(|c| c.is_finite()).count();
        let mut w = vec![0.0; costs.len()];
        prop_assert_eq!(softmin_weights(&costs, lambda, &mut w), finite);
        let mut acc = Accumulator::<f64, 1, 64>::new(Weighting::Total, lambda);
        for (k, c) in costs.iter().enumerate() {
            acc.add_total(*c, (0..64).map(|i| SVector::<f64, 1>::new(if i == k { 1.0 } else { 0.0 })));
        }
        let st = acc.status();
        prop_assert_eq!(st.degenerate, finite == 0);
        prop_assert_eq!(st.non_finite as usize, costs.len() - finite);
        for k in 0..costs.len() {
            let want_k = if finite == 0 { 0.0 } else { want[k] };
            prop_assert!((w[k] - want_k).abs() <= 1e-12, "softmin {k}: {} vs {want_k}", w[k]);
            if finite > 0 {
                let implied = acc.mean_perturbation(k).unwrap()[0];
                prop_assert!((implied - want_k).abs() <= 1e-12, "accumulator {k}: {implied} vs {want_k}");
            }
        }
        if finite > 0 {
            let ess = crate::reference::effective_samples(&want);
            prop_assert!((st.effective_samples - ess).abs() <= 1e-9 * costs.len() as f64);
            let min = costs.iter().copied().filter(|c| c.is_finite()).fold(f64::INFINITY, f64::min);
            prop_assert_eq!(st.min_cost, min);
        }
    }

    /// The cost-to-go weighting against the reference: step `i` of rollout `k` weighted by
    /// `softmin_k(S_{i,k})`, and the plan after `apply`, clamped.
    #[test]
    fn cost_to_go_update_matches_the_reference(
        (costs, dus) in rollouts(1..64), lambda in 0.01f64..100.0,
        tail in prop::collection::vec(prop::array::uniform4(-5.0f64..5.0), 64),
        start in prop::array::uniform4(-1.0f64..1.0), bound in 0.5f64..3.0,
    ) {
        let profiles: Vec<[f64; N]> = costs.iter().zip(&tail).map(|(c, t)| {
            let mut p = [*c; N];
            for i in 1..N { p[i] = p[i - 1] - t[i]; }
            p
        }).collect();
        let mut params = MppiParams::<f64, 1>::isotropic(lambda, 2.0, 0.1, costs.len(), 1.0);
        params.u_min = V::new(-bound);
        params.u_max = V::new(bound);
        let cfg = params.validate(N).unwrap();
        let mut acc = Accumulator::<f64, 1, N>::for_config(&cfg);
        for (p, du) in profiles.iter().zip(&dus) {
            acc.add_cost_to_go(p, du.map(V::new));
        }
        let mut plan = Plan::<f64, 1, N>::from_steps(start.map(V::new));
        acc.apply(&mut plan, &cfg);
        for i in 0..N {
            let at_i: Vec<f64> = profiles.iter().map(|p| p[i]).collect();
            let w = crate::reference::weights(&at_i, lambda);
            let mean: f64 = w.iter().zip(&dus).map(|(w, d)| w * d[i]).sum();
            let want = (start[i] + mean).clamp(-bound, bound);
            prop_assert!((plan.steps()[i][0] - want).abs() <= 1e-10, "step {i}: {} vs {want}", plan.steps()[i][0]);
        }
    }

    #[test]
    fn constant_cost_shift_changes_nothing((costs, dus) in rollouts(1..64), lambda in 0.01f64..100.0, shift in -1e3f64..1e3) {
        let shifted: Vec<f64> = costs.iter().map(|c| c + shift).collect();
        prop_assert!(close(&mean_total(&costs, &dus, lambda), &mean_total(&shifted, &dus, lambda), 1e-9));
    }

    #[test]
    fn scaling_costs_and_lambda_together_changes_nothing((costs, dus) in rollouts(1..64), lambda in 0.01f64..100.0, scale in 1e-3f64..1e3) {
        let scaled: Vec<f64> = costs.iter().map(|c| c * scale).collect();
        prop_assert!(close(&mean_total(&costs, &dus, lambda), &mean_total(&scaled, &dus, lambda * scale), 1e-9));
    }

    #[test]
    fn vanishing_lambda_selects_the_best_rollout((mut costs, dus) in rollouts(2..64), best in any::<prop::sample::Index>()) {
        let b = best.index(costs.len());
        let min_other = costs.iter().enumerate().filter(|(k, _)| *k != b).map(|(_, c)| *c).fold(f64::INFINITY, f64::min);
        costs[b] = min_other - 1.0;
        let got = mean_total(&costs, &dus, 1e-3);
        prop_assert!(close(&got, &dus[b], 1e-12), "{got:?} vs {:?}", dus[b]);
    }

    #[test]
    fn equal_costs_give_the_mean_perturbation((costs, dus) in rollouts(1..64), lambda in 1e-4f64..100.0) {
        let equal = vec![costs[0]; costs.len()];
        let mean: [f64; N] = core::array::from_fn(|i| dus.iter().map(|d| d[i]).sum::<f64>() / dus.len() as f64);
        prop_assert!(close(&mean_total(&equal, &dus, lambda), &mean, 1e-12));
    }

    #[test]
    fn rollout_order_does_not_matter((costs, dus) in rollouts(1..64), lambda in 0.01f64..100.0, seed in any::<u64>()) {
        let mut idx: Vec<usize> = (0..costs.len()).collect();
        // A seeded Fisher-Yates permutation.
        let mut s = seed;
        for i in (1..idx.len()).rev() {
            s = mppi_core::noise::splitmix64(s);
            idx.swap(i, (s % (i as u64 + 1)) as usize);
        }
        let pc: Vec<f64> = idx.iter().map(|&k| costs[k]).collect();
        let pd: Vec<[f64; N]> = idx.iter().map(|&k| dus[k]).collect();
        prop_assert!(close(&mean_total(&costs, &dus, lambda), &mean_total(&pc, &pd, lambda), 1e-10));
    }

    /// The one-pass f32 update against a two-pass f64 reference, for both weightings.
    #[test]
    fn streaming_f32_matches_two_pass_f64_reference(
        (costs, dus) in rollouts(1..64), lambda in 0.05f64..100.0,
        tail in prop::collection::vec(prop::array::uniform4(0.0f64..5.0), 64),
    ) {
        // Cost-to-go profiles: total cost, then decreasing by non-negative step costs.
        let ctg: Vec<[f64; N]> = costs.iter().zip(&tail).map(|(c, t)| {
            let mut p = [*c; N];
            for i in 1..N { p[i] = p[i - 1] - t[i]; }
            p
        }).collect();
        let mut acc_t = Accumulator::<f32, 1, N>::new(Weighting::Total, lambda as f32);
        let mut acc_c = Accumulator::<f32, 1, N>::new(Weighting::CostToGo, lambda as f32);
        for ((c, p), du) in costs.iter().zip(&ctg).zip(&dus) {
            let d = du.map(|v| SVector::<f32, 1>::new(v as f32));
            acc_t.add_total(*c as f32, d);
            acc_c.add_cost_to_go(&p.map(|v| v as f32), d);
        }
        for i in 0..N {
            let costs_i: Vec<f64> = ctg.iter().map(|p| p[i]).collect();
            let w_tot = softmin_ref(&costs, lambda);
            let w_ctg = softmin_ref(&costs_i, lambda);
            let want_t: f64 = w_tot.iter().zip(&dus).map(|(w, d)| w * d[i]).sum();
            let want_c: f64 = w_ctg.iter().zip(&dus).map(|(w, d)| w * d[i]).sum();
            let got_t = f64::from(acc_t.mean_perturbation(i).unwrap()[0]);
            let got_c = f64::from(acc_c.mean_perturbation(i).unwrap()[0]);
            // f32 costs up to 50 with lambda >= 0.05: exponent error <= ~50 * 6e-8 / 0.05.
            prop_assert!((got_t - want_t).abs() < 2e-4, "total step {i}: {got_t} vs {want_t}");
            prop_assert!((got_c - want_c).abs() < 2e-4, "ctg step {i}: {got_c} vs {want_c}");
        }
        let st = acc_t.status();
        let w = softmin_ref(&costs, lambda);
        let ess = 1.0 / w.iter().map(|v| v * v).sum::<f64>();
        prop_assert!((f64::from(st.effective_samples) - ess).abs() < 1e-3 * ess);
        prop_assert!(st.effective_samples >= 1.0 - 1e-5 && f64::from(st.effective_samples) <= costs.len() as f64 * (1.0 + 1e-5));
    }

    #[test]
    fn non_finite_costs_get_zero_weight((mut costs, dus) in rollouts(2..64), bad in any::<prop::sample::Index>(), kind in 0u8..3) {
        let b = bad.index(costs.len());
        let clean: Vec<f64> = costs.iter().enumerate().filter(|(k, _)| *k != b).map(|(_, c)| *c).collect();
        let clean_du: Vec<[f64; N]> = dus.iter().enumerate().filter(|(k, _)| *k != b).map(|(_, d)| *d).collect();
        costs[b] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][kind as usize];
        prop_assert!(close(&mean_total(&costs, &dus, 1.0), &mean_total(&clean, &clean_du, 1.0), 1e-12));
    }

    #[test]
    fn applied_plans_stay_within_bounds(
        (costs, dus) in rollouts(1..64), lo in -1.0f64..0.0, width in 0.0f64..2.0, start in prop::array::uniform4(0.0f64..1.0),
    ) {
        let mut p = MppiParams::<f64, 1>::isotropic(1.0, 10.0, 0.1, costs.len(), 1.0);
        p.u_min = V::new(lo);
        p.u_max = V::new(lo + width);
        p.u_init = V::new(lo);
        p.weighting = Weighting::Total;
        let cfg = p.validate(N).unwrap();
        let mut plan = Plan::<f64, 1, N>::from_steps(start.map(|s| V::new(lo + s * width)));
        let mut acc = Accumulator::<f64, 1, N>::for_config(&cfg);
        for (c, du) in costs.iter().zip(&dus) {
            // Clamped perturbations, as the sampler produces them.
            let d: [V; N] = core::array::from_fn(|i| cfg.clamp(&(plan.steps()[i] + V::new(du[i] * 3.0))) - plan.steps()[i]);
            acc.add_total(*c, d);
        }
        acc.apply(&mut plan, &cfg);
        for u in plan.iter() {
            prop_assert!(u[0] >= lo && u[0] <= lo + width, "{} outside [{lo}, {}]", u[0], lo + width);
        }
    }

    #[test]
    fn shift_moves_every_entry_and_appends_u_init(steps in prop::array::uniform8(-5.0f64..5.0), init in -5.0f64..5.0) {
        let mut plan = Plan::<f64, 1, 8>::from_steps(steps.map(V::new));
        let first = plan.shift(V::new(init));
        prop_assert_eq!(first[0], steps[0]);
        for i in 0..7 {
            prop_assert_eq!(plan.steps()[i][0], steps[i + 1]);
        }
        prop_assert_eq!(plan.steps()[7][0], init);
    }
}

proptest! {
    #![proptest_config(config())]

    /// Accumulating in chunks and merging them in order equals one pass over all rollouts
    /// (both weightings, f64, within rounding), and the status agrees.
    #[test]
    fn merged_chunks_equal_one_pass(
        (costs, dus) in rollouts(1..64), lambda in 0.01f64..100.0, chunk in 1usize..17,
        tail in prop::collection::vec(prop::array::uniform4(0.0f64..5.0), 64), ctg in any::<bool>(),
    ) {
        let weighting = if ctg { Weighting::CostToGo } else { Weighting::Total };
        let profiles: Vec<[f64; N]> = costs.iter().zip(&tail).map(|(c, t)| {
            let mut p = [*c; N];
            for i in 1..N { p[i] = p[i - 1] - t[i]; }
            p
        }).collect();
        let feed = |acc: &mut Accumulator<f64, 1, N>, k: usize| {
            let d = dus[k].map(V::new);
            match weighting {
                Weighting::Total => acc.add_total(costs[k], d),
                Weighting::CostToGo => acc.add_cost_to_go(&profiles[k], d),
            }
        };
        let mut whole = Accumulator::<f64, 1, N>::new(weighting, lambda);
        (0..costs.len()).for_each(|k| feed(&mut whole, k));
        let mut merged = Accumulator::<f64, 1, N>::new(weighting, lambda);
        for start in (0..costs.len()).step_by(chunk) {
            let mut part = Accumulator::<f64, 1, N>::new(weighting, lambda);
            (start..(start + chunk).min(costs.len())).for_each(|k| feed(&mut part, k));
            prop_assert!(merged.merge(&part));
        }
        for i in 0..N {
            let (a, b) = (whole.mean_perturbation(i).unwrap()[0], merged.mean_perturbation(i).unwrap()[0]);
            prop_assert!((a - b).abs() < 1e-10, "step {i}: {a} vs {b}");
        }
        let (sa, sb) = (whole.status(), merged.status());
        prop_assert_eq!(sa.min_cost, sb.min_cost);
        prop_assert!((sa.mean_cost - sb.mean_cost).abs() <= 1e-12 * (1.0 + sa.mean_cost.abs()));
        prop_assert_eq!(sa.rollouts, sb.rollouts);
        prop_assert!((sa.effective_samples - sb.effective_samples).abs() < 1e-9 * sa.effective_samples);
        // Different weighting or temperature: refused.
        prop_assert!(!merged.merge(&Accumulator::new(weighting, lambda * 2.0)));
    }
}

proptest! {
    #![proptest_config(config())]

    /// The status's mean cost is the arithmetic mean of the finite totals, non-finite ones left
    /// out, under both weightings, in f64 and streamed in f32 (whose running mean is within a
    /// few ulps per rollout of the f64 sum), and `+inf` when no total is finite.
    #[test]
    fn the_mean_cost_is_the_mean_of_the_finite_totals(
        (mut costs, dus) in rollouts(1..64), lambda in 0.01f64..100.0, shift in -1e4f64..1e4,
        bad in prop::collection::vec((any::<prop::sample::Index>(), 0u8..3), 0..4), ctg in any::<bool>(),
    ) {
        for c in costs.iter_mut() {
            *c += shift;
        }
        for (idx, kind) in bad {
            let b = idx.index(costs.len());
            costs[b] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][kind as usize];
        }
        let finite: Vec<f64> = costs.iter().copied().filter(|c| c.is_finite()).collect();
        let weighting = if ctg { Weighting::CostToGo } else { Weighting::Total };
        let mut acc = Accumulator::<f64, 1, N>::new(weighting, lambda);
        let mut acc32 = Accumulator::<f32, 1, N>::new(weighting, lambda as f32);
        for (c, du) in costs.iter().zip(&dus) {
            match weighting {
                Weighting::Total => acc.add_total(*c, du.map(V::new)),
                Weighting::CostToGo => acc.add_cost_to_go(&[*c; N], du.map(V::new)),
            }
            acc32.add_total(*c as f32, du.map(|d| SVector::<f32, 1>::new(d as f32)));
        }
        let (st, st32) = (acc.status(), acc32.status());
        if finite.is_empty() {
            prop_assert!(st.degenerate && st.mean_cost == f64::INFINITY);
            prop_assert!(st32.mean_cost == f32::INFINITY);
        } else {
            let want = finite.iter().sum::<f64>() / finite.len() as f64;
            let scale = 1.0 + finite.iter().map(|c| c.abs()).fold(0.0, f64::max);
            prop_assert!((st.mean_cost - want).abs() <= 1e-12 * scale, "{} vs {}", st.mean_cost, want);
            let tol = 4.0 * f64::from(f32::EPSILON) * scale * finite.len() as f64;
            prop_assert!((f64::from(st32.mean_cost) - want).abs() <= tol, "{} vs {}", st32.mean_cost, want);
        }
    }
}

/// Totals near `f32::MAX` whose sum overflows: the running mean stays finite and right.
#[test]
fn the_mean_cost_does_not_overflow_where_a_sum_would() {
    let big = f32::MAX * 0.75;
    let mut acc = Accumulator::<f32, 1, N>::new(Weighting::Total, 1.0);
    for c in [big, big, big * 0.5, big] {
        acc.add_total(c, [SVector::<f32, 1>::new(0.0); N]);
    }
    let want = (f64::from(big) * 3.5) / 4.0;
    let got = f64::from(acc.status().mean_cost);
    assert!((got - want).abs() <= 1e-6 * want, "{got} vs {want}");
}
