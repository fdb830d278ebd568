//! The instruction set the batched engine's hot loop is compiled for, chosen at run time.
//!
//! The crate is built for the target's baseline (no `target-cpu=native`: a binary built on one
//! machine must not die of an illegal instruction on another). The batched rollout loop is
//! compiled twice, once for the baseline and once with `#[target_feature(enable = "avx2,fma")]`,
//! and [`Isa::detect`] picks the widest the processor reports. No fused multiply-add is written
//! and the compiler does not contract `a * b + c` on its own, so both paths compute the same
//! bits (tested).

/// An instruction-set level of the batched engine's hot loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Isa {
    /// The target's baseline (SSE2 on x86-64, NEON on aarch64).
    Baseline,
    /// x86-64 with AVX2 and FMA (8 `f32` lanes per instruction).
    Avx2,
    /// x86-64 with AVX-512 F/VL/DQ/BW (16 `f32` lanes per instruction; native 64-bit
    /// multiplies for the noise generator).
    Avx512,
}

impl Isa {
    /// Every level this crate can dispatch to, narrowest first.
    pub const ALL: [Isa; 3] = [Isa::Baseline, Isa::Avx2, Isa::Avx512];

    /// The widest level the running processor supports.
    pub fn detect() -> Self {
        Self::ALL
            .into_iter()
            .rev()
            .find(|i| i.is_available())
            .unwrap_or(Isa::Baseline)
    }

    /// The level named by the environment variable `MPPI_CPU_ISA` (`baseline`, `avx2`,
    /// `avx512`) when it is set and available, else [`Isa::detect`]. Lets a user pin a path
    /// (for comparisons, or to work around a platform problem) without rebuilding.
    pub fn from_env_or_detect() -> Self {
        std::env::var("MPPI_CPU_ISA")
            .ok()
            .and_then(|v| Self::ALL.into_iter().find(|i| i.name() == v.trim()))
            .filter(|i| i.is_available())
            .unwrap_or_else(Self::detect)
    }

    /// Whether the running processor supports this level.
    pub fn is_available(self) -> bool {
        match self {
            Isa::Baseline => true,
            Isa::Avx2 => avx2_available(),
            Isa::Avx512 => avx512_available(),
        }
    }

    /// A short name (`"baseline"`, `"avx2"`).
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
fn avx2_available() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

#[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
fn avx512_available() -> bool {
    avx2_available()
        && std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("avx512bw")
}

#[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
fn avx2_available() -> bool {
    false
}

#[cfg(not(any(target_arch = "x86", target_arch = "x86_64")))]
fn avx512_available() -> bool {
    false
}

impl core::fmt::Display for Isa {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}
