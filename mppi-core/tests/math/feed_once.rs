//! A rollout index fed twice is refused with a typed error and counted, never accumulated twice
//! (`Mppi::feed_total_once`, `Mppi::feed_cost_to_go_once`, `FeedSet`).

use mppi_core::nalgebra::SVector;
use mppi_core::{FeedError, FeedSet, Mppi, MppiParams, Weighting};

fn controller(weighting: Weighting) -> Mppi<f32, 2, 1, 4> {
    let mut p = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.1, 64, 0.5);
    p.u_min = SVector::<f32, 1>::new(-1.0);
    p.u_max = SVector::<f32, 1>::new(1.0);
    p.weighting = weighting;
    Mppi::new(p).unwrap()
}

#[test]
fn sixty_four_feeds_of_one_index_count_once() {
    let mut c = controller(Weighting::Total);
    let mut seen = FeedSet::<2>::new();
    let t = c.begin();
    assert_eq!(c.feed_total_once(&mut seen, t.iteration, 3, 1.0), Ok(()));
    for _ in 1..64 {
        assert_eq!(
            c.feed_total_once(&mut seen, t.iteration, 3, 1.0),
            Err(FeedError::Duplicate { index: 3 })
        );
    }
    assert_eq!(seen.duplicates(), 63);
    let st = c.pending_status();
    assert_eq!(st.rollouts, 1, "accumulated once");
    assert!(
        st.effective_samples <= 1.0 + 1e-6,
        "ESS {}",
        st.effective_samples
    );
}

#[test]
fn the_set_starts_afresh_with_each_iteration_and_cost_to_go_is_guarded_too() {
    let mut c = controller(Weighting::CostToGo);
    let mut seen = FeedSet::<2>::new();
    let t = c.begin();
    c.feed_cost_to_go_once(&mut seen, t.iteration, 63, &[1.0; 4])
        .unwrap();
    assert_eq!(
        c.feed_cost_to_go_once(&mut seen, t.iteration, 63, &[1.0; 4]),
        Err(FeedError::Duplicate { index: 63 })
    );
    c.finish();
    c.advance();
    let t = c.begin();
    assert_eq!(
        c.feed_cost_to_go_once(&mut seen, t.iteration, 63, &[1.0; 4]),
        Ok(()),
        "a new iteration"
    );
    // A wrong weighting or index is refused before the set is touched.
    assert_eq!(
        c.feed_total_once(&mut seen, t.iteration, 5, 1.0),
        Err(FeedError::WrongWeighting)
    );
    assert!(matches!(
        c.feed_cost_to_go_once(&mut seen, t.iteration, 64, &[1.0; 4]),
        Err(FeedError::RolloutIndex { .. })
    ));
    assert_eq!(seen.duplicates(), 1);
}

#[test]
fn a_set_smaller_than_k_is_refused() {
    let mut c = controller(Weighting::Total);
    let mut seen = FeedSet::<1>::new();
    let t = c.begin();
    assert_eq!(
        c.feed_total_once(&mut seen, t.iteration, 0, 1.0),
        Err(FeedError::FeedSetTooSmall {
            rollouts: 64,
            capacity: 32
        })
    );
    assert_eq!(c.pending_status().rollouts, 0);
}

#[test]
fn every_index_fed_once_is_taken_in_any_order() {
    for weighting in [Weighting::Total, Weighting::CostToGo] {
        let mut c = controller(weighting);
        let mut seen = FeedSet::<2>::new();
        let t = c.begin();
        // 64 distinct indices, across both words, in an order that is not sorted.
        for i in 0..64u32 {
            let k = (i * 37) % 64;
            let fed = match weighting {
                Weighting::Total => c.feed_total_once(&mut seen, t.iteration, k, k as f32),
                Weighting::CostToGo => {
                    c.feed_cost_to_go_once(&mut seen, t.iteration, k, &[k as f32; 4])
                }
            };
            assert_eq!(fed, Ok(()), "index {k}");
        }
        assert_eq!(seen.duplicates(), 0);
        assert_eq!(c.pending_status().rollouts, 64);
    }
}
