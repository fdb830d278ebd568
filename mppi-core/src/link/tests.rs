//! Round trips, corruption and the payload rules.

use std::vec::Vec;

use super::*;

fn request() -> Request {
    let plan: Vec<f32> = (0..50).map(|i| i as f32 * 0.25).collect();
    let mut r = Request::new(
        7,
        0xDEAD_BEEF,
        1024,
        ResponseMode::TopN(16),
        0.5,
        &[0.0, 1.0, -2.0, 3.5],
        &plan,
    )
    .unwrap();
    r.config_hash = 0x1234_5678_9ABC_DEF0;
    r
}

fn top(seq: u32) -> Vec<u8> {
    let pairs: Vec<(u32, f32)> = (0..16).map(|i| (i * 3, 10.0 + i as f32)).collect();
    let t = TopN::new(7, 1024, 0, 1e-3, 10.0, &pairs).unwrap();
    frame(seq, &Message::Top(t))
}

fn frame(seq: u32, m: &Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(0xB007, seq, m, &mut buf).unwrap();
    buf[..n].to_vec()
}

/// Rewrites the CRC after a payload edit (a forger's CRC-valid frame).
fn recrc(f: &mut [u8]) {
    let n = f.len() - CRC_LEN;
    let crc = crc32(&f[..n]);
    f[n..].copy_from_slice(&crc.to_le_bytes());
}

fn drain(rx: &mut Receiver, bytes: &[u8]) -> (Vec<u32>, Vec<DecodeError>) {
    let (mut ok, mut bad) = (Vec::new(), Vec::new());
    for &b in bytes {
        rx.push(b);
        while let Some(ev) = rx.poll() {
            match ev {
                Ok(f) => ok.push(f.seq),
                Err(e) => bad.push(e),
            }
        }
    }
    (ok, bad)
}

#[test]
fn crc32_matches_the_standard_check_value() {
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    assert_eq!(crc32(b""), 0);
    assert_eq!(crc32(b"a"), 0xE8B7_BE43);
}

#[test]
fn every_kind_round_trips() {
    let costs: Vec<f32> = (0..CHUNK_COSTS).map(|i| 1e3 + i as f32).collect();
    let pairs: Vec<(u32, f32)> = (0..MAX_TOP as u32).map(|i| (i, i as f32)).collect();
    let messages = [
        Message::Request(request()),
        Message::Costs(CostChunk::new(7, 1024, 128, 2, &costs).unwrap()),
        Message::Top(TopN::new(7, 1024, 0, 1e-3, 0.0, &pairs).unwrap()),
        Message::Refused(Refusal {
            plan_version: 7,
            code: RefusalCode::ConfigMismatch,
            detail: 42,
        }),
    ];
    for (seq, m) in messages.iter().enumerate() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(99, seq as u32, m, &mut buf).unwrap();
        assert_eq!(n, m.encoded_len());
        let (frame, used) = decode(&buf[..n + 3]).unwrap();
        assert_eq!(used, n);
        assert_eq!(
            (frame.session, frame.seq, frame.tagged),
            (99, seq as u32, false)
        );
        assert_eq!(&frame.message, m);
    }
}

#[test]
fn every_single_bit_flip_is_detected() {
    let buf = frame(3, &Message::Request(request()));
    for bit in 0..buf.len() * 8 {
        let mut b = buf.clone();
        b[bit / 8] ^= 1 << (bit % 8);
        assert!(decode(&b).is_err(), "flip of bit {bit} went unnoticed");
    }
}

#[test]
fn every_prefix_is_incomplete_and_oversized_fields_are_refused() {
    let buf = frame(3, &Message::Request(request()));
    for len in 0..buf.len() {
        assert!(matches!(
            decode(&buf[..len]),
            Err(DecodeError::Incomplete { .. })
        ));
    }
    let long = [0.0f32; MAX_STATE + 1];
    assert_eq!(
        Request::new(0, 0, 1, ResponseMode::AllCosts, 0.0, &long, &[]),
        Err(EncodeError::TooLong {
            field: "state",
            len: MAX_STATE + 1,
            max: MAX_STATE
        })
    );
    assert_eq!(
        Request::new(0, 0, 1, ResponseMode::TopN(0), 0.0, &[], &[]),
        Err(EncodeError::TopCount { n: 0 })
    );
    let mut small = [0u8; 8];
    assert!(matches!(
        encode(0, 0, &Message::Request(request()), &mut small),
        Err(EncodeError::BufferTooSmall { .. })
    ));
}

