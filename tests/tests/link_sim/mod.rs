//! The simulated offload link shared by the link tests: the firmware's client against the
//! host's server in-process, with a fault per request.
#![allow(dead_code)]

use std::collections::VecDeque;

use mppi_core::ReferenceEngine;
use mppi_core::link::ResponseMode;
use mppi_core::link::{self, CRC_LEN, HEADER_LEN, Key, MAX_FRAME, Message};
use mppi_firmware::client::{ClientConfig, Clock, Link, OffloadClient, Outcome};
use mppi_firmware::scenario::{self, CartPoleMppi, HORIZON};
use mppi_host_gpu::offload::{OffloadServer, ServeSummary};

/// The host's server on the core's reference engine of the scenario's model.
pub type Server = OffloadServer<
    ReferenceEngine<scenario::Model, scenario::SwingUp, f32, 1, HORIZON>,
    4,
    1,
    HORIZON,
>;

/// What the simulated host does with each request (by request number from 1).
#[derive(Clone, Copy, PartialEq, Debug)]
pub enum Fault {
    None,
    /// A payload byte of the first answer frame flipped.
    CorruptCrc,
    /// The previous answer arrives again first.
    StaleFirst,
    /// The previous answer arrives again first, with a length bit flipped.
    StaleWithBadLength,
    /// No answer.
    Drop,
    /// Cost chunks in reverse order.
    ReverseChunks,
    /// A top-n answer whose indices are all the first one (CRC recomputed).
    RepeatedTopIndex,
    /// A top-n answer with its pairs cut out and the count 0 (CRC recomputed).
    EmptyTop,
    /// A top-n answer with a NaN dropped mass (CRC recomputed).
    NanMass,
    /// The request itself echoed back instead of an answer.
    WrongKind,
    /// A forged top-n (valid CRC, no key) for the current request first.
    Forged,
}

/// Rewrites the CRC of a frame (what a forger without the key can do).
pub fn recrc(f: &mut [u8]) {
    let n = f.len() - CRC_LEN;
    let crc = link::crc32(&f[..n]);
    f[n..].copy_from_slice(&crc.to_le_bytes());
}

/// A link whose far end is an in-process server; answers appear immediately (or never).
pub struct SimLink {
    pub server: Server,
    pub inbox: VecDeque<u8>,
    pub previous: Vec<u8>,
    pub requests: u32,
    pub fault: fn(u32) -> Fault,
    pub alive: fn(u32) -> bool,
    pub summary: ServeSummary,
}

impl SimLink {
    pub fn new(server: Server, fault: fn(u32) -> Fault, alive: fn(u32) -> bool) -> Self {
        Self {
            server,
            inbox: VecDeque::new(),
            previous: Vec::new(),
            requests: 0,
            fault,
            alive,
            summary: ServeSummary::default(),
        }
    }
}

/// Top-n payload offsets: dropped mass at 16, count at 24, pairs from 26.
const TOP_MASS: usize = HEADER_LEN + 16;
const TOP_COUNT: usize = HEADER_LEN + 24;
const TOP_PAIRS: usize = HEADER_LEN + 26;

