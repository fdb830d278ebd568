//! The CLI's engine path on the GPU: `run(.., EngineKind::Gpu, ..)` (what `mppi-sim cartpole
//! --engine gpu` calls) on any adapter (lavapipe in CI: `WGPU_BACKEND=vulkan`) agrees with the
//! threaded CPU engine, for the cart-pole and for the quadrotor in a moving forest; the teams
//! run on it; and `auto` never takes a software adapter.

mod gpu_common;

use std::path::{Path, PathBuf};

use mppi_sim::engine::EngineKind;
use mppi_sim::experiment::{Experiment, Overrides, Scenario, builtin, run};

/// Controls run (the first control periods).
const STEPS: usize = 3;
/// Controls held to [`TOL`]: the first two. From the third on the closed loop has amplified the
/// f32 rounding 50 to 300 times a period (lavapipe: 5e-5, 1e-5, 3.4e-3 with the libm noise;
/// 6.2e-5, 3.6e-4, 1.9e-2 with the `f32` noise contract, whose normals are another sample), so
/// later periods are held to [`TOL_LATE`], still far below the O(1) of a real fault.
const COMPARED: usize = 2;
/// `|u_gpu - u_cpu| <= TOL_LATE` after [`COMPARED`] periods: 1.4% of the sampling standard
/// deviation, five times the largest difference seen.
const TOL_LATE: f64 = 0.1;
/// `|u_gpu - u_cpu| <= TOL`: 0.1% of the sampling standard deviation `sigma sqrt(nu / dt)`
/// = 7.07. The GPU engine is f32 (rollouts and update rounded to f32; the noise is the
/// contract's f32 on both) against the f64 CPU engine, and the difference compounds through the
/// warm-started plan and the plant. A wrong noise stream, model or weighting differs by O(1).
const TOL: f64 = 1e-3 * 7.07;

/// A tiny cart-pole run: K = 256, 3 control periods, temperature high enough that the weights
/// are smooth (so an f32 rounding cannot flip an arg-min), one iteration a period and no
/// smoothing (the main job's averaging is [`tiny_averaging`]).
fn tiny() -> Experiment {
    let (name, text) = builtin(Scenario::Cartpole);
    let mut e = Experiment::parse(text, Path::new(name)).unwrap();
    e.controller.ess_fraction = None;
    e.controller.smoothing_window = None;
    e.controller.smoothing_order = None;
    e.sim.iterations = 1;
    e.controller.rollouts = 256;
    e.controller.nu = 1.0;
    e.controller.control_weight = None;
    e.controller.lambda = Some(100.0);
    e.controller.noise_std = vec![1.0];
    e.sim.duration = STEPS as f64 * 0.02;
    e.sim.substeps = 2;
    e.sim.initial_state = Some(vec![0.0, 0.3, 0.0, 0.0]);
    e.output.plots = false;
    e
}

fn controls(dir: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(dir.join("episode.csv")).unwrap();
    // Columns: t, p, theta, p_dot, theta_dot, u, q; the last row has no control.
    text.lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(5).and_then(|u| u.parse::<f64>().ok()))
        .collect()
}

fn out_dir(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("mppi-sim-engines-{tag}-{}", std::process::id()))
}

/// [`tiny`] with the main job's averaging: an adaptive temperature (here an ESS of half of K,
/// so that the weights stay smooth), two iterations a period and 15-step smoothing.
fn tiny_averaging() -> Experiment {
    let mut e = tiny();
    e.controller.ess_fraction = Some(0.5);
    e.controller.smoothing_window = Some(15);
    e.sim.iterations = 2;
    e
}

#[test]
fn cartpole_episode_on_the_gpu_engine_agrees_with_the_cpu_engine() {
    if gpu_common::context("cartpole_episode_on_the_gpu_engine_agrees_with_the_cpu_engine")
        .is_none()
    {
        return;
    }
    agree(tiny(), "plain");
}

#[test]
fn the_averaging_cartpole_on_the_gpu_engine_agrees_with_the_cpu_engine() {
    if gpu_common::context("the_averaging_cartpole_on_the_gpu_engine_agrees_with_the_cpu_engine")
        .is_none()
    {
        return;
    }
    agree(tiny_averaging(), "averaging");
}

