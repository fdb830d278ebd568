//! The offload link's faults, in-process: the firmware's client (`mppi_firmware::client`) against
//! the host's server (`mppi_host_gpu::offload`) over a simulated byte link. Each fault is a
//! test: a bad CRC, a corrupted header or length, reordered chunks, a repeated-index, empty or
//! NaN top-n, a wrong response kind, a late or stale answer, no answer, a host that dies, and a
//! host that sends garbage forever. The same faults run end to end under QEMU in
//! `scripts/firmware-ci.sh`. Sessions, configuration and the MAC: `link_sessions.rs`.

mod link_sim;

use link_sim::{Fault, K, SimLink, Ticks, client_config, run, server, updated};
use mppi_core::link::{self, Message, ResponseMode};
use mppi_firmware::client::{Link, OffloadClient, Outcome};
use mppi_firmware::scenario::{self, CartPoleMppi, HORIZON};

#[test]
fn clean_link_updates_every_period_in_both_modes() {
    for mode in [ResponseMode::AllCosts, ResponseMode::TopN(16)] {
        let r = run(mode, 5, |_| Fault::None, |_| true);
        assert!(r.outcomes.iter().all(updated));
        let s = r.client.stats();
        assert_eq!(
            (s.requests, s.updates, s.bad_crc, s.stale, s.timeouts),
            (5, 5, 0, 0, 0)
        );
    }
}

/// Three all-costs iterations with no skipping budget against the core's reference engine on
/// `params`: the plans must be identical.
fn offloaded_plans_equal_the_reference_engine(params: mppi_core::MppiParams<f32, 1>, why: &str) {
    let mut mppi = CartPoleMppi::new(params).unwrap();
    let mut reference = CartPoleMppi::new(params).unwrap();
    let mut link = SimLink::new(link_sim::server_for(params), |_| Fault::None, |_| true);
    let config = mppi_firmware::client::ClientConfig {
        mass_budget: 0.0,
        ..link_sim::client_config(ResponseMode::AllCosts, 1000, None)
    };
    let mut client = OffloadClient::<1024>::new(config, &mppi).unwrap();
    let mut engine = mppi_core::ReferenceEngine::<_, _, f32, 1, HORIZON>::new(
        scenario::model(),
        scenario::cost(),
    );
    let x = nalgebra::SVector::<f32, 4>::new(0.0, 0.3, 0.1, 0.0);
    for _ in 0..3 {
        let out = client
            .iterate(&mut mppi, &x, 0.0, &mut link, &mut Ticks(0))
            .unwrap();
        assert!(updated(&out));
        let Ok(_) = reference.improve(&mut engine, &x, 0.0);
        assert_eq!(mppi.plan(), reference.plan(), "{why}");
        mppi.advance();
        reference.advance();
    }
}

/// The scenario's parameters with 100x the control noise, so that the rollouts' costs spread
/// well beyond `40 lambda` (with its tiny noise they lie within it).
fn spread(mut params: mppi_core::MppiParams<f32, 1>) -> mppi_core::MppiParams<f32, 1> {
    params.noise_cov *= 1e4;
    params
}

#[test]
fn offloaded_update_equals_the_reference_engine() {
    // All costs with no skipping budget: the same update as the core's reference engine.
    offloaded_plans_equal_the_reference_engine(
        scenario::params(128, 4),
        "the same costs, noise and order",
    );
}

#[test]
fn an_adaptive_temperature_is_fitted_to_the_offloaded_costs_like_the_reference_engine() {
    // The MCU has all K costs in all-costs mode, so it fits the iteration's temperature to them
    // (`temper`) before it feeds any: the same update as the core's reference engine, which
    // fits it to the same costs. The host needs no change (the temperature is not in the
    // configuration hash: the costs do not depend on it).
    use mppi_core::update::{EssTarget, Temperature};
    let mut params = spread(scenario::params(128, 4));
    params.temperature = Temperature::Adaptive(EssTarget::Fraction(0.1));
    offloaded_plans_equal_the_reference_engine(params, "the same temperature fit");
}

#[test]
fn a_fixed_temperature_apart_from_lambda_weighs_the_offloaded_costs_at_it() {
    use mppi_core::update::Temperature;
    // A temperature that averages (the scenario's lambda = 1e-4 picks one rollout): at lambda's
    // cutoff the client would feed only the best rollouts.
    let mut params = spread(scenario::params(128, 4));
    params.temperature = Temperature::Fixed(1.0);
    offloaded_plans_equal_the_reference_engine(params, "the configured temperature");
}

