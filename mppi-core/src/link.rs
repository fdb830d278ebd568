//! The offload wire protocol: fixed-layout frames between a controller that owns the plan (e.g.
//! firmware) and a sampler that computes rollout costs (e.g. a host with a GPU).
//!
//! The controller sends a [`Request`]: the plan version (its iteration counter), the noise seed,
//! `K`, the state and the plan. The sampler simulates the `K` rollouts with the noise of
//! `(seed, plan version, k)` (see [`noise`](crate::noise)) and answers either with every cost, in
//! [`CostChunk`]s of at most [`CHUNK_COSTS`], or with the `n` largest-weight `(index, cost)` pairs
//! and the weight mass it dropped ([`TopN`]). The perturbations never cross the link: the
//! controller regenerates them from the seed and applies the update itself, so it keeps authority
//! over the plan and keeps executing the shifted plan when no answer comes.
//!
//! A frame on the wire, all integers and floats little-endian:
//!
//! ```text
//! offset  size  field
//! 0       2     magic 0xA5 0x5A
//! 2       1     protocol version (VERSION)
//! 3       1     kind: 1 request, 2 cost chunk, 3 top-n
//! 4       4     sequence number (a response repeats its request's)
//! 8       2     payload length L (<= MAX_PAYLOAD)
//! 10      L     payload (layout per kind, see the encoders)
//! 10+L    4     CRC-32 (IEEE 802.3: reflected, poly 0xEDB88320, init and xorout 0xFFFFFFFF)
//!               over bytes 0 .. 10+L
//! ```
//!
//! [`decode`] is a pure function over `&[u8]` that never panics; [`Receiver`] resynchronises a
//! byte stream on it (a corrupted frame is skipped whole and reported, so it can be counted).

use core::fmt;

/// The protocol version carried by every frame.
pub const VERSION: u8 = 1;
/// The two bytes every frame starts with.
pub const MAGIC: [u8; 2] = [0xA5, 0x5A];
/// Bytes before the payload: magic, version, kind, sequence, length.
pub const HEADER_LEN: usize = 10;
/// Bytes of the trailing CRC.
pub const CRC_LEN: usize = 4;
/// The largest payload a frame may carry.
pub const MAX_PAYLOAD: usize = 1024;
/// The largest frame on the wire.
pub const MAX_FRAME: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;
/// The largest state dimension a request carries.
pub const MAX_STATE: usize = 16;
/// The largest plan (`N * NU` values) a request carries.
pub const MAX_PLAN: usize = 192;
/// The most costs in one [`CostChunk`].
pub const CHUNK_COSTS: usize = 128;
/// The most pairs in one [`TopN`] response.
pub const MAX_TOP: usize = 64;

const KIND_REQUEST: u8 = 1;
const KIND_COSTS: u8 = 2;
const KIND_TOP: u8 = 3;

// Payload sizes: fixed part + variable part.
const REQUEST_FIXED: usize = 8 + 8 + 4 + 1 + 2 + 4 + 1 + 2;
const COSTS_FIXED: usize = 8 + 4 + 4 + 4 + 2;
const TOP_FIXED: usize = 8 + 4 + 4 + 4 + 4 + 2;

// Every frame kind fits the payload bound.
const _: () = assert!(REQUEST_FIXED + 4 * (MAX_STATE + MAX_PLAN) <= MAX_PAYLOAD);
const _: () = assert!(COSTS_FIXED + 4 * CHUNK_COSTS <= MAX_PAYLOAD);
const _: () = assert!(TOP_FIXED + 8 * MAX_TOP <= MAX_PAYLOAD);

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

/// How the sampler should answer a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ResponseMode {
    /// Every rollout's total cost, in chunks of at most [`CHUNK_COSTS`].
    AllCosts,
    /// Only the `n` (`1..=MAX_TOP`) largest-weight rollouts and the weight mass of the rest.
    TopN(u16),
}

/// A request: sample the rollouts of plan version `plan_version` from `state`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Request {
    /// The controller's iteration counter: the costs must be computed against this plan.
    pub plan_version: u64,
    /// The noise seed.
    pub seed: u64,
    /// The number of rollouts `K`.
    pub rollouts: u32,
    /// The answer wanted.
    pub mode: ResponseMode,
    /// The time of the state (seconds), for time-varying models.
    pub t0: f32,
    state_len: u8,
    state: [f32; MAX_STATE],
    plan_len: u16,
    plan: [f32; MAX_PLAN],
}

