//! The frame MAC: HMAC-SHA256 (RustCrypto `hmac` + `sha2`, no_std, no allocation) over the
//! header and payload, truncated to [`TAG_LEN`] bytes. The header holds the session and the
//! sequence number, so a tag also binds a frame to its request: a replayed frame fails the
//! receiver's session and sequence checks even though its tag is valid.

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

use super::{Key, TAG_LEN};

type HmacSha256 = Hmac<Sha256>;

fn mac(key: &Key, signed: &[u8]) -> HmacSha256 {
    // HMAC takes a key of any length: `new_from_slice` cannot fail here.
    let mut m = match <HmacSha256 as KeyInit>::new_from_slice(key.bytes()) {
        Ok(m) => m,
        Err(_) => <HmacSha256 as KeyInit>::new(&Default::default()),
    };
    m.update(signed);
    m
}

/// The tag of `signed` (header and payload).
pub(super) fn tag(key: &Key, signed: &[u8]) -> [u8; TAG_LEN] {
    let full = mac(key, signed).finalize().into_bytes();
    let mut out = [0u8; TAG_LEN];
    for (d, s) in out.iter_mut().zip(full.iter()) {
        *d = *s;
    }
    out
}

/// Whether `tag` is the tag of `signed`, compared in constant time.
pub(super) fn verify(key: &Key, signed: &[u8], tag: &[u8]) -> bool {
    tag.len() == TAG_LEN && mac(key, signed).verify_truncated_left(tag).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hmac_sha256_matches_rfc_4231_case_2_truncated() {
        // RFC 4231 test case 2 uses a 4-byte key; HMAC pads it with zeros to the block, which
        // is exactly what a 32-byte key of "Jefe" followed by zeros gives.
        let mut k = [0u8; 32];
        k[..4].copy_from_slice(b"Jefe");
        let t = tag(&Key::new(k), b"what do ya want for nothing?");
        assert_eq!(
            t,
            [
                0x5b, 0xdc, 0xc1, 0x46, 0xbf, 0x60, 0x75, 0x4e, 0x6a, 0x04, 0x24, 0x26, 0x08, 0x95,
                0x75, 0xc7
            ]
        );
        assert!(verify(&Key::new(k), b"what do ya want for nothing?", &t));
        assert!(!verify(&Key::new(k), b"what do ya want for nothing!", &t));
    }
}
