//! The single-threaded reference rollout (Algorithm 1, lines 10-13).
//!
//! For rollout `k` the perturbations are regenerated from the seed (see [`noise`](crate::noise)),
//! clamped into the bounds, and the system is integrated with the model's Euler step:
//!
//! ```text
//! v_i     = clamp(u_i + du_i),   du_i <- v_i - u_i
//! x_{i+1} = x_i + (f(x_i) + G(x_i) v_i) dt
//! c_i     = dt * [ q(x_{i+1}) + (1 - 1/nu)/2 du_i^T R du_i + u_i^T R du_i + 1/2 u_i^T R u_i ]
//!           + (w / dt) |v_i - v_{i-1}|^2      (i >= 1; the control-rate penalty, w = 0 by default)
//!           + dt (du_i^T R du_i - m_i) / (2 nu) (i >= 1; time-correlated noise, see `colored`)
//! S~_i    = phi(x_N) + sum_{j >= i} c_j          (cost-to-go; S~_0 is the total)
//! ```
//!
//! Once [`Cost::terminated_at`] holds for the state a step produced, the state is frozen and `q` keeps being charged there.
//! Sums use Kahan compensation: with the paper's `lambda = 1e-4`, the rounding of a plain `f32`
//! running sum of costs near `2e3` is several `lambda` (see `docs/numerics.md`).

use nalgebra::SVector;

use crate::likelihood::control_terms;
use crate::noise::{NoiseSource, PerturbationStream, SeededNoise};
use crate::scalar::fixed;
use crate::{Config, Cost, Dynamics, Plan, Real};

/// A compensated (Kahan-Babuska-Neumaier) running sum.
///
/// ```
/// use mppi_core::rollout::KahanSum;
/// let mut s = KahanSum::new(1.0e8f32);
/// for _ in 0..1000 {
///     s.add(1.0);
/// }
/// assert_eq!(s.value(), 1.0e8 + 1000.0); // a plain f32 sum stays at 1e8
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KahanSum<T> {
    sum: T,
    comp: T,
}

impl<T: Real> KahanSum<T> {
    /// A sum starting at `v`.
    #[inline]
    pub fn new(v: T) -> Self {
        Self {
            sum: v,
            comp: T::zero(),
        }
    }
    /// Adds `v`.
    #[inline]
    pub fn add(&mut self, v: T) {
        let t = self.sum + v;
        if self.sum.abs() >= v.abs() {
            self.comp += (self.sum - t) + v;
        } else {
            self.comp += (v - t) + self.sum;
        }
        self.sum = t;
    }
    /// The compensated value.
    #[inline]
    pub fn value(&self) -> T {
        self.sum + self.comp
    }
}

/// Buffers of one rollout: its clamped perturbations and its cost-to-go profile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutBuffers<T: Real, const NU: usize, const N: usize> {
    /// The clamped perturbations `du_0 .. du_{N-1}`.
    pub perturbations: [SVector<T, NU>; N],
    /// The per-step costs `c_i`, then overwritten by the cost-to-go `S~_i`.
    pub cost_to_go: [T; N],
}

impl<T: Real, const NU: usize, const N: usize> Default for RolloutBuffers<T, NU, N> {
    fn default() -> Self {
        Self {
            perturbations: [fixed::zeros(); N],
            cost_to_go: [T::zero(); N],
        }
    }
}

/// Simulates rollout `k` of `iteration` from `x0` around `plan`, starting at time `t0`, with the
/// seeded noise of `config`. Fills `buf` and returns the total cost `S~_0` (non-finite if the
/// rollout blew up).
#[allow(clippy::too_many_arguments)]
pub fn simulate<T, D, C, const NX: usize, const NU: usize, const N: usize>(
    dynamics: &D,
    cost: &C,
    config: &Config<T, NU>,
    x0: &SVector<T, NX>,
    t0: T,
    plan: &Plan<T, NU, N>,
    iteration: u64,
    k: u32,
    buf: &mut RolloutBuffers<T, NU, N>,
) -> T
where
    T: Real,
    D: Dynamics<T, NX, NU>,
    C: Cost<T, NX>,
{
    match simulate_with(
        dynamics,
        cost,
        config,
        &SeededNoise,
        x0,
        t0,
        plan,
        iteration,
        k,
        buf,
    ) {
        Ok(total) => total,
        Err(never) => match never {},
    }
}