impl Request {
    /// A request; fails when the state or the plan exceed [`MAX_STATE`] / [`MAX_PLAN`], or a
    /// top-n count is outside `1..=MAX_TOP`.
    pub fn new(
        plan_version: u64,
        seed: u64,
        rollouts: u32,
        mode: ResponseMode,
        t0: f32,
        state: &[f32],
        plan: &[f32],
    ) -> Result<Self, EncodeError> {
        check_mode(mode)?;
        let mut r = Self {
            plan_version,
            seed,
            rollouts,
            mode,
            t0,
            state_len: 0,
            state: [0.0; MAX_STATE],
            plan_len: 0,
            plan: [0.0; MAX_PLAN],
        };
        r.state_len = copy_into(&mut r.state, state, "state")? as u8;
        r.plan_len = copy_into(&mut r.plan, plan, "plan")? as u16;
        Ok(r)
    }

    /// The state `x0`.
    pub fn state(&self) -> &[f32] {
        self.state.get(..usize::from(self.state_len)).unwrap_or(&[])
    }

    /// The plan, flattened step-major (`u_i[j]` at `i * NU + j`).
    pub fn plan(&self) -> &[f32] {
        self.plan.get(..usize::from(self.plan_len)).unwrap_or(&[])
    }
}

/// A chunk of the total costs `S~_k` for `k` in `offset .. offset + count`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostChunk {
    /// The plan version the costs were computed against.
    pub plan_version: u64,
    /// `K` of the request.
    pub rollouts: u32,
    /// The index of the first cost.
    pub offset: u32,
    /// Rollouts with a non-finite cost among all `K` (the same in every chunk).
    pub non_finite: u32,
    count: u16,
    costs: [f32; CHUNK_COSTS],
}

impl CostChunk {
    /// A chunk; fails when `costs` is longer than [`CHUNK_COSTS`].
    pub fn new(
        plan_version: u64,
        rollouts: u32,
        offset: u32,
        non_finite: u32,
        costs: &[f32],
    ) -> Result<Self, EncodeError> {
        let mut c = Self {
            plan_version,
            rollouts,
            offset,
            non_finite,
            count: 0,
            costs: [0.0; CHUNK_COSTS],
        };
        c.count = copy_into(&mut c.costs, costs, "costs")? as u16;
        Ok(c)
    }

    /// The costs of rollouts `offset ..`.
    pub fn costs(&self) -> &[f32] {
        self.costs.get(..usize::from(self.count)).unwrap_or(&[])
    }
}

/// The `n` largest-weight rollouts and the weight mass of the others.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TopN {
    /// The plan version the costs were computed against.
    pub plan_version: u64,
    /// `K` of the request.
    pub rollouts: u32,
    /// Rollouts with a non-finite cost.
    pub non_finite: u32,
    /// The normalised softmin weight mass of the rollouts not listed, in `[0, 1]`.
    pub dropped_mass: f32,
    /// The smallest total cost among all `K`.
    pub min_cost: f32,
    count: u16,
    pairs: [(u32, f32); MAX_TOP],
}

impl TopN {
    /// A top-n answer; fails when there are more than [`MAX_TOP`] pairs.
    pub fn new(
        plan_version: u64,
        rollouts: u32,
        non_finite: u32,
        dropped_mass: f32,
        min_cost: f32,
        pairs: &[(u32, f32)],
    ) -> Result<Self, EncodeError> {
        let mut t = Self {
            plan_version,
            rollouts,
            non_finite,
            dropped_mass,
            min_cost,
            count: 0,
            pairs: [(0, 0.0); MAX_TOP],
        };
        t.count = copy_into(&mut t.pairs, pairs, "pairs")? as u16;
        Ok(t)
    }

    /// The `(rollout index, total cost)` pairs, largest weight first.
    pub fn pairs(&self) -> &[(u32, f32)] {
        self.pairs.get(..usize::from(self.count)).unwrap_or(&[])
    }
}

