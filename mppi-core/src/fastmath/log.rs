//! Natural logarithm: the exponent split off exactly, the mantissa reduced to
//! `[sqrt(1/2), sqrt(2))`, and Cephes' `logf` minimax polynomial (Moshier) evaluated without
//! fused multiply-adds. Within 1 ulp of `f64` (measured 0.80) on every 7th `f32` in `(0, 1]`,
//! subnormals included, on every noise uniform `j 2^-24`, and on a sweep to `f32::MAX` (tested).

use core::f32::consts::FRAC_1_SQRT_2;

// ln 2 in two parts: `LN2_HI` has 9 significant bits, so `e * LN2_HI` is exact for |e| < 2^15.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
const P: [f32; 9] = [
    7.037_683_6e-2,
    -1.151_461e-1,
    1.167_699_9e-1,
    -1.242_014_1e-1,
    1.424_932_3e-1,
    -1.666_805_8e-1,
    2.000_071_4e-1,
    -2.499_999_4e-1,
    3.333_333e-1,
];
/// `2^23`, to lift subnormals into the normal range.
const TWO_POW_23: f32 = 8_388_608.0;

/// `ln x`: `-inf` at `±0`, NaN for negative `x` and NaN, `inf` at `inf`; subnormals within
/// the same 1 ulp as normal numbers.
///
/// ```
/// use mppi_core::fastmath::ln;
/// assert_eq!(ln(1.0), 0.0);
/// assert!((ln(0.5) + core::f32::consts::LN_2).abs() <= f32::EPSILON * 0.5);
/// assert_eq!(ln(0.0), f32::NEG_INFINITY);
/// assert!(ln(-1.0).is_nan());
/// ```
#[inline]
pub fn ln(x: f32) -> f32 {
    if x > 0.0 && x < f32::INFINITY {
        if x < f32::MIN_POSITIVE {
            // Exact scaling; the kernel then sees a normal number.
            ln_normal_bits((x * TWO_POW_23).to_bits(), -23)
        } else {
            ln_normal_bits(x.to_bits(), 0)
        }
    } else if x == 0.0 {
        f32::NEG_INFINITY
    } else if x == f32::INFINITY {
        x
    } else {
        f32::NAN
    }
}

/// `ln x` for a positive normal finite `x`, without the special cases: the branch-free kernel
/// the noise contract uses (its `u1` is always in `[2^-24, 1]`). Other inputs give meaningless
/// values. Bit for bit what [`ln`] returns for such `x`.
#[inline]
pub fn ln_positive_normal(x: f32) -> f32 {
    ln_normal_bits(x.to_bits(), 0)
}

/// The kernel on the bits of a positive normal number, plus `extra` in the exponent.
#[inline(always)]
fn ln_normal_bits(bits: u32, extra: i32) -> f32 {
    let e = ((bits >> 23) & 0xff) as i32 - 126 + extra;
    // x = 2^e m with m in [0.5, 1); then into [sqrt(1/2), sqrt(2)) and f = m - 1, exactly
    // (Sterbenz: both subtractions are of numbers within a factor of two).
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let small = m < FRAC_1_SQRT_2;
    let e = (if small { e - 1 } else { e }) as f32;
    let f = if small { m + m - 1.0 } else { m - 1.0 };
    let z = f * f;
    let mut y = P[0];
    for c in &P[1..] {
        y = y * f + *c;
    }
    // ln(1 + f) = f - f^2/2 + f^3 P(f); the small terms first, the large ones last.
    y = y * f * z;
    y += LN2_LO * e;
    y += -0.5 * z;
    (f + y) + LN2_HI * e
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Error in units of the last place of the correctly rounded result.
    pub(crate) fn ulps(got: f32, want: f64) -> f64 {
        let w = want as f32;
        let spacing = if w == 0.0 {
            f64::from(f32::from_bits(1))
        } else {
            // The spacing of f32 values at |want| (the gap above the rounded result).
            let a = w.abs();
            f64::from(f32::from_bits(a.to_bits() + 1)) - f64::from(a)
        };
        (f64::from(got) - want).abs() / spacing
    }

    #[test]
    fn within_one_ulp_on_every_f32_in_the_unit_interval() {
        // Every f32 in (0, 1], subnormals included: ~1.07e9 values; a stride keeps it quick in
        // debug builds while still visiting every exponent and mantissa pattern class.
        let stride = if cfg!(debug_assertions) { 4099 } else { 7 };
        let mut worst = 0.0f64;
        let mut bits = 1u32;
        while bits <= 1.0f32.to_bits() {
            let x = f32::from_bits(bits);
            let want = libm::log(f64::from(x));
            worst = worst.max(ulps(ln(x), want));
            bits += stride;
        }
        println!("ln on (0, 1]: worst {worst} ulp");
        assert!(worst <= 1.0, "worst {worst} ulp");
        // The noise's uniforms j 2^-24, every one of them.
        for j in 1..=(1u32 << 24) {
            let x = j as f32 * (1.0 / 16_777_216.0);
            let e = ulps(ln(x), libm::log(f64::from(x)));
            assert!(e <= 1.0, "ln({x:e}): {e} ulp");
            assert_eq!(ln(x).to_bits(), ln_positive_normal(x).to_bits());
        }
    }

    #[test]
    fn within_one_ulp_above_one() {
        let mut worst = 0.0f64;
        let mut bits = 1.0f32.to_bits();
        while bits < f32::INFINITY.to_bits() {
            let x = f32::from_bits(bits);
            worst = worst.max(ulps(ln(x), libm::log(f64::from(x))));
            bits += 1013;
        }
        worst = worst.max(ulps(ln(f32::MAX), libm::log(f64::from(f32::MAX))));
        println!("ln on [1, MAX]: worst {worst} ulp");
        assert!(worst <= 1.0, "worst {worst} ulp");
    }

    #[test]
    fn special_values() {
        assert_eq!(ln(1.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(ln(0.0), f32::NEG_INFINITY);
        assert_eq!(ln(-0.0), f32::NEG_INFINITY);
        assert_eq!(ln(f32::INFINITY), f32::INFINITY);
        assert!(ln(f32::NAN).is_nan());
        assert!(ln(-1e-30).is_nan());
        assert!(ln(f32::NEG_INFINITY).is_nan());
        // The smallest subnormal, 2^-149.
        let tiny = f32::from_bits(1);
        assert!((f64::from(ln(tiny)) - (-149.0 * core::f64::consts::LN_2)).abs() < 1e-5);
        assert_eq!(ln(2.0), core::f32::consts::LN_2);
    }
}
