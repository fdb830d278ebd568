//! Framing: the header, the CRC-32, the optional MAC tag, and the bounds-checked readers and
//! writers the payload codecs use.

use super::{
    CRC_LEN, DecodeError, EncodeError, Frame, HEADER_LEN, Key, MAGIC, MAX_PAYLOAD, Message,
    TAG_LEN, VERSION,
};

/// Bit 7 of the kind byte: a MAC tag follows the payload.
pub(super) const KIND_TAGGED: u8 = 0x80;

/// The CRC-32 lookup table, computed at compile time (indexing in a const block cannot fail at
/// run time: an out-of-range index would fail the build).
#[allow(clippy::indexing_slicing)]
const CRC_TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut b = 0;
        while b < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            b += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
};

/// Continues a CRC-32 over `bytes` from a running (pre-inversion) register `crc`.
#[inline]
fn crc32_update(mut crc: u32, bytes: &[u8]) -> u32 {
    for &b in bytes {
        // The index is masked to 0..=255, inside the table.
        let idx = ((crc ^ u32::from(b)) & 0xFF) as usize;
        let t = CRC_TABLE.get(idx).copied().unwrap_or(0);
        crc = t ^ (crc >> 8);
    }
    crc
}

/// CRC-32 (IEEE 802.3) of `bytes`; `crc32(b"123456789") == 0xCBF4_3926`.
pub fn crc32(bytes: &[u8]) -> u32 {
    !crc32_update(0xFFFF_FFFF, bytes)
}

/// A bounds-checked little-endian writer.
pub(super) struct Writer<'a> {
    pub(super) buf: &'a mut [u8],
    pub(super) pos: usize,
}

impl Writer<'_> {
    pub(super) fn put(&mut self, bytes: &[u8]) {
        // Callers size the buffer first (`encoded_len`); a short buffer only truncates.
        let rest = self.buf.get_mut(self.pos..).unwrap_or(&mut []);
        for (d, s) in rest.iter_mut().zip(bytes) {
            *d = *s;
        }
        self.pos = self.pos.saturating_add(bytes.len());
    }
    pub(super) fn u8(&mut self, v: u8) {
        self.put(&[v]);
    }
    pub(super) fn u16(&mut self, v: u16) {
        self.put(&v.to_le_bytes());
    }
    pub(super) fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }
    pub(super) fn u64(&mut self, v: u64) {
        self.put(&v.to_le_bytes());
    }
    pub(super) fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
}

/// A bounds-checked little-endian reader over a CRC-checked payload.
pub(super) struct Reader<'a> {
    pub(super) buf: &'a [u8],
    pub(super) pos: usize,
    pub(super) frame_len: usize,
    pub(super) session: u32,
    pub(super) seq: u32,
}

impl Reader<'_> {
    fn take<const M: usize>(&mut self, field: &'static str) -> Result<[u8; M], DecodeError> {
        let bad = self.bad(field);
        let end = self.pos.checked_add(M).ok_or(bad)?;
        let bytes = self.buf.get(self.pos..end).ok_or(bad)?;
        let arr: [u8; M] = bytes.try_into().map_err(|_| bad)?;
        self.pos = end;
        Ok(arr)
    }
    pub(super) fn u8(&mut self, f: &'static str) -> Result<u8, DecodeError> {
        Ok(u8::from_le_bytes(self.take::<1>(f)?))
    }
    pub(super) fn u16(&mut self, f: &'static str) -> Result<u16, DecodeError> {
        Ok(u16::from_le_bytes(self.take::<2>(f)?))
    }
    pub(super) fn u32(&mut self, f: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take::<4>(f)?))
    }
    pub(super) fn u64(&mut self, f: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.take::<8>(f)?))
    }
    pub(super) fn f32(&mut self, f: &'static str) -> Result<f32, DecodeError> {
        Ok(f32::from_bits(self.u32(f)?))
    }
    pub(super) fn bad(&self, field: &'static str) -> DecodeError {
        DecodeError::BadPayload {
            field,
            frame_len: self.frame_len,
            session: self.session,
            seq: self.seq,
        }
    }
    /// Reads `count` floats into the front of `dst` (`count <= dst.len()` checked) and zeroes
    /// the rest, as a message built by its constructor has it (a decoder's slot may hold an
    /// earlier, longer message).
    pub(super) fn f32s(
        &mut self,
        dst: &mut [f32],
        count: usize,
        f: &'static str,
    ) -> Result<(), DecodeError> {
        let bad = self.bad(f);
        let (used, rest) = dst.split_at_mut_checked(count).ok_or(bad)?;
        for d in used {
            *d = self.f32(f)?;
        }
        rest.iter_mut().for_each(|d| *d = 0.0);
        Ok(())
    }
}

/// Encodes `message` for `session` with sequence number `seq` into the front of `out`, without
/// a MAC tag; returns the frame's length ([`Message::encoded_len`]).
pub fn encode(
    session: u32,
    seq: u32,
    message: &Message,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    encode_with(session, seq, message, None, out)
}

/// As [`encode`], with a MAC tag under `key`; the frame is [`TAG_LEN`] bytes longer.
#[cfg(feature = "mac")]
pub fn encode_keyed(
    session: u32,
    seq: u32,
    message: &Message,
    key: &Key,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    encode_with(session, seq, message, Some(key), out)
}

