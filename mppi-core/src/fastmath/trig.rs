//! Sine and cosine: a three-part Cody-Waite reduction by `pi/2` and the Cephes minimax polynomials
//! on `[-pi/4, pi/4]`. Absolute error below `5e-7` for `|x| <= 1e3` (tested against `f64`).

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
///
/// ```
/// let (s, c) = mppi_core::fastmath::sincos(1.0);
/// assert!((s - 1.0f64.sin() as f32).abs() < 5e-7 && (c - 1.0f64.cos() as f32).abs() < 5e-7);
/// ```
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
    quadrant(k as u32, sincos_reduced(r))
}

/// `(sin r, cos r)` for `|r| <= pi/4` (a little beyond is fine): the Cephes polynomials
/// alone, without reduction. Absolute error below `1.5e-7` there (tested).
#[inline]
pub fn sincos_reduced(r: f32) -> (f32, f32) {
    let z = r * r;
    let s = r + r * z * (S1 + z * (S2 + z * S3));
    let c = 1.0 - 0.5 * z + z * z * (C1 + z * (C2 + z * C3));
    (s, c)
}

/// `(sin, cos)` of `q pi/2 + r` from `(sin r, cos r)`: exact sign changes and swaps by the
/// quadrant `q mod 4`.
#[inline]
pub fn quadrant(q: u32, (s, c): (f32, f32)) -> (f32, f32) {
    match q & 3 {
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

#[cfg(test)]
mod tests {
    use super::{quadrant, sincos, sincos_reduced};

    #[test]
    fn within_5e_7_of_f64_over_a_thousand_radians() {
        let mut worst = 0.0f64;
        for i in -2_000_000..=2_000_000 {
            let x = i as f32 * 5e-4;
            let (s, c) = sincos(x);
            let xd = f64::from(x);
            worst = worst
                .max((f64::from(s) - libm::sin(xd)).abs())
                .max((f64::from(c) - libm::cos(xd)).abs());
        }
        println!("sincos on [-1e3, 1e3]: worst {worst:e}");
        assert!(worst < 5e-7, "worst absolute error {worst:e}");
    }

    #[test]
    fn the_reduced_kernel_within_1_5e_7_on_the_octant() {
        let mut worst = 0.0f64;
        let quarter = core::f32::consts::FRAC_PI_4 * (1.0 + 2.0 * f32::EPSILON);
        for i in -1_000_000..=1_000_000 {
            let r = quarter * (i as f32 / 1e6);
            let (s, c) = sincos_reduced(r);
            let rd = f64::from(r);
            worst = worst
                .max((f64::from(s) - libm::sin(rd)).abs())
                .max((f64::from(c) - libm::cos(rd)).abs());
            // Odd and even exactly, so the noise is symmetric.
            assert_eq!(sincos_reduced(-r), (-s, c));
        }
        println!("sincos_reduced on [-pi/4, pi/4]: worst {worst:e}");
        assert!(worst < 1.5e-7, "worst absolute error {worst:e}");
    }

    #[test]
    fn quadrant_rotates_by_quarter_turns() {
        for q in 0..8u32 {
            let r = 0.3f32;
            let (s, c) = quadrant(q, sincos_reduced(r));
            let t = f64::from(q) * core::f64::consts::FRAC_PI_2 + f64::from(r);
            assert!((f64::from(s) - t.sin()).abs() < 2e-7 && (f64::from(c) - t.cos()).abs() < 2e-7);
        }
    }

    #[test]
    fn non_finite_gives_nan() {
        assert!(sincos(f32::NAN).0.is_nan());
        assert!(sincos(f32::INFINITY).1.is_nan());
        assert!(sincos(f32::NEG_INFINITY).0.is_nan());
    }
}
