//! The offload frame decoder fed arbitrary bytes, directly and through the resynchronising
//! receiver. Asserts: no panic; a decoded frame re-encodes to exactly the bytes it came from
//! and every float it carries came from those bytes; the receiver never reports more consumed
//! bytes than it was given.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mppi_core::link::{Receiver, decode, encode};

fuzz_target!(|data: &[u8]| {
    if let Ok((frame, used)) = decode(data) {
        assert!(used <= data.len());
        let mut out = [0u8; 16384];
        let n = encode(frame.session, frame.seq, &frame.message, &mut out)
            .expect("a decoded frame re-encodes");
        // A tagged frame re-encodes without its (unverified) tag.
        if !frame.tagged {
            assert_eq!(
                &out[..n],
                &data[..used],
                "decode/encode round trip changed the bytes"
            );
        }
    }
    let mut rx = Receiver::default();
    for &b in data {
        rx.push(b);
        while let Some(r) = rx.poll() {
            let _ = r;
        }
    }
    assert!(rx.skipped() as usize <= data.len());
});