#[cfg_attr(not(feature = "mac"), allow(unused_variables))]
pub(super) fn encode_with(
    session: u32,
    seq: u32,
    message: &Message,
    key: Option<&Key>,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    message.check()?;
    let payload_len = message.payload_len();
    let tag_len = if key.is_some() { TAG_LEN } else { 0 };
    let len = HEADER_LEN + payload_len + tag_len + CRC_LEN;
    let out = out
        .get_mut(..len)
        .ok_or(EncodeError::BufferTooSmall { needed: len })?;
    let mut w = Writer { buf: out, pos: 0 };
    w.put(&MAGIC);
    w.u8(VERSION);
    w.u8(message.kind() | if key.is_some() { KIND_TAGGED } else { 0 });
    w.u32(session);
    w.u32(seq);
    // payload_len <= MAX_PAYLOAD (const-asserted for every kind).
    w.u16(payload_len as u16);
    message.write_payload(&mut w);
    #[cfg(feature = "mac")]
    if let Some(k) = key {
        let tag = super::mac::tag(k, w.buf.get(..HEADER_LEN + payload_len).unwrap_or(&[]));
        w.put(&tag);
    }
    let body = len - CRC_LEN;
    let crc = crc32(w.buf.get(..body).unwrap_or(&[]));
    w.u32(crc);
    Ok(len)
}

/// Decodes the frame at the front of `bytes`; returns it and the number of bytes it occupied.
/// A MAC tag, if present, is skipped unverified ([`Frame::tagged`]); on a keyed link use
/// `decode_keyed` (feature `mac`).
///
/// Never panics. Trailing bytes after the frame are left alone. [`DecodeError::Incomplete`]
/// means the bytes so far are a valid prefix; the other errors mean they are not a frame.
pub fn decode(bytes: &[u8]) -> Result<(Frame, usize), DecodeError> {
    let mut frame = Frame::EMPTY;
    let used = decode_into(bytes, None, &mut frame)?;
    Ok((frame, used))
}

/// As [`decode`], but the frame must carry a MAC tag that matches `key`
/// ([`DecodeError::Unauthenticated`], [`DecodeError::BadMac`]).
#[cfg(feature = "mac")]
pub fn decode_keyed(bytes: &[u8], key: &Key) -> Result<(Frame, usize), DecodeError> {
    let mut frame = Frame::EMPTY;
    let used = decode_into(bytes, Some(key), &mut frame)?;
    Ok((frame, used))
}

/// Decodes the frame at the front of `bytes` into `out` (in place: the receiver's slot, so a
/// frame of up to 900 bytes is never moved); returns the bytes it occupied. On an error `out`
/// may hold part of a message and must not be used.
#[cfg_attr(not(feature = "mac"), allow(unused_variables))]
pub(super) fn decode_into(
    bytes: &[u8],
    key: Option<&Key>,
    out: &mut Frame,
) -> Result<usize, DecodeError> {
    let need = |n: usize| DecodeError::Incomplete { needed: n };
    for (i, m) in MAGIC.iter().enumerate() {
        match bytes.get(i) {
            None => return Err(need(HEADER_LEN)),
            Some(b) if b != m => return Err(DecodeError::BadMagic),
            Some(_) => {}
        }
    }
    // Reject an impossible header as soon as its bytes arrive, not after all 14: a stream
    // resynchronises faster. (With the whole header present the checks below do it.)
    if bytes.len() < HEADER_LEN {
        if let Some(&v) = bytes.get(2)
            && v != VERSION
        {
            return Err(DecodeError::BadVersion { got: v });
        }
        if let Some(&k) = bytes.get(3)
            && !Message::is_kind(k & !KIND_TAGGED)
        {
            return Err(DecodeError::BadKind { got: k });
        }
    }
    let header: &[u8; HEADER_LEN] = bytes
        .get(..HEADER_LEN)
        .and_then(|h| h.try_into().ok())
        .ok_or(need(HEADER_LEN))?;
    let [
        _,
        _,
        version,
        raw_kind,
        a0,
        a1,
        a2,
        a3,
        s0,
        s1,
        s2,
        s3,
        l0,
        l1,
    ] = *header;
    if version != VERSION {
        return Err(DecodeError::BadVersion { got: version });
    }
    let kind = raw_kind & !KIND_TAGGED;
    let tagged = raw_kind & KIND_TAGGED != 0;
    if !Message::is_kind(kind) {
        return Err(DecodeError::BadKind { got: raw_kind });
    }
    let session = u32::from_le_bytes([a0, a1, a2, a3]);
    let seq = u32::from_le_bytes([s0, s1, s2, s3]);
    let payload_len = u16::from_le_bytes([l0, l1]);
    if usize::from(payload_len) > MAX_PAYLOAD {
        return Err(DecodeError::BadLength { got: payload_len });
    }
    let signed_len = HEADER_LEN + usize::from(payload_len);
    let body_len = signed_len + if tagged { TAG_LEN } else { 0 };
    let frame_len = body_len + CRC_LEN;
    let frame = bytes.get(..frame_len).ok_or(need(frame_len))?;
    let (body, crc_bytes) = frame.split_at(body_len);
    let crc_arr: [u8; 4] = crc_bytes.try_into().map_err(|_| need(frame_len))?;
    if crc32(body) != u32::from_le_bytes(crc_arr) {
        return Err(DecodeError::BadCrc { frame_len });
    }
    let (signed, tag) = body.split_at(signed_len);
    #[cfg(feature = "mac")]
    if let Some(k) = key {
        if !tagged {
            return Err(DecodeError::Unauthenticated { frame_len });
        }
        if !super::mac::verify(k, signed, tag) {
            return Err(DecodeError::BadMac { frame_len });
        }
    }
    let _ = tag;
    let mut r = Reader {
        buf: signed.get(HEADER_LEN..).unwrap_or(&[]),
        pos: 0,
        frame_len,
        session,
        seq,
    };
    Message::read_payload_into(kind, &mut r, &mut out.message)?;
    if r.pos != r.buf.len() {
        return Err(r.bad("length"));
    }
    out.session = session;
    out.seq = seq;
    out.tagged = tagged;
    Ok(frame_len)
}
