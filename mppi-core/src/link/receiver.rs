//! The stream decoder: it finds frames in a byte stream without losing a valid one.

use super::frame::{KIND_TAGGED, decode_into};
use super::{CRC_LEN, DecodeError, Frame, HEADER_LEN, Key, MAGIC, MAX_FRAME, TAG_LEN};

/// The frame length a header claims (the header's own length while it is incomplete).
fn claimed_len(bytes: &[u8]) -> usize {
    match (bytes.get(3), bytes.get(12), bytes.get(13)) {
        (Some(&kind), Some(&l0), Some(&l1)) => {
            let tag = if kind & KIND_TAGGED != 0 { TAG_LEN } else { 0 };
            HEADER_LEN + usize::from(u16::from_le_bytes([l0, l1])) + tag + CRC_LEN
        }
        _ => HEADER_LEN,
    }
}

/// A stream decoder: feed it bytes as they arrive, poll it for frames.
///
/// - Bytes before a magic are skipped and counted ([`skipped`](Self::skipped)).
/// - A bad header (version, kind, length) is not a frame start: one byte is dropped and the
///   scan goes on; counted in [`bad_headers`](Self::bad_headers).
/// - A frame whose CRC (or MAC) fails is reported once, and the scan resumes one byte after its
///   start: its header may be the corrupt part (a flipped length claims a span that holds valid
///   frames), so the next magic inside that span is tried before anything is thrown away.
/// - A frame whose CRC matches but whose payload breaks the rules is reported and skipped whole
///   (its bytes are intact, so nothing inside it is a frame).
/// - [`abandon_partial`](Self::abandon_partial) gives up on a frame that never completes (its
///   length claimed more than came) and rescans its bytes.
///
/// Its buffer holds one frame ([`MAX_FRAME`] bytes), and it decodes into a [`Frame`] it holds
/// and lends out ([`poll`](Self::poll)): a frame is up to 900 bytes, and moving it by value
/// through the decoder, the receiver and the caller's handler cost a microcontroller several
/// KiB of stack.
#[derive(Clone, Debug)]
pub struct Receiver {
    buf: [u8; MAX_FRAME],
    len: usize,
    /// The length the buffered frame's (valid, complete) header claims; 0 until one is seen.
    /// Until that many bytes are in, `poll` has nothing to decide and does not decode.
    claimed: usize,
    frame: Frame,
    key: Option<Key>,
    skipped: u32,
    bad_headers: u32,
}

impl Default for Receiver {
    fn default() -> Self {
        Self::new()
    }
}

impl Receiver {
    /// An empty receiver that accepts frames with or without a MAC tag (unverified).
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            claimed: 0,
            frame: Frame::EMPTY,
            key: None,
            skipped: 0,
            bad_headers: 0,
        }
    }

    /// An empty receiver that accepts only frames whose MAC tag matches `key`.
    #[cfg(feature = "mac")]
    pub const fn keyed(key: Key) -> Self {
        let mut r = Self::new();
        r.key = Some(key);
        r
    }

    /// Bytes skipped so far while hunting for a frame start.
    pub fn skipped(&self) -> u32 {
        self.skipped
    }

    /// Magic bytes followed by an impossible header, so far.
    pub fn bad_headers(&self) -> u32 {
        self.bad_headers
    }

    /// Bytes buffered (a partial frame).
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Drops any partial frame without looking inside it (e.g. the peer restarted).
    pub fn clear(&mut self) {
        self.len = 0;
        self.claimed = 0;
    }

    /// Gives up on the partial frame at the front, if any: reports it as
    /// [`DecodeError::Truncated`] and rescans its bytes after its first, so that complete
    /// frames inside it come out of the following [`poll`](Self::poll)s. Call it when the
    /// stream has gone quiet (e.g. at an answer's deadline), after `poll` returned `None`; a
    /// whole frame in the buffer is left to `poll`.
    pub fn abandon_partial(&mut self) -> Option<DecodeError> {
        if self.len == 0 {
            return None;
        }
        // `poll` leaves bytes only when they are an incomplete frame: no need to decode them
        // again (and hold a whole `Frame` on the stack) to know what the header claimed.
        let have = self.len;
        let claimed = claimed_len(self.buf.get(..self.len).unwrap_or(&[]));
        if have >= claimed {
            return None; // a whole frame: `poll` decides it
        }
        self.drop_front(1);
        Some(DecodeError::Truncated { have, claimed })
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
    /// The frame is the receiver's own, lent until the next call (copy it to keep it).
    pub fn poll(&mut self) -> Option<Result<&Frame, DecodeError>> {
        loop {
            // A valid header was seen and its frame is not complete yet: nothing to decode.
            // (Checked per byte; decoding per byte would parse the header each time.)
            if self.len == 0 || self.len < self.claimed {
                return None;
            }
            let bytes = self.buf.get(..self.len).unwrap_or(&[]);
            match decode_into(bytes, self.key.as_ref(), &mut self.frame) {
                Ok(used) => {
                    self.drop_front(used);
                    return Some(Ok(&self.frame));
                }
                Err(DecodeError::Incomplete { needed }) => {
                    // While the header is incomplete each new byte may reveal it impossible
                    // (rejected at once); past it, only the frame's full length matters.
                    if needed > HEADER_LEN {
                        self.claimed = needed;
                    }
                    return None;
                }
                Err(
                    e @ (DecodeError::BadCrc { .. }
                    | DecodeError::BadMac { .. }
                    | DecodeError::Unauthenticated { .. }),
                ) => {
                    // The claimed span is untrusted: look for a frame inside it.
                    self.drop_front(1);
                    return Some(Err(e));
                }
                Err(e) => match e.frame_len() {
                    Some(n) => {
                        self.drop_front(n);
                        return Some(Err(e));
                    }
                    None => {
                        // Not a frame start: drop a byte and look again.
                        if !matches!(e, DecodeError::BadMagic) {
                            self.bad_headers = self.bad_headers.saturating_add(1);
                        }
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
        // A new front: its header is not known yet.
        self.claimed = 0;
        for i in n..self.len {
            let v = self.buf.get(i).copied().unwrap_or(0);
            if let Some(d) = self.buf.get_mut(i - n) {
                *d = v;
            }
        }
        self.len -= n;
    }
}
