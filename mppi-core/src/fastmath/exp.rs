//! Exponential: `x = n ln 2 + r` with `n` rounded to nearest by the `1.5 * 2^23` trick and `r`
//! from a two-part Cody-Waite reduction, Cephes' `expf` minimax polynomial (Moshier) on
//! `|r| <= ln(2)/2` evaluated without fused multiply-adds, then an exact scaling by `2^n`.
//! Worst error 1 ulp against `f64` over the whole finite range, subnormal results included
//! (tested).

use core::f32::consts::LOG2_E;

// ln 2 in two parts: `LN2_HI` has 9 significant bits, so `n * LN2_HI` is exact for |n| < 2^15.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
const P: [f32; 6] = [
    1.987_569_1e-4,
    1.398_2e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    5e-1,
];
/// `1.5 * 2^23`: adding and subtracting it rounds `|v| < 2^22` to the nearest integer.
const ROUND_MAGIC: f32 = 12_582_912.0;
/// Above this `e^x` rounds to infinity (`ln f32::MAX` is 88.722839).
const OVERFLOW: f32 = 88.722_84;
/// Below this `e^x` rounds to zero (half the smallest subnormal is `e^-103.97`).
const UNDERFLOW: f32 = -103.972_08;

/// `e^x`: `0` for `x` below about `-103.97` and at `-inf`, `inf` above `88.72284` and at
/// `inf`, NaN for NaN; subnormal results are rounded once.
///
/// ```
/// use mppi_core::fastmath::exp;
/// assert_eq!(exp(0.0), 1.0);
/// assert!((exp(1.0) - core::f32::consts::E).abs() <= f32::EPSILON * 2.0);
/// assert_eq!(exp(-200.0), 0.0);
/// assert_eq!(exp(100.0), f32::INFINITY);
/// ```
#[inline]
pub fn exp(x: f32) -> f32 {
    if x.is_nan() {
        return x;
    }
    if x > OVERFLOW {
        return f32::INFINITY;
    }
    if x < UNDERFLOW {
        return 0.0;
    }
    let (y, ni) = reduced(x);
    if (-126..=127).contains(&ni) {
        y * pow2(ni)
    } else {
        // 2^n in two normal halves: the first product is exact, the second rounds once.
        let h = ni / 2;
        (y * pow2(h)) * pow2(ni - h)
    }
}

/// `e^x` for `-87 <= x <= 0` (the importance weights' range), without a branch, so a loop over
/// SIMD lanes vectorises. The same operations as [`exp`], so the same bits there (tested);
/// outside that range the result is meaningless.
///
/// ```
/// use mppi_core::fastmath::{exp, exp_nonpositive};
/// assert_eq!(exp_nonpositive(-3.25), exp(-3.25));
/// assert_eq!(exp_nonpositive(0.0), 1.0);
/// ```
#[inline(always)]
pub fn exp_nonpositive(x: f32) -> f32 {
    let (y, ni) = reduced(x);
    y * pow2(ni)
}

/// `e^r` of the reduced argument and the power of two `n` with `e^x = e^r 2^n`.
#[inline(always)]
fn reduced(x: f32) -> (f32, i32) {
    let t = x * LOG2_E + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    // The integer n sits in t's low mantissa bits (|n| <= 150).
    let ni = t.to_bits().wrapping_sub(ROUND_MAGIC.to_bits()) as i32;
    // Exact: n LN2_HI has at most 17 significant bits and is within a factor 2 of x.
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = P[0];
    for c in &P[1..] {
        p = p * r + *c;
    }
    ((p * (r * r) + r) + 1.0, ni)
}

/// `2^n` for `-126 <= n <= 127`.
#[inline(always)]
fn pow2(n: i32) -> f32 {
    f32::from_bits(((n + 127) as u32) << 23)
}

#[cfg(test)]
mod tests {
    use super::super::log::tests::ulps;
    use super::*;

    #[test]
    fn within_one_ulp_over_the_finite_range() {
        // Every f32 in [-104, 89] at a stride, plus the weights' range [-40, 0] densely.
        let stride = if cfg!(debug_assertions) { 997 } else { 13 };
        let mut worst = 0.0f64;
        for (lo, hi, step) in [(-104.0f32, 89.0f32, stride), (-40.0, 0.0, stride.min(101))] {
            for sign_bits in [0x8000_0000u32..=lo.to_bits(), 0..=hi.to_bits()] {
                for bits in sign_bits.step_by(step as usize) {
                    let x = f32::from_bits(bits);
                    if x < lo || x > hi {
                        continue;
                    }
                    let want = libm::exp(f64::from(x));
                    if want > f64::from(f32::MAX) {
                        assert_eq!(exp(x), f32::INFINITY, "{x}");
                        continue;
                    }
                    worst = worst.max(ulps(exp(x), want));
                }
            }
        }
        println!("exp on [-104, 89]: worst {worst} ulp");
        assert!(worst <= 1.0, "worst {worst} ulp");
    }

    #[test]
    fn the_branch_free_form_is_exp_bit_for_bit_on_the_weights_range() {
        // Every 7th f32 of [-87, 0] (every one in release would be 1.1e9).
        let stride = if cfg!(debug_assertions) { 4099 } else { 7 };
        for bits in (0x8000_0000u32..=(-87.0f32).to_bits()).step_by(stride) {
            let x = f32::from_bits(bits);
            assert_eq!(exp_nonpositive(x).to_bits(), exp(x).to_bits(), "{x}");
        }
        assert_eq!(exp_nonpositive(-87.0).to_bits(), exp(-87.0).to_bits());
    }

    #[test]
    fn special_values_and_the_edges_of_the_range() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp(f32::INFINITY), f32::INFINITY);
        assert!(exp(f32::NAN).is_nan());
        // Tiny arguments: e^x rounds to 1 (or the value just below it).
        assert_eq!(exp(1e-30), 1.0);
        assert_eq!(exp(f32::from_bits(1)), 1.0);
        // The largest finite result and the first overflow.
        assert!(exp(88.72283).is_finite());
        assert_eq!(exp(88.722_85), f32::INFINITY);
        // Subnormal results: 2^-149 is e^-103.2789.
        let t = exp(-103.278_93);
        assert_eq!(t, f32::from_bits(1), "{t:e}");
        assert_eq!(exp(-104.0), 0.0);
        assert!(exp(-90.0) > 0.0 && exp(-90.0) < f32::MIN_POSITIVE);
    }
}
