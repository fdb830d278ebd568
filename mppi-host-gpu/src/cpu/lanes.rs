//! Branch-free `f32` elementary functions for structure-of-arrays lanes (for models, costs and
//! the weights; the noise does not use them: [`LaneNormals`](super::LaneNormals) computes the
//! noise contract's exact bits with the core's `fastmath` kernels).
//!
//! `libm`'s `expf`/`logf`/`sinf` are calls with branches, which stop the compiler from
//! vectorising a loop over lanes. These are the Cephes single-precision kernels (Moshier) with
//! every branch replaced by a select, and the quadrant/exponent rounding done with the
//! `1.5 * 2^23` trick instead of `floor` (which baseline x86-64 lacks as an instruction), so a
//! `for l in 0..L` loop over them compiles to SIMD on any target.
//!
//! Every multiply-add of the polynomials goes through an [`Arith`]: [`Fused`] (one rounding, a
//! single FMA instruction) where the instruction-set path has FMA, [`Unfused`] (a multiply and
//! an add) where it has not. Both round exactly as IEEE 754 says, so two paths with the same
//! `Arith` give the same bits on any processor. Accuracy (tested against `f64`, both kinds):
//! `exp` and `ln` within 2 ulp; `sin_cos` and `cos` within `2e-7` absolute for `|x| <= 1e3`
//! (beyond about `1e4` the three-part reduction loses accuracy, and beyond `6e6` it is
//! meaningless: models whose angles can grow without bound should wrap them).

/// How `a * b + c` is evaluated: the one choice that lets the lane code run with fused
/// multiply-adds where the instruction set has them and stay exact where it has not.
pub trait Arith: Copy + Send + Sync + 'static {
    /// Whether [`madd`](Arith::madd) rounds once.
    const FUSED: bool;

    /// `a * b + c`.
    fn madd(a: f32, b: f32, c: f32) -> f32;
}

/// `a * b + c` rounded once (`f32::mul_add`): one instruction on FMA hardware (x86-64 with
/// AVX2/AVX-512 paths, aarch64). On a target without FMA it is a slow library call: use
/// [`Unfused`] there.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fused;

/// `a * b + c` rounded twice (a multiply, then an add): x86-64's SSE2 baseline, which has no
/// FMA instruction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Unfused;

