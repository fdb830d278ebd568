//! Branch-free `f32` elementary functions for structure-of-arrays lanes.
//!
//! `libm`'s `expf`/`logf`/`sinf` are calls with branches, which stop the compiler from
//! vectorising a loop over lanes. These are the Cephes single-precision kernels (Moshier) with
//! every branch replaced by a select, and the quadrant/exponent rounding done with the
//! `1.5 * 2^23` trick instead of `floor` (which baseline x86-64 lacks as an instruction), so a
//! `for l in 0..L` loop over them compiles to SIMD on any target. No fused multiply-add is used:
//! every instruction-set path gives the same bits. Accuracy (tested against `f64`): `exp` and
//! `ln` within 2 ulp; `sin_cos` and `cos` within `2e-7` absolute for `|x| <= 1e3` (beyond
//! about `1e4` the three-part reduction loses accuracy, and beyond `6e6` it is meaningless:
//! models whose angles can grow without bound should wrap them).

/// `1.5 * 2^23`: adding and subtracting it rounds an `f32` of magnitude below `2^22` to the
/// nearest integer, and the integer is then in the low mantissa bits.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// Round-to-nearest of `x` (|x| < 2^22) as a float and as its integer's low bits.
#[inline(always)]
fn round_split(x: f32) -> (f32, u32) {
    let t = x + ROUND_MAGIC;
    (
        t - ROUND_MAGIC,
        t.to_bits().wrapping_sub(ROUND_MAGIC.to_bits()),
    )
}

/// `e^x`, branch-free; `0` for `x < -87.3` (and for `-inf`), saturating near `f32::MAX`
/// above `88.7`. NaN is not preserved (callers mask non-finite inputs).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let xc = x.clamp(-87.3, 88.7);
    let (n, ni) = round_split(xc * core::f32::consts::LOG2_E);
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_2e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 5e-1;
    let y = p * (r * r) + r + 1.0;
    let scale = f32::from_bits(ni.wrapping_add(127) << 23);
    let out = y * scale;
    if x < -87.3 { 0.0 } else { out }
}

/// `ln x` for positive normal `x`, branch-free (subnormals, zero, negatives and non-finite
/// inputs give meaningless values: callers pass `(0, 1]` uniforms or positive costs).
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    const SQRT_HALF: f32 = core::f32::consts::FRAC_1_SQRT_2;
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 126;
    // Mantissa in [0.5, 1).
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let small = m < SQRT_HALF;
    let e = (if small { e - 1 } else { e }) as f32;
    let m = if small { m + m - 1.0 } else { m - 1.0 };
    let z = m * m;
    let mut y = 7.037_683_6e-2_f32;
    y = y * m - 1.151_461e-1;
    y = y * m + 1.167_699_9e-1;
    y = y * m - 1.242_014_1e-1;
    y = y * m + 1.424_932_3e-1;
    y = y * m - 1.666_805_8e-1;
    y = y * m + 2.000_071_4e-1;
    y = y * m - 2.499_999_4e-1;
    y = y * m + 3.333_333e-1;
    y = y * m * z;
    y += -2.121_944_4e-4 * e;
    y += -0.5 * z;
    (m + y) + 0.693_359_4 * e
}

/// `(sin x, cos x)`, branch-free, for `|x|` up to about `1e4` (range reduction by `pi/2` in
/// three parts).
#[inline(always)]
pub fn sin_cos(x: f32) -> (f32, f32) {
    const DP1: f32 = 0.785_156_25 * 2.0;
    const DP2: f32 = 2.418_756_5e-4 * 2.0;
    const DP3: f32 = 3.774_895e-8 * 2.0;
    let ax = x.abs();
    let (q, qi) = round_split(ax * core::f32::consts::FRAC_2_PI);
    let r = ((ax - q * DP1) - q * DP2) - q * DP3;
    let z = r * r;
    let s = ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r;
    let c = ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0;
    let odd = qi & 1 == 1;
    let (sr, cr) = if odd { (c, -s) } else { (s, c) };
    let flip = qi & 2 == 2;
    let (sr, cr) = if flip { (-sr, -cr) } else { (sr, cr) };
    let sr = if x < 0.0 { -sr } else { sr };
    (sr, cr)
}