#[test]
fn a_chunk_breaking_the_layout_is_refused_on_both_sides() {
    assert_eq!(
        CostChunk::new(1, 10, 5, 0, &[1.0; 5]),
        Err(EncodeError::Invalid { field: "offset" })
    );
    assert_eq!(
        CostChunk::new(1, 200, 128, 0, &[1.0; 8]),
        Err(EncodeError::Invalid { field: "count" })
    );
    // A forged chunk reaching past K, with a valid CRC.
    let mut f = frame(
        0,
        &Message::Costs(CostChunk::new(1, 10, 0, 0, &[1.0; 10]).unwrap()),
    );
    f[HEADER_LEN + 12..HEADER_LEN + 16].copy_from_slice(&5u32.to_le_bytes());
    recrc(&mut f);
    assert!(matches!(
        decode(&f),
        Err(DecodeError::BadPayload {
            field: "offset",
            seq: 0,
            session: 0xB007,
            ..
        })
    ));
}

/// Top-n payload offsets: dropped_mass at 16, count at 24, pairs from 26.
const TOP_MASS: usize = HEADER_LEN + 16;
const TOP_COUNT: usize = HEADER_LEN + 24;
const TOP_PAIRS: usize = HEADER_LEN + 26;

#[test]
fn a_top_n_with_repeated_indices_is_refused() {
    let pairs: Vec<(u32, f32)> = (0..64).map(|i| (i, 1.0)).collect();
    let mut f = frame(
        1,
        &Message::Top(TopN::new(1, 100, 0, 0.0, 1.0, &pairs).unwrap()),
    );
    for i in 0..64 {
        f[TOP_PAIRS + 8 * i..TOP_PAIRS + 8 * i + 4].copy_from_slice(&5u32.to_le_bytes());
    }
    recrc(&mut f);
    assert!(matches!(
        decode(&f),
        Err(DecodeError::BadPayload {
            field: "duplicate index",
            ..
        })
    ));
    let dup = [(5, 1.0), (5, 1.0)];
    assert_eq!(
        TopN::new(1, 100, 0, 0.0, 1.0, &dup),
        Err(EncodeError::Invalid {
            field: "duplicate index"
        })
    );
}

#[test]
fn a_top_n_without_pairs_is_refused() {
    let one = frame(
        1,
        &Message::Top(TopN::new(1, 100, 0, 0.0, 1.0, &[(3, 1.0)]).unwrap()),
    );
    // Count 0 and the pair cut out: a CRC-valid, empty top-n.
    let mut f = one[..TOP_PAIRS].to_vec();
    f[TOP_COUNT..TOP_COUNT + 2].copy_from_slice(&0u16.to_le_bytes());
    f[12..14].copy_from_slice(&((TOP_PAIRS - HEADER_LEN) as u16).to_le_bytes());
    f.extend_from_slice(&[0; CRC_LEN]);
    recrc(&mut f);
    assert!(matches!(
        decode(&f),
        Err(DecodeError::BadPayload { field: "count", .. })
    ));
    assert_eq!(
        TopN::new(1, 100, 0, 0.0, 1.0, &[]),
        Err(EncodeError::Invalid { field: "count" })
    );
}

