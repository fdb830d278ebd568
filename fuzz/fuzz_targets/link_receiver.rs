//! The stream receiver fed arbitrary bytes in arbitrary bursts, unkeyed and keyed, with
//! `abandon_partial` between bursts (a quiet line). Asserts: no panic; every frame it yields
//! re-encodes to valid bytes; a keyed receiver yields only tagged frames; a valid frame placed
//! after any garbage is always recovered (resynchronisation never loses it).
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use mppi_core::link::{self, Key, MAX_FRAME, Message, Receiver, TopN};

#[derive(Arbitrary, Debug)]
struct Input {
    bursts: Vec<Vec<u8>>,
    key: Option<[u8; 32]>,
    abandon: bool,
}

fn feed(rx: &mut Receiver, bytes: &[u8], keyed: bool, seqs: &mut Vec<u32>) {
    // With no bytes, still poll: after `abandon_partial` the rescanned bytes wait for it.
    for b in bytes
        .iter()
        .map(Some)
        .chain(bytes.is_empty().then_some(None))
    {
        if let Some(&b) = b {
            rx.push(b);
        }
        while let Some(ev) = rx.poll() {
            if let Ok(f) = ev {
                assert!(
                    !keyed || f.tagged,
                    "a keyed receiver took an untagged frame"
                );
                let mut out = [0u8; MAX_FRAME];
                link::encode(f.session, f.seq, &f.message, &mut out)
                    .expect("a decoded frame re-encodes");
                seqs.push(f.seq);
            }
        }
    }
}

fuzz_target!(|i: Input| {
    let key = i.key.map(Key::new);
    let mut rx = key.map_or_else(Receiver::new, Receiver::keyed);
    let mut seqs = Vec::new();
    let mut total = 0usize;
    for burst in &i.bursts {
        feed(&mut rx, burst, key.is_some(), &mut seqs);
        total += burst.len();
        if i.abandon {
            while rx.abandon_partial().is_some() {
                feed(&mut rx, &[], key.is_some(), &mut seqs);
            }
        }
    }
    assert!(rx.skipped() as usize <= total);
    // After any garbage, a quiet line and then a valid frame: the frame comes out.
    while rx.abandon_partial().is_some() {
        feed(&mut rx, &[], key.is_some(), &mut seqs);
    }
    let t = TopN::new(1, 10, 0, 0.0, 1.0, &[(3, 1.0)]).expect("a valid top-n");
    let mut buf = [0u8; MAX_FRAME];
    let n = match &key {
        Some(k) => link::encode_keyed(7, 0xFEED, &Message::Top(t), k, &mut buf),
        None => link::encode(7, 0xFEED, &Message::Top(t), &mut buf),
    }
    .expect("encodes");
    seqs.clear();
    feed(&mut rx, &buf[..n], key.is_some(), &mut seqs);
    while rx.abandon_partial().is_some() {
        feed(&mut rx, &[], key.is_some(), &mut seqs);
    }
    assert!(
        seqs.contains(&0xFEED),
        "the valid frame after the garbage was lost"
    );
});
