//! Why a message cannot be encoded, or bytes are not a frame.

use core::fmt;

use super::{MAX_PAYLOAD, MAX_TOP, VERSION};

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
    /// A field violates the message's rules (the decoder would refuse the frame).
    Invalid {
        /// The field.
        field: &'static str,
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
            Self::Invalid { field } => write!(f, "field {field} breaks the message's rules"),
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
    /// The first two bytes are not [`MAGIC`](super::MAGIC).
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
    /// The CRC does not match: the frame (as long as its header claims) is corrupt.
    BadCrc {
        /// The length the header claimed, header to CRC.
        frame_len: usize,
    },
    /// A keyed decoder got a frame without a MAC tag.
    Unauthenticated {
        /// The whole frame's length, header to CRC.
        frame_len: usize,
    },
    /// The MAC tag does not match the key: forged or corrupted.
    BadMac {
        /// The whole frame's length, header to CRC.
        frame_len: usize,
    },
    /// The CRC (and MAC, if keyed) matched but the payload is inconsistent.
    BadPayload {
        /// The field that is wrong.
        field: &'static str,
        /// The whole frame's length, header to CRC.
        frame_len: usize,
        /// The frame's session, so that a refusal can name the request.
        session: u32,
        /// The frame's sequence number.
        seq: u32,
    },
    /// The stream stopped inside a frame whose header claims more bytes than came
    /// ([`Receiver::abandon_partial`](super::Receiver::abandon_partial)).
    Truncated {
        /// Bytes of it that arrived.
        have: usize,
        /// Bytes its header claimed.
        claimed: usize,
    },
}

impl DecodeError {
    /// For an error detected after a valid header: how many bytes the bad frame claims.
    pub fn frame_len(&self) -> Option<usize> {
        match *self {
            Self::BadCrc { frame_len }
            | Self::Unauthenticated { frame_len }
            | Self::BadMac { frame_len }
            | Self::BadPayload { frame_len, .. } => Some(frame_len),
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
            Self::Unauthenticated { frame_len } => {
                write!(
                    f,
                    "a {frame_len}-byte frame without a MAC tag on a keyed link"
                )
            }
            Self::BadMac { frame_len } => write!(f, "MAC mismatch in a {frame_len}-byte frame"),
            Self::BadPayload { field, .. } => write!(f, "inconsistent payload field {field}"),
            Self::Truncated { have, claimed } => {
                write!(f, "frame cut off after {have} of {claimed} bytes")
            }
        }
    }
}

impl core::error::Error for DecodeError {}
