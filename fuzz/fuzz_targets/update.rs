//! The streaming update fed arbitrary costs (NaN, +-inf, huge, subnormal) and perturbations.
//! Asserts: no panic; the plan stays finite and inside its bounds; a degenerate status leaves
//! the plan unchanged; the status is consistent with the costs.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use mppi_core::update::Accumulator;
use mppi_core::{MppiParams, Plan, Weighting};
use nalgebra::SVector;

const N: usize = 6;
const NU: usize = 2;

#[derive(Arbitrary, Debug)]
struct Input {
    lambda: f32,
    cost_to_go: bool,
    plan: [[f32; NU]; N],
    rollouts: Vec<([f32; N], [[f32; NU]; N])>,
}

fuzz_target!(|input: Input| {
    let mut p = MppiParams::<f32, NU>::isotropic(input.lambda, 2.0, 0.05, 1, 1.0);
    p.u_min = SVector::<f32, NU>::new(-1.0, -2.0);
    p.u_max = SVector::<f32, NU>::new(1.0, 0.5);
    p.weighting = if input.cost_to_go { Weighting::CostToGo } else { Weighting::Total };
    let Ok(cfg) = p.validate(N) else { return };
    let start = Plan::<f32, NU, N>::from_steps(input.plan.map(|u| cfg.clamp(&SVector::from(u))));
    if start.iter().any(|u| u.iter().any(|v| !v.is_finite())) {
        return;
    }
    let mut acc = Accumulator::<f32, NU, N>::for_config(&cfg);
    let mut min_finite = f32::INFINITY;
    for (costs, dus) in &input.rollouts {
        let du = dus.map(SVector::from);
        if costs[0].is_finite() {
            min_finite = min_finite.min(costs[0]);
        }
        if input.cost_to_go {
            acc.add_cost_to_go(costs, du);
        } else {
            acc.add_total(costs[0], du);
        }
    }
    let mut plan = start;
    let st = acc.apply(&mut plan, &cfg);
    assert_eq!(st.rollouts as usize, input.rollouts.len());
    if st.degenerate {
        assert_eq!(plan, start, "a degenerate update changed the plan");
        assert_eq!(st.non_finite as usize, input.rollouts.len());
    } else {
        assert_eq!(st.min_cost, min_finite);
        assert!(st.effective_samples >= 1.0 - 1e-3, "ESS {}", st.effective_samples);
    }
    for u in plan.iter() {
        for ((v, lo), hi) in u.iter().zip(cfg.params().u_min.iter()).zip(cfg.params().u_max.iter()) {
            assert!(v.is_finite() && v >= lo && v <= hi, "plan entry {v} outside [{lo}, {hi}]");
        }
    }
});
