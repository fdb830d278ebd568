//! The instruction set the batched engine's hot loop is compiled for, chosen at run time.
//!
//! The crate is built for the target's baseline (no `target-cpu=native`: a binary built on one
//! machine must not die of an illegal instruction on another). The batched rollout loop is
//! compiled once per level (the baseline, `#[target_feature(enable = "avx2,fma")]` and AVX-512),
//! and [`Isa::detect`] picks the widest the processor reports.
//!
//! The AVX2 and AVX-512 paths evaluate the lane code's multiply-adds fused (one rounding,
//! [`lanes::Fused`](super::lanes::Fused)); x86-64's SSE2 baseline has no FMA and evaluates
//! them as a multiply and an add ([`lanes::Unfused`](super::lanes::Unfused)). IEEE 754 fixes
//! the result of each, so paths with the same [`Isa::fused`] give the same plan bit for bit
//! (tested), whatever the processor; the unfused baseline agrees with them within rounding.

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
        Self::choose(std::env::var("MPPI_CPU_ISA").ok().as_deref())
    }

    /// The level named `name` (see [`Isa::name`]) if it is available, else the widest.
    pub fn choose(name: Option<&str>) -> Self {
        name.and_then(Self::from_name)
            .filter(|i| i.is_available())
            .unwrap_or_else(Self::detect)
    }

    /// The level of a name (`baseline`, `avx2`, `avx512`; surrounding blanks ignored).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|i| i.name() == name.trim())
    }

    /// Whether the running processor supports this level.
    pub fn is_available(self) -> bool {
        match self {
            Isa::Baseline => true,
            Isa::Avx2 => avx2_available(),
            Isa::Avx512 => avx512_available(),
        }
    }

    /// Whether this level's hot loop uses fused multiply-adds. Levels that agree on this
    /// give bitwise the same plans.
    pub fn fused(self) -> bool {
        match self {
            Isa::Baseline => <super::batch::BaselineArith as super::lanes::Arith>::FUSED,
            Isa::Avx2 | Isa::Avx512 => true,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_or_unavailable_names_fall_back_to_the_widest() {
        for isa in Isa::ALL {
            assert_eq!(Isa::from_name(isa.name()), Some(isa));
            assert_eq!(Isa::from_name(&format!(" {isa} ")), Some(isa));
        }
        assert_eq!(Isa::from_name("avx1024"), None);
        assert!(Isa::detect().is_available());
        assert_eq!(Isa::choose(None), Isa::detect());
        assert_eq!(Isa::choose(Some("nonsense")), Isa::detect());
        assert_eq!(Isa::choose(Some("baseline")), Isa::Baseline);
        for isa in Isa::ALL {
            let want = if isa.is_available() {
                isa
            } else {
                Isa::detect()
            };
            assert_eq!(Isa::choose(Some(isa.name())), want);
        }
    }
}
