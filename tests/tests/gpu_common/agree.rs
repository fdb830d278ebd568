//! The agreement checks every model runs: device rollouts vs the core's reference rollout, and
//! the device update vs the core's streaming update on the device's own costs and noise.

use mppi_core::nalgebra::SVector;
use mppi_core::rollout::{RolloutBuffers, simulate};
use mppi_core::update::Accumulator;
use mppi_core::{Config, Cost, Dynamics, Plan, RolloutEngine, Weighting};
use mppi_host_gpu::gpu::{GpuContext, GpuEngine, GpuEngineOptions, GpuModel};

/// Tolerances of one model's agreement test.
#[derive(Clone, Copy, Debug)]
pub struct Tolerances {
    /// `|du_gpu - du_cpu| <= du * (1 + |du_cpu|) * sample_scale`-free bound per entry
    /// (perturbations are the normals times `sqrt(nu/dt) L`, so the normals' tolerance scaled).
    pub du_rel: f32,
    /// `|S_gpu - S_cpu| <= cost_rel * (1 + |S_cpu|)` per cost-to-go entry.
    pub cost_rel: f32,
}

/// The report of [`check_rollouts`]: worst errors seen.
#[derive(Clone, Copy, Debug, Default)]
pub struct Worst {
    pub du: f32,
    pub cost: f32,
}

/// Runs one iteration on the device and compares every rollout with `simulate` on `reference`.
#[allow(clippy::too_many_arguments)]
pub fn check_rollouts<M, D, C, const NX: usize, const NU: usize, const N: usize>(
    ctx: &GpuContext,
    model: M,
    dynamics: &D,
    cost: &C,
    config: &Config<f32, NU>,
    options: GpuEngineOptions,
    x0: SVector<f32, NX>,
    plan: Plan<f32, NU, N>,
    tol: Tolerances,
) -> (Worst, GpuEngine<M, NX, NU, N>)
where
    M: GpuModel<NX, NU>,
    D: Dynamics<f32, NX, NU>,
    C: Cost<f32, NX>,
{
    let mut engine = GpuEngine::<M, NX, NU, N>::new(ctx, model, config, options).unwrap();
    let iteration = 3;
    let mut p = plan;
    engine.improve(config, &x0, 0.0, &mut p, iteration).unwrap();
    let data = engine.read_rollouts().unwrap();
    let mut buf = RolloutBuffers::<f32, NU, N>::default();
    let mut worst = Worst::default();
    let scale = config.sample_scale() * config.noise_chol().amax();
    for k in 0..config.rollouts() {
        simulate(
            dynamics, cost, config, &x0, 0.0, &plan, iteration, k, &mut buf,
        );
        let ku = k as usize;
        for i in 0..N {
            for j in 0..NU {
                let want = buf.perturbations[i][j];
                let got = data.perturbations[(ku * N + i) * NU + j];
                let err = (got - want).abs() / (scale * (1.0 + (want / scale).abs()));
                worst.du = worst.du.max(err);
                assert!(
                    err <= tol.du_rel,
                    "du k {k} i {i} j {j}: gpu {got} cpu {want} (err {err:e})"
                );
            }
            let want = buf.cost_to_go[i];
            let got = data.cost_to_go[ku * N + i];
            if !want.is_finite() {
                assert!(!got.is_finite(), "k {k} i {i}: cpu {want}, gpu {got}");
                continue;
            }
            let err = (got - want).abs() / (1.0 + want.abs());
            worst.cost = worst.cost.max(err);
            assert!(
                err <= tol.cost_rel,
                "cost-to-go k {k} i {i}: gpu {got} cpu {want} (err {err:e})"
            );
        }
    }
    (worst, engine)
}