#[test]
fn a_top_n_with_nan_or_out_of_range_mass_is_refused() {
    for mass in [f32::NAN, -0.1, 1.5, f32::INFINITY] {
        let mut f = top(1);
        f[TOP_MASS..TOP_MASS + 4].copy_from_slice(&mass.to_le_bytes());
        recrc(&mut f);
        assert!(
            matches!(
                decode(&f),
                Err(DecodeError::BadPayload {
                    field: "dropped_mass",
                    ..
                })
            ),
            "mass {mass}"
        );
    }
    // Costs must be finite and ascending, starting at min_cost.
    assert!(TopN::new(1, 100, 0, 0.0, 1.0, &[(1, 1.0), (2, f32::NAN)]).is_err());
    assert!(TopN::new(1, 100, 0, 0.0, 1.0, &[(1, 2.0), (2, 1.0)]).is_err());
    assert!(TopN::new(1, 100, 0, 0.0, 0.5, &[(1, 1.0)]).is_err());
}

#[test]
fn a_flipped_length_loses_none_of_the_frames_inside_its_span() {
    // The first frame's length gains 512: its claimed span covers the next frames. The bad
    // frame is reported once and every valid frame after it still decodes.
    let mut bad = top(100);
    bad[13] ^= 0x02;
    let mut stream = bad.clone();
    for seq in 1..=6 {
        stream.extend_from_slice(&top(seq));
    }
    let mut rx = Receiver::new();
    let (ok, errs) = drain(&mut rx, &stream);
    assert_eq!(ok, [1, 2, 3, 4, 5, 6]);
    assert_eq!(errs.len(), 1);
    assert!(matches!(errs[0], DecodeError::BadCrc { .. }));
}

#[test]
fn a_frame_that_never_completes_is_abandoned_without_losing_what_followed() {
    // A flipped length claims more than the rest of the burst: at the deadline the receiver
    // gives up on it and the frames it swallowed come out.
    let mut bad = top(100);
    bad[13] ^= 0x02;
    let mut stream = bad;
    stream.extend_from_slice(&top(1));
    let mut rx = Receiver::new();
    let (ok, errs) = drain(&mut rx, &stream);
    assert!(
        ok.is_empty() && errs.is_empty(),
        "still waiting for the span"
    );
    assert!(matches!(
        rx.abandon_partial(),
        Some(DecodeError::Truncated { .. })
    ));
    let mut more = Vec::new();
    while let Some(ev) = rx.poll() {
        more.push(ev.map(|f| f.seq));
    }
    assert_eq!(more, [Ok(1)]);
    assert_eq!(rx.abandon_partial(), None, "nothing partial left");
    // A whole frame not yet polled is left to `poll`, never abandoned.
    for b in top(2) {
        rx.push(b);
    }
    assert_eq!(rx.abandon_partial(), None);
    assert_eq!(rx.poll().map(|r| r.map(|f| f.seq)), Some(Ok(2)));
}

#[test]
fn header_corruption_is_skipped_and_counted() {
    for byte in 2..HEADER_LEN {
        let mut bad = top(100);
        bad[byte] ^= 0x80;
        let mut stream = bad;
        stream.extend_from_slice(&top(1));
        let mut rx = Receiver::new();
        let (ok, errs) = drain(&mut rx, &stream);
        let partial = rx.abandon_partial();
        let mut ok = ok;
        while let Some(Ok(f)) = rx.poll() {
            ok.push(f.seq);
        }
        assert_eq!(ok, [1], "header byte {byte}");
        assert!(
            !errs.is_empty() || rx.bad_headers() > 0 || partial.is_some(),
            "header byte {byte}: the corruption is visible"
        );
    }
}

#[test]
fn receiver_resynchronises_after_noise_and_a_corrupt_payload() {
    let a = frame(1, &Message::Request(request()));
    let mut stream = vec![0x00, 0xA5, 0x13, 0xFF];
    let mut bad = a.clone();
    bad[40] ^= 0x10;
    stream.extend_from_slice(&bad);
    stream.extend_from_slice(&a);
    let mut rx = Receiver::new();
    let (ok, errs) = drain(&mut rx, &stream);
    assert_eq!(ok, [1]);
    assert_eq!(errs.len(), 1);
    assert!(matches!(errs[0], DecodeError::BadCrc { .. }));
    assert!(rx.skipped() >= 3);
}

#[cfg(feature = "mac")]
mod keyed {
    use super::*;

