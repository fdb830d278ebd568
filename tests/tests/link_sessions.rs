//! The offload link across restarts, configuration changes and hostile peers: the session
//! nonce, the configuration hash, the host's bounds and refusals, and the optional MAC.

mod link_sim;

use std::io::{self, Read, Write};

use link_sim::{Fault, K, SESSION, SimLink, Ticks, client_config, run_on, server, updated};
use mppi_core::link::{
    self, DecodeError, Key, MAX_FRAME, Message, Receiver, RefusalCode, Request, ResponseMode,
};
use mppi_firmware::client::{ClientConfig, OffloadClient, Outcome};
use mppi_firmware::scenario::{self, CartPoleMppi};
use mppi_host_gpu::offload::Faults;

const KEY: Key = Key::new([0x42; link::KEY_LEN]);

#[test]
fn an_answer_buffered_before_an_mcu_restart_never_matches_the_new_boot() {
    // Boot 1 sends its first request; the answer is still on the wire when the MCU resets.
    let mut link = SimLink::new(server(K, 9), |_| Fault::None, |_| true);
    let boot = |session| {
        let mppi = CartPoleMppi::new(scenario::params(K, 9)).unwrap();
        let config = ClientConfig {
            session,
            ..client_config(ResponseMode::TopN(16), 100_000, None)
        };
        let client = OffloadClient::<1024>::new(config, &mppi).unwrap();
        (mppi, client)
    };
    let (mut mppi1, mut client1) = boot(SESSION);
    let x1 = nalgebra::SVector::<f32, 4>::new(0.5, 2.0, 0.0, 0.0);
    client1
        .send_request(&mut mppi1, &x1, 0.0, &mut link)
        .unwrap();
    let buffered: Vec<u8> = link.inbox.drain(..).collect();
    // Boot 2: the same seed, iteration 0 and sequence number 1 again, another state.
    let (mut mppi2, mut client2) = boot(SESSION.wrapping_add(1));
    let (mut reference, _) = boot(SESSION.wrapping_add(1));
    let x2 = scenario::start();
    client2
        .send_request(&mut mppi2, &x2, 0.0, &mut link)
        .unwrap();
    let fresh: Vec<u8> = link.inbox.drain(..).collect();
    assert_eq!(client2.seq(), client1.seq(), "sequence numbers restart");
    let out = client2.receive(&buffered, &mut mppi2);
    assert_eq!(out, None, "the old boot's answer is not taken");
    assert_eq!(client2.stats().stale, 1);
    let out = client2.receive(&fresh, &mut mppi2);
    assert!(out.as_ref().is_some_and(updated));
    // The plan is the one from boot 2's own answer.
    let mut link2 = SimLink::new(server(K, 9), |_| Fault::None, |_| true);
    let mut client_ref = OffloadClient::<1024>::new(
        ClientConfig {
            session: SESSION.wrapping_add(1),
            ..client_config(ResponseMode::TopN(16), 100_000, None)
        },
        &reference,
    )
    .unwrap();
    client_ref
        .iterate(&mut reference, &x2, 0.0, &mut link2, &mut Ticks(0))
        .unwrap();
    assert_eq!(mppi2.plan(), reference.plan());
}

#[test]
fn a_runtime_set_nu_the_host_does_not_share_is_refused() {
    let mut link = SimLink::new(server(K, 9), |_| Fault::None, |_| true);
    let mut mppi = CartPoleMppi::new(scenario::params(K, 9)).unwrap();
    let config = client_config(ResponseMode::TopN(16), 100_000, None);
    let mut client = OffloadClient::<1024>::new(config, &mppi).unwrap();
    let x = scenario::start();
    let out = client
        .iterate(&mut mppi, &x, 0.0, &mut link, &mut Ticks(0))
        .unwrap();
    assert!(updated(&out));
    mppi.advance();
    mppi.set_nu(2.0 * scenario::NU_EXPLORE).unwrap();
    let before = *mppi.plan();
    let out = client
        .iterate(&mut mppi, &x, 0.0, &mut link, &mut Ticks(0))
        .unwrap();
    let expected = server(K, 9).config_hash(K as u32).unwrap();
    assert_eq!(
        out,
        Outcome::Refused {
            code: RefusalCode::ConfigMismatch,
            detail: expected
        }
    );
    assert_eq!(mppi.plan(), &before, "a refusal leaves the plan");
    assert_eq!((client.stats().refused, link.summary.refused), (1, 1));
}

