//! The offload wire protocol: fixed-layout frames between a controller that owns the plan (e.g.
//! firmware) and a sampler that computes rollout costs (e.g. a host with a GPU).
//!
//! The controller sends a [`Request`]: the plan version (its iteration counter), the noise seed,
//! `K`, a hash of the configuration both sides must share ([`config_hash`]), the state and the
//! plan. The sampler simulates the `K` rollouts with the noise of `(seed, plan version, k)` (see
//! [`noise`](crate::noise)) and answers either with every cost, in [`CostChunk`]s of at most
//! [`CHUNK_COSTS`], or with the `n` largest-weight `(index, cost)` pairs and the weight mass it
//! dropped ([`TopN`]), or refuses with a [`Refusal`]. The perturbations never cross the link: the
//! controller regenerates them from the seed and applies the update itself, so it keeps authority
//! over the plan and keeps executing the shifted plan when no answer comes.
//!
//! A frame on the wire, all integers and floats little-endian:
//!
//! ```text
//! offset  size  field
//! 0       2     magic 0xA5 0x5A
//! 2       1     protocol version (VERSION = 2)
//! 3       1     kind: 1 request, 2 cost chunk, 3 top-n, 4 refusal; bit 7 set: a MAC tag follows
//!               the payload
//! 4       4     session: the controller's boot nonce (a response repeats its request's)
//! 8       4     sequence number (a response repeats its request's)
//! 12      2     payload length L (<= MAX_PAYLOAD)
//! 14      L     payload (layout per kind, see `messages`)
//! 14+L    16    only with bit 7 of the kind: HMAC-SHA256 over bytes 0 .. 14+L, first 16 bytes
//! then    4     CRC-32 (IEEE 802.3: reflected, poly 0xEDB88320, init and xorout 0xFFFFFFFF)
//!               over every byte before it
//! ```
//!
//! [`decode`] is a pure function over `&[u8]` that never panics; [`Receiver`] resynchronises a
//! byte stream on it without losing a valid frame (after a CRC failure it looks for the next
//! frame inside the span the bad frame claimed) and reports every corrupted frame once, so that
//! a caller can count it. The MAC (feature `mac`) is optional: the default build carries no
//! cryptography and a frame without a tag costs nothing extra.

mod error;
mod frame;
mod hash;
#[cfg(feature = "mac")]
mod mac;
mod messages;
mod receiver;
mod select;

use core::fmt;

pub use error::{DecodeError, EncodeError};
pub use frame::{crc32, decode, encode};
#[cfg(feature = "mac")]
pub use frame::{decode_keyed, encode_keyed};
pub use hash::{Fnv64, config_hash};
pub use messages::{CostChunk, Refusal, RefusalCode, Request, ResponseMode, TopN};
pub use receiver::Receiver;
pub use select::{TopSelection, select_top};

/// The protocol version carried by every frame (2: session nonce, configuration hash,
/// refusals, optional MAC).
pub const VERSION: u8 = 2;
/// The two bytes every frame starts with.
pub const MAGIC: [u8; 2] = [0xA5, 0x5A];
/// Bytes before the payload: magic, version, kind, session, sequence, length.
pub const HEADER_LEN: usize = 14;
/// Bytes of the trailing CRC.
pub const CRC_LEN: usize = 4;
/// Bytes of the MAC tag of an authenticated frame.
pub const TAG_LEN: usize = 16;
/// Bytes of a MAC key.
pub const KEY_LEN: usize = 32;
/// The largest payload a frame may carry.
pub const MAX_PAYLOAD: usize = 1024;
/// The largest frame on the wire (authenticated, with the largest payload).
pub const MAX_FRAME: usize = HEADER_LEN + MAX_PAYLOAD + TAG_LEN + CRC_LEN;
/// The largest state dimension a request carries.
pub const MAX_STATE: usize = 16;
/// The largest plan (`N * NU` values) a request carries.
pub const MAX_PLAN: usize = 192;
/// The most costs in one [`CostChunk`].
pub const CHUNK_COSTS: usize = 128;
/// The most pairs in one [`TopN`] response.
pub const MAX_TOP: usize = 64;

/// A shared secret for the frame MAC. Its `Debug` output never shows the bytes.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Key([u8; KEY_LEN]);

impl Key {
    /// A key from its bytes (provisioned per device, never sent on the link).
    pub const fn new(bytes: [u8; KEY_LEN]) -> Self {
        Self(bytes)
    }

    #[cfg(feature = "mac")]
    pub(crate) fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }
}

impl fmt::Debug for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Key(..)")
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
    /// Sampler to controller: the request cannot be answered.
    Refused(Refusal),
}

/// A decoded frame: where it belongs and the message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// The controller's session (boot nonce); a response repeats its request's.
    pub session: u32,
    /// The sequence number (a response repeats its request's).
    pub seq: u32,
    /// Whether the frame carried a MAC tag (verified when decoded with a key).
    pub tagged: bool,
    /// The content.
    pub message: Message,
}

impl Frame {
    /// A decoder's empty slot.
    pub(crate) const EMPTY: Self = Self {
        session: 0,
        seq: 0,
        tagged: false,
        message: Message::EMPTY,
    };
}

#[cfg(test)]
mod tests;
