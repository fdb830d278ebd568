//! What the engine tests of the simulator share: tiny scenarios, their episode files, and the
//! agreement of an `f32` engine (GPU, SIMD CPU) with the `f64` threaded CPU engine within stated
//! tolerances.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use mppi_core::{MppiParams, RolloutEngine};
use mppi_sim::engine::EngineKind;
use mppi_sim::experiment::{Experiment, Overrides, Scenario, builtin, run};
use nalgebra::SVector;

/// Controls run (the first control periods).
pub const STEPS: usize = 3;
/// Controls held to [`TOL`]: the first two. From the third on the closed loop has amplified the
/// f32 rounding 50 to 300 times a period (lavapipe: 5e-5, 1e-5, 3.4e-3 with the libm noise;
/// 6.2e-5, 3.6e-4, 1.9e-2 with the `f32` noise contract, whose normals are another sample), so
/// later periods are held to [`TOL_LATE`], still far below the O(1) of a real fault.
pub const COMPARED: usize = 2;
/// `|u_f32 - u_cpu| <= TOL_LATE` after [`COMPARED`] periods: 1.4% of the sampling standard
/// deviation, five times the largest difference seen.
pub const TOL_LATE: f64 = 0.1;
/// `|u_f32 - u_cpu| <= TOL`: 0.1% of the sampling standard deviation `sigma sqrt(nu / dt)`
/// = 7.07. The f32 engines (rollouts and update rounded to f32; the noise is the contract's f32
/// on both) against the f64 CPU engine, and the difference compounds through the warm-started
/// plan and the plant. A wrong noise stream, model or weighting differs by O(1).
pub const TOL: f64 = 1e-3 * 7.07;

/// The sampling standard deviation `5 sqrt(1 / 0.02)` \[rpm\] of [`tiny_forest`].
pub const SIGMA: f64 = 35.36;

/// `|u_f32 - u_cpu| <= QUAD_TOL` \[rpm\] on every rotor command of the first control periods:
/// 0.1% of the sampling standard deviation. The f32 engines against the f64 CPU engine
/// (measured on lavapipe: 3.7e-3 rpm for one quadrotor, 1.4e-4 / 6.4e-4 for the first commands
/// of the teams of 3 / 9). Checked by breaking the device scene on purpose: trunks standing
/// still over the horizon, dated one second off, or six times too thick moved the quadrotor's
/// commands by more than 0.15 rpm and the team of 3's first ones by 0.6 to 1.9 rpm.
pub const QUAD_TOL: f64 = 1e-3 * SIGMA;

/// A tiny cart-pole run: K = 256, 3 control periods, temperature high enough that the weights
/// are smooth (so an f32 rounding cannot flip an arg-min), one iteration a period and no
/// smoothing (the main job's averaging is [`tiny_averaging`]).
pub fn tiny() -> Experiment {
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

pub fn controls(dir: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(dir.join("episode.csv")).unwrap();
    // Columns: t, p, theta, p_dot, theta_dot, u, q; the last row has no control.
    text.lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(5).and_then(|u| u.parse::<f64>().ok()))
        .collect()
}

pub fn out_dir(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("mppi-sim-engines-{tag}-{}", std::process::id()))
}

/// [`tiny`] with the main job's averaging: an adaptive temperature (here an ESS of half of K,
/// so that the weights stay smooth), two iterations a period and 15-step smoothing.
pub fn tiny_averaging() -> Experiment {
    let mut e = tiny();
    e.controller.ess_fraction = Some(0.5);
    e.controller.smoothing_window = Some(15);
    e.sim.iterations = 2;
    e
}

