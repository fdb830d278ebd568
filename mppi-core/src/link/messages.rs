//! The four messages, their payload layouts and the rules a decoded payload must satisfy.
//!
//! Payloads (after the header):
//!
//! ```text
//! request   plan_version u64, seed u64, config_hash u64, rollouts u32, mode u8 (0 all, 1 top),
//!           top_n u16, t0 f32, state_len u8, plan_len u16, state f32 x state_len,
//!           plan f32 x plan_len
//! costs     plan_version u64, rollouts u32, offset u32, non_finite u32, count u16,
//!           costs f32 x count
//! top-n     plan_version u64, rollouts u32, non_finite u32, dropped_mass f32, min_cost f32,
//!           count u16, (index u32, cost f32) x count
//! refusal   plan_version u64, code u8, detail u64
//! ```

use super::frame::{Reader, Writer};
use super::{
    CHUNK_COSTS, DecodeError, EncodeError, HEADER_LEN, MAX_PAYLOAD, MAX_PLAN, MAX_STATE, MAX_TOP,
    Message, TAG_LEN,
};

const KIND_REQUEST: u8 = 1;
const KIND_COSTS: u8 = 2;
const KIND_TOP: u8 = 3;
const KIND_REFUSAL: u8 = 4;

// Payload sizes: fixed part + variable part.
const REQUEST_FIXED: usize = 8 + 8 + 8 + 4 + 1 + 2 + 4 + 1 + 2;
const COSTS_FIXED: usize = 8 + 4 + 4 + 4 + 2;
const TOP_FIXED: usize = 8 + 4 + 4 + 4 + 4 + 2;
const REFUSAL_LEN: usize = 8 + 1 + 8;

// Every frame kind fits the payload bound.
const _: () = assert!(REQUEST_FIXED + 4 * (MAX_STATE + MAX_PLAN) <= MAX_PAYLOAD);
const _: () = assert!(COSTS_FIXED + 4 * CHUNK_COSTS <= MAX_PAYLOAD);
const _: () = assert!(TOP_FIXED + 8 * MAX_TOP <= MAX_PAYLOAD);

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
    /// [`config_hash`](super::config_hash) of the controller's configuration and model: the
    /// sampler refuses a request whose hash differs from its own.
    pub config_hash: u64,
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
    const EMPTY: Self = Self {
        plan_version: 0,
        seed: 0,
        config_hash: 0,
        rollouts: 0,
        mode: ResponseMode::AllCosts,
        t0: 0.0,
        state_len: 0,
        state: [0.0; MAX_STATE],
        plan_len: 0,
        plan: [0.0; MAX_PLAN],
    };

    /// A request (with `config_hash` 0: set it before sending); fails when the state or the
    /// plan exceed [`MAX_STATE`] / [`MAX_PLAN`], or a top-n count is outside `1..=MAX_TOP`.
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
            config_hash: 0,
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
///
/// Rules (checked by [`CostChunk::new`] and the decoder): `offset` is a multiple of
/// [`CHUNK_COSTS`] below `K`, the chunk holds `min(CHUNK_COSTS, K - offset)` costs, and
/// `non_finite <= K`.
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
    const EMPTY: Self = Self {
        plan_version: 0,
        rollouts: 0,
        offset: 0,
        non_finite: 0,
        count: 0,
        costs: [0.0; CHUNK_COSTS],
    };

    /// A chunk; fails when `costs` is longer than [`CHUNK_COSTS`] or the rules above fail.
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
        c.rule()
            .map_or(Ok(c), |field| Err(EncodeError::Invalid { field }))
    }

    /// The costs of rollouts `offset ..`.
    pub fn costs(&self) -> &[f32] {
        self.costs.get(..usize::from(self.count)).unwrap_or(&[])
    }

    /// The first rule broken, if any.
    fn rule(&self) -> Option<&'static str> {
        let (k, offset) = (u64::from(self.rollouts), u64::from(self.offset));
        let expected = (CHUNK_COSTS as u64).min(k.saturating_sub(offset));
        if offset >= k || !offset.is_multiple_of(CHUNK_COSTS as u64) {
            Some("offset")
        } else if u64::from(self.count) != expected {
            Some("count")
        } else if self.non_finite > self.rollouts {
            Some("non_finite")
        } else {
            None
        }
    }
}

