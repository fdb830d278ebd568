//! Seeded, regenerable exploration noise: one PCG stream per rollout.
//!
//! Any party that holds the seed (a GPU shader, a host, the firmware) regenerates rollout `k`'s
//! perturbations of iteration `it` without storing `K x N x NU` numbers. The derivation is a
//! contract, specified exactly here and in `docs/noise.md`:
//!
//! ```text
//! splitmix64(z):  z += 0x9E3779B97F4A7C15
//!                 z  = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9
//!                 z  = (z ^ (z >> 27)) * 0x94D049BB133111EB
//!                 return z ^ (z >> 31)                      (all arithmetic mod 2^64)
//! base(seed, it)  = splitmix64(seed ^ splitmix64(it))
//! state(seed, it, k) = splitmix64(base(seed, it) ^ k)
//! stream k        = rand_pcg::Pcg32::new(state(seed, it, k), k)   (PCG-XSH-RR 64/32,
//!                   increment 2k + 1, multiplier 6364136223846793005)
//! ```
//!
//! Standard normals come from Box-Muller on consecutive pairs of 32-bit outputs `(a, b)`,
//! computed in `f32` only with [`fastmath`] (no fused multiply-add, so every
//! IEEE target gets the same bits; `docs/noise.md` has the exact operation order):
//!
//! ```text
//! u1 = ((a >> 8) + 1) * 2^-24               in (0, 1], exact
//! j  = b >> 8;  q = j >> 22                 (the quadrant)
//! r  = ((j & (2^22 - 1)) - 2^21 + 1/2) * (pi * 2^-23)     |r| < pi/4
//! R  = sqrt(-2 ln u1)                       fastmath::ln_positive_normal, IEEE sqrt
//! (s, c) = quadrant(q, sincos_reduced(r))   = (sin t, cos t), t = q pi/2 + r
//! z0 = R c (used first),  z1 = R s
//! ```
//!
//! The angle `t = 2 pi ((j + 1/2) 2^-24 - 1/8)` is uniform on a grid of `2^24` points; the
//! eighth-turn offset (harmless: the pair's distribution is rotation invariant) makes the
//! quadrant an integer and the remainder a polynomial's argument, with no range reduction.
//! The normals of rollout `k` are consumed in step-major order (step 0 channels `0..NU`, then
//! step 1, ...), one stream across the whole horizon; a spare `z1` carries over to the next step.
//! A perturbation is `du_i = sqrt(nu / dt) L eps_i` with `Sigma_u = L L^T` (lower Cholesky).
//!
//! The normals come from a [`NoiseSource`]: [`SeededNoise`] is the contract above, and
//! [`NoiseTensor`] replays standard normals the caller supplies, so an implementation outside
//! this crate can be compared with the core sample for sample (`examples/injected_noise.rs`).

use core::convert::Infallible;
use core::marker::PhantomData;
use core::slice::ChunksExact;

use nalgebra::SVector;
use rand_core::Rng;
use rand_pcg::Pcg32;

use crate::scalar::fixed;
use crate::{Config, NoiseError, Real, fastmath};

/// The splitmix64 finaliser (Steele, Lea, Flood 2014), used to derive stream states.
#[inline]
pub const fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The per-iteration base state `splitmix64(seed ^ splitmix64(iteration))`.
#[inline]
pub const fn iteration_base(seed: u64, iteration: u64) -> u64 {
    splitmix64(seed ^ splitmix64(iteration))
}

/// The initial PCG state of rollout `k` in `iteration`.
#[inline]
pub const fn rollout_state(seed: u64, iteration: u64, k: u32) -> u64 {
    splitmix64(iteration_base(seed, iteration) ^ k as u64)
}