impl Link for SimLink {
    fn send(&mut self, bytes: &[u8]) {
        self.requests += 1;
        let n = self.requests;
        if !(self.alive)(n) {
            return; // the host is down: the request is lost
        }
        let ev = link::decode(bytes);
        let (frame, _) = ev.expect("the client sends valid frames");
        let mut answer = self
            .server
            .respond(Ok(frame), &mut self.summary)
            .expect("a request gets an answer or a refusal");
        let clean = answer.clone();
        match (self.fault)(n) {
            Fault::None => {}
            Fault::CorruptCrc => answer[HEADER_LEN + 5] ^= 0x01,
            Fault::StaleFirst => self.inbox.extend(std::mem::take(&mut self.previous)),
            Fault::StaleWithBadLength => {
                let mut prev = std::mem::take(&mut self.previous);
                prev[13] ^= 0x01; // +256 bytes: the claimed span covers the real answer
                self.inbox.extend(prev);
            }
            Fault::Drop => answer.clear(),
            Fault::ReverseChunks => {
                let mut frames = Vec::new();
                let mut rest = &answer[..];
                while let Ok((_, used)) = link::decode(rest) {
                    frames.push(rest[..used].to_vec());
                    rest = &rest[used..];
                }
                answer = frames.into_iter().rev().flatten().collect();
            }
            Fault::RepeatedTopIndex => {
                let first = answer[TOP_PAIRS..TOP_PAIRS + 4].to_vec();
                let count = u16::from_le_bytes([answer[TOP_COUNT], answer[TOP_COUNT + 1]]);
                for i in 1..usize::from(count) {
                    answer[TOP_PAIRS + 8 * i..TOP_PAIRS + 8 * i + 4].copy_from_slice(&first);
                    // Same cost too, so that only the repetition is wrong.
                    let c = answer[TOP_PAIRS + 4..TOP_PAIRS + 8].to_vec();
                    answer[TOP_PAIRS + 8 * i + 4..TOP_PAIRS + 8 * i + 8].copy_from_slice(&c);
                }
                recrc(&mut answer);
            }
            Fault::EmptyTop => {
                let mut f = answer[..TOP_PAIRS].to_vec();
                f[TOP_COUNT..TOP_COUNT + 2].copy_from_slice(&0u16.to_le_bytes());
                f[12..14].copy_from_slice(&((TOP_PAIRS - HEADER_LEN) as u16).to_le_bytes());
                f.extend_from_slice(&[0; CRC_LEN]);
                recrc(&mut f);
                answer = f;
            }
            Fault::NanMass => {
                answer[TOP_MASS..TOP_MASS + 4].copy_from_slice(&f32::NAN.to_le_bytes());
                recrc(&mut answer);
            }
            Fault::WrongKind => answer = bytes.to_vec(),
            Fault::Forged => {
                // The real answer with every pair's cost zeroed: the forger picks the rollouts.
                // Untagged (no key), so a keyed client refuses it; an unkeyed one would not.
                let (f, _) = link::decode(&answer).expect("a top-n answer");
                let Message::Top(t) = f.message else {
                    panic!("top-n mode")
                };
                let pairs: Vec<(u32, f32)> = t.pairs().iter().map(|&(k, _)| (k, 0.0)).collect();
                let forged =
                    link::TopN::new(t.plan_version, t.rollouts, 0, 0.0, 0.0, &pairs).unwrap();
                let mut buf = [0u8; MAX_FRAME];
                let len = link::encode(f.session, f.seq, &Message::Top(forged), &mut buf).unwrap();
                self.inbox.extend(&buf[..len]);
            }
        }
        self.inbox.extend(answer);
        self.previous = clean;
    }
    fn recv(&mut self) -> Option<u8> {
        self.inbox.pop_front()
    }
}

/// A clock that advances one tick per reading.
pub struct Ticks(pub u64);
impl Clock for Ticks {
    fn now(&mut self) -> u64 {
        self.0 += 1;
        self.0
    }
}

pub const K: usize = 256;
pub const SESSION: u32 = 0x5E55_1011;

pub fn server(k: usize, seed: u64) -> Server {
    server_for(scenario::params(k, seed))
}

/// A host for the controller parameters `params` (which must hash like the client's).
pub fn server_for(params: mppi_core::MppiParams<f32, 1>) -> Server {
    Server::new(
        ReferenceEngine::new(scenario::model(), scenario::cost()),
        params,
    )
    .unwrap()
    .with_model_id(scenario::model_id())
}

pub fn client_config(mode: ResponseMode, timeout: u64, key: Option<Key>) -> ClientConfig {
    ClientConfig {
        session: SESSION,
        model: scenario::model_id(),
        key,
        ..ClientConfig::new(mode, timeout, 1e-3)
    }
}

pub struct Run {
    pub outcomes: Vec<Outcome>,
    pub client: OffloadClient<1024>,
    pub mppi: CartPoleMppi,
    pub link: SimLink,
}

pub fn run(mode: ResponseMode, steps: u32, fault: fn(u32) -> Fault, alive: fn(u32) -> bool) -> Run {
    run_on(
        SimLink::new(server(K, 9), fault, alive),
        client_config(mode, 100_000, None),
        steps,
    )
}

pub fn run_on(mut link: SimLink, config: ClientConfig, steps: u32) -> Run {
    let mut mppi = CartPoleMppi::new(scenario::params(K, 9)).unwrap();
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
        link,
    }
}

pub fn updated(o: &Outcome) -> bool {
    matches!(o, Outcome::Updated { .. })
}