/// Feeds the device's own costs and perturbations (as read back) to the core's streaming
/// update in `f64` and compares with the plan the device computed. Returns the worst
/// `|u_gpu - u_core|` relative to `1 + |u|`.
pub fn check_update<M, const NX: usize, const NU: usize, const N: usize>(
    engine: &mut GpuEngine<M, NX, NU, N>,
    config: &Config<f32, NU>,
    x0: SVector<f32, NX>,
    plan: Plan<f32, NU, N>,
    tol: f64,
) -> f64
where
    M: GpuModel<NX, NU>,
{
    let mut gpu_plan = plan;
    let status = engine.improve(config, &x0, 0.0, &mut gpu_plan, 5).unwrap();
    let data = engine.read_rollouts().unwrap();
    let cfg64 = config_f64(config);
    let mut acc = Accumulator::<f64, NU, N>::for_config(&cfg64);
    for k in 0..data.rollouts {
        let dus = (0..N).map(|i| {
            SVector::<f64, NU>::from_fn(|j, _| f64::from(data.perturbations[(k * N + i) * NU + j]))
        });
        let ctg: [f64; N] = std::array::from_fn(|i| f64::from(data.cost_to_go[k * N + i]));
        match config.params().weighting {
            Weighting::Total => acc.add_total(ctg[0], dus),
            Weighting::CostToGo => acc.add_cost_to_go(&ctg, dus),
        }
    }
    let mut core_plan: Plan<f64, NU, N> = Plan::from_steps(plan.steps().map(|u| u.cast()));
    let want = acc.apply(&mut core_plan, &cfg64);
    assert_eq!(status.degenerate, want.degenerate);
    assert_eq!(status.rollouts, want.rollouts);
    assert_eq!(status.non_finite, want.non_finite);
    if !want.degenerate {
        assert!(
            (f64::from(status.min_cost) - want.min_cost).abs()
                <= 1e-6 * (1.0 + want.min_cost.abs())
        );
        // The device sums K f32 differences from the least cost in a tree.
        let mean_err = (f64::from(status.mean_cost) - want.mean_cost).abs();
        assert!(
            mean_err <= 1e-5 * (1.0 + want.mean_cost.abs()),
            "mean cost gpu {} core {}",
            status.mean_cost,
            want.mean_cost
        );
        let ess_err = (f64::from(status.effective_samples) - want.effective_samples).abs()
            / want.effective_samples;
        assert!(
            ess_err < 1e-3,
            "ESS gpu {} core {}",
            status.effective_samples,
            want.effective_samples
        );
    }
    let mut worst = 0.0f64;
    for (g, c) in gpu_plan.iter().zip(core_plan.iter()) {
        for (a, b) in g.iter().zip(c.iter()) {
            let err = (f64::from(*a) - b).abs() / (1.0 + b.abs());
            worst = worst.max(err);
            assert!(err <= tol, "plan: gpu {a} core {b} (err {err:e})");
        }
    }
    worst
}

/// What [`check_rollouts_f64`] saw.
#[derive(Clone, Copy, Debug, Default)]
pub struct F64Report {
    /// Worst errors over the compared rollouts.
    pub worst: Worst,
    /// Rollouts left out of the cost comparison: at some step the reference state was within
    /// `margin_eps` of a discontinuity of the cost (the crash indicator), where an `f32`
    /// rounding may put the device on the other side.
    pub marginal: usize,
    /// The worst cost-to-go error of the marginal rollouts (not checked).
    pub marginal_cost: f32,
    /// Reference rollouts that crashed (were frozen) at some step.
    pub crashed: usize,
}

/// A cost that records, for the rollout being simulated, the smallest `margin` (distance to a
/// discontinuity of the cost) of any state it is asked about and whether the rollout crashed.
struct Watch<'a, C, F> {
    inner: &'a C,
    margin: &'a F,
    smallest: std::cell::Cell<f64>,
    crashed: std::cell::Cell<bool>,
}

impl<C, F, const NX: usize> Cost<f64, NX> for Watch<'_, C, F>
where
    C: Cost<f64, NX>,
    F: Fn(&SVector<f64, NX>, Option<usize>) -> f64,
{
    fn running(&self, x: &SVector<f64, NX>, step: usize) -> f64 {
        self.note(x, Some(step));
        self.inner.running(x, step)
    }
    fn terminal(&self, x: &SVector<f64, NX>) -> f64 {
        self.inner.terminal(x)
    }
    fn terminated(&self, x: &SVector<f64, NX>) -> bool {
        self.note(x, None);
        let c = self.inner.terminated(x);
        self.crashed.set(self.crashed.get() || c);
        c
    }
    fn terminated_at(&self, x: &SVector<f64, NX>, step: usize) -> bool {
        self.note(x, Some(step));
        let c = self.inner.terminated_at(x, step);
        self.crashed.set(self.crashed.get() || c);
        c
    }
}

impl<C, F> Watch<'_, C, F> {
    fn note<const NX: usize>(&self, x: &SVector<f64, NX>, step: Option<usize>)
    where
        F: Fn(&SVector<f64, NX>, Option<usize>) -> f64,
    {
        self.smallest
            .set(self.smallest.get().min((self.margin)(x, step)));
    }
}