/// The 32-bit integer stream of rollout `k` in `iteration`.
///
/// ```
/// use mppi_core::noise::rollout_rng;
/// use rand_core::Rng;
/// // Any holder of the seed regenerates the same stream.
/// let (mut a, mut b) = (rollout_rng(7, 3, 11), rollout_rng(7, 3, 11));
/// assert_eq!(a.next_u32(), b.next_u32());
/// ```
#[inline]
pub fn rollout_rng(seed: u64, iteration: u64, k: u32) -> Pcg32 {
    Pcg32::new(rollout_state(seed, iteration, k), u64::from(k))
}

/// `2^-24`, the spacing of the uniform variates.
const TWO_POW_M24: f32 = 1.0 / 16_777_216.0;
/// The angle step `pi * 2^-23` (`f32` pi scaled exactly).
const ANGLE_STEP: f32 = core::f32::consts::PI / 8_388_608.0;

/// Box-Muller on two 32-bit words: the pair `(z0, z1)` of standard normals, in `f32` only
/// (the contract of the module docs, bit for bit on every IEEE target).
///
/// ```
/// // u1 = 1 gives R = 0: both variates are zero.
/// let (z0, z1) = mppi_core::noise::box_muller(u32::MAX, 0);
/// assert_eq!((z0, z1), (0.0, 0.0));
/// // The smallest u1, 2^-24, gives the largest radius sqrt(48 ln 2) = 5.768.
/// let (z0, z1) = mppi_core::noise::box_muller(0, 0);
/// assert!(((z0 * z0 + z1 * z1).sqrt() - 5.768).abs() < 1e-3);
/// ```
#[inline]
pub fn box_muller(a: u32, b: u32) -> (f32, f32) {
    // Exact: the integers are below 2^24 + 1, the scalings are powers of two.
    let u1 = ((a >> 8) + 1) as f32 * TWO_POW_M24;
    let j = b >> 8;
    let g = ((j & 0x3f_ffff) as i32 - 0x20_0000) as f32 + 0.5;
    let radius = fastmath::sqrt(-2.0 * fastmath::ln_positive_normal(u1));
    let (s, c) = fastmath::quadrant(j >> 22, fastmath::sincos_reduced(g * ANGLE_STEP));
    (radius * c, radius * s)
}

/// A stream of standard normal variates for one rollout.
#[derive(Clone, Debug)]
pub struct NormalStream<T: Real> {
    rng: Pcg32,
    spare: Option<f32>,
    scalar: PhantomData<T>,
}

impl<T: Real> NormalStream<T> {
    /// The stream of rollout `k` in `iteration` (see the module docs).
    pub fn new(seed: u64, iteration: u64, k: u32) -> Self {
        Self {
            rng: rollout_rng(seed, iteration, k),
            spare: None,
            scalar: PhantomData,
        }
    }

    /// The next standard normal variate (computed in `f32`, then widened exactly to `T`).
    #[inline]
    pub fn next_normal(&mut self) -> T {
        T::of_f32(self.next_normal_f32())
    }

    /// The next standard normal variate as the contract's `f32`.
    #[inline]
    pub fn next_normal_f32(&mut self) -> f32 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let a = self.rng.next_u32();
        let b = self.rng.next_u32();
        let (z0, z1) = box_muller(a, b);
        self.spare = Some(z1);
        z0
    }

    /// The next `NU` standard normals (one step's `eps`).
    #[inline]
    pub fn next_vector<const NU: usize>(&mut self) -> SVector<T, NU> {
        SVector::<T, NU>::from_fn(|_, _| self.next_normal())
    }
}

/// Where the standard normals `eps_0, eps_1, ...` of each rollout come from.
///
/// The core turns them into perturbations `du_i = sqrt(nu/dt) L eps_i` (clamped into the bounds)
/// wherever it samples: [`rollout::simulate_with`](crate::rollout::simulate_with), the
/// [`ReferenceEngine`](crate::ReferenceEngine) and the split API's feeds
/// ([`Mppi::feed_total_with`](crate::Mppi::feed_total_with)). A source that yields fewer
/// vectors than the horizon makes the remaining perturbations NaN: that rollout's cost is
/// non-finite and it gets zero weight.
pub trait NoiseSource<T: Real, const NU: usize> {
    /// Why a rollout's normals cannot be had.
    type Error;
    /// The per-step normals of one rollout.
    type Normals<'a>: Iterator<Item = SVector<T, NU>>
    where
        Self: 'a;
    /// The normals of rollout `k` in `iteration` (`seed` is the configuration's).
    fn normals(&self, seed: u64, iteration: u64, k: u32) -> Result<Self::Normals<'_>, Self::Error>;
}

