//! [`Ad`]: a forward-mode dual number that satisfies [`mppi_core::Real`], so the models and
//! costs, written once over `T: Real`, are differentiated exactly as written.
//!
//! The arithmetic is `num-dual`'s: [`Ad<V>`] is a transparent newtype over any `Copy` nalgebra
//! [`RealField`] `V` (here `num_dual::DualSVec64<N>` for Jacobians and
//! `num_dual::Dual2Vec64<N>` for gradients with Hessians) and forwards every operation to it.
//! The newtype exists only because `Real` is implemented for `f32`/`f64` one by one rather than
//! for every `RealField + Copy`, and the orphan rule forbids implementing it for a `num-dual`
//! type from this crate. With a blanket `impl<T: RealField + Copy> Real for T` in `mppi-core`
//! the wrapper could be dropped.
//!
//! Comparisons (`<`, `max`, `clamp`, ...) look at the real part only, as in `num-dual`: branches
//! follow the same path as the `f64` code, and the derivative is that of the branch taken.

use core::fmt;
use core::iter::{Product, Sum};
use core::ops::{
    Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Rem, RemAssign, Sub, SubAssign,
};

use approx::{AbsDiffEq, RelativeEq, UlpsEq};
use mppi_core::Real;
use nalgebra::{ComplexField, Field, RealField, SimdValue};
use num_traits::{FromPrimitive, Num, One, Signed, Zero};
use simba::scalar::{SubsetOf, SupersetOf};

/// A `Real` scalar that carries derivatives: a newtype over the `num-dual` number `V`.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
#[repr(transparent)]
pub struct Ad<V>(pub V);

impl<V: RealField + Copy> Real for Ad<V> {
    #[inline]
    fn to_f64(self) -> f64 {
        self.0.to_subset_unchecked()
    }
}

impl<V: fmt::Display> fmt::Display for Ad<V> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

macro_rules! binop {
    ($($tr:ident $m:ident $tra:ident $ma:ident),*) => {$(
        impl<V: $tr<Output = V>> $tr for Ad<V> {
            type Output = Self;
            #[inline]
            fn $m(self, rhs: Self) -> Self {
                Ad(self.0.$m(rhs.0))
            }
        }
        impl<V: $tra> $tra for Ad<V> {
            #[inline]
            fn $ma(&mut self, rhs: Self) {
                self.0.$ma(rhs.0)
            }
        }
    )*};
}
binop!(
    Add add AddAssign add_assign,
    Sub sub SubAssign sub_assign,
    Mul mul MulAssign mul_assign,
    Div div DivAssign div_assign,
    Rem rem RemAssign rem_assign
);

impl<V: Neg<Output = V>> Neg for Ad<V> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        Ad(-self.0)
    }
}

impl<V: Zero + Add<Output = V>> Sum for Ad<V> {
    fn sum<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Ad(V::zero()), |a, b| Ad(a.0 + b.0))
    }
}

impl<V: One + Mul<Output = V>> Product for Ad<V> {
    fn product<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Ad(V::one()), |a, b| Ad(a.0 * b.0))
    }
}

impl<V: Zero> Zero for Ad<V> {
    #[inline]
    fn zero() -> Self {
        Ad(V::zero())
    }
    #[inline]
    fn is_zero(&self) -> bool {
        self.0.is_zero()
    }
}

impl<V: One + PartialEq> One for Ad<V> {
    #[inline]
    fn one() -> Self {
        Ad(V::one())
    }
}

impl<V: Num> Num for Ad<V> {
    type FromStrRadixErr = V::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, Self::FromStrRadixErr> {
        V::from_str_radix(s, radix).map(Ad)
    }
}

impl<V: Signed> Signed for Ad<V> {
    fn abs(&self) -> Self {
        Ad(self.0.abs())
    }
    fn abs_sub(&self, other: &Self) -> Self {
        Ad(self.0.abs_sub(&other.0))
    }
    fn signum(&self) -> Self {
        Ad(self.0.signum())
    }
    fn is_positive(&self) -> bool {
        self.0.is_positive()
    }
    fn is_negative(&self) -> bool {
        self.0.is_negative()
    }
}

impl<V: FromPrimitive> FromPrimitive for Ad<V> {
    fn from_i64(n: i64) -> Option<Self> {
        V::from_i64(n).map(Ad)
    }
    fn from_u64(n: u64) -> Option<Self> {
        V::from_u64(n).map(Ad)
    }
    fn from_f64(n: f64) -> Option<Self> {
        V::from_f64(n).map(Ad)
    }
    fn from_f32(n: f32) -> Option<Self> {
        V::from_f32(n).map(Ad)
    }
}

impl<V: AbsDiffEq<Epsilon = V>> AbsDiffEq for Ad<V> {
    type Epsilon = Self;
    fn default_epsilon() -> Self {
        Ad(V::default_epsilon())
    }
    fn abs_diff_eq(&self, other: &Self, epsilon: Self) -> bool {
        self.0.abs_diff_eq(&other.0, epsilon.0)
    }
}

