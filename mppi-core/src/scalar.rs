//! The scalar type the core is generic over.
//!
//! `f32` is the default everywhere (GPUs and the Cortex-M4F have no fast `f64`); the same code
//! instantiated with `f64` is the reference the tests compare against.

use nalgebra::RealField;

/// A real scalar usable by the core: `f32` or `f64`.
///
/// Blanket-implemented for every `Copy` nalgebra [`RealField`]; with nalgebra's `libm` feature the
/// transcendental functions work without `std`.
///
/// ```
/// use mppi_core::Real;
/// fn half<T: Real>(x: T) -> T {
///     x * T::c(0.5)
/// }
/// assert_eq!(half(3.0f32), 1.5);
/// assert_eq!(half(3.0f64), 1.5);
/// ```
pub trait Real: RealField + Copy {
    /// Converts an `f64` constant (exactly for `f64`, rounded to nearest for `f32`).
    #[inline]
    fn c(v: f64) -> Self {
        nalgebra::convert(v)
    }
    /// Converts a `usize` count (rounded for very large counts in `f32`).
    #[inline]
    fn of_usize(v: usize) -> Self {
        // Counts in this crate are rollouts and steps, far below 2^53.
        nalgebra::convert(v as f64)
    }
    /// Whether the value is NaN.
    #[inline]
    #[allow(clippy::eq_op)]
    fn is_nan_value(self) -> bool {
        self != self
    }
    /// Lossless widening to `f64` (used by diagnostics and tests).
    fn to_f64(self) -> f64;
    /// Exact conversion from `f32` (the noise contract's normals are `f32`); an identity in
    /// `f32`, so the MCU does no `f64` round trip.
    #[inline]
    fn of_f32(v: f32) -> Self {
        Self::c(f64::from(v))
    }
    /// `(sin x, cos x)` for models: [`fastmath::sincos`](crate::fastmath::sincos) in `f32`
    /// (absolute error below `5e-7` for `|x| <= 1e3`, and `f32`-only, so the MCU computes it in
    /// hardware); nalgebra's `sin_cos` for every other scalar (`f64`, dual numbers).
    #[inline]
    fn fast_sin_cos(self) -> (Self, Self) {
        self.sin_cos()
    }
    /// `e^x` for the importance weights: [`fastmath::exp`](crate::fastmath::exp) in `f32` (within
    /// 1 ulp, `f32`-only, the same bits on every IEEE target); nalgebra's `exp` for every other
    /// scalar.
    #[inline]
    fn fast_exp(self) -> Self {
        self.exp()
    }
    /// `e^x` for `-87 <= x <= 0`, the importance weights' range, without a branch (so a loop
    /// over SIMD lanes vectorises): [`fastmath::exp_nonpositive`](crate::fastmath::exp_nonpositive)
    /// in `f32`, the same bits as [`fast_exp`](Real::fast_exp) there; nalgebra's `exp` for
    /// every other scalar.
    #[inline]
    fn fast_exp_nonpositive(self) -> Self {
        self.exp()
    }
    /// `ln x`: [`fastmath::ln`](crate::fastmath::ln) in `f32` (within 1 ulp, `f32`-only);
    /// nalgebra's `ln` for every other scalar.
    #[inline]
    fn fast_ln(self) -> Self {
        self.ln()
    }
}

impl Real for f32 {
    #[inline]
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    #[inline]
    fn of_f32(v: f32) -> Self {
        v
    }
    #[inline]
    fn fast_sin_cos(self) -> (Self, Self) {
        crate::fastmath::sincos(self)
    }
    #[inline]
    fn fast_exp(self) -> Self {
        crate::fastmath::exp(self)
    }
    #[inline(always)]
    fn fast_exp_nonpositive(self) -> Self {
        crate::fastmath::exp_nonpositive(self)
    }
    #[inline]
    fn fast_ln(self) -> Self {
        crate::fastmath::ln(self)
    }
}

impl Real for f64 {
    #[inline]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline]
    fn of_f32(v: f32) -> Self {
        f64::from(v)
    }
}

/// Panic-free constructors for fixed-size matrices.
///
/// nalgebra's `zeros`, `repeat` and `identity` fill through an iterator guarded by an
/// `assert!` that the optimiser does not always remove; `from_fn` writes every entry directly,
/// so these keep the link-time no-panic proof (tests/no-panic) green.
pub mod fixed {
    use nalgebra::SMatrix;

    use crate::Real;

    /// The zero matrix.
    #[inline]
    pub fn zeros<T: Real, const R: usize, const C: usize>() -> SMatrix<T, R, C> {
        repeat(T::zero())
    }

    /// Every entry equal to `v`.
    #[inline]
    pub fn repeat<T: Real, const R: usize, const C: usize>(v: T) -> SMatrix<T, R, C> {
        SMatrix::<T, R, C>::from_fn(|_, _| v)
    }

    /// `v` on the diagonal, zero elsewhere.
    #[inline]
    pub fn diagonal<T: Real, const R: usize, const C: usize>(v: T) -> SMatrix<T, R, C> {
        SMatrix::<T, R, C>::from_fn(|r, c| if r == c { v } else { T::zero() })
    }
}