/// `cos x`, branch-free (the cosine half of [`sin_cos`], same accuracy).
#[inline(always)]
pub fn cos(x: f32) -> f32 {
    const DP1: f32 = 0.785_156_25 * 2.0;
    const DP2: f32 = 2.418_756_5e-4 * 2.0;
    const DP3: f32 = 3.774_895e-8 * 2.0;
    let ax = x.abs();
    let (q, qi) = round_split(ax * core::f32::consts::FRAC_2_PI);
    let r = ((ax - q * DP1) - q * DP2) - q * DP3;
    let z = r * r;
    let s = ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r;
    let c = ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0;
    // cos(q pi/2 + r): c, -s, -c, s for q = 0, 1, 2, 3 (cos is even: |x| suffices).
    let v = if qi & 1 == 1 { -s } else { c };
    if qi & 2 == 2 { -v } else { v }
}

/// Applies `f` to every lane (a loop the compiler vectorises when `f` is branch-free).
#[inline(always)]
pub fn map<const L: usize>(x: &[f32; L], f: impl Fn(f32) -> f32) -> [f32; L] {
    let mut out = [0.0; L];
    for (o, v) in out.iter_mut().zip(x) {
        *o = f(*v);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f32, b: f64) -> f64 {
        let spacing = f64::from(f32::EPSILON) * b.abs().max(f64::from(f32::MIN_POSITIVE));
        (f64::from(a) - b).abs() / spacing
    }

    #[test]
    fn exp_is_within_two_ulp_of_f64() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -87.0 + 175.0 * (i as f32) / 200_000.0;
            worst = worst.max(ulps(exp(x), f64::from(x).exp()));
        }
        assert!(worst <= 2.0, "worst {worst} ulp");
        assert_eq!(exp(-100.0), 0.0);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn ln_is_within_two_ulp_of_f64_on_the_unit_interval_and_beyond() {
        let mut worst = 0.0f64;
        for i in 1..=(1 << 16) {
            // Box-Muller's u1 = j * 2^-24, plus a sweep up to 1e6.
            for x in [
                (i as f32) * 2.0f32.powi(-24),
                (i as f32) * (1.0 / 256.0),
                i as f32 * 15.0,
            ] {
                let want = f64::from(x).ln();
                if want.abs() > 1e-3 {
                    worst = worst.max(ulps(ln(x), want));
                } else {
                    assert!((f64::from(ln(x)) - want).abs() < 1e-9);
                }
            }
        }
        assert!(worst <= 2.0, "worst {worst} ulp");
        assert_eq!(ln(1.0), 0.0);
    }

    #[test]
    fn sin_cos_track_f64() {
        let mut worst = 0.0f64;
        for i in 0..400_000 {
            let x = -1000.0 + 2000.0 * (i as f32) / 400_000.0;
            let (s, c) = sin_cos(x);
            let xd = f64::from(x);
            worst = worst.max((f64::from(s) - xd.sin()).abs());
            worst = worst.max((f64::from(c) - xd.cos()).abs());
        }
        assert!(worst < 2e-7, "worst {worst}");
        for i in 0..100_000 {
            let x = -1000.0 + 2000.0 * (i as f32) / 100_000.0;
            assert_eq!(cos(x), sin_cos(x).1, "{x}");
        }
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        // Exact at the quadrant boundaries within rounding.
        let (s, c) = sin_cos(core::f32::consts::FRAC_PI_2);
        assert!((s - 1.0).abs() < 1e-7 && c.abs() < 1e-7);
    }

    #[test]
    fn map_applies_per_lane() {
        assert_eq!(map(&[0.0, 1.0], |v| v + 1.0), [1.0, 2.0]);
    }
}
