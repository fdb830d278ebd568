//! The controller's split API fed an arbitrary sequence of calls (stale iterations, out-of-range
//! indices, non-finite costs, plans). Asserts: no panic; refused feeds are typed errors; the plan
//! stays finite and inside its bounds; a degenerate finish leaves the plan unchanged.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use mppi_core::{Mppi, MppiParams, Plan, Weighting};
use nalgebra::SVector;

const N: usize = 5;

#[derive(Arbitrary, Debug)]
enum Call {
    Begin,
    FeedTotal { iteration_offset: i8, k: u32, cost: f32 },
    FeedProfile { iteration_offset: i8, k: u32, costs: [f32; N] },
    Finish,
    Advance,
    SetPlan([f32; N]),
    SetNu(f32),
}

#[derive(Arbitrary, Debug)]
struct Input {
    rollouts: u8,
    total: bool,
    calls: Vec<Call>,
}

fuzz_target!(|i: Input| {
    let mut p = MppiParams::<f32, 1>::isotropic(0.5, 4.0, 0.05, usize::from(i.rollouts), 0.3);
    p.u_min = SVector::<f32, 1>::new(-1.0);
    p.u_max = SVector::<f32, 1>::new(1.0);
    p.weighting = if i.total { Weighting::Total } else { Weighting::CostToGo };
    let Ok(mut c) = Mppi::<f32, 2, 1, N>::new(p) else {
        assert_eq!(i.rollouts, 0);
        return;
    };
    for call in i.calls {
        match call {
            Call::Begin => {
                c.begin();
            }
            Call::FeedTotal { iteration_offset, k, cost } => {
                let it = c.iteration().wrapping_add_signed(i64::from(iteration_offset));
                let ok = c.feed_total(it, k, cost).is_ok();
                assert!(!ok || (it == c.iteration() && k < u32::from(i.rollouts) && i.total));
            }
            Call::FeedProfile { iteration_offset, k, costs } => {
                let it = c.iteration().wrapping_add_signed(i64::from(iteration_offset));
                let ok = c.feed_cost_to_go(it, k, &costs).is_ok();
                assert!(!ok || (it == c.iteration() && k < u32::from(i.rollouts) && !i.total));
            }
            Call::Finish => {
                let before = *c.plan();
                let st = c.finish();
                if st.degenerate {
                    assert_eq!(*c.plan(), before);
                }
            }
            Call::Advance => {
                let u = c.advance();
                assert!(u[0].is_finite());
            }
            Call::SetPlan(v) => c.set_plan(Plan::from_steps(v.map(SVector::<f32, 1>::new))),
            Call::SetNu(nu) => {
                let _ = c.set_nu(nu);
            }
        }
        for u in c.plan().iter() {
            assert!(u[0].is_finite() && (-1.0..=1.0).contains(&u[0]), "plan entry {}", u[0]);
        }
    }
});