impl<V: RelativeEq<Epsilon = V>> RelativeEq for Ad<V> {
    fn default_max_relative() -> Self {
        Ad(V::default_max_relative())
    }
    fn relative_eq(&self, other: &Self, epsilon: Self, max_relative: Self) -> bool {
        self.0.relative_eq(&other.0, epsilon.0, max_relative.0)
    }
}

impl<V: UlpsEq<Epsilon = V>> UlpsEq for Ad<V> {
    fn default_max_ulps() -> u32 {
        V::default_max_ulps()
    }
    fn ulps_eq(&self, other: &Self, epsilon: Self, max_ulps: u32) -> bool {
        self.0.ulps_eq(&other.0, epsilon.0, max_ulps)
    }
}

/// A scalar is its own single SIMD lane, as for `f64`.
impl<V: RealField + Copy> SimdValue for Ad<V> {
    const LANES: usize = 1;
    type Element = Self;
    type SimdBool = bool;
    #[inline]
    fn splat(val: Self) -> Self {
        val
    }
    #[inline]
    fn extract(&self, _: usize) -> Self {
        *self
    }
    // The trait declares these `unsafe`; the bodies are safe (one lane, no indexing).
    #[allow(unsafe_code)]
    #[inline]
    unsafe fn extract_unchecked(&self, _: usize) -> Self {
        *self
    }
    #[inline]
    fn replace(&mut self, _: usize, val: Self) {
        *self = val;
    }
    #[allow(unsafe_code)]
    #[inline]
    unsafe fn replace_unchecked(&mut self, _: usize, val: Self) {
        *self = val;
    }
    #[inline]
    fn select(self, cond: bool, other: Self) -> Self {
        if cond { self } else { other }
    }
}

impl<V: RealField + Copy> Field for Ad<V> {}

impl<V: RealField + Copy> SubsetOf<Ad<V>> for Ad<V> {
    #[inline]
    fn to_superset(&self) -> Self {
        *self
    }
    #[inline]
    fn from_superset(element: &Self) -> Option<Self> {
        Some(*element)
    }
    #[inline]
    fn from_superset_unchecked(element: &Self) -> Self {
        *element
    }
    #[inline]
    fn is_in_subset(_: &Self) -> bool {
        true
    }
}

macro_rules! subset_of_float {
    ($($f:ty),*) => {$(
        /// A constant: real part `v`, derivatives zero.
        impl<V: RealField + Copy> SubsetOf<Ad<V>> for $f {
            #[inline]
            fn to_superset(&self) -> Ad<V> {
                Ad(V::from_subset(self))
            }
            #[inline]
            fn from_superset_unchecked(element: &Ad<V>) -> Self {
                <V as SupersetOf<$f>>::to_subset_unchecked(&element.0)
            }
            #[inline]
            fn is_in_subset(element: &Ad<V>) -> bool {
                <V as SupersetOf<$f>>::is_in_subset(&element.0)
            }
        }
    )*};
}
subset_of_float!(f32, f64);

macro_rules! unary {
    ($($m:ident),*) => {$(
        #[inline]
        fn $m(self) -> Self {
            Ad(self.0.$m())
        }
    )*};
}

macro_rules! constant {
    ($($m:ident),*) => {$(
        #[inline]
        fn $m() -> Self {
            Ad(V::$m())
        }
    )*};
}

impl<V: RealField + Copy> ComplexField for Ad<V> {
    type RealField = Self;

    unary!(
        floor,
        ceil,
        round,
        trunc,
        fract,
        recip,
        conjugate,
        sin,
        cos,
        tan,
        asin,
        acos,
        atan,
        sinh,
        cosh,
        tanh,
        asinh,
        acosh,
        atanh,
        log2,
        log10,
        ln,
        ln_1p,
        sqrt,
        exp,
        exp2,
        exp_m1,
        cbrt,
        real,
        imaginary,
        modulus,
        modulus_squared,
        argument,
        norm1,
        abs
    );

    #[inline]
    fn from_real(re: Self) -> Self {
        re
    }
    #[inline]
    fn scale(self, factor: Self) -> Self {
        Ad(self.0.scale(factor.0))
    }
    #[inline]
    fn unscale(self, factor: Self) -> Self {
        Ad(self.0.unscale(factor.0))
    }
    #[inline]
    fn mul_add(self, a: Self, b: Self) -> Self {
        Ad(self.0.mul_add(a.0, b.0))
    }
    #[inline]
    fn hypot(self, other: Self) -> Self {
        Ad(self.0.hypot(other.0))
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.0.sin_cos();
        (Ad(s), Ad(c))
    }
    #[inline]
    fn log(self, base: Self) -> Self {
        Ad(self.0.log(base.0))
    }
    #[inline]
    fn powi(self, n: i32) -> Self {
        Ad(self.0.powi(n))
    }
    #[inline]
    fn powf(self, n: Self) -> Self {
        Ad(self.0.powf(n.0))
    }
    #[inline]
    fn powc(self, n: Self) -> Self {
        Ad(self.0.powc(n.0))
    }
    #[inline]
    fn is_finite(&self) -> bool {
        self.0.is_finite()
    }
    #[inline]
    fn try_sqrt(self) -> Option<Self> {
        self.0.try_sqrt().map(Ad)
    }
}

