//! The core's noise streams, `L` rollouts at a time in structure-of-arrays lanes.
//!
//! Lane `l` holds the PCG32 stream of rollout `k0 + l` exactly as
//! [`mppi_core::noise::rollout_rng`] derives it, so the 32-bit words are bit for bit the core's.
//! Box-Muller uses the same formula as [`mppi_core::noise::box_muller`] with the branch-free
//! [`lanes`](super::lanes) `ln`/`sin_cos` (within 2 ulp of libm's, fused or not), so the normals
//! agree with the core's to a few ulp. All lanes consume in lockstep (step-major, a spare carried), the
//! same order as the core's per-rollout stream.

use mppi_core::noise::rollout_state;

use super::lanes::{self, Arith};

const PCG_MUL: u64 = 6_364_136_223_846_793_005;
const TWO_POW_M24: f32 = 1.0 / 16_777_216.0;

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

    /// The next standard normal of every lane, with the lane functions' multiply-adds
    /// evaluated as `A` says.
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
            // Exact: both integers are below 2^24 + 1 (through i32, which every SIMD level
            // converts natively).
            let u1 = ((a >> 8) + 1) as i32 as f32 * TWO_POW_M24;
            let u2 = (b >> 8) as i32 as f32 * TWO_POW_M24;
            let r = (-2.0 * lanes::ln::<A>(u1)).sqrt();
            let (s, c) = lanes::sin_cos::<A>(core::f32::consts::TAU * u2);
            *z0 = r * c;
            *z1 = r * s;
        }
        self.has_spare = true;
        z0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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

    fn normals_agree_with_the_core<A: Arith>() {
        let mut lanes = LaneNormals::<4>::new(9, 0, 0);
        let mut refs: Vec<_> = (0..4).map(|l| NormalStream::<f32>::new(9, 0, l)).collect();
        let mut worst = 0.0f32;
        for _ in 0..10_001 {
            let got = lanes.next_normal::<A>();
            for (l, r) in refs.iter_mut().enumerate() {
                let want = r.next_normal();
                worst = worst.max((got[l] - want).abs() / (1.0 + want.abs()));
            }
        }
        assert!(
            worst < 4.0 * f32::EPSILON * 8.0,
            "fused {}: worst relative error {worst}",
            A::FUSED
        );
    }

    #[test]
    fn normals_agree_with_the_core_within_a_few_ulp_fused_and_unfused() {
        normals_agree_with_the_core::<lanes::Unfused>();
        normals_agree_with_the_core::<lanes::Fused>();
    }
}