#[test]
fn a_model_the_host_does_not_simulate_is_refused() {
    let link = SimLink::new(server(K, 9).with_model_id(1), |_| Fault::None, |_| true);
    let r = run_on(link, client_config(ResponseMode::AllCosts, 1000, None), 2);
    assert!(r.outcomes.iter().all(|o| matches!(
        o,
        Outcome::Refused {
            code: RefusalCode::ConfigMismatch,
            ..
        }
    )));
}

/// A byte stream: reads from a script, collects what is written.
struct Duplex {
    input: io::Cursor<Vec<u8>>,
    output: Vec<u8>,
}
impl Read for Duplex {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.input.read(buf)
    }
}
impl Write for Duplex {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.output.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

fn request(rollouts: u32, config_hash: u64) -> Request {
    let mppi = CartPoleMppi::new(scenario::params(K, 9)).unwrap();
    let mut flat = [0.0f32; 64];
    let n = mppi.plan().write_flat(&mut flat);
    let mut r = Request::new(
        0,
        9,
        rollouts,
        ResponseMode::TopN(8),
        0.0,
        scenario::start().as_slice(),
        &flat[..n],
    )
    .unwrap();
    r.config_hash = config_hash;
    r
}

fn frames(bytes: &[u8], key: Option<Key>) -> Vec<(u32, Message)> {
    let mut rx = key.map_or_else(Receiver::new, Receiver::keyed);
    let mut out = Vec::new();
    for &b in bytes {
        rx.push(b);
        while let Some(ev) = rx.poll() {
            let f = ev.expect("the host sends valid frames");
            out.push((f.seq, f.message));
        }
    }
    out
}

fn encode(seq: u32, m: &Message, key: Option<&Key>) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = match key {
        Some(k) => link::encode_keyed(SESSION, seq, m, k, &mut buf),
        None => link::encode(SESSION, seq, m, &mut buf),
    }
    .unwrap();
    buf[..n].to_vec()
}

#[test]
fn an_oversized_or_bad_request_is_refused_and_the_host_keeps_serving() {
    let mut host = server(K, 9);
    let hash = host.config_hash(K as u32).unwrap();
    let mut input = encode(1, &Message::Request(request(u32::MAX, hash)), None);
    // A CRC-valid request whose mode byte is impossible.
    let mut bad = encode(2, &Message::Request(request(K as u32, hash)), None);
    bad[link::HEADER_LEN + 28] = 9;
    link_sim::recrc(&mut bad);
    input.extend(bad);
    input.extend(encode(3, &Message::Request(request(K as u32, hash)), None));
    let mut stream = Duplex {
        input: io::Cursor::new(input),
        output: Vec::new(),
    };
    let summary = host.serve(&mut stream).unwrap();
    assert_eq!((summary.requests, summary.refused), (1, 2));
    let got = frames(&stream.output, None);
    assert_eq!(got.len(), 3);
    assert!(matches!(
        got[0],
        (1, Message::Refused(r)) if r.code == RefusalCode::TooManyRollouts
            && r.detail == u64::from(mppi_host_gpu::offload::DEFAULT_MAX_ROLLOUTS)
    ));
    assert!(matches!(got[1], (2, Message::Refused(r)) if r.code == RefusalCode::BadRequest));
    assert!(
        matches!(got[2], (3, Message::Top(_))),
        "later requests are answered"
    );
}

#[test]
fn a_keyed_link_updates_and_refuses_a_forged_answer() {
    let link = SimLink::new(server(K, 9).with_key(KEY), |_| Fault::Forged, |_| true);
    let r = run_on(
        link,
        client_config(ResponseMode::TopN(16), 100_000, Some(KEY)),
        4,
    );
    let s = r.client.stats();
    assert!(
        r.outcomes.iter().all(updated),
        "the genuine answers are used"
    );
    assert_eq!(s.bad_frames, 4, "each forgery is refused and counted");
    // The same forgery on an unkeyed link is taken: the CRC is no defence.
    let link = SimLink::new(server(K, 9), |_| Fault::Forged, |_| true);
    let r = run_on(
        link,
        client_config(ResponseMode::TopN(16), 100_000, None),
        1,
    );
    assert_eq!(r.client.stats().bad_frames, 0);
}