/// The seeded, regenerable streams of the module docs: what every engine and the firmware use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SeededNoise;

/// The normals of one seeded rollout, a step (`NU` values) at a time.
#[derive(Clone, Debug)]
pub struct SeededNormals<T: Real, const NU: usize>(NormalStream<T>);

impl<T: Real, const NU: usize> SeededNormals<T, NU> {
    /// The stream of rollout `k` in `iteration`.
    pub fn new(seed: u64, iteration: u64, k: u32) -> Self {
        Self(NormalStream::new(seed, iteration, k))
    }
}

impl<T: Real, const NU: usize> Iterator for SeededNormals<T, NU> {
    type Item = SVector<T, NU>;
    #[inline]
    fn next(&mut self) -> Option<SVector<T, NU>> {
        Some(self.0.next_vector())
    }
}

impl<T: Real, const NU: usize> NoiseSource<T, NU> for SeededNoise {
    type Error = Infallible;
    type Normals<'a> = SeededNormals<T, NU>;
    #[inline]
    fn normals(
        &self,
        seed: u64,
        iteration: u64,
        k: u32,
    ) -> Result<SeededNormals<T, NU>, Infallible> {
        Ok(SeededNormals::new(seed, iteration, k))
    }
}

/// Standard normals supplied by the caller: a flat `K x N x NU` tensor, rollout-major, then
/// step, then channel (`data[(k * N + i) * NU + j] = eps_{k,i}[j]`), used for every iteration.
///
/// ```
/// use mppi_core::noise::{NoiseSource, NoiseTensor};
/// // K = 2 rollouts of N = 3 steps, NU = 1.
/// let eps = [0.5, -1.0, 2.0, 0.0, 1.0, -0.5];
/// let tensor = NoiseTensor::<f64, 1, 3>::new(&eps)?;
/// assert_eq!(tensor.rollouts(), 2);
/// let row: Vec<f64> = tensor.normals(0, 0, 1).unwrap().map(|v| v[0]).collect();
/// assert_eq!(row, [0.0, 1.0, -0.5]);
/// assert!(tensor.normals(0, 0, 2).is_err());
/// # Ok::<(), mppi_core::NoiseError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseTensor<'a, T: Real, const NU: usize, const N: usize> {
    data: &'a [T],
}

impl<'a, T: Real, const NU: usize, const N: usize> NoiseTensor<'a, T, NU, N> {
    /// Wraps `data`, whose length must be a non-zero multiple of `N * NU`.
    pub fn new(data: &'a [T]) -> Result<Self, NoiseError> {
        let per_rollout = N.checked_mul(NU).unwrap_or(0);
        if per_rollout == 0 || data.is_empty() || !data.len().is_multiple_of(per_rollout) {
            return Err(NoiseError::Shape {
                len: data.len(),
                per_rollout,
            });
        }
        Ok(Self { data })
    }

    /// The number of rollouts `K` the tensor holds.
    pub fn rollouts(&self) -> usize {
        self.data.len() / (N * NU).max(1)
    }
}

/// One rollout's row of a [`NoiseTensor`].
#[derive(Clone, Debug)]
pub struct TensorRow<'a, T, const NU: usize> {
    steps: ChunksExact<'a, T>,
}

impl<T: Real, const NU: usize> Iterator for TensorRow<'_, T, NU> {
    type Item = SVector<T, NU>;
    #[inline]
    fn next(&mut self) -> Option<SVector<T, NU>> {
        let step = self.steps.next()?;
        Some(SVector::<T, NU>::from_fn(|r, _| {
            step.get(r).copied().unwrap_or_else(T::zero)
        }))
    }
}

