//! The offload link's faults, in-process: the firmware's client (`mppi_firmware::client`) against
//! the host's server (`mppi_host_gpu::offload`) over a simulated byte link. Each fault of the
//! issue is a test: a bad CRC is dropped and counted; a late or stale answer is ignored; no
//! answer in time leaves the plan to be shifted; a host that dies and comes back is survived.
//! The same faults run end to end under QEMU in `scripts/firmware-ci.sh`.

use std::collections::VecDeque;

use mppi_core::link::{self, Message, ResponseMode};
use mppi_firmware::client::{ClientConfig, Clock, Link, OffloadClient, Outcome};
use mppi_firmware::scenario::{self, CartPoleMppi, HORIZON};
use mppi_host_gpu::offload::OffloadServer;

type Server = OffloadServer<scenario::Model, scenario::SwingUp, 4, 1, HORIZON>;

/// What the simulated host does with each request (by request number from 1).
#[derive(Clone, Copy, PartialEq)]
enum Fault {
    None,
    CorruptCrc,
    StaleFirst,
    Drop,
}

/// A link whose far end is an in-process server; answers appear immediately (or never).
struct SimLink {
    server: Server,
    inbox: VecDeque<u8>,
    previous: Vec<u8>,
    requests: u32,
    fault: fn(u32) -> Fault,
    alive: fn(u32) -> bool,
}

impl Link for SimLink {
    fn send(&mut self, bytes: &[u8]) {
        self.requests += 1;
        let n = self.requests;
        if !(self.alive)(n) {
            return; // the host is down: the request is lost
        }
        let (frame, _) = link::decode(bytes).expect("the client sends valid frames");
        let Message::Request(req) = frame.message else {
            panic!("the client sends requests")
        };
        let mut answer = self.server.answer(frame.seq, &req).expect("answerable");
        let clean = answer.clone();
        match (self.fault)(n) {
            Fault::None => {}
            Fault::CorruptCrc => answer[link::HEADER_LEN + 5] ^= 0x01,
            Fault::StaleFirst => {
                let prev = std::mem::take(&mut self.previous);
                self.inbox.extend(prev);
            }
            Fault::Drop => answer.clear(),
        }
        self.inbox.extend(answer);
        self.previous = clean;
    }
    fn recv(&mut self) -> Option<u8> {
        self.inbox.pop_front()
    }
}

/// A clock that advances one tick per reading.
struct Ticks(u64);
impl Clock for Ticks {
    fn now(&mut self) -> u64 {
        self.0 += 1;
        self.0
    }
}

struct Run {
    outcomes: Vec<Outcome>,
    client: OffloadClient<1024>,
    mppi: CartPoleMppi,
}

fn run(mode: ResponseMode, steps: u32, fault: fn(u32) -> Fault, alive: fn(u32) -> bool) -> Run {
    let k = 256;
    let mut mppi = CartPoleMppi::new(scenario::params(k, 9)).unwrap();
    let server = Server::new(scenario::model(), scenario::cost(), scenario::params(k, 9)).unwrap();
    let mut link = SimLink {
        server,
        inbox: VecDeque::new(),
        previous: Vec::new(),
        requests: 0,
        fault,
        alive,
    };
    let config = ClientConfig {
        mode,
        timeout: 100_000,
        mass_budget: 1e-3,
    };
    let mut client = OffloadClient::<1024>::new(config, &mppi).unwrap();
    let mut clock = Ticks(0);
    let mut x = scenario::start();
    let mut outcomes = Vec::new();
    for step in 0..steps {
        let t = step as f32 * scenario::DT;
        let out = client
            .iterate(&mut mppi, &x, t, &mut link, &mut clock)
            .unwrap();
        outcomes.push(out);
        let u = mppi.advance();
        x = scenario::plant_step(&x, u[0], t);
    }
    Run {
        outcomes,
        client,
        mppi,
    }
}

fn updated(o: &Outcome) -> bool {
    matches!(o, Outcome::Updated { .. })
}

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

#[test]
fn offloaded_update_equals_the_reference_engine() {
    // All costs with no skipping budget: the same update as the core's reference engine.
    let k = 128;
    let params = scenario::params(k, 4);
    let mut mppi = CartPoleMppi::new(params).unwrap();
    let mut reference = CartPoleMppi::new(params).unwrap();
    let mut link = SimLink {
        server: Server::new(scenario::model(), scenario::cost(), params).unwrap(),
        inbox: VecDeque::new(),
        previous: Vec::new(),
        requests: 0,
        fault: |_| Fault::None,
        alive: |_| true,
    };
    let config = ClientConfig {
        mode: ResponseMode::AllCosts,
        timeout: 1000,
        mass_budget: 0.0,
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
        assert_eq!(
            mppi.plan(),
            reference.plan(),
            "the same costs, noise and order"
        );
        mppi.advance();
        reference.advance();
    }
}

#[test]
fn a_bad_crc_is_dropped_and_counted() {
    let r = run(
        ResponseMode::TopN(16),
        6,
        |n| {
            if n % 3 == 0 {
                Fault::CorruptCrc
            } else {
                Fault::None
            }
        },
        |_| true,
    );
    let s = r.client.stats();
    assert_eq!(s.bad_crc, 2);
    // The only answer frame of those periods was lost: they time out, the rest update.
    assert_eq!(s.timeouts, 2);
    assert_eq!(s.updates, 4);
    // All costs: a corrupted chunk loses the period too, and the rest still decodes.
    let r = run(
        ResponseMode::AllCosts,
        4,
        |n| {
            if n == 2 {
                Fault::CorruptCrc
            } else {
                Fault::None
            }
        },
        |_| true,
    );
    assert_eq!(
        (r.client.stats().bad_crc, r.client.stats().timeouts),
        (1, 1)
    );
    assert!(updated(&r.outcomes[2]) && updated(&r.outcomes[3]));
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
    let mut link = SimLink {
        server: Server::new(scenario::model(), scenario::cost(), scenario::params(k, 2)).unwrap(),
        inbox: VecDeque::new(),
        previous: Vec::new(),
        requests: 0,
        fault: |_| Fault::Drop,
        alive: |_| true,
    };
    let config = ClientConfig {
        mode: ResponseMode::AllCosts,
        timeout: 50,
        mass_budget: 1e-3,
    };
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

#[test]
fn garbage_before_an_answer_is_skipped() {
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
}