/// A frame's content.
#[derive(Clone, Copy, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)] // fixed-size by design: no heap, one stack slot
pub enum Message {
    /// Controller to sampler.
    Request(Request),
    /// Sampler to controller: part of the costs.
    Costs(CostChunk),
    /// Sampler to controller: the largest-weight rollouts.
    Top(TopN),
}

/// A decoded frame: the sequence number and the message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// The sequence number (a response repeats its request's).
    pub seq: u32,
    /// The content.
    pub message: Message,
}

/// Why a message could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum EncodeError {
    /// A variable-length field is longer than its capacity.
    TooLong {
        /// The field.
        field: &'static str,
        /// Its length.
        len: usize,
        /// Its capacity.
        max: usize,
    },
    /// A top-n count outside `1..=MAX_TOP`.
    TopCount {
        /// The count given.
        n: u16,
    },
    /// The output buffer is smaller than the frame.
    BufferTooSmall {
        /// The frame's size.
        needed: usize,
    },
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::TooLong { field, len, max } => {
                write!(f, "{field} has {len} entries, at most {max} fit a frame")
            }
            Self::TopCount { n } => write!(f, "top-n count {n} is outside [1, {MAX_TOP}]"),
            Self::BufferTooSmall { needed } => {
                write!(f, "the output buffer must hold {needed} bytes")
            }
        }
    }
}

impl core::error::Error for EncodeError {}

/// Why bytes are not a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum DecodeError {
    /// More bytes are needed: the frame is `needed` bytes long (as far as is known yet).
    Incomplete {
        /// The total length needed.
        needed: usize,
    },
    /// The first two bytes are not [`MAGIC`].
    BadMagic,
    /// An unsupported protocol version.
    BadVersion {
        /// The version found.
        got: u8,
    },
    /// An unknown frame kind.
    BadKind {
        /// The kind found.
        got: u8,
    },
    /// The payload length exceeds [`MAX_PAYLOAD`].
    BadLength {
        /// The length found.
        got: u16,
    },
    /// The CRC does not match: the frame (`frame_len` bytes) is corrupt.
    BadCrc {
        /// The whole frame's length, header to CRC.
        frame_len: usize,
    },
    /// The CRC matched but the payload is inconsistent.
    BadPayload {
        /// The field that is wrong.
        field: &'static str,
        /// The whole frame's length, header to CRC.
        frame_len: usize,
    },
}

impl DecodeError {
    /// For an error detected after a valid header: how many bytes the bad frame occupies.
    pub fn frame_len(&self) -> Option<usize> {
        match *self {
            Self::BadCrc { frame_len } | Self::BadPayload { frame_len, .. } => Some(frame_len),
            _ => None,
        }
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Incomplete { needed } => write!(f, "incomplete frame: {needed} bytes needed"),
            Self::BadMagic => f.write_str("bad magic bytes"),
            Self::BadVersion { got } => {
                write!(f, "protocol version {got}, expected {VERSION}")
            }
            Self::BadKind { got } => write!(f, "unknown frame kind {got}"),
            Self::BadLength { got } => {
                write!(f, "payload length {got} exceeds {MAX_PAYLOAD}")
            }
            Self::BadCrc { frame_len } => write!(f, "CRC mismatch in a {frame_len}-byte frame"),
            Self::BadPayload { field, .. } => write!(f, "inconsistent payload field {field}"),
        }
    }
}

impl core::error::Error for DecodeError {}

fn check_mode(mode: ResponseMode) -> Result<(), EncodeError> {
    match mode {
        ResponseMode::TopN(n) if n == 0 || usize::from(n) > MAX_TOP => {
            Err(EncodeError::TopCount { n })
        }
        _ => Ok(()),
    }
}

fn copy_into<V: Copy>(dst: &mut [V], src: &[V], field: &'static str) -> Result<usize, EncodeError> {
    let too_long = EncodeError::TooLong {
        field,
        len: src.len(),
        max: dst.len(),
    };
    if src.len() > dst.len() {
        return Err(too_long);
    }
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s;
    }
    Ok(src.len())
}

