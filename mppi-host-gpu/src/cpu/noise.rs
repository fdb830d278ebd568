//! The core's noise streams, `L` rollouts at a time in structure-of-arrays lanes.
//!
//! Lane `l` holds the PCG32 stream of rollout `k0 + l` exactly as
//! [`mppi_core::noise::rollout_rng`] derives it, so the 32-bit words are bit for bit the core's.
//! Box-Muller is the contract's `f32` formula ([`mppi_core::noise::box_muller`]) through the
//! core's own [`fastmath`] kernels (`ln_positive_normal`, `sincos_reduced`: plain adds and
//! multiplies, which vectorise) with the quadrant chosen by selects instead of a `match`, and
//! no fused operation on any instruction-set path: the normals are the core's bit for bit. All
//! lanes consume in lockstep (step-major, a spare carried), the same order as the core's
//! per-rollout stream.

use mppi_core::fastmath;
use mppi_core::noise::rollout_state;

use super::lanes::Arith;

const PCG_MUL: u64 = 6_364_136_223_846_793_005;
const TWO_POW_M24: f32 = 1.0 / 16_777_216.0;
/// The contract's angle step `pi * 2^-23`.
const ANGLE_STEP: f32 = core::f32::consts::PI / 8_388_608.0;

/// The contract's Box-Muller pair, branch-free: the same operations as
/// [`mppi_core::noise::box_muller`], the quadrant's swaps and signs as selects.
#[inline(always)]
fn box_muller(a: u32, b: u32) -> (f32, f32) {
    // Exact: both integers are below 2^24 + 1 (through i32, which every SIMD level converts
    // natively).
    let u1 = ((a >> 8) + 1) as i32 as f32 * TWO_POW_M24;
    let j = b >> 8;
    let g = ((j & 0x3f_ffff) as i32 - 0x20_0000) as f32 + 0.5;
    // IEEE sqrt is correctly rounded everywhere (a vector sqrt here, `vsqrt` on the MCU).
    let radius = (-2.0 * fastmath::ln_positive_normal(u1)).sqrt();
    let (s, c) = fastmath::sincos_reduced(g * ANGLE_STEP);
    // Quadrant q = j >> 22: (s, c), (c, -s), (-s, -c), (-c, s).
    let odd = j & (1 << 22) != 0;
    let (sin, cos) = if odd { (c, s) } else { (s, c) };
    let neg_sin = j & (1 << 23) != 0;
    let neg_cos = ((j >> 22) ^ (j >> 23)) & 1 != 0;
    let sin = if neg_sin { -sin } else { sin };
    let cos = if neg_cos { -cos } else { cos };
    (radius * cos, radius * sin)
}

/// `L` PCG32 (XSH-RR 64/32) streams, one per rollout.
#[derive(Clone, Debug)]
pub struct LaneNormals<const L: usize> {
    state: [u64; L],
    inc: [u64; L],
    spare: [f32; L],
    has_spare: bool,
}

impl<const L: usize> LaneNormals<L> {
    /// The streams of rollouts `k0 .. k0 + L` in `iteration` under `seed`.
    pub fn new(seed: u64, iteration: u64, k0: u32) -> Self {
        let mut state = [0u64; L];
        let mut inc = [0u64; L];
        for (l, (s, i)) in state.iter_mut().zip(inc.iter_mut()).enumerate() {
            let k = k0.wrapping_add(l as u32);
            // rand_pcg's Pcg32::new(state, stream): inc = 2 stream + 1, then one step from
            // state + inc.
            *i = (u64::from(k) << 1) | 1;
            *s = rollout_state(seed, iteration, k)
                .wrapping_add(*i)
                .wrapping_mul(PCG_MUL)
                .wrapping_add(*i);
        }
        Self {
            state,
            inc,
            spare: [0.0; L],
            has_spare: false,
        }
    }

    /// The next 32-bit word of every lane.
    #[inline(always)]
    pub fn next_u32(&mut self) -> [u32; L] {
        let mut out = [0u32; L];
        for ((o, s), i) in out
            .iter_mut()
            .zip(self.state.iter_mut())
            .zip(self.inc.iter())
        {
            let old = *s;
            *s = old.wrapping_mul(PCG_MUL).wrapping_add(*i);
            let xsh = (((old >> 18) ^ old) >> 27) as u32;
            *o = xsh.rotate_right((old >> 59) as u32);
        }
        out
    }