fn agree(exp: Experiment, tag: &str) {
    let (gdir, cdir) = (
        out_dir(&format!("gpu-{tag}")),
        out_dir(&format!("cpu-{tag}")),
    );
    let g = run(&exp, EngineKind::Gpu, &Overrides::default(), Some(&gdir)).unwrap();
    let c = run(&exp, EngineKind::Cpu, &Overrides::default(), Some(&cdir)).unwrap();
    assert_eq!(g.engine, "gpu");
    assert!(
        g.engine_detail.starts_with("engine: gpu on "),
        "{}",
        g.engine_detail
    );
    assert_eq!(c.engine, "cpu-threaded");
    let (ug, uc) = (controls(&gdir), controls(&cdir));
    assert_eq!((ug.len(), uc.len()), (STEPS, STEPS));
    for (i, (a, b)) in ug.iter().zip(uc.iter()).enumerate() {
        eprintln!(
            "{tag} step {i}: gpu {a:.6}, cpu {b:.6}, diff {:e}",
            (a - b).abs()
        );
        let tol = if i < COMPARED { TOL } else { TOL_LATE };
        assert!(
            (a - b).abs() <= tol,
            "{tag} step {i}: gpu {a} vs cpu {b} (tolerance {tol})"
        );
    }
    let _ = std::fs::remove_dir_all(&gdir);
    let _ = std::fs::remove_dir_all(&cdir);
}

#[test]
fn auto_never_takes_a_software_adapter() {
    // Runs everywhere: with no GPU, or only lavapipe, `auto` must be the CPU engine.
    let mut exp = tiny();
    exp.controller.rollouts = 16;
    exp.sim.duration = 0.02;
    let r = run(&exp, EngineKind::Auto, &Overrides::default(), None).unwrap();
    eprintln!("auto: {}", r.engine_detail);
    // `describe` marks a software adapter it took with "[software adapter"; the reason `auto`
    // gives for refusing one may mention software adapters, which is fine.
    assert!(
        !r.engine_detail.contains("[software adapter"),
        "{}",
        r.engine_detail
    );
    match r.engine {
        "gpu" => assert!(
            r.engine_detail.contains("hardware GPU"),
            "{}",
            r.engine_detail
        ),
        "cpu-threaded" => assert!(
            r.engine_detail.starts_with("engine: cpu (auto"),
            "{}",
            r.engine_detail
        ),
        other => panic!("auto took {other}"),
    }
    // The policy itself, without the scenario: a GPU selection is never a software adapter.
    if let mppi_host_gpu::select::Selection::Gpu(ctx) =
        mppi_host_gpu::select::select_engine(mppi_host_gpu::select::DeviceChoice::Auto).unwrap()
    {
        assert!(!ctx.is_software(), "{}", ctx.adapter_description());
    }
}

#[test]
fn the_adapter_revalidates_its_f32_config_when_the_f64_parameters_change() {
    use mppi_core::{MppiParams, Plan, RolloutEngine};
    use mppi_host_gpu::gpu::Launch;
    use mppi_host_gpu::gpu::WgslPlant;
    use mppi_sim::models::swing_up::CartPoleSwingUp;
    type CartPole = WgslPlant<CartPoleSwingUp>;
    use mppi_sim::costs::cartpole::CartPoleCost;
    use mppi_sim::engine::GpuAdapter;
    use nalgebra::SVector;
    let Some(ctx) = gpu_common::context(
        "the_adapter_revalidates_its_f32_config_when_the_f64_parameters_change",
    ) else {
        return;
    };
    const N: usize = 20;
    let a = MppiParams::<f64, 1>::isotropic(100.0, 1.0, 0.02, 64, 1.0);
    let mut b = a;
    b.nu = 4.0;
    b.seed = 3;
    let (ca, cb) = (a.validate(N).unwrap(), b.validate(N).unwrap());
    let build = || {
        GpuAdapter::<CartPole, CartPoleCost<f64>, 4, 1, N>::new(
            &ctx,
            WgslPlant::new(CartPoleSwingUp::default()).unwrap(),
            CartPoleCost::default(),
            |_, _| false,
            Launch::PerRollout,
            &a,
        )
        .unwrap()
    };
    let x0 = SVector::<f64, 4>::new(0.0, 0.3, 0.0, 0.0);
    let mut reused = build();
    let mut p = Plan::<f64, 1, N>::filled(SVector::zeros());
    reused.improve(&ca, &x0, 0.0, &mut p, 0).unwrap();
    let mut got = Plan::<f64, 1, N>::filled(SVector::zeros());
    reused.improve(&cb, &x0, 0.0, &mut got, 1).unwrap();
    // A fresh engine built for `a` and run on `b` alone: the same bits if `b` was revalidated.
    let mut fresh = build();
    let mut want = Plan::<f64, 1, N>::filled(SVector::zeros());
    fresh.improve(&cb, &x0, 0.0, &mut want, 1).unwrap();
    assert_eq!(got, want);
    // And `b` differs from `a` (else the check above proves nothing).
    let mut with_a = Plan::<f64, 1, N>::filled(SVector::zeros());
    build().improve(&ca, &x0, 0.0, &mut with_a, 1).unwrap();
    assert_ne!(got, with_a);
}