#[test]
fn a_keyed_host_refuses_replayed_and_unauthenticated_requests() {
    let mut host = server(K, 9).with_key(KEY);
    let hash = host.config_hash(K as u32).unwrap();
    let req = Message::Request(request(K as u32, hash));
    let mut input = encode(5, &req, Some(&KEY));
    input.extend(encode(5, &req, Some(&KEY))); // replayed
    input.extend(encode(4, &req, Some(&KEY))); // older
    input.extend(encode(6, &req, None)); // no tag
    input.extend(encode(7, &req, Some(&KEY)));
    let mut stream = Duplex {
        input: io::Cursor::new(input),
        output: Vec::new(),
    };
    let summary = host.serve(&mut stream).unwrap();
    assert_eq!(
        (summary.requests, summary.refused, summary.bad_frames),
        (2, 2, 1)
    );
    let got = frames(&stream.output, Some(KEY));
    let seqs: Vec<u32> = got.iter().map(|(s, _)| *s).collect();
    assert_eq!(seqs, [5, 5, 4, 7]);
    assert!(matches!(got[1].1, Message::Refused(r) if r.code == RefusalCode::Replay));
    assert!(matches!(got[2].1, Message::Refused(r) if r.code == RefusalCode::Replay));
    // Every frame the host sent is authenticated: an unkeyed decoder sees the tag.
    assert!(link::decode(&stream.output).unwrap().0.tagged);
    assert!(matches!(
        link::decode_keyed(&stream.output, &Key::new([0; link::KEY_LEN])),
        Err(DecodeError::BadMac { .. })
    ));
}

#[test]
fn host_faults_still_apply_to_answers_only() {
    // A refusal is never corrupted by the fault injection (it is not an answer).
    let mut host = server(K, 9).with_faults(Faults {
        corrupt_every: 1,
        ..Faults::default()
    });
    let mut stream = Duplex {
        input: io::Cursor::new(encode(1, &Message::Request(request(K as u32, 0)), None)),
        output: Vec::new(),
    };
    host.serve(&mut stream).unwrap();
    assert!(matches!(
        frames(&stream.output, None)[0].1,
        Message::Refused(r) if r.code == RefusalCode::ConfigMismatch
    ));
}

/// `offload-host --key-file` reads a bounded regular file only: a directory, a FIFO, a device
/// or an oversized file is refused with its path before any connection is tried, never read
/// without end.
#[test]
fn a_key_file_that_is_not_a_small_regular_file_is_refused_with_its_path() {
    let d = std::env::temp_dir().join(format!("offload-key-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let big = d.join("big.key");
    std::fs::write(&big, vec![b'0'; 1 << 20]).unwrap();
    let fifo = d.join("fifo.key");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    let mut cases = vec![
        (d.clone(), "not a regular file"),
        ("/dev/zero".into(), "not a regular file"),
        ("/dev/urandom".into(), "not a regular file"),
        (big, "limit"),
    ];
    if made.is_ok_and(|s| s.success()) {
        cases.push((fifo, "not a regular file"));
    }
    for (path, why) in cases {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_offload-host"))
            .args([
                "--connect",
                "127.0.0.1:9",
                "--retry-secs",
                "0",
                "--key-file",
            ])
            .arg(&path)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let start = std::time::Instant::now();
        while child.try_wait().unwrap().is_none() {
            if start.elapsed() > std::time::Duration::from_secs(20) {
                let _ = child.kill();
                panic!("offload-host still reading {}", path.display());
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{}: accepted", path.display());
        assert!(err.contains(&*path.to_string_lossy()), "{err}");
        assert!(err.contains(why), "{}: {err}", path.display());
    }
    let _ = std::fs::remove_dir_all(&d);
}