/// A bounds-checked little-endian writer.
struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) {
        // Callers size the buffer first (`encoded_len`); a short buffer only truncates.
        let rest = self.buf.get_mut(self.pos..).unwrap_or(&mut []);
        for (d, s) in rest.iter_mut().zip(bytes) {
            *d = *s;
        }
        self.pos = self.pos.saturating_add(bytes.len());
    }
    fn u8(&mut self, v: u8) {
        self.put(&[v]);
    }
    fn u16(&mut self, v: u16) {
        self.put(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.put(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
}

/// A bounds-checked little-endian reader over a CRC-checked payload.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    frame_len: usize,
}

impl Reader<'_> {
    fn take<const M: usize>(&mut self, field: &'static str) -> Result<[u8; M], DecodeError> {
        let bad = DecodeError::BadPayload {
            field,
            frame_len: self.frame_len,
        };
        let end = self.pos.checked_add(M).ok_or(bad)?;
        let bytes = self.buf.get(self.pos..end).ok_or(bad)?;
        let arr: [u8; M] = bytes.try_into().map_err(|_| bad)?;
        self.pos = end;
        Ok(arr)
    }
    fn u8(&mut self, f: &'static str) -> Result<u8, DecodeError> {
        Ok(u8::from_le_bytes(self.take::<1>(f)?))
    }
    fn u16(&mut self, f: &'static str) -> Result<u16, DecodeError> {
        Ok(u16::from_le_bytes(self.take::<2>(f)?))
    }
    fn u32(&mut self, f: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take::<4>(f)?))
    }
    fn u64(&mut self, f: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.take::<8>(f)?))
    }
    fn f32(&mut self, f: &'static str) -> Result<f32, DecodeError> {
        Ok(f32::from_bits(self.u32(f)?))
    }
    fn bad(&self, field: &'static str) -> DecodeError {
        DecodeError::BadPayload {
            field,
            frame_len: self.frame_len,
        }
    }
    /// Reads `count` floats into the front of `dst` (`count <= dst.len()` checked).
    fn f32s(&mut self, dst: &mut [f32], count: usize, f: &'static str) -> Result<(), DecodeError> {
        let bad = self.bad(f);
        for d in dst.get_mut(..count).ok_or(bad)? {
            *d = self.f32(f)?;
        }
        Ok(())
    }
}

impl Message {
    fn kind(&self) -> u8 {
        match self {
            Self::Request(_) => KIND_REQUEST,
            Self::Costs(_) => KIND_COSTS,
            Self::Top(_) => KIND_TOP,
        }
    }

    fn payload_len(&self) -> usize {
        match self {
            Self::Request(r) => {
                REQUEST_FIXED + 4 * (usize::from(r.state_len) + usize::from(r.plan_len))
            }
            Self::Costs(c) => COSTS_FIXED + 4 * usize::from(c.count),
            Self::Top(t) => TOP_FIXED + 8 * usize::from(t.count),
        }
    }

    /// The frame's size on the wire.
    pub fn encoded_len(&self) -> usize {
        HEADER_LEN + self.payload_len() + CRC_LEN
    }

    fn write_payload(&self, w: &mut Writer<'_>) {
        match self {
            Self::Request(r) => {
                w.u64(r.plan_version);
                w.u64(r.seed);
                w.u32(r.rollouts);
                let (mode, n) = match r.mode {
                    ResponseMode::AllCosts => (0, 0),
                    ResponseMode::TopN(n) => (1, n),
                };
                w.u8(mode);
                w.u16(n);
                w.f32(r.t0);
                w.u8(r.state_len);
                w.u16(r.plan_len);
                r.state().iter().for_each(|v| w.f32(*v));
                r.plan().iter().for_each(|v| w.f32(*v));
            }
            Self::Costs(c) => {
                w.u64(c.plan_version);
                w.u32(c.rollouts);
                w.u32(c.offset);
                w.u32(c.non_finite);
                w.u16(c.count);
                c.costs().iter().for_each(|v| w.f32(*v));
            }
            Self::Top(t) => {
                w.u64(t.plan_version);
                w.u32(t.rollouts);
                w.u32(t.non_finite);
                w.f32(t.dropped_mass);
                w.f32(t.min_cost);
                w.u16(t.count);
                for (k, c) in t.pairs() {
                    w.u32(*k);
                    w.f32(*c);
                }
            }
        }
    }
}

