//! `f32`-only sine and cosine for the model on the MCU.
//!
//! `libm`'s `sinf`/`cosf` evaluate in `f64`, which the Cortex-M4F has no hardware for: about
//! 2000-2900 instructions a call under QEMU, more than the rest of a rollout step together
//! (docs/embedded.md). This is a three-part Cody-Waite reduction by `pi/2` and the Cephes minimax
//! polynomials on `[-pi/4, pi/4]`, in `f32` multiply-adds only, so the firmware and the host
//! compute the same bits. Absolute error below `5e-7` for `|x| <= 1e3` (tested against `f64`).

use core::f32::consts::FRAC_2_PI;

// pi/2 in three parts (Cephes' DP1..DP3, doubled): the first two have few significant bits, so
// `k * DP1` and `k * DP2` are exact for |k| < 2^13.
const DP1: f32 = 1.570_312_5;
const DP2: f32 = 4.837_513e-4;
const DP3: f32 = 7.549_79e-8;
const S1: f32 = -1.666_665_5e-1;
const S2: f32 = 8.332_161e-3;
const S3: f32 = -1.951_529_6e-4;
const C1: f32 = 4.166_664_6e-2;
const C2: f32 = -1.388_731_6e-3;
const C3: f32 = 2.443_315_7e-5;

/// `(sin x, cos x)`; NaN for non-finite `x`.
#[inline]
pub fn sincos(x: f32) -> (f32, f32) {
    if !x.is_finite() {
        return (f32::NAN, f32::NAN);
    }
    let half = if x >= 0.0 { 0.5 } else { -0.5 };
    // Saturating cast; beyond |x| ~ 1e9 the reduction is meaningless anyway.
    let k = (x * FRAC_2_PI + half) as i32;
    let kf = k as f32;
    let r = ((x - kf * DP1) - kf * DP2) - kf * DP3;
    let z = r * r;
    let s = r + r * z * (S1 + z * (S2 + z * S3));
    let c = 1.0 - 0.5 * z + z * z * (C1 + z * (C2 + z * C3));
    match k & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// `cos x`.
#[inline]
pub fn cos(x: f32) -> f32 {
    sincos(x).1
}
