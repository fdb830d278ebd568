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
    let p = config.params();
    let cfg64 = {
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
        q.validate(N).unwrap()
    };
    let mut acc = Accumulator::<f64, NU, N>::for_config(&cfg64);
    for k in 0..data.rollouts {
        let dus = (0..N).map(|i| {
            SVector::<f64, NU>::from_fn(|j, _| f64::from(data.perturbations[(k * N + i) * NU + j]))
        });
        let ctg: [f64; N] = std::array::from_fn(|i| f64::from(data.cost_to_go[k * N + i]));
        match p.weighting {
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