impl Arith for Fused {
    const FUSED: bool = true;
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

impl Arith for Unfused {
    const FUSED: bool = false;
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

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
pub fn exp<A: Arith>(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let xc = x.clamp(-87.3, 88.7);
    let (n, ni) = round_split(xc * core::f32::consts::LOG2_E);
    let r = A::madd(-n, LN2_LO, A::madd(-n, LN2_HI, xc));
    let mut p = 1.987_569_1e-4_f32;
    p = A::madd(p, r, 1.398_2e-3);
    p = A::madd(p, r, 8.333_452e-3);
    p = A::madd(p, r, 4.166_579_6e-2);
    p = A::madd(p, r, 1.666_666_5e-1);
    p = A::madd(p, r, 5e-1);
    let y = A::madd(p, r * r, r) + 1.0;
    let scale = f32::from_bits(ni.wrapping_add(127) << 23);
    let out = y * scale;
    if x < -87.3 { 0.0 } else { out }
}

/// `ln x` for positive normal `x`, branch-free (subnormals, zero, negatives and non-finite
/// inputs give meaningless values: callers pass `(0, 1]` uniforms or positive costs).
#[inline(always)]
pub fn ln<A: Arith>(x: f32) -> f32 {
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
    y = A::madd(y, m, -1.151_461e-1);
    y = A::madd(y, m, 1.167_699_9e-1);
    y = A::madd(y, m, -1.242_014_1e-1);
    y = A::madd(y, m, 1.424_932_3e-1);
    y = A::madd(y, m, -1.666_805_8e-1);
    y = A::madd(y, m, 2.000_071_4e-1);
    y = A::madd(y, m, -2.499_999_4e-1);
    y = A::madd(y, m, 3.333_333e-1);
    y = y * m * z;
    y = A::madd(-2.121_944_4e-4, e, y);
    y = A::madd(-0.5, z, y);
    A::madd(0.693_359_4, e, m + y)
}

/// `|x| - q pi/2` in three parts (Cody-Waite), and its square.
#[inline(always)]
fn reduce_quadrant<A: Arith>(ax: f32, q: f32) -> (f32, f32) {
    const DP1: f32 = 0.785_156_25 * 2.0;
    const DP2: f32 = 2.418_756_5e-4 * 2.0;
    const DP3: f32 = 3.774_895e-8 * 2.0;
    let r = A::madd(-q, DP3, A::madd(-q, DP2, A::madd(-q, DP1, ax)));
    (r, r * r)
}

/// `(sin r, cos r)` for `|r| <= pi/4`, `z = r^2` (Cephes minimax polynomials).
#[inline(always)]
fn quadrant_poly<A: Arith>(r: f32, z: f32) -> (f32, f32) {
    let ps = A::madd(
        A::madd(-1.951_529_6e-4, z, 8.332_161e-3),
        z,
        -1.666_665_5e-1,
    );
    let s = A::madd(ps * z, r, r);
    let pc = A::madd(
        A::madd(2.443_315_7e-5, z, -1.388_731_6e-3),
        z,
        4.166_664_6e-2,
    );
    let c = A::madd(pc * z, z, A::madd(-0.5, z, 1.0));
    (s, c)
}

/// `(sin x, cos x)`, branch-free, for `|x|` up to about `1e4` (range reduction by `pi/2` in
/// three parts).
#[inline(always)]
pub fn sin_cos<A: Arith>(x: f32) -> (f32, f32) {
    let ax = x.abs();
    let (q, qi) = round_split(ax * core::f32::consts::FRAC_2_PI);
    let (r, z) = reduce_quadrant::<A>(ax, q);
    let (s, c) = quadrant_poly::<A>(r, z);
    let odd = qi & 1 == 1;
    let (sr, cr) = if odd { (c, -s) } else { (s, c) };
    let flip = qi & 2 == 2;
    let (sr, cr) = if flip { (-sr, -cr) } else { (sr, cr) };
    let sr = if x < 0.0 { -sr } else { sr };
    (sr, cr)
}

/// `cos x`, branch-free (the cosine half of [`sin_cos`], same accuracy).
#[inline(always)]
pub fn cos<A: Arith>(x: f32) -> f32 {
    let ax = x.abs();
    let (q, qi) = round_split(ax * core::f32::consts::FRAC_2_PI);
    let (r, z) = reduce_quadrant::<A>(ax, q);
    let (s, c) = quadrant_poly::<A>(r, z);
    // cos(q pi/2 + r): c, -s, -c, s for q = 0, 1, 2, 3 (cos is even: |x| suffices).
    let v = if qi & 1 == 1 { -s } else { c };
    if qi & 2 == 2 { -v } else { v }
}

/// Folds the lanes pairwise in a fixed order (halves folded onto each other): lane `l` takes
/// `f(lane l, lane l + n - h)`, and for odd `n` the middle lane waits a round.
///
/// The order does not depend on the instruction set, so every path gives the same bits; the
/// folds are vector operations, where `iter().sum()` is a chain of `L` dependent scalar adds
/// (the compiler may not reassociate float sums).
#[inline(always)]
fn fold_pairs<const L: usize>(x: &[f32; L], f: impl Fn(f32, f32) -> f32) -> f32 {
    let mut v = *x;
    let mut n = L;
    while n > 1 {
        let h = n / 2;
        for l in 0..h {
            v[l] = f(v[l], v[l + n - h]);
        }
        n -= h;
    }
    v[0]
}

/// The sum of the lanes, in the fixed pairwise order of the folds.
#[inline(always)]
pub fn sum<const L: usize>(x: &[f32; L]) -> f32 {
    fold_pairs(x, |a, b| a + b)
}

/// The smallest lane, by the same pairwise folds as [`sum`] (NaN lanes never win: a NaN
/// compares false, keeping the other lane).
#[inline(always)]
pub fn min<const L: usize>(x: &[f32; L]) -> f32 {
    fold_pairs(x, |a, o| if o < a || a.is_nan() { o } else { a })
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

    fn exp_is_within_two_ulp_of_f64<A: Arith>() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -87.0 + 175.0 * (i as f32) / 200_000.0;
            worst = worst.max(ulps(exp::<A>(x), f64::from(x).exp()));
        }
        assert!(worst <= 2.0, "fused {}: worst {worst} ulp", A::FUSED);
        assert_eq!(exp::<A>(-100.0), 0.0);
        assert_eq!(exp::<A>(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp::<A>(0.0), 1.0);
    }