/// The `f64` twin of an `f32` configuration (the same parameters, widened).
pub fn config_f64<const NU: usize>(config: &Config<f32, NU>) -> Config<f64, NU> {
    let p = config.params();
    let mut q = mppi_core::MppiParams::<f64, NU>::isotropic(
        f64::from(p.lambda),
        f64::from(p.nu),
        f64::from(p.dt),
        p.rollouts,
        1.0,
    );
    q.noise_cov = p.noise_cov.cast();
    q.u_min = p.u_min.cast();
    q.u_max = p.u_max.cast();
    q.u_init = p.u_init.cast();
    q.weighting = p.weighting;
    q.seed = p.seed;
    q.validate(config.horizon()).unwrap()
}

/// Runs one iteration on the device from `(x0, t0)` and compares every rollout with the core's
/// `simulate` in `f64` on `dynamics` and `cost` (the host's own model and cost, not an `f32`
/// copy). `margin(x, step)` is the reference state's distance to the nearest discontinuity of
/// the cost at that step (`None`: the initial state); rollouts that come within `margin_eps`
/// are counted and left out of the cost comparison (their perturbations are still compared).
#[allow(clippy::too_many_arguments)]
pub fn check_rollouts_f64<M, D, C, F, const NX: usize, const NU: usize, const N: usize>(
    ctx: &GpuContext,
    model: M,
    dynamics: &D,
    cost: &C,
    margin: &F,
    margin_eps: f64,
    config: &Config<f32, NU>,
    options: GpuEngineOptions,
    x0: SVector<f32, NX>,
    t0: f32,
    plan: Plan<f32, NU, N>,
    tol: Tolerances,
) -> F64Report
where
    M: GpuModel<NX, NU>,
    D: Dynamics<f64, NX, NU>,
    C: Cost<f64, NX>,
    F: Fn(&SVector<f64, NX>, Option<usize>) -> f64,
{
    let mut engine = GpuEngine::<M, NX, NU, N>::new(ctx, model, config, options).unwrap();
    let iteration = 3;
    let mut p = plan;
    engine.improve(config, &x0, t0, &mut p, iteration).unwrap();
    let data = engine.read_rollouts().unwrap();
    let cfg64 = config_f64(config);
    let x64: SVector<f64, NX> = x0.cast();
    let plan64: Plan<f64, NU, N> = Plan::from_steps(plan.steps().map(|u| u.cast()));
    let watch = Watch {
        inner: cost,
        margin,
        smallest: std::cell::Cell::new(f64::INFINITY),
        crashed: std::cell::Cell::new(false),
    };
    let mut buf = RolloutBuffers::<f64, NU, N>::default();
    let mut report = F64Report::default();
    let scale = f64::from(config.sample_scale() * config.noise_chol().amax());
    for k in 0..config.rollouts() {
        watch.smallest.set(f64::INFINITY);
        watch.crashed.set(false);
        simulate(
            dynamics,
            &watch,
            &cfg64,
            &x64,
            f64::from(t0),
            &plan64,
            iteration,
            k,
            &mut buf,
        );
        report.crashed += usize::from(watch.crashed.get());
        let ku = k as usize;
        for i in 0..N {
            for j in 0..NU {
                let want = buf.perturbations[i][j];
                let got = f64::from(data.perturbations[(ku * N + i) * NU + j]);
                let err = (got - want).abs() / (scale * (1.0 + (want / scale).abs()));
                report.worst.du = report.worst.du.max(err as f32);
                assert!(
                    err <= f64::from(tol.du_rel),
                    "du k {k} i {i} j {j}: gpu {got} cpu {want} (err {err:e})"
                );
            }
        }
        let marginal = watch.smallest.get() < margin_eps;
        report.marginal += usize::from(marginal);
        for i in 0..N {
            let want = buf.cost_to_go[i];
            let got = f64::from(data.cost_to_go[ku * N + i]);
            if !want.is_finite() {
                assert!(!got.is_finite(), "k {k} i {i}: cpu {want}, gpu {got}");
                continue;
            }
            let err = (got - want).abs() / (1.0 + want.abs());
            if marginal {
                report.marginal_cost = report.marginal_cost.max(err as f32);
                continue;
            }
            report.worst.cost = report.worst.cost.max(err as f32);
            assert!(
                err <= f64::from(tol.cost_rel),
                "cost-to-go k {k} i {i}: gpu {got} cpu {want} (err {err:e})"
            );
        }
    }
    report
}