    /// The next standard normal of every lane: the contract's bits, whatever `A` (the noise
    /// path fuses nothing; `A` is the engine path's, kept so call sites name one arithmetic).
    #[inline(always)]
    pub fn next_normal<A: Arith>(&mut self) -> [f32; L] {
        if self.has_spare {
            self.has_spare = false;
            return self.spare;
        }
        let a = self.next_u32();
        let b = self.next_u32();
        let mut z0 = [0.0f32; L];
        for (((z0, z1), a), b) in z0.iter_mut().zip(self.spare.iter_mut()).zip(a).zip(b) {
            (*z0, *z1) = box_muller(a, b);
        }
        self.has_spare = true;
        z0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::lanes;
    use mppi_core::noise::{NormalStream, rollout_rng};
    use rand_core::Rng;

    #[test]
    fn words_are_the_cores_streams_bit_for_bit() {
        let mut lanes = LaneNormals::<8>::new(42, 3, 100);
        let mut refs: Vec<_> = (0..8).map(|l| rollout_rng(42, 3, 100 + l)).collect();
        for _ in 0..50 {
            let got = lanes.next_u32();
            for (l, r) in refs.iter_mut().enumerate() {
                assert_eq!(got[l], r.next_u32());
            }
        }
    }

    fn normals_are_the_cores_bit_for_bit<A: Arith>() {
        let mut lanes = LaneNormals::<4>::new(9, 0, 0);
        let mut refs: Vec<_> = (0..4).map(|l| NormalStream::<f32>::new(9, 0, l)).collect();
        for i in 0..10_001 {
            let got = lanes.next_normal::<A>();
            for (l, r) in refs.iter_mut().enumerate() {
                let want = r.next_normal();
                assert_eq!(got[l].to_bits(), want.to_bits(), "lane {l}, normal {i}");
            }
        }
    }

    #[test]
    fn normals_are_the_cores_bit_for_bit_fused_and_unfused() {
        normals_are_the_cores_bit_for_bit::<lanes::Unfused>();
        normals_are_the_cores_bit_for_bit::<lanes::Fused>();
    }

    const W: usize = 16;

    fn fill<A: Arith>(out: &mut [[f32; W]]) {
        let mut n = LaneNormals::<W>::new(5, 8, 3);
        for o in out.iter_mut() {
            *o = n.next_normal::<A>();
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn fill_avx2(out: &mut [[f32; W]]) {
        fill::<lanes::Fused>(out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
    fn fill_avx512(out: &mut [[f32; W]]) {
        fill::<lanes::Fused>(out)
    }

    /// The normals compiled for each instruction-set level (as the batched engine's hot loop is)
    /// are the core's bit for bit; levels the processor lacks are reported and skipped.
    #[test]
    fn every_instruction_set_path_gives_the_cores_bits() {
        use crate::cpu::Isa;
        let steps = 3001;
        let mut want = vec![[0.0f32; W]; steps];
        let mut refs: Vec<_> = (0..W as u32)
            .map(|l| NormalStream::<f32>::new(5, 8, 3 + l))
            .collect();
        for row in want.iter_mut() {
            for (l, r) in refs.iter_mut().enumerate() {
                row[l] = r.next_normal();
            }
        }
        for isa in Isa::ALL {
            if !isa.is_available() {
                println!("skipped {}: not available on this processor", isa.name());
                continue;
            }
            let mut got = vec![[0.0f32; W]; steps];
            match isa {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: the processor reported the level's features just above.
                #[allow(unsafe_code)]
                Isa::Avx2 => unsafe { fill_avx2(&mut got) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: as above.
                #[allow(unsafe_code)]
                Isa::Avx512 => unsafe { fill_avx512(&mut got) },
                _ => fill::<crate::cpu::batch::BaselineArith>(&mut got),
            }
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                for l in 0..W {
                    assert_eq!(
                        g[l].to_bits(),
                        w[l].to_bits(),
                        "{}: step {i} lane {l}",
                        isa.name()
                    );
                }
            }
        }
    }

    #[test]
    fn the_quadrant_selects_match_the_cores_match_on_every_quadrant_and_edge() {
        // All four quadrants, both octant edges of each, and the extreme radii.
        for q in 0..4u32 {
            for f in [0u32, 1, 0x1f_ffff, 0x20_0000, 0x3f_ffff] {
                let b = ((q << 22) | f) << 8;
                for a in [0u32, 0x100, 0x8000_0000, u32::MAX] {
                    let got = box_muller(a, b);
                    let want = mppi_core::noise::box_muller(a, b);
                    assert_eq!(
                        (got.0.to_bits(), got.1.to_bits()),
                        (want.0.to_bits(), want.1.to_bits()),
                        "{a:#x} {b:#x}"
                    );
                }
            }
        }
    }
}