/// [`simulate`] with the standard normals of `noise` (for example a [`NoiseTensor`] the caller
/// supplies); fails only when `noise` has no normals for rollout `k`.
///
/// [`NoiseTensor`]: crate::noise::NoiseTensor
#[allow(clippy::too_many_arguments)]
pub fn simulate_with<T, D, C, S, const NX: usize, const NU: usize, const N: usize>(
    dynamics: &D,
    cost: &C,
    config: &Config<T, NU>,
    noise: &S,
    x0: &SVector<T, NX>,
    t0: T,
    plan: &Plan<T, NU, N>,
    iteration: u64,
    k: u32,
    buf: &mut RolloutBuffers<T, NU, N>,
) -> Result<T, S::Error>
where
    T: Real,
    D: Dynamics<T, NX, NU>,
    C: Cost<T, NX>,
    S: NoiseSource<T, NU> + ?Sized,
{
    let dt = config.params().dt;
    let r = config.control_weight();
    let coeff = config.exploration_coeff();
    let normals = noise.normals(config.params().seed, iteration, k)?;
    let mut noise = PerturbationStream::from_normals(config, normals);
    let mut x = *x0;
    let mut frozen = cost.terminated(&x);
    let mut t = t0;
    for (i, ((u, du_out), c_out)) in plan
        .iter()
        .zip(buf.perturbations.iter_mut())
        .zip(buf.cost_to_go.iter_mut())
        .enumerate()
    {
        let du = noise.next_clamped(u);
        if !frozen {
            x = dynamics.step(&x, &(u + du), t, dt);
            frozen = cost.terminated_at(&x, i);
        }
        *du_out = du;
        *c_out = dt * (cost.running(&x, i) + control_terms(u, &du, r, coeff));
        t += dt;
    }
    // The control-rate penalty in a pass of its own: the loop above stays what it was (on the
    // Cortex-M4F a penalty inside it cost 7% of the local controller even when off).
    let rate = config.rate_coeff();
    if rate != T::zero() {
        let mut previous: Option<SVector<T, NU>> = None;
        for ((u, du), c) in plan
            .iter()
            .zip(buf.perturbations.iter())
            .zip(buf.cost_to_go.iter_mut())
        {
            let v = u + du;
            if let Some(p) = previous {
                *c += rate * (v - p).norm_squared();
            }
            previous = Some(v);
        }
    }
    // The likelihood ratio of time-correlated noise beyond the white terms, also in a pass of
    // its own and skipped for white noise.
    let colored = config.colored();
    if colored.ou().a() != T::zero() {
        let mut previous: Option<&SVector<T, NU>> = None;
        for (du, c) in buf.perturbations.iter().zip(buf.cost_to_go.iter_mut()) {
            *c += dt * colored.correction(du, previous, r);
            previous = Some(du);
        }
    }
    // Cost-to-go, backwards, compensated.
    let mut acc = KahanSum::new(cost.terminal(&x));
    for c in buf.cost_to_go.iter_mut().rev() {
        acc.add(*c);
        *c = acc.value();
    }
    Ok(buf
        .cost_to_go
        .first()
        .copied()
        .unwrap_or_else(|| acc.value()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kahan_recovers_what_a_plain_f32_sum_loses() {
        // 1e4 additions of 0.01 onto 2000: the plain f32 sum drifts, the compensated one not.
        let mut plain = 2000.0f32;
        let mut k = KahanSum::new(2000.0f32);
        for _ in 0..10_000 {
            plain += 0.01;
            k.add(0.01);
        }
        let exact = 2000.0f64 + 10_000.0 * f64::from(0.01f32);
        assert!((f64::from(k.value()) - exact).abs() < 2e-4);
        assert!((f64::from(plain) - exact).abs() > 1e-2);
    }
}