#[test]
fn a_bad_crc_is_dropped_and_counted() {
    let every_third = |n| {
        if n % 3 == 0 {
            Fault::CorruptCrc
        } else {
            Fault::None
        }
    };
    let r = run(ResponseMode::TopN(16), 6, every_third, |_| true);
    let s = r.client.stats();
    assert_eq!(s.bad_crc, 2);
    // The only answer frame of those periods was lost: they time out, the rest update.
    assert_eq!(s.timeouts, 2);
    assert_eq!(s.updates, 4);
    // All costs: a corrupted chunk loses the period too, and the rest still decodes.
    let second = |n| {
        if n == 2 {
            Fault::CorruptCrc
        } else {
            Fault::None
        }
    };
    let r = run(ResponseMode::AllCosts, 4, second, |_| true);
    assert_eq!(
        (r.client.stats().bad_crc, r.client.stats().timeouts),
        (1, 1)
    );
    assert!(updated(&r.outcomes[2]) && updated(&r.outcomes[3]));
}

#[test]
fn a_corrupted_length_does_not_swallow_the_answer_behind_it() {
    // Before every second answer, the previous one arrives with a length bit flipped: its
    // claimed span covers the real answer, which must still be read.
    let r = run(
        ResponseMode::TopN(16),
        6,
        |n| {
            if n % 2 == 0 {
                Fault::StaleWithBadLength
            } else {
                Fault::None
            }
        },
        |_| true,
    );
    let s = r.client.stats();
    assert_eq!((s.updates, s.timeouts), (6, 0), "{s:?}");
    // Each corrupted copy is counted once: as a bad CRC when the span filled up, or as a
    // truncated frame when the answer's deadline came first.
    assert_eq!(s.bad_crc + s.bad_frames, 3, "{s:?}");
}

#[test]
fn reordered_chunks_give_the_same_update() {
    let inorder = run(ResponseMode::AllCosts, 3, |_| Fault::None, |_| true);
    let reversed = run(
        ResponseMode::AllCosts,
        3,
        |_| Fault::ReverseChunks,
        |_| true,
    );
    assert!(reversed.outcomes.iter().all(updated));
    assert_eq!(inorder.mppi.plan(), reversed.mppi.plan());
    assert_eq!(reversed.client.stats().bad_frames, 0);
}

#[test]
fn a_top_n_with_repeated_indices_no_pairs_or_nan_mass_is_refused_and_counted() {
    for fault in [Fault::RepeatedTopIndex, Fault::EmptyTop, Fault::NanMass] {
        let r = run(ResponseMode::TopN(16), 1, move_fault(fault), |_| true);
        let s = r.client.stats();
        assert_eq!(
            (s.updates, s.bad_frames, s.timeouts),
            (0, 1, 1),
            "{fault:?}: refused, counted, never an update"
        );
        assert_eq!(r.outcomes[0], Outcome::TimedOut);
    }
}

/// A fault for request 1 only (closures passed as `fn` cannot capture).
fn move_fault(f: Fault) -> fn(u32) -> Fault {
    match f {
        Fault::RepeatedTopIndex => |_| Fault::RepeatedTopIndex,
        Fault::EmptyTop => |_| Fault::EmptyTop,
        Fault::NanMass => |_| Fault::NanMass,
        _ => |_| Fault::None,
    }
}

#[test]
fn a_wrong_response_kind_is_counted_and_not_used() {
    let r = run(ResponseMode::TopN(16), 2, |_| Fault::WrongKind, |_| true);
    let s = r.client.stats();
    assert_eq!((s.updates, s.bad_frames, s.timeouts), (0, 2, 2));
}

#[test]
fn a_stale_answer_is_ignored() {
    // Before every second answer, the previous period's answer arrives again.
    let r = run(
        ResponseMode::TopN(16),
        6,
        |n| {
            if n % 2 == 0 {
                Fault::StaleFirst
            } else {
                Fault::None
            }
        },
        |_| true,
    );
    let s = r.client.stats();
    assert_eq!(s.stale, 3);
    assert_eq!((s.updates, s.timeouts), (6, 0));
}

#[test]
fn a_late_answer_times_out_then_is_ignored_as_stale() {
    // Period 2's answer is dropped (late): timeout; a late copy of it then arrives before
    // period 3's answer (StaleFirst resends the previous answer) and is ignored.
    let r = run(
        ResponseMode::TopN(16),
        4,
        |n| match n {
            2 => Fault::Drop,
            3 => Fault::StaleFirst,
            _ => Fault::None,
        },
        |_| true,
    );
    let s = r.client.stats();
    assert_eq!((s.timeouts, s.stale, s.updates), (1, 1, 3));
    assert_eq!(r.outcomes[1], Outcome::TimedOut);
}