/// Encodes `message` with sequence number `seq` into the front of `out`; returns the frame's
/// length.
pub fn encode(seq: u32, message: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
    if let Message::Request(r) = message {
        check_mode(r.mode)?;
    }
    let len = message.encoded_len();
    let out = out
        .get_mut(..len)
        .ok_or(EncodeError::BufferTooSmall { needed: len })?;
    let payload_len = len - HEADER_LEN - CRC_LEN;
    let mut w = Writer { buf: out, pos: 0 };
    w.put(&MAGIC);
    w.u8(VERSION);
    w.u8(message.kind());
    w.u32(seq);
    // payload_len <= MAX_PAYLOAD (const-asserted for every kind).
    w.u16(payload_len as u16);
    message.write_payload(&mut w);
    let body = len - CRC_LEN;
    let crc = crc32(w.buf.get(..body).unwrap_or(&[]));
    w.u32(crc);
    Ok(len)
}

/// Decodes the frame at the front of `bytes`; returns it and the number of bytes it occupied.
///
/// Never panics. Trailing bytes after the frame are left alone. [`DecodeError::Incomplete`]
/// means the bytes so far are a valid prefix; the other errors mean they are not a frame.
pub fn decode(bytes: &[u8]) -> Result<(Frame, usize), DecodeError> {
    let need = |n: usize| DecodeError::Incomplete { needed: n };
    for (i, m) in MAGIC.iter().enumerate() {
        match bytes.get(i) {
            None => return Err(need(HEADER_LEN)),
            Some(b) if b != m => return Err(DecodeError::BadMagic),
            Some(_) => {}
        }
    }
    let header: &[u8; HEADER_LEN] = bytes
        .get(..HEADER_LEN)
        .and_then(|h| h.try_into().ok())
        .ok_or(need(HEADER_LEN))?;
    let [_, _, version, kind, s0, s1, s2, s3, l0, l1] = *header;
    if version != VERSION {
        return Err(DecodeError::BadVersion { got: version });
    }
    if !matches!(kind, KIND_REQUEST | KIND_COSTS | KIND_TOP) {
        return Err(DecodeError::BadKind { got: kind });
    }
    let seq = u32::from_le_bytes([s0, s1, s2, s3]);
    let payload_len = u16::from_le_bytes([l0, l1]);
    if usize::from(payload_len) > MAX_PAYLOAD {
        return Err(DecodeError::BadLength { got: payload_len });
    }
    let body_len = HEADER_LEN + usize::from(payload_len);
    let frame_len = body_len + CRC_LEN;
    let frame = bytes.get(..frame_len).ok_or(need(frame_len))?;
    let (body, crc_bytes) = frame.split_at(body_len);
    let crc_arr: [u8; 4] = crc_bytes.try_into().map_err(|_| need(frame_len))?;
    if crc32(body) != u32::from_le_bytes(crc_arr) {
        return Err(DecodeError::BadCrc { frame_len });
    }
    let mut r = Reader {
        buf: body.get(HEADER_LEN..).unwrap_or(&[]),
        pos: 0,
        frame_len,
    };
    let message = match kind {
        KIND_REQUEST => Message::Request(read_request(&mut r)?),
        KIND_COSTS => Message::Costs(read_costs(&mut r)?),
        _ => Message::Top(read_top(&mut r)?),
    };
    if r.pos != r.buf.len() {
        return Err(r.bad("length"));
    }
    Ok((Frame { seq, message }, frame_len))
}

fn read_request(r: &mut Reader<'_>) -> Result<Request, DecodeError> {
    let plan_version = r.u64("plan_version")?;
    let seed = r.u64("seed")?;
    let rollouts = r.u32("rollouts")?;
    let mode_tag = r.u8("mode")?;
    let n = r.u16("top_n")?;
    let mode = match mode_tag {
        0 => ResponseMode::AllCosts,
        1 if n >= 1 && usize::from(n) <= MAX_TOP => ResponseMode::TopN(n),
        _ => return Err(r.bad("mode")),
    };
    let t0 = r.f32("t0")?;
    let state_len = r.u8("state_len")?;
    let plan_len = r.u16("plan_len")?;
    let mut req = Request {
        plan_version,
        seed,
        rollouts,
        mode,
        t0,
        state_len,
        state: [0.0; MAX_STATE],
        plan_len,
        plan: [0.0; MAX_PLAN],
    };
    r.f32s(&mut req.state, usize::from(state_len), "state_len")?;
    r.f32s(&mut req.plan, usize::from(plan_len), "plan_len")?;
    Ok(req)
}