    const KEY: Key = Key::new([7; KEY_LEN]);

    fn sealed(seq: u32) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode_keyed(5, seq, &Message::Request(request()), &KEY, &mut buf).unwrap();
        assert_eq!(n, Message::Request(request()).encoded_len_tagged());
        buf[..n].to_vec()
    }

    #[test]
    fn a_keyed_frame_round_trips_and_a_forgery_is_refused() {
        let f = sealed(3);
        let (frame, _) = decode_keyed(&f, &KEY).unwrap();
        assert!(frame.tagged);
        assert_eq!(frame.message, Message::Request(request()));
        // An unkeyed decoder reads it too, without verifying.
        assert!(decode(&f).unwrap().0.tagged);
        // A wrong key, or a payload edit with a recomputed CRC (a forger without the key).
        let other = Key::new([8; KEY_LEN]);
        assert!(matches!(
            decode_keyed(&f, &other),
            Err(DecodeError::BadMac { .. })
        ));
        let mut forged = f.clone();
        forged[HEADER_LEN + 30] ^= 1;
        recrc(&mut forged);
        assert!(matches!(
            decode_keyed(&forged, &KEY),
            Err(DecodeError::BadMac { .. })
        ));
        // A frame without a tag on a keyed link.
        let plain = super::frame(3, &Message::Request(request()));
        assert!(matches!(
            decode_keyed(&plain, &KEY),
            Err(DecodeError::Unauthenticated { .. })
        ));
    }

    #[test]
    fn a_keyed_receiver_drops_forgeries_and_keeps_the_genuine_frames() {
        let mut stream = super::frame(1, &Message::Request(request()));
        let mut forged = sealed(2);
        forged[HEADER_LEN + 30] ^= 1;
        recrc(&mut forged);
        stream.extend_from_slice(&forged);
        stream.extend_from_slice(&sealed(3));
        let mut rx = Receiver::keyed(KEY);
        let (ok, errs) = drain(&mut rx, &stream);
        assert_eq!(ok, [3]);
        assert!(matches!(errs[0], DecodeError::Unauthenticated { .. }));
        assert!(errs.iter().any(|e| matches!(e, DecodeError::BadMac { .. })));
    }
}

#[test]
fn a_receiver_reusing_its_slot_yields_each_frame_as_built() {
    // The receiver decodes in place into the frame it holds: a shorter message after a longer
    // one of the same kind, and kinds in turn, must come out exactly as they were built (the
    // unused tail zeroed), equal to the plain `decode` of their bytes.
    let short = Request::new(8, 1, 64, ResponseMode::AllCosts, 0.0, &[1.0], &[2.0]).unwrap();
    let few: Vec<(u32, f32)> = (0..2).map(|i| (i, 1.0 + i as f32)).collect();
    let costs: Vec<f32> = (0..128).map(|i| i as f32).collect();
    let messages = [
        Message::Request(request()),
        Message::Request(short),
        Message::Top(
            TopN::new(7, 1024, 0, 1e-3, 10.0, &[(5, 10.0), (9, 11.0), (1, 12.5)]).unwrap(),
        ),
        Message::Top(TopN::new(7, 1024, 0, 0.5, 1.0, &few).unwrap()),
        Message::Costs(CostChunk::new(7, 1024, 128, 0, &costs).unwrap()),
        Message::Costs(CostChunk::new(7, 130, 128, 0, &costs[..2]).unwrap()),
        Message::Request(short),
    ];
    let mut rx = Receiver::new();
    for (seq, m) in messages.iter().enumerate() {
        let bytes = frame(seq as u32, m);
        let mut got = Vec::new();
        for &b in &bytes {
            rx.push(b);
            while let Some(ev) = rx.poll() {
                got.push(*ev.unwrap());
            }
        }
        let (plain, used) = decode(&bytes).unwrap();
        assert_eq!(used, bytes.len());
        assert_eq!(got, [plain], "frame {seq}");
        assert_eq!(plain.message, *m, "frame {seq}");
    }
}