impl<T: Real, const NU: usize, const N: usize> NoiseSource<T, NU> for NoiseTensor<'_, T, NU, N> {
    type Error = NoiseError;
    type Normals<'b>
        = TensorRow<'b, T, NU>
    where
        Self: 'b;
    fn normals(
        &self,
        _seed: u64,
        _iteration: u64,
        k: u32,
    ) -> Result<TensorRow<'_, T, NU>, NoiseError> {
        let per_rollout = N * NU;
        let missing = NoiseError::MissingRollout {
            index: k,
            rollouts: self.rollouts(),
        };
        let start = (k as usize).checked_mul(per_rollout).ok_or(missing)?;
        let row = self
            .data
            .get(start..start.saturating_add(per_rollout))
            .ok_or(missing)?;
        Ok(TensorRow {
            steps: row.chunks_exact(NU.max(1)),
        })
    }
}

/// Generates the (clamped) perturbations of one rollout, step after step.
///
/// With control bounds the sampled control `v = clamp(u_i + du_i)` is what the rollout applies,
/// and the update uses the clamped perturbation `v - u_i` (so every sampled control, and every
/// convex combination of them, respects the bounds).
///
/// The normals are coloured when the configuration has a
/// [`noise_correlation`](crate::MppiParams::noise_correlation).
#[derive(Clone, Debug)]
pub struct PerturbationStream<'a, T: Real, const NU: usize, I = SeededNormals<T, NU>> {
    config: &'a Config<T, NU>,
    normals: I,
    /// The previous coloured normal (time-correlated noise only).
    prev: Option<SVector<T, NU>>,
}

impl<'a, T: Real, const NU: usize> PerturbationStream<'a, T, NU> {
    /// The perturbations of rollout `k` in `iteration`, under `config`'s seed and noise.
    pub fn new(config: &'a Config<T, NU>, iteration: u64, k: u32) -> Self {
        Self::from_normals(
            config,
            SeededNormals::new(config.params().seed, iteration, k),
        )
    }
}

