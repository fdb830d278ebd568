//! The f64 <-> f32 bridge of an `f32` engine (GPU, SIMD CPU) under the simulator's `f64`
//! controller.
//!
//! At each iteration the state, the start time and the plan are rounded to `f32`, and the
//! improved plan and the status widened back. The `f32` [`Config`] is cached and rebuilt only
//! when the `f64` parameters change (e.g. `nu` set between iterations).

use mppi_core::{Config, MppiParams, Plan, RolloutEngine, UpdateStatus};
use nalgebra::SVector;

use super::EngineError;

/// The f64 parameters rounded to f32.
pub fn params_f32<const NU: usize>(p: &MppiParams<f64, NU>) -> MppiParams<f32, NU> {
    MppiParams {
        lambda: p.lambda as f32,
        nu: p.nu as f32,
        dt: p.dt as f32,
        rollouts: p.rollouts,
        noise_cov: p.noise_cov.cast::<f32>(),
        u_min: p.u_min.cast::<f32>(),
        u_max: p.u_max.cast::<f32>(),
        u_init: p.u_init.cast::<f32>(),
        weighting: p.weighting,
        temperature: p.temperature.map(|v| v as f32),
        control_rate_weight: p.control_rate_weight as f32,
        noise_correlation: p.noise_correlation as f32,
        seed: p.seed,
    }
}

/// [`params_f32`], checked for horizon `n`.
pub(crate) fn validate<const NU: usize>(
    p: &MppiParams<f64, NU>,
    n: usize,
) -> Result<Config<f32, NU>, EngineError> {
    params_f32(p)
        .validate(n)
        .map_err(|e| EngineError(format!("the parameters rounded to f32 are invalid: {e}")))
}

fn widen(s: UpdateStatus<f32>) -> UpdateStatus<f64> {
    UpdateStatus {
        min_cost: f64::from(s.min_cost),
        mean_cost: f64::from(s.mean_cost),
        effective_samples: f64::from(s.effective_samples),
        rollouts: s.rollouts,
        non_finite: s.non_finite,
        degenerate: s.degenerate,
        temperature: f64::from(s.temperature),
    }
}

/// The cached `f32` configuration and the `f32` plan of one `f32` engine.
#[derive(Clone, Debug)]
pub(crate) struct Narrowed<const NU: usize, const N: usize> {
    cached: (MppiParams<f64, NU>, Config<f32, NU>),
    plan: Plan<f32, NU, N>,
}

impl<const NU: usize, const N: usize> Narrowed<NU, N> {
    /// The bridge for `params`, refused when they do not hold in `f32`.
    pub(crate) fn new(params: &MppiParams<f64, NU>) -> Result<Self, EngineError> {
        Ok(Self {
            cached: (*params, validate(params, N)?),
            plan: Plan::filled(SVector::zeros()),
        })
    }

    /// The `f32` configuration of `params` (the cached one while they stay the same).
    pub(crate) fn config(
        &mut self,
        params: &MppiParams<f64, NU>,
    ) -> Result<&Config<f32, NU>, EngineError> {
        if self.cached.0 != *params {
            self.cached = (*params, validate(params, N)?);
        }
        Ok(&self.cached.1)
    }

    /// One iteration of the `f32` `engine` on the rounded state, time and plan. Only a
    /// successful iteration touches the caller's plan.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn improve<E, const NX: usize>(
        &mut self,
        engine: &mut E,
        config: &Config<f64, NU>,
        x0: &SVector<f64, NX>,
        t0: f64,
        plan: &mut Plan<f64, NU, N>,
        iteration: u64,
        error: impl FnOnce(E::Error) -> EngineError,
    ) -> Result<UpdateStatus<f64>, EngineError>
    where
        E: RolloutEngine<f32, NX, NU, N> + ?Sized,
    {
        self.config(config.params())?;
        for (d, s) in self.plan.iter_mut().zip(plan.iter()) {
            *d = s.cast::<f32>();
        }
        let x = x0.cast::<f32>();
        let status = engine
            .improve(&self.cached.1, &x, t0 as f32, &mut self.plan, iteration)
            .map_err(error)?;
        // The engine clamped to the bounds rounded to f32, which can lie an f32 ulp outside the
        // f64 ones (0.6 rounds up to 0.600000024): clamp again in f64, or a saturated plan is
        // inadmissible to the controller and every update is dropped as degenerate.
        let p = config.params();
        for (d, s) in plan.iter_mut().zip(self.plan.iter()) {
            *d = s.cast::<f64>();
            for ((v, lo), hi) in d.iter_mut().zip(p.u_min.iter()).zip(p.u_max.iter()) {
                // Comparisons, not `max`/`min`, so a non-finite entry stays visible.
                *v = if *v > *hi {
                    *hi
                } else if *v < *lo {
                    *lo
                } else {
                    *v
                };
            }
        }
        Ok(widen(status))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_round_to_f32_field_by_field() {
        let mut p = MppiParams::<f64, 2>::isotropic(0.3, 50.0, 0.02, 100, 0.1);
        p.u_min = SVector::<f64, 2>::new(-1.5, f64::NEG_INFINITY);
        p.seed = 9;
        let q = params_f32(&p);
        assert_eq!(q.lambda, 0.3f32);
        assert_eq!(q.nu, 50.0f32);
        assert_eq!(q.dt, 0.02f32);
        assert_eq!(q.rollouts, 100);
        assert_eq!(q.noise_cov[(1, 1)], (0.1f64 * 0.1) as f32);
        assert_eq!(q.u_min[1], f32::NEG_INFINITY);
        assert_eq!(q.seed, 9);
        assert!(q.validate(10).is_ok());
    }
}