/// The named columns of `episode.csv`, one vector per column, rows that have them.
fn columns(dir: &Path, names: &[&str]) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("episode.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| header.iter().position(|h| h == n).unwrap())
        .collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    idx.iter()
        .map(|&i| {
            rows.iter()
                .filter_map(|r| r[i].parse::<f64>().ok())
                .collect()
        })
        .collect()
}

/// The quadrotor (or team) scenario, small: `k` rollouts, `steps` control periods, trunks moving
/// at 3 m/s, a temperature high enough that the weights are smooth.
fn tiny_forest(s: Scenario, k: usize, steps: usize) -> Experiment {
    let (name, text) = builtin(s);
    let mut e = Experiment::parse(text, Path::new(name)).unwrap();
    e.controller.rollouts = k;
    // nu = 1: no exploration term, so the weights follow the state cost (with the files'
    // nu = 18 or 50 that term's spread makes the best rollout take all the weight).
    e.controller.nu = 1.0;
    e.controller.lambda = Some(100.0);
    e.controller.control_weight = None;
    e.sim.duration = steps as f64 * 0.02;
    e.sim.substeps = 2;
    e.forest.speed = 3.0;
    e.output.plots = false;
    e
}

/// The sampling standard deviation `5 sqrt(1 / 0.02)` \[rpm\] of [`tiny_forest`].
const SIGMA: f64 = 35.36;

/// `|u_gpu - u_cpu| <= QUAD_TOL` \[rpm\] on every rotor command of the first control periods:
/// 0.1% of the sampling standard deviation. The f32 GPU engine against the f64 CPU engine
/// (measured on lavapipe: 3.7e-3 rpm for one quadrotor, 1.4e-4 / 6.4e-4 for the first commands
/// of the teams of 3 / 9). Checked by breaking the device scene on purpose: trunks standing
/// still over the horizon, dated one second off, or six times too thick moved the quadrotor's
/// commands by more than 0.15 rpm and the team of 3's first ones by 0.6 to 1.9 rpm.
const QUAD_TOL: f64 = 1e-3 * SIGMA;

#[test]
fn quadrotor_in_a_moving_forest_on_the_gpu_engine_agrees_with_the_cpu_engine() {
    if gpu_common::context("quadrotor_in_a_moving_forest_on_the_gpu_engine").is_none() {
        return;
    }
    let exp = tiny_forest(Scenario::Quadrotor, 128, STEPS);
    let (gdir, cdir) = (out_dir("quad-gpu"), out_dir("quad-cpu"));
    let g = run(&exp, EngineKind::Gpu, &Overrides::default(), Some(&gdir)).unwrap();
    let c = run(&exp, EngineKind::Cpu, &Overrides::default(), Some(&cdir)).unwrap();
    assert_eq!((g.engine, c.engine), ("gpu", "cpu-threaded"));
    let names = ["u1", "u2", "u3", "u4"];
    let (ug, uc) = (columns(&gdir, &names), columns(&cdir, &names));
    let mut worst = 0.0f64;
    for (j, (a, b)) in ug.iter().zip(uc.iter()).enumerate() {
        assert_eq!((a.len(), b.len()), (STEPS, STEPS));
        for (i, (x, y)) in a.iter().zip(b.iter()).enumerate() {
            worst = worst.max((x - y).abs());
            assert!(
                (x - y).abs() <= QUAD_TOL,
                "step {i} rotor {j}: gpu {x} vs cpu {y}"
            );
        }
    }
    eprintln!("quadrotor, moving forest: worst |u_gpu - u_cpu| over {STEPS} steps {worst:e} rpm");
    let _ = std::fs::remove_dir_all(&gdir);
    let _ = std::fs::remove_dir_all(&cdir);
}