fn read_costs(r: &mut Reader<'_>) -> Result<CostChunk, DecodeError> {
    let plan_version = r.u64("plan_version")?;
    let rollouts = r.u32("rollouts")?;
    let offset = r.u32("offset")?;
    let non_finite = r.u32("non_finite")?;
    let count = r.u16("count")?;
    let mut c = CostChunk {
        plan_version,
        rollouts,
        offset,
        non_finite,
        count,
        costs: [0.0; CHUNK_COSTS],
    };
    r.f32s(&mut c.costs, usize::from(count), "count")?;
    let end = u64::from(offset) + u64::from(count);
    if end > u64::from(rollouts) {
        return Err(r.bad("offset"));
    }
    Ok(c)
}

fn read_top(r: &mut Reader<'_>) -> Result<TopN, DecodeError> {
    let plan_version = r.u64("plan_version")?;
    let rollouts = r.u32("rollouts")?;
    let non_finite = r.u32("non_finite")?;
    let dropped_mass = r.f32("dropped_mass")?;
    let min_cost = r.f32("min_cost")?;
    let count = r.u16("count")?;
    let mut t = TopN {
        plan_version,
        rollouts,
        non_finite,
        dropped_mass,
        min_cost,
        count,
        pairs: [(0, 0.0); MAX_TOP],
    };
    let bad = r.bad("count");
    for p in t.pairs.get_mut(..usize::from(count)).ok_or(bad)? {
        let k = r.u32("pairs")?;
        if k >= rollouts {
            return Err(r.bad("pairs"));
        }
        *p = (k, r.f32("pairs")?);
    }
    Ok(t)
}

/// The result of [`select_top`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TopSelection {
    /// Pairs written to the front of the output.
    pub count: usize,
    /// The normalised weight mass of the rollouts not selected, in `[0, 1]`.
    pub dropped_mass: f32,
    /// The smallest finite cost (`+inf` when none is finite).
    pub min_cost: f32,
    /// Costs that were NaN or infinite (never selected).
    pub non_finite: u32,
}

/// Picks the `out.len()` largest-weight rollouts of `costs` (the smallest costs), largest weight
/// first, as `(index, cost)` pairs, and the weight mass `sum_{k not picked} w_k` of the rest, with
/// `w_k = exp(-(c_k - min)/lambda) / sum` computed in `f64`. `O(K * n)`, no allocation.
pub fn select_top(costs: &[f32], lambda: f32, out: &mut [(u32, f32)]) -> TopSelection {
    let min = costs
        .iter()
        .filter(|c| c.is_finite())
        .fold(f32::INFINITY, |m, c| m.min(*c));
    let non_finite = costs.iter().filter(|c| !c.is_finite()).count() as u32;
    let inv_lambda = 1.0 / f64::from(lambda);
    let weight = |c: f32| {
        if c.is_finite() {
            libm::exp(-(f64::from(c) - f64::from(min)) * inv_lambda)
        } else {
            0.0
        }
    };
    let total: f64 = costs.iter().map(|c| weight(*c)).sum();
    // Insertion into a sorted (ascending cost) prefix of `out`.
    let mut count = 0usize;
    for (k, &c) in costs.iter().enumerate() {
        if !c.is_finite() {
            continue;
        }
        let pos = out
            .get(..count)
            .unwrap_or(&[])
            .iter()
            .position(|(_, oc)| c < *oc)
            .unwrap_or(count);
        if pos >= out.len() {
            continue;
        }
        let end = (count + 1).min(out.len());
        // Shift pos..end-1 up by one (the last one falls off when full), then insert.
        for j in (pos + 1..end).rev() {
            let prev = out.get(j - 1).copied().unwrap_or((0, 0.0));
            if let Some(d) = out.get_mut(j) {
                *d = prev;
            }
        }
        if let Some(d) = out.get_mut(pos) {
            *d = (k as u32, c);
        }
        count = end;
    }
    let kept: f64 = out
        .get(..count)
        .unwrap_or(&[])
        .iter()
        .map(|(_, c)| weight(*c))
        .sum();
    let dropped = if total > 0.0 {
        ((total - kept) / total).max(0.0)
    } else {
        0.0
    };
    TopSelection {
        count,
        dropped_mass: dropped as f32,
        min_cost: min,
        non_finite,
    }
}