/// The named columns of `episode.csv`, one vector per column, rows that have them.
pub fn columns(dir: &Path, names: &[&str]) -> Vec<Vec<f64>> {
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
pub fn tiny_forest(s: Scenario, k: usize, steps: usize) -> Experiment {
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

/// The cart-pole episode `exp` on engine `kind` (reported as `name`, its detail line starting
/// with `detail`) against the threaded CPU engine, control by control.
pub fn cartpole_agrees(exp: Experiment, tag: &str, kind: EngineKind, name: &str, detail: &str) {
    let (gdir, cdir) = (
        out_dir(&format!("{name}-{tag}")),
        out_dir(&format!("cpu-{tag}-{name}")),
    );
    let g = run(&exp, kind, &Overrides::default(), Some(&gdir)).unwrap();
    let c = run(&exp, EngineKind::Cpu, &Overrides::default(), Some(&cdir)).unwrap();
    assert_eq!(g.engine, name);
    assert!(g.engine_detail.starts_with(detail), "{}", g.engine_detail);
    assert_eq!(c.engine, "cpu-threaded");
    let (ug, uc) = (controls(&gdir), controls(&cdir));
    assert_eq!((ug.len(), uc.len()), (STEPS, STEPS));
    for (i, (a, b)) in ug.iter().zip(uc.iter()).enumerate() {
        eprintln!(
            "{tag} step {i}: {name} {a:.6}, cpu {b:.6}, diff {:e}",
            (a - b).abs()
        );
        let tol = if i < COMPARED { TOL } else { TOL_LATE };
        assert!(
            (a - b).abs() <= tol,
            "{tag} step {i}: {name} {a} vs cpu {b} (tolerance {tol})"
        );
    }
    let _ = std::fs::remove_dir_all(&gdir);
    let _ = std::fs::remove_dir_all(&cdir);
}

/// The quadrotor in a moving forest on engine `kind` (reported as `name`) against the threaded
/// CPU engine, every rotor command of [`STEPS`] periods within [`QUAD_TOL`].
pub fn quadrotor_agrees(kind: EngineKind, name: &str) {
    let exp = tiny_forest(Scenario::Quadrotor, 128, STEPS);
    let (gdir, cdir) = (
        out_dir(&format!("quad-{name}")),
        out_dir(&format!("quad-cpu-{name}")),
    );
    let g = run(&exp, kind, &Overrides::default(), Some(&gdir)).unwrap();
    let c = run(&exp, EngineKind::Cpu, &Overrides::default(), Some(&cdir)).unwrap();
    assert_eq!((g.engine, c.engine), (name, "cpu-threaded"));
    let names = ["u1", "u2", "u3", "u4"];
    let (ug, uc) = (columns(&gdir, &names), columns(&cdir, &names));
    let mut worst = 0.0f64;
    for (j, (a, b)) in ug.iter().zip(uc.iter()).enumerate() {
        assert_eq!((a.len(), b.len()), (STEPS, STEPS));
        for (i, (x, y)) in a.iter().zip(b.iter()).enumerate() {
            worst = worst.max((x - y).abs());
            assert!(
                (x - y).abs() <= QUAD_TOL,
                "step {i} rotor {j}: {name} {x} vs cpu {y}"
            );
        }
    }
    eprintln!(
        "quadrotor, moving forest: worst |u_{name} - u_cpu| over {STEPS} steps {worst:e} rpm"
    );
    let _ = std::fs::remove_dir_all(&gdir);
    let _ = std::fs::remove_dir_all(&cdir);
}

/// The teams of 3 (`K` 64) and 9 (`K` 16) in a moving forest on engine `kind` (reported as
/// `name`) against the threaded CPU engine: two periods, every rotor's first command within
/// [`QUAD_TOL`].
pub fn teams_agree(kind: EngineKind, name: &str) {
    for (vehicles, k) in [(3, 64), (9, 16)] {
        let mut exp = tiny_forest(Scenario::Team, k, 2);
        exp.team.vehicles = vehicles;
        let (gdir, cdir) = (
            out_dir(&format!("team-{name}")),
            out_dir(&format!("team-cpu-{name}")),
        );
        let g = run(&exp, kind, &Overrides::default(), Some(&gdir)).unwrap();
        run(&exp, EngineKind::Cpu, &Overrides::default(), Some(&cdir)).unwrap();
        assert_eq!(g.engine, name, "{}", g.engine_detail);
        assert_eq!(g.metrics.steps, 2);
        let names: Vec<String> = (0..4 * vehicles).map(|j| format!("u{j}")).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let (ug, uc) = (columns(&gdir, &names), columns(&cdir, &names));
        assert_eq!(ug.len(), 4 * vehicles);
        let worst = ug
            .iter()
            .zip(uc.iter())
            .map(|(a, b)| (a[0] - b[0]).abs())
            .fold(0.0, f64::max);
        eprintln!("team of {vehicles}: worst first |u_{name} - u_cpu| {worst:e} rpm");
        assert!(worst <= QUAD_TOL, "team of {vehicles}: {worst}");
        let _ = std::fs::remove_dir_all(&gdir);
        let _ = std::fs::remove_dir_all(&cdir);
    }
}

/// The race car's parameters with bounds that `f32` cannot hold (the steering limit 0.6 rounds
/// up to 0.600000024), horizon 100.
pub fn race_params_at_f32_bounds() -> MppiParams<f64, 2> {
    let (name, text) = builtin(Scenario::Racecar);
    let exp = Experiment::parse(text, Path::new(name)).unwrap();
    let (lo, hi) = (
        SVector::<f64, 2>::new(-0.6, -58.5),
        SVector::<f64, 2>::new(0.6, 58.5),
    );
    assert!(f64::from(0.6f32) > 0.6);
    exp.mppi_params::<2>(100, lo, hi, SVector::zeros()).unwrap()
}

/// An `f32` engine clamps to the bounds rounded to `f32`, and its adapter clamps again in `f64`,
/// so a plan saturated at the bound is admissible and the controller keeps the update. (Before,
/// every update of the race car on the GPU was dropped as degenerate: 498 of 500 ticks.)
pub fn saturated_plan_is_kept<E>(engine: &mut E, params: MppiParams<f64, 2>)
where
    E: RolloutEngine<f64, 8, 2, 100>,
    E::Error: core::fmt::Debug,
{
    let mut mppi = mppi_core::Mppi::<f64, 8, 2, 100>::new(params).unwrap();
    let x0 = SVector::<f64, 8>::from([0.0, -6.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0]);
    let mut saturated = 0;
    for tick in 0..5 {
        let out = mppi.step(engine, &x0, 0.02 * f64::from(tick)).unwrap();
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