impl<'a, T, const NU: usize, I> PerturbationStream<'a, T, NU, I>
where
    T: Real,
    I: Iterator<Item = SVector<T, NU>>,
{
    /// The perturbations made from the standard normals `normals` (see [`NoiseSource`]),
    /// coloured as the configuration says.
    pub fn from_normals(config: &'a Config<T, NU>, normals: I) -> Self {
        Self {
            config,
            normals,
            prev: None,
        }
    }

    /// The raw (unclamped) perturbation of the next step: `sqrt(nu/dt) L z` (NaN once the
    /// normals run out), where `z` is the normal `eps` itself for white noise and its
    /// colouring `a z_prev + sqrt(1 - a^2) eps` under
    /// [`MppiParams::noise_correlation`](crate::MppiParams::noise_correlation) `a > 0`.
    #[inline]
    pub fn next_raw(&mut self) -> SVector<T, NU> {
        let mut eps = self
            .normals
            .next()
            .unwrap_or_else(|| fixed::repeat(T::zero() / T::zero()));
        let ou = self.config.colored().ou();
        if ou.a() != T::zero() {
            eps = ou.step(self.prev.as_ref(), &eps);
            self.prev = Some(eps);
        }
        self.config.noise_chol() * eps * self.config.sample_scale()
    }

    /// The next step's perturbation around the plan's control `u`, clamped so that `u + du` is
    /// inside the bounds. Returns `du` (not `u + du`).
    #[inline(always)]
    pub fn next_clamped(&mut self, u: &SVector<T, NU>) -> SVector<T, NU> {
        let raw = self.next_raw();
        self.config.clamp(&(u + raw)) - u
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MppiParams;

    /// The PCG-XSH-RR step written out from the specification, independent of rand_pcg.
    fn spec_pcg(state0: u64, stream: u64, n: usize) -> std::vec::Vec<u32> {
        const MUL: u64 = 6_364_136_223_846_793_005;
        let inc = (stream << 1) | 1;
        let mut s = state0.wrapping_add(inc).wrapping_mul(MUL).wrapping_add(inc);
        (0..n)
            .map(|_| {
                let old = s;
                s = s.wrapping_mul(MUL).wrapping_add(inc);
                let xsh = (((old >> 18) ^ old) >> 27) as u32;
                xsh.rotate_right((old >> 59) as u32)
            })
            .collect()
    }

    #[test]
    fn splitmix64_matches_the_reference_vector() {
        // First outputs of the splitmix64 generator seeded with 0 (Vigna's reference code),
        // i.e. splitmix64(0), splitmix64(0 + golden) ... computed by the finaliser.
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(0x9E37_79B9_7F4A_7C15), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn rand_pcg_stream_matches_the_written_specification() {
        for (seed, it, k) in [
            (0u64, 0u64, 0u32),
            (42, 7, 3),
            (u64::MAX, 1 << 40, u32::MAX),
        ] {
            let mut rng = rollout_rng(seed, it, k);
            let spec = spec_pcg(rollout_state(seed, it, k), u64::from(k), 16);
            let got: std::vec::Vec<u32> = (0..16).map(|_| rng.next_u32()).collect();
            assert_eq!(got, spec);
        }
    }

    #[test]
    fn box_muller_tracks_the_f64_formula_and_widens_exactly() {
        // The same angle and radius in f64 with libm: within the f32 rounding of R and the
        // functions' accuracy (ln 1 ulp, the kernel 1.5e-7).
        let mut rng = rollout_rng(1, 2, 3);
        let mut s64 = NormalStream::<f64>::new(1, 2, 3);
        let mut s32 = NormalStream::<f32>::new(1, 2, 3);
        for _ in 0..20_000 {
            let (a, b) = (rng.next_u32(), rng.next_u32());
            let (z0, z1) = box_muller(a, b);
            let u1 = f64::from((a >> 8) + 1) / 16_777_216.0;
            let t = core::f64::consts::TAU * ((f64::from(b >> 8) + 0.5) / 16_777_216.0 - 0.125);
            let r = libm::sqrt(-2.0 * libm::log(u1));
            assert!(
                (f64::from(z0) - r * libm::cos(t)).abs() < 1e-6 * (1.0 + r),
                "{a} {b}"
            );
            assert!(
                (f64::from(z1) - r * libm::sin(t)).abs() < 1e-6 * (1.0 + r),
                "{a} {b}"
            );
            for z in [z0, z1] {
                assert_eq!(s64.next_normal(), f64::from(z));
                assert_eq!(s32.next_normal().to_bits(), z.to_bits());
            }
        }
    }

    #[test]
    fn streams_differ_between_rollouts_and_iterations_and_repeat_exactly() {
        let first = |it, k| NormalStream::<f64>::new(9, it, k).next_normal();
        assert_eq!(first(0, 0), first(0, 0));
        assert_ne!(first(0, 0), first(0, 1));
        assert_ne!(first(0, 0), first(1, 0));
    }

    #[test]
    fn clamped_perturbations_keep_the_sample_inside_the_bounds() {
        let mut p = MppiParams::<f64, 2>::isotropic(1.0, 100.0, 0.01, 4, 1.0);
        p.u_min = SVector::<f64, 2>::new(-0.5, -1.0);
        p.u_max = SVector::<f64, 2>::new(0.5, 1.0);
        let cfg = p.validate(4).unwrap();
        let mut s = PerturbationStream::new(&cfg, 0, 0);
        let u = SVector::<f64, 2>::new(0.4, -0.9);
        for _ in 0..100 {
            let v = u + s.next_clamped(&u);
            assert!(v[0] >= -0.5 && v[0] <= 0.5 && v[1] >= -1.0 && v[1] <= 1.0);
        }
    }
}