#[test]
fn quadrotor_teams_in_a_moving_forest_run_on_the_gpu_engine() {
    if gpu_common::context("quadrotor_teams_in_a_moving_forest_run_on_the_gpu_engine").is_none() {
        return;
    }
    for (vehicles, k) in [(3, 64), (9, 16)] {
        let mut exp = tiny_forest(Scenario::Team, k, 2);
        exp.team.vehicles = vehicles;
        let (gdir, cdir) = (out_dir("team-gpu"), out_dir("team-cpu"));
        let g = run(&exp, EngineKind::Gpu, &Overrides::default(), Some(&gdir)).unwrap();
        run(&exp, EngineKind::Cpu, &Overrides::default(), Some(&cdir)).unwrap();
        assert_eq!(g.engine, "gpu", "{}", g.engine_detail);
        assert_eq!(g.metrics.steps, 2);
        // The first command of every rotor agrees with the CPU engine's.
        let names: Vec<String> = (0..4 * vehicles).map(|j| format!("u{j}")).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let (ug, uc) = (columns(&gdir, &names), columns(&cdir, &names));
        let worst = ug
            .iter()
            .zip(uc.iter())
            .map(|(a, b)| (a[0] - b[0]).abs())
            .fold(0.0, f64::max);
        eprintln!("team of {vehicles}: worst first |u_gpu - u_cpu| {worst:e} rpm");
        assert!(worst <= QUAD_TOL, "team of {vehicles}: {worst}");
        let _ = std::fs::remove_dir_all(&gdir);
        let _ = std::fs::remove_dir_all(&cdir);
    }
}

/// Bounds that `f32` cannot hold (the race car's steering limit 0.6 rounds up to 0.600000024):
/// the device clamps to the rounded bound, and the adapter clamps again in `f64`, so a plan
/// saturated at the bound is admissible and the controller keeps the update. Before, every
/// update of the race car on the GPU was dropped as degenerate (498 of 500 ticks).
#[test]
fn a_plan_saturated_at_a_bound_f32_cannot_hold_is_kept() {
    use mppi_core::Mppi;
    use mppi_core::plant::PlantModel;
    use mppi_host_gpu::gpu::{Launch, WgslPlant};
    use mppi_sim::engine::GpuAdapter;
    use mppi_sim::models::race_lap::RaceCarLap;
    use nalgebra::SVector;
    let Some(ctx) = gpu_common::context("a_plan_saturated_at_a_bound_f32_cannot_hold_is_kept")
    else {
        return;
    };
    let (name, text) = builtin(Scenario::Racecar);
    let exp = Experiment::parse(text, Path::new(name)).unwrap();
    let (lo, hi) = (
        SVector::<f64, 2>::new(-0.6, -58.5),
        SVector::<f64, 2>::new(0.6, 58.5),
    );
    assert!(f64::from(0.6f32) > 0.6);
    let params = exp.mppi_params::<2>(100, lo, hi, SVector::zeros()).unwrap();
    let mut engine = GpuAdapter::<_, _, 8, 2, 100>::new(
        &ctx,
        WgslPlant::new(RaceCarLap::default()).unwrap(),
        PlantModel(RaceCarLap::default()),
        |_, _| false,
        Launch::PerRollout,
        &params,
    )
    .unwrap();
    let mut mppi = Mppi::<f64, 8, 2, 100>::new(params).unwrap();
    let x0 = SVector::<f64, 8>::from([0.0, -6.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0]);
    let mut saturated = 0;
    for tick in 0..5 {
        let out = mppi.step(&mut engine, &x0, 0.02 * f64::from(tick)).unwrap();
        assert!(!out.status.degenerate, "tick {tick}: {:?}", out.status);
        for u in mppi.plan().iter() {
            assert!(
                u.x.abs() <= 0.6 && u.y.abs() <= 58.5,
                "{u:?} outside the bounds"
            );
            saturated += usize::from(u.x.abs() == 0.6);
        }
    }
    eprintln!("{saturated} plan steps at the steering bound");
    assert!(
        saturated > 0,
        "no step reached the bound: the test checks nothing"
    );
}