#[test]
fn no_answer_in_time_leaves_the_plan_for_the_shift() {
    let k = 64;
    let mut mppi = CartPoleMppi::new(scenario::params(k, 2)).unwrap();
    let before = *mppi.plan();
    let mut link = SimLink::new(server(k, 2), |_| Fault::Drop, |_| true);
    let config = client_config(ResponseMode::AllCosts, 50, None);
    let mut client = OffloadClient::<1024>::new(config, &mppi).unwrap();
    let out = client
        .iterate(&mut mppi, &scenario::start(), 0.0, &mut link, &mut Ticks(0))
        .unwrap();
    assert_eq!(out, Outcome::TimedOut);
    assert_eq!(mppi.plan(), &before, "no answer: the plan is untouched");
    let mut shifted = before;
    shifted.shift(mppi.config().params().u_init);
    mppi.advance();
    assert_eq!(mppi.plan(), &shifted, "then the shifted plan is executed");
}

#[test]
fn a_host_that_dies_and_restarts_is_survived() {
    // The host is down for requests 4..=8.
    let r = run(
        ResponseMode::TopN(16),
        12,
        |_| Fault::None,
        |n| !(4..=8).contains(&n),
    );
    let s = r.client.stats();
    assert_eq!(s.timeouts, 5);
    assert_eq!(s.updates, 7);
    assert!(
        r.outcomes[8..].iter().all(updated),
        "updates resume after the restart"
    );
    assert!(r.mppi.plan().iter().all(|u| u[0].is_finite()));
}

/// A host that never stops sending: noise full of magic bytes, headers with big lengths, and
/// valid frames for other requests.
struct Garbage {
    state: u64,
    frame: Vec<u8>,
    pos: usize,
}

impl Link for Garbage {
    fn send(&mut self, _bytes: &[u8]) {}
    fn recv(&mut self) -> Option<u8> {
        if self.pos < self.frame.len() {
            self.pos += 1;
            return Some(self.frame[self.pos - 1]);
        }
        self.state = self
            .state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let r = (self.state >> 33) as u32;
        if r.is_multiple_of(97) {
            self.pos = 0; // a valid answer to a request never sent
        }
        Some(match r % 5 {
            0 => 0xA5,
            1 => 0x5A,
            2 => link::VERSION,
            _ => (r >> 8) as u8,
        })
    }
}

#[test]
fn a_host_sending_garbage_forever_costs_only_timeouts() {
    let mut mppi = CartPoleMppi::new(scenario::params(K, 3)).unwrap();
    let before = *mppi.plan();
    let pairs = [(1u32, 1.0f32)];
    let t = link::TopN::new(0, K as u32, 0, 0.0, 1.0, &pairs).unwrap();
    let mut buf = [0u8; link::MAX_FRAME];
    let n = link::encode(link_sim::SESSION, 999, &Message::Top(t), &mut buf).unwrap();
    let mut garbage = Garbage {
        state: 1,
        frame: buf[..n].to_vec(),
        pos: n,
    };
    let config = client_config(ResponseMode::TopN(16), 5_000, None);
    let mut client = OffloadClient::<1024>::new(config, &mppi).unwrap();
    let mut clock = Ticks(0);
    for period in 0..20u64 {
        let start = clock.0;
        let out = client
            .iterate(&mut mppi, &scenario::start(), 0.0, &mut garbage, &mut clock)
            .unwrap();
        assert_eq!(out, Outcome::TimedOut, "period {period}");
        assert!(clock.0 - start <= 5_000 + 10, "the deadline holds");
    }
    assert_eq!(mppi.plan(), &before, "garbage never changes the plan");
    let s = client.stats();
    assert_eq!((s.timeouts, s.updates), (20, 0));
    assert!(
        s.stale > 0,
        "valid frames for other requests are counted as stale"
    );
    assert!(client.skipped_bytes() > 10_000);
}

#[test]
fn garbage_before_an_answer_is_skipped_and_bad_headers_counted() {
    let mut rx = link::Receiver::new();
    let mut seen = 0;
    for b in [0x00u8, 0xA5, 0x5A, 0x09, 0xFF, 0xA5].into_iter() {
        rx.push(b);
        while let Some(ev) = rx.poll() {
            let _ = ev;
            seen += 1;
        }
    }
    // A header with a bad version is not a frame: no event, only skipped bytes.
    assert_eq!(seen, 0);
    assert!(rx.skipped() >= 1);
    assert_eq!(rx.bad_headers(), 1);
}