/// The `n` largest-weight rollouts and the weight mass of the others.
///
/// Rules (checked by [`TopN::new`] and the decoder): at least one pair; indices below `K` and
/// distinct; costs finite and ascending (largest weight first), the first equal to `min_cost`;
/// `dropped_mass` in `[0, 1]`; `non_finite <= K - count`.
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
    const EMPTY: Self = Self {
        plan_version: 0,
        rollouts: 0,
        non_finite: 0,
        dropped_mass: 0.0,
        min_cost: 0.0,
        count: 0,
        pairs: [(0, 0.0); MAX_TOP],
    };

    /// A top-n answer; fails when there are more than [`MAX_TOP`] pairs or a rule above fails.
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
        t.rule()
            .map_or(Ok(t), |field| Err(EncodeError::Invalid { field }))
    }

    /// The `(rollout index, total cost)` pairs, largest weight first.
    pub fn pairs(&self) -> &[(u32, f32)] {
        self.pairs.get(..usize::from(self.count)).unwrap_or(&[])
    }

    /// The first rule broken, if any. `O(n^2)` over at most [`MAX_TOP`] pairs.
    fn rule(&self) -> Option<&'static str> {
        let pairs = self.pairs();
        let Some(&(_, first)) = pairs.first() else {
            return Some("count");
        };
        if !(0.0..=1.0).contains(&self.dropped_mass) {
            return Some("dropped_mass");
        }
        if first != self.min_cost {
            return Some("min_cost");
        }
        if u64::from(self.non_finite) + pairs.len() as u64 > u64::from(self.rollouts) {
            return Some("non_finite");
        }
        let mut prev = first;
        for (i, &(k, c)) in pairs.iter().enumerate() {
            if k >= self.rollouts || !c.is_finite() || c < prev {
                return Some("pairs");
            }
            prev = c;
            if pairs.get(..i).unwrap_or(&[]).iter().any(|&(j, _)| j == k) {
                return Some("duplicate index");
            }
        }
        None
    }
}

/// Why the sampler refused a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RefusalCode {
    /// The request's payload is inconsistent (`detail` 0).
    BadRequest,
    /// `K` exceeds the sampler's bound (`detail`: the bound).
    TooManyRollouts,
    /// The state or plan length does not fit the sampler's model (`detail`: the expected
    /// length).
    Shape,
    /// The configuration hash differs from the sampler's (`detail`: the sampler's hash).
    ConfigMismatch,
    /// The parameters with the request's seed and `K` do not validate (`detail` 0).
    Params,
    /// A keyed sampler got a request without a valid MAC (`detail` 0).
    Unauthenticated,
    /// The sequence number was already served in this session (`detail`: the last one).
    Replay,
}

impl RefusalCode {
    const ALL: [Self; 7] = [
        Self::BadRequest,
        Self::TooManyRollouts,
        Self::Shape,
        Self::ConfigMismatch,
        Self::Params,
        Self::Unauthenticated,
        Self::Replay,
    ];

    /// The code on the wire.
    pub fn as_u8(self) -> u8 {
        match self {
            Self::BadRequest => 1,
            Self::TooManyRollouts => 2,
            Self::Shape => 3,
            Self::ConfigMismatch => 4,
            Self::Params => 5,
            Self::Unauthenticated => 6,
            Self::Replay => 7,
        }
    }

    fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.as_u8() == v)
    }
}

/// The sampler's refusal of a request, with a reason.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Refusal {
    /// The plan version of the refused request (0 when it could not be read).
    pub plan_version: u64,
    /// Why.
    pub code: RefusalCode,
    /// A number that goes with the code (see [`RefusalCode`]).
    pub detail: u64,
}

fn check_mode(mode: ResponseMode) -> Result<(), EncodeError> {
    match mode {
        ResponseMode::TopN(n) if n == 0 || usize::from(n) > MAX_TOP => {
            Err(EncodeError::TopCount { n })
        }
        _ => Ok(()),
    }
}

fn copy_into<V: Copy>(dst: &mut [V], src: &[V], field: &'static str) -> Result<usize, EncodeError> {
    if src.len() > dst.len() {
        return Err(EncodeError::TooLong {
            field,
            len: src.len(),
            max: dst.len(),
        });
    }
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s;
    }
    Ok(src.len())
}

impl Message {
    pub(super) fn kind(&self) -> u8 {
        match self {
            Self::Request(_) => KIND_REQUEST,
            Self::Costs(_) => KIND_COSTS,
            Self::Top(_) => KIND_TOP,
            Self::Refused(_) => KIND_REFUSAL,
        }
    }

    pub(super) fn is_kind(kind: u8) -> bool {
        matches!(kind, KIND_REQUEST | KIND_COSTS | KIND_TOP | KIND_REFUSAL)
    }

    /// The rules of the message (a message built by hand may break them).
    pub(super) fn check(&self) -> Result<(), EncodeError> {
        let rule = match self {
            Self::Request(r) => return check_mode(r.mode),
            Self::Costs(c) => c.rule(),
            Self::Top(t) => t.rule(),
            Self::Refused(_) => None,
        };
        rule.map_or(Ok(()), |field| Err(EncodeError::Invalid { field }))
    }

    pub(super) fn payload_len(&self) -> usize {
        match self {
            Self::Request(r) => {
                REQUEST_FIXED + 4 * (usize::from(r.state_len) + usize::from(r.plan_len))
            }
            Self::Costs(c) => COSTS_FIXED + 4 * usize::from(c.count),
            Self::Top(t) => TOP_FIXED + 8 * usize::from(t.count),
            Self::Refused(_) => REFUSAL_LEN,
        }
    }