impl<V: RealField + Copy> RealField for Ad<V> {
    constant!(
        pi,
        two_pi,
        frac_pi_2,
        frac_pi_3,
        frac_pi_4,
        frac_pi_6,
        frac_pi_8,
        frac_1_pi,
        frac_2_pi,
        frac_2_sqrt_pi,
        e,
        log2_e,
        log10_e,
        ln_2,
        ln_10
    );

    #[inline]
    fn is_sign_positive(&self) -> bool {
        self.0.is_sign_positive()
    }
    #[inline]
    fn is_sign_negative(&self) -> bool {
        self.0.is_sign_negative()
    }
    #[inline]
    fn copysign(self, sign: Self) -> Self {
        Ad(self.0.copysign(sign.0))
    }
    #[inline]
    fn max(self, other: Self) -> Self {
        Ad(self.0.max(other.0))
    }
    #[inline]
    fn min(self, other: Self) -> Self {
        Ad(self.0.min(other.0))
    }
    #[inline]
    fn clamp(self, min: Self, max: Self) -> Self {
        Ad(self.0.clamp(min.0, max.0))
    }
    #[inline]
    fn atan2(self, other: Self) -> Self {
        Ad(self.0.atan2(other.0))
    }
    #[inline]
    fn min_value() -> Option<Self> {
        V::min_value().map(Ad)
    }
    #[inline]
    fn max_value() -> Option<Self> {
        V::max_value().map(Ad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::{Dual2SVec64, DualSVec64};

    type J2 = Ad<DualSVec64<2>>;

    fn var(v: f64, i: usize) -> J2 {
        Ad(DualSVec64::<2>::from_re(v).derivative(i))
    }

    /// f(a, b) = sin(a) * exp(b) + a^2 / b via the `Real` API, checked against hand derivatives.
    fn f<T: Real>(a: T, b: T) -> T {
        a.sin() * b.exp() + a.powi(2) / b + T::c(0.5) * a.atan2(b)
    }

    #[test]
    fn gradient_matches_hand_derivative() {
        let (a, b) = (0.7, 1.3);
        let y = f(var(a, 0), var(b, 1));
        let g =
            y.0.eps
                .unwrap_generic(nalgebra::Const::<2>, nalgebra::Const::<1>);
        let r2 = a * a + b * b;
        let da = a.cos() * b.exp() + 2.0 * a / b + 0.5 * b / r2;
        let db = a.sin() * b.exp() - a * a / (b * b) - 0.5 * a / r2;
        assert!((y.to_f64() - f(a, b)).abs() < 1e-15);
        assert!((g[0] - da).abs() < 1e-13, "{} vs {da}", g[0]);
        assert!((g[1] - db).abs() < 1e-13, "{} vs {db}", g[1]);
    }

    #[test]
    fn constants_and_conversions_carry_no_derivative() {
        let c = J2::c(2.5);
        assert_eq!(c.to_f64(), 2.5);
        assert!(c.0.eps.0.is_none());
        assert_eq!(J2::pi().to_f64(), core::f64::consts::PI);
        let x = var(3.0, 0);
        assert!(x > J2::c(2.0) && x.max(J2::c(4.0)).to_f64() == 4.0);
    }

    #[test]
    fn hessian_of_a_quadratic_form_is_exact() {
        let x = Ad(Dual2SVec64::<2>::from_re(1.5).derivative(0));
        let y = Ad(Dual2SVec64::<2>::from_re(-0.5).derivative(1));
        let q = Ad::c(3.0) * x * x + x * y + Ad::c(2.0) * y * y;
        let h =
            q.0.v2
                .unwrap_generic(nalgebra::Const::<2>, nalgebra::Const::<2>);
        assert_eq!(
            [h[(0, 0)], h[(0, 1)], h[(1, 0)], h[(1, 1)]],
            [6.0, 1.0, 1.0, 4.0]
        );
    }

    #[test]
    fn nalgebra_matrices_of_ad_multiply() {
        let m =
            nalgebra::SMatrix::<J2, 2, 2>::new(var(1.0, 0), J2::c(2.0), J2::c(0.0), var(3.0, 1));
        let v = nalgebra::SVector::<J2, 2>::new(J2::c(1.0), J2::c(1.0));
        let r = m * v;
        assert_eq!(r[0].to_f64(), 3.0);
        assert_eq!(r[1].to_f64(), 3.0);
        assert!((m.norm().to_f64() - 14f64.sqrt()).abs() < 1e-15);
    }
}