/// A stream decoder: feed it bytes as they arrive, poll it for frames.
///
/// Bytes before a magic are skipped; a frame whose CRC or payload is bad is skipped whole (its
/// header's length) and reported once, so that a caller can count corrupted frames; a bad
/// header drops one byte and rescans. Its buffer holds one frame ([`MAX_FRAME`] bytes).
#[derive(Clone, Debug)]
pub struct Receiver {
    buf: [u8; MAX_FRAME],
    len: usize,
    /// Bytes skipped while hunting for a frame start.
    skipped: u32,
}

impl Default for Receiver {
    fn default() -> Self {
        Self::new()
    }
}

impl Receiver {
    /// An empty receiver.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            skipped: 0,
        }
    }

    /// Bytes skipped so far while hunting for a frame start.
    pub fn skipped(&self) -> u32 {
        self.skipped
    }

    /// Drops any partial frame (e.g. after the peer restarted).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Appends one byte. Call [`poll`](Self::poll) after each byte (or batch of bytes).
    pub fn push(&mut self, byte: u8) {
        if self.len == 0 && MAGIC.first() != Some(&byte) {
            self.skipped = self.skipped.saturating_add(1);
            return;
        }
        if let Some(slot) = self.buf.get_mut(self.len) {
            *slot = byte;
            self.len += 1;
        } else {
            // Cannot happen: a full buffer always holds a decidable frame and poll drains it.
            self.drop_front(1);
        }
    }

    /// The next complete frame or error in the buffer, if any; call until it returns `None`.
    pub fn poll(&mut self) -> Option<Result<Frame, DecodeError>> {
        loop {
            if self.len == 0 {
                return None;
            }
            let bytes = self.buf.get(..self.len).unwrap_or(&[]);
            match decode(bytes) {
                Ok((frame, used)) => {
                    self.drop_front(used);
                    return Some(Ok(frame));
                }
                Err(DecodeError::Incomplete { .. }) => return None,
                Err(e) => match e.frame_len() {
                    Some(n) => {
                        self.drop_front(n);
                        return Some(Err(e));
                    }
                    None => {
                        // Not a frame start: drop a byte and look again (silently: noise).
                        self.drop_front(1);
                        self.skipped = self.skipped.saturating_add(1);
                    }
                },
            }
        }
    }

    /// Removes the first `n` bytes, then skips to the next magic start byte.
    fn drop_front(&mut self, n: usize) {
        self.shift_left(n);
        let start = self
            .buf
            .get(..self.len)
            .unwrap_or(&[])
            .iter()
            .position(|b| Some(b) == MAGIC.first())
            .unwrap_or(self.len);
        if start > 0 {
            self.shift_left(start);
            self.skipped = self.skipped.saturating_add(start as u32);
        }
    }

    /// Moves bytes `n..len` to the front (written out: no index can be out of range).
    fn shift_left(&mut self, n: usize) {
        let n = n.min(self.len);
        if n == 0 {
            return;
        }
        for i in n..self.len {
            let v = self.buf.get(i).copied().unwrap_or(0);
            if let Some(d) = self.buf.get_mut(i - n) {
                *d = v;
            }
        }
        self.len -= n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request() -> Request {
        let plan: std::vec::Vec<f32> = (0..50).map(|i| i as f32 * 0.25).collect();
        Request::new(
            7,
            0xDEAD_BEEF,
            1024,
            ResponseMode::TopN(16),
            0.5,
            &[0.0, 1.0, -2.0, 3.5],
            &plan,
        )
        .unwrap()
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        assert_eq!(crc32(b"a"), 0xE8B7_BE43);
    }

    #[test]
    fn every_kind_round_trips() {
        let costs: std::vec::Vec<f32> = (0..CHUNK_COSTS).map(|i| 1e3 + i as f32).collect();
        let pairs: std::vec::Vec<(u32, f32)> = (0..MAX_TOP as u32).map(|i| (i, i as f32)).collect();
        let messages = [
            Message::Request(request()),
            Message::Costs(CostChunk::new(7, 1024, 128, 2, &costs).unwrap()),
            Message::Top(TopN::new(7, 1024, 0, 1e-3, 12.5, &pairs).unwrap()),
        ];
        for (seq, m) in messages.iter().enumerate() {
            let mut buf = [0u8; MAX_FRAME];
            let n = encode(seq as u32, m, &mut buf).unwrap();
            assert_eq!(n, m.encoded_len());
            assert!(n <= MAX_FRAME);
            let (frame, used) = decode(&buf[..n + 3]).unwrap();
            assert_eq!(used, n);
            assert_eq!(frame.seq, seq as u32);
            assert_eq!(&frame.message, m);
        }
    }

    #[test]
    fn every_single_bit_flip_is_detected() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(3, &Message::Request(request()), &mut buf).unwrap();
        for bit in 0..n * 8 {
            let mut b = buf;
            b[bit / 8] ^= 1 << (bit % 8);
            assert!(decode(&b[..n]).is_err(), "flip of bit {bit} went unnoticed");
        }
    }

    #[test]
    fn every_prefix_is_incomplete_and_oversized_fields_are_refused() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(3, &Message::Request(request()), &mut buf).unwrap();
        for len in 0..n {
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
            encode(0, &Message::Request(request()), &mut small),
            Err(EncodeError::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn a_consistent_crc_over_a_bad_payload_is_refused() {
        // A cost chunk reaching past K, with a valid CRC.
        let chunk = CostChunk::new(1, 10, 5, 0, &[1.0; 8]).unwrap();
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(0, &Message::Costs(chunk), &mut buf).unwrap();
        assert_eq!(
            decode(&buf[..n]),
            Err(DecodeError::BadPayload {
                field: "offset",
                frame_len: n
            })
        );
    }

    #[test]
    fn receiver_resynchronises_after_noise_and_a_corrupt_frame() {
        let mut a = [0u8; MAX_FRAME];
        let na = encode(1, &Message::Request(request()), &mut a).unwrap();
        let mut stream = std::vec::Vec::new();
        stream.extend_from_slice(&[0x00, 0xA5, 0x13, 0xFF]);
        let mut bad = a;
        bad[40] ^= 0x10;
        stream.extend_from_slice(&bad[..na]);
        stream.extend_from_slice(&a[..na]);
        let mut rx = Receiver::new();
        let (mut ok, mut crc) = (0, 0);
        for b in stream {
            rx.push(b);
            while let Some(ev) = rx.poll() {
                match ev {
                    Ok(f) => {
                        assert_eq!(f.seq, 1);
                        ok += 1;
                    }
                    Err(DecodeError::BadCrc { .. }) => crc += 1,
                    Err(e) => panic!("unexpected {e}"),
                }
            }
        }
        assert_eq!((ok, crc), (1, 1));
        assert!(rx.skipped() >= 3);
    }
    #[test]
    fn select_top_picks_the_smallest_costs_and_reports_the_rest() {
        let costs = [5.0f32, 1.0, f32::NAN, 3.0, 2.0, 4.0];
        let mut out = [(0u32, 0.0f32); 3];
        let sel = select_top(&costs, 1.0, &mut out);
        assert_eq!(sel.count, 3);
        assert_eq!(out, [(1, 1.0), (4, 2.0), (3, 3.0)]);
        assert_eq!(sel.non_finite, 1);
        assert_eq!(sel.min_cost, 1.0);
        // Direct: weights exp(-(c - 1)) of 1, 2, 3 against all five finite ones.
        let w = |c: f64| (-(c - 1.0)).exp();
        let all: f64 = [5.0, 1.0, 3.0, 2.0, 4.0].iter().map(|c| w(*c)).sum();
        let want = (w(4.0) + w(5.0)) / all;
        assert!((f64::from(sel.dropped_mass) - want).abs() < 1e-6);
        // Fewer candidates than slots.
        let mut big = [(0u32, 0.0f32); 8];
        let sel = select_top(&costs, 1.0, &mut big);
        assert_eq!(sel.count, 5);
        assert!(sel.dropped_mass.abs() < 1e-7);
    }
}
