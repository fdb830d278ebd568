//! The offload host's request handling (`OffloadServer::respond`, what `serve` does per frame)
//! fed arbitrary requests and raw bytes: any `K`, mode, lengths, hash, session and sequence
//! number, unkeyed or keyed. Asserts: no panic; no request runs more than the bound's rollouts;
//! every byte the host sends decodes as answers or refusals (never a request) for the session
//! and sequence number of the frame that caused them; a refusal is counted.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use mppi_core::{MppiParams, ReferenceEngine};
use mppi_core::link::{self, Key, MAX_FRAME, Message, Receiver, Request, ResponseMode};
use mppi_host_gpu::offload::{OffloadServer, ServeSummary};
use mppi_sim::costs::cartpole::CartPoleCost;
use mppi_sim::models::cartpole::CartPoleVelocity;

const N: usize = 4;
const MAX_K: u32 = 64;

#[derive(Arbitrary, Debug)]
enum Op {
    Request {
        session: u32,
        seq: u32,
        rollouts: u32,
        top: Option<u16>,
        right_hash: bool,
        state: Vec<f32>,
        plan: Vec<f32>,
        tagged: bool,
    },
    Bytes(Vec<u8>),
}

#[derive(Arbitrary, Debug)]
struct Input {
    keyed: bool,
    ops: Vec<Op>,
}

fuzz_target!(|i: Input| {
    let key = Key::new([9; link::KEY_LEN]);
    let params = MppiParams::<f32, 1>::isotropic(1.0, 1.0, 0.05, 16, 0.5);
    let engine = ReferenceEngine::<_, _, f32, 1, N>::new(
        CartPoleVelocity::<f32>::default(),
        CartPoleCost::<f32>::default(),
    );
    let server = OffloadServer::<_, 4, 1, N>::new(engine, params)
    .expect("valid parameters")
    .with_max_rollouts(MAX_K);
    let mut server = if i.keyed {
        server.with_key(key)
    } else {
        server
    };
    let mut rx = if i.keyed {
        Receiver::keyed(key)
    } else {
        Receiver::new()
    };
    let mut summary = ServeSummary::default();
    for op in i.ops.iter().take(16) {
        let bytes = match op {
            Op::Bytes(b) => b.clone(),
            Op::Request {
                session,
                seq,
                rollouts,
                top,
                right_hash,
                state,
                plan,
                tagged,
            } => {
                let mode = top.map_or(ResponseMode::AllCosts, ResponseMode::TopN);
                let Ok(mut r) = Request::new(0, 1, *rollouts, mode, 0.0, state, plan) else {
                    continue;
                };
                r.config_hash = match (*right_hash, server.config_hash(*rollouts)) {
                    (true, Ok(h)) => h,
                    _ => 0,
                };
                let mut buf = [0u8; MAX_FRAME];
                let m = Message::Request(r);
                let n = if *tagged {
                    link::encode_keyed(*session, *seq, &m, &key, &mut buf)
                } else {
                    link::encode(*session, *seq, &m, &mut buf)
                };
                match n {
                    Ok(n) => buf[..n].to_vec(),
                    Err(_) => continue,
                }
            }
        };
        for b in bytes {
            rx.push(b);
            while let Some(ev) = rx.poll() {
                let origin = ev.as_ref().ok().map(|f| (f.session, f.seq));
                let refused = summary.refused;
                let Some(out) = server.respond(ev.copied(), &mut summary) else {
                    continue;
                };
                let mut rest = &out[..];
                while !rest.is_empty() {
                    let (f, used) = link::decode(rest).expect("the host sends valid frames");
                    assert!(!matches!(f.message, Message::Request(_)));
                    assert_eq!(f.tagged, i.keyed);
                    if let Some(o) = origin {
                        assert_eq!((f.session, f.seq), o);
                    }
                    match f.message {
                        Message::Refused(_) => assert_eq!(summary.refused, refused + 1),
                        Message::Costs(c) => assert!(c.rollouts <= MAX_K),
                        Message::Top(t) => assert!(t.rollouts <= MAX_K),
                        Message::Request(_) => {}
                    }
                    rest = &rest[used..];
                }
            }
        }
    }
});
