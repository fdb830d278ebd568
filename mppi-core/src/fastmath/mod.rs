//! `f32`-only elementary functions for targets without a fast `f64` (the Cortex-M4F's FPU is
//! single precision; `libm`'s `f32` functions evaluate in `f64` there, thousands of soft-float
//! instructions a call).
//!
//! Each function uses `f32` adds, multiplies, `sqrt` and exact integer operations only, never a
//! fused multiply-add, so every target that rounds IEEE single precision to nearest (the host,
//! the SIMD lanes, the MCU) computes the same bits. Accuracy against `f64` is stated on each
//! function and tested:
//!
//! | function | domain | tested bound (measured worst) against `f64` |
//! | --- | --- | --- |
//! | [`ln`] | positive `f32`, subnormals too (every 7th `f32` in `(0, 1]`, every 1013th above) | 1 ulp (0.80 ulp) |
//! | [`exp`] | `[-104, 89]`, every 13th `f32`, subnormal results too (beyond: `0`, `inf`) | 1 ulp (0.98 ulp) |
//! | [`sincos`] | `abs(x) <= 1e3` | `5e-7` absolute (`9.2e-8`) |
//! | [`sincos_reduced`] | `abs(r) <= pi/4` | `1.5e-7` absolute (`7.4e-8`) |
//!
//! Special values: `ln(0) = -inf`, `ln(inf) = inf`, `ln` of a negative or NaN is NaN;
//! `exp(-inf) = 0`, `exp(inf) = inf`, `exp(NaN)` is NaN (tested).

mod exp;
mod log;
mod trig;

pub use exp::{exp, exp_nonpositive};
pub use log::{ln, ln_positive_normal};
pub use trig::{cos, quadrant, sincos, sincos_reduced};

/// `sqrt x`, correctly rounded (IEEE 754 requires it of every implementation, so it is the same
/// bits everywhere). On a hard-float Arm target the FPU's `vsqrt.f32` (one instruction; `libm`'s
/// portable `sqrtf` is about 45 integer instructions there), elsewhere `libm::sqrtf`, which is
/// the `sqrtss` instruction on x86-64.
#[inline]
pub fn sqrt(x: f32) -> f32 {
    #[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
    {
        arm_vsqrt(x)
    }
    #[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
    {
        libm::sqrtf(x)
    }
}

/// `vsqrt.f32` through `s15`, saved and restored in a core register: stable Rust offers the
/// `sreg` operand class only with the `vfp2` feature, which single-precision FPUs (the M4F's
/// FPv4-SP) do not enable.
#[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
#[inline(always)]
#[allow(unsafe_code)]
fn arm_vsqrt(x: f32) -> f32 {
    let y: u32;
    // SAFETY: touches only the declared core registers and s15, which it restores; no memory,
    // no stack. Every eabihf Arm target has an FPU with vsqrt.f32.
    unsafe {
        core::arch::asm!(
            "vmov {t}, s15",
            "vmov s15, {x}",
            "vsqrt.f32 s15, s15",
            "vmov {y}, s15",
            "vmov s15, {t}",
            x = in(reg) x.to_bits(),
            y = lateout(reg) y,
            t = out(reg) _,
            options(pure, nomem, nostack),
        );
    }
    f32::from_bits(y)
}