    /// The frame's size on the wire without a MAC tag (add [`TAG_LEN`] with one).
    pub fn encoded_len(&self) -> usize {
        HEADER_LEN + self.payload_len() + super::CRC_LEN
    }

    /// The frame's size on the wire with a MAC tag.
    pub fn encoded_len_tagged(&self) -> usize {
        self.encoded_len() + TAG_LEN
    }

    pub(super) fn write_payload(&self, w: &mut Writer<'_>) {
        match self {
            Self::Request(r) => {
                w.u64(r.plan_version);
                w.u64(r.seed);
                w.u64(r.config_hash);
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
            Self::Refused(f) => {
                w.u64(f.plan_version);
                w.u8(f.code.as_u8());
                w.u64(f.detail);
            }
        }
    }

    /// Reads a payload of `kind` (one of `is_kind`) into `out` and checks its rules.
    ///
    /// In place: a message is up to 900 bytes, and the receiver decodes into the one it holds
    /// instead of moving a fresh one through several stack frames. A slot of another kind is
    /// reset first; on an error `out` holds a partial message (the caller discards it).
    pub(super) fn read_payload_into(
        kind: u8,
        r: &mut Reader<'_>,
        out: &mut Self,
    ) -> Result<(), DecodeError> {
        match kind {
            KIND_REQUEST => {
                if !matches!(out, Self::Request(_)) {
                    *out = Self::Request(Request::EMPTY);
                }
                if let Self::Request(req) = out {
                    read_request(r, req)?;
                }
            }
            KIND_COSTS => {
                if !matches!(out, Self::Costs(_)) {
                    *out = Self::Costs(CostChunk::EMPTY);
                }
                if let Self::Costs(c) = out {
                    read_costs(r, c)?;
                }
            }
            KIND_TOP => {
                if !matches!(out, Self::Top(_)) {
                    *out = Self::Top(TopN::EMPTY);
                }
                if let Self::Top(t) = out {
                    read_top(r, t)?;
                }
            }
            _ => *out = Self::Refused(read_refusal(r)?),
        }
        match out.check() {
            Ok(()) => Ok(()),
            Err(EncodeError::Invalid { field }) => Err(r.bad(field)),
            Err(_) => Err(r.bad("mode")),
        }
    }

    /// A placeholder message for a decoder's slot: all zero bits, so that a receiver in a
    /// `static` stays in `.bss` instead of taking its size again in flash (`.data`).
    pub(super) const EMPTY: Self = Self::Request(Request::EMPTY);
}

fn read_request(r: &mut Reader<'_>, req: &mut Request) -> Result<(), DecodeError> {
    req.plan_version = r.u64("plan_version")?;
    req.seed = r.u64("seed")?;
    req.config_hash = r.u64("config_hash")?;
    req.rollouts = r.u32("rollouts")?;
    let mode_tag = r.u8("mode")?;
    let n = r.u16("top_n")?;
    req.mode = match mode_tag {
        0 => ResponseMode::AllCosts,
        1 => ResponseMode::TopN(n),
        _ => return Err(r.bad("mode")),
    };
    req.t0 = r.f32("t0")?;
    req.state_len = r.u8("state_len")?;
    req.plan_len = r.u16("plan_len")?;
    r.f32s(&mut req.state, usize::from(req.state_len), "state_len")?;
    r.f32s(&mut req.plan, usize::from(req.plan_len), "plan_len")
}

fn read_costs(r: &mut Reader<'_>, c: &mut CostChunk) -> Result<(), DecodeError> {
    c.plan_version = r.u64("plan_version")?;
    c.rollouts = r.u32("rollouts")?;
    c.offset = r.u32("offset")?;
    c.non_finite = r.u32("non_finite")?;
    c.count = r.u16("count")?;
    r.f32s(&mut c.costs, usize::from(c.count), "count")
}

fn read_top(r: &mut Reader<'_>, t: &mut TopN) -> Result<(), DecodeError> {
    t.plan_version = r.u64("plan_version")?;
    t.rollouts = r.u32("rollouts")?;
    t.non_finite = r.u32("non_finite")?;
    t.dropped_mass = r.f32("dropped_mass")?;
    t.min_cost = r.f32("min_cost")?;
    t.count = r.u16("count")?;
    let bad = r.bad("count");
    let (used, rest) = t
        .pairs
        .split_at_mut_checked(usize::from(t.count))
        .ok_or(bad)?;
    for p in used {
        *p = (r.u32("pairs")?, r.f32("pairs")?);
    }
    // Entries past `count` are zero, as in a message built by `TopN::new`, so that frames
    // compare equal whatever the slot held before.
    rest.iter_mut().for_each(|p| *p = (0, 0.0));
    Ok(())
}

fn read_refusal(r: &mut Reader<'_>) -> Result<Refusal, DecodeError> {
    let plan_version = r.u64("plan_version")?;
    let code = r.u8("code")?;
    let code = RefusalCode::from_u8(code).ok_or(r.bad("code"))?;
    Ok(Refusal {
        plan_version,
        code,
        detail: r.u64("detail")?,
    })
}