    fn ln_is_within_two_ulp_of_f64<A: Arith>() {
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
                    worst = worst.max(ulps(ln::<A>(x), want));
                } else {
                    assert!((f64::from(ln::<A>(x)) - want).abs() < 1e-9);
                }
            }
        }
        assert!(worst <= 2.0, "fused {}: worst {worst} ulp", A::FUSED);
        assert_eq!(ln::<A>(1.0), 0.0);
    }

    fn sin_cos_track_f64<A: Arith>() {
        let mut worst = 0.0f64;
        for i in 0..400_000 {
            let x = -1000.0 + 2000.0 * (i as f32) / 400_000.0;
            let (s, c) = sin_cos::<A>(x);
            let xd = f64::from(x);
            worst = worst.max((f64::from(s) - xd.sin()).abs());
            worst = worst.max((f64::from(c) - xd.cos()).abs());
        }
        assert!(worst < 2e-7, "fused {}: worst {worst}", A::FUSED);
        for i in 0..100_000 {
            let x = -1000.0 + 2000.0 * (i as f32) / 100_000.0;
            assert_eq!(cos::<A>(x), sin_cos::<A>(x).1, "{x}");
        }
        assert_eq!(sin_cos::<A>(0.0), (0.0, 1.0));
        // Exact at the quadrant boundaries within rounding.
        let (s, c) = sin_cos::<A>(core::f32::consts::FRAC_PI_2);
        assert!((s - 1.0).abs() < 1e-7 && c.abs() < 1e-7);
    }

    #[test]
    fn exp_ln_and_sin_cos_are_accurate_fused_and_unfused() {
        exp_is_within_two_ulp_of_f64::<Unfused>();
        exp_is_within_two_ulp_of_f64::<Fused>();
        ln_is_within_two_ulp_of_f64::<Unfused>();
        ln_is_within_two_ulp_of_f64::<Fused>();
        sin_cos_track_f64::<Unfused>();
        sin_cos_track_f64::<Fused>();
    }

    #[test]
    fn fused_rounds_once_and_unfused_twice() {
        // (1 + 2^-12)^2 = 1 + 2^-11 + 2^-24: the last term is lost when the product is
        // rounded to f32 before the subtraction.
        let a = 1.0 + 2.0f32.powi(-12);
        let c = -(1.0 + 2.0f32.powi(-11));
        assert_eq!(Fused::madd(a, a, c), 2.0f32.powi(-24));
        assert_eq!(Unfused::madd(a, a, c), 0.0);
    }

    #[test]
    fn pairwise_sum_and_min_match_direct_evaluation() {
        // Exact on integers (every partial sum representable), for even, odd and unit widths.
        let x: [f32; 7] = [3.0, -1.0, 4.0, 1.0, -5.0, 9.0, 2.0];
        assert_eq!(sum(&x), 13.0);
        assert_eq!(min(&x), -5.0);
        assert_eq!(sum(&[2.5f32]), 2.5);
        let y: [f32; 32] = core::array::from_fn(|l| (l as f32) * 0.37 - 3.0);
        let direct: f64 = y.iter().map(|v| f64::from(*v)).sum();
        assert!((f64::from(sum(&y)) - direct).abs() < 1e-5);
        assert_eq!(min(&y), -3.0);
        // The pairing: lanes l and l + 16, then l and l + 8, ...
        let mut z = [0.0f32; 4];
        z[0] = 1.0;
        z[2] = 1e-8;
        z[1] = -1.0;
        z[3] = 1e-8;
        assert_eq!(sum(&z), (1.0 + 1e-8) + (-1.0 + 1e-8));
        // NaN lanes never become the minimum; infinities do when nothing is smaller.
        assert_eq!(min(&[f32::NAN, 2.0, f32::INFINITY, 1.0]), 1.0);
        assert_eq!(min(&[1.0, f32::NAN]), 1.0);
        assert_eq!(min(&[f32::INFINITY; 3]), f32::INFINITY);
    }

    #[test]
    fn map_applies_per_lane() {
        assert_eq!(map(&[0.0, 1.0], |v| v + 1.0), [1.0, 2.0]);
    }
}
