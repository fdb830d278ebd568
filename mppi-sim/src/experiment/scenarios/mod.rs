//! The four named scenarios of Sec. VI, each a closed-loop episode built from an
//! [`Experiment`], with its metrics, a time-series CSV and its plots.
//!
//! Horizons are compiled in (the controller's `N` is a const generic): cart-pole 50 steps
//! (1 s, Sec. VI.A), race car 100 steps (2 s, "about 2 s from entering a corner to exit"),
//! quadrotor and team 75 steps (1.5 s); the paper gives no horizon for the last
//! two.

use std::error::Error;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mppi_core::{Cost, Mppi};
use nalgebra::{SVector, Vector3};

use super::config::{ConfigError, Experiment, Scenario};
use super::files::{create_dir, draw};
use crate::costs::quadrotor::{ForestCost, ForestScene};
use crate::costs::racecar::RaceTrackCost;
use crate::costs::team::TeamForestCost;
use crate::engine::gpu::forest::{gpu_quadrotor, gpu_team, sync_quadrotor, sync_team, team_launch};
use crate::engine::{
    BoxedEngine, EngineKind, ErrorPolicy, FallbackEngine, GpuSupport, SimdSupport, cpu_engine,
    make_engine,
};
use crate::env::forest::{Forest, OwnedGrid};
use crate::models::quadrotor::{QUAD_NX, Quadrotor};
use crate::models::race_lap::RaceCarLap;
use crate::models::racecar::RaceCar;
use crate::models::swing_up::CartPoleSwingUp;
use crate::models::team::{BODY_NX, Team};
use crate::plot::{CartPoleFigure, ForestFigure, PathFigure, UpdateFigure};
use crate::sim::{Episode, Metrics, Monitor, MppiController, run_episode};
use mppi_core::plant::PlantModel;
use mppi_core::{Dynamics, MppiParams};
use mppi_host_gpu::gpu::GpuModel;
use mppi_host_gpu::gpu::Launch;
use mppi_host_gpu::gpu::WgslPlant;

mod cartpole;
mod forest;
mod racecar;
mod team;

use cartpole::cartpole;
use forest::{ForestSetup, date_scene, quadrotor, rotor_bounds, waypoint};
use racecar::racecar;
use team::team;

/// Cart-pole horizon: 1 s at 50 Hz (Sec. VI.A).
pub const CARTPOLE_N: usize = 50;
/// Race-car horizon: 2 s.
pub const RACECAR_N: usize = 100;
/// Quadrotor horizon: 1.5 s.
pub const QUADROTOR_N: usize = 75;
/// Team horizon: 1.5 s.
pub const TEAM_N: usize = 75;

/// Values that replace the file's, for sweeps.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Overrides {
    /// `controller.rollouts`.
    pub rollouts: Option<usize>,
    /// `controller.nu`.
    pub nu: Option<f64>,
    /// `controller.seed` (and `sim.noise_seed`).
    pub seed: Option<u64>,
}

impl Overrides {
    /// The experiment with these values substituted.
    pub fn apply(&self, exp: &Experiment) -> Experiment {
        let mut e = exp.clone();
        if let Some(k) = self.rollouts {
            e.controller.rollouts = k;
        }
        if let Some(nu) = self.nu {
            e.controller.nu = nu;
        }
        if let Some(s) = self.seed {
            e.controller.seed = s;
            e.sim.noise_seed = s;
        }
        e
    }
}

/// What a run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct RunReport {
    /// The scenario.
    pub scenario: Scenario,
    /// The engine that ran it.
    pub engine: &'static str,
    /// Which engine was selected and why (with the adapter), and any fallback during the run.
    pub engine_detail: String,
    /// Rollouts, `nu`, `lambda` actually used.
    pub rollouts: usize,
    /// Exploration factor.
    pub nu: f64,
    /// Temperature.
    pub lambda: f64,
    /// Control period \[s\].
    pub dt: f64,
    /// The episode's metrics.
    pub metrics: Metrics,
    /// Scenario-specific numbers (laps, mean speed, ...).
    pub extra: Vec<(&'static str, f64)>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

impl RunReport {
    /// A one-screen summary.
    pub fn summary(&self) -> String {
        let m = &self.metrics;
        let mut s = String::new();
        let _ = writeln!(s, "scenario        {}", self.scenario.name());
        let _ = writeln!(s, "engine          {}", self.engine);
        for line in self.engine_detail.lines() {
            let _ = writeln!(s, "                {line}");
        }
        let _ = writeln!(s, "rollouts        {}", self.rollouts);
        let _ = writeln!(s, "nu / lambda     {} / {:e}", self.nu, self.lambda);
        let _ = writeln!(
            s,
            "steps           {} ({:.2} s)",
            m.steps,
            m.steps as f64 * self.dt
        );
        let _ = writeln!(
            s,
            "mean cost       {:.2}  (total {:.2})",
            m.mean_cost, m.total_cost
        );
        let goal = m
            .time_to_goal
            .map_or("never".to_string(), |t| format!("{t:.2} s"));
        let _ = writeln!(s, "time to goal    {goal}");
        let _ = writeln!(s, "crashed         {}", m.crashed);
        let _ = writeln!(s, "success         {}", m.success);
        let _ = writeln!(
            s,
            "compute / iter  {:.2} ms mean, {:.2} ms max",
            m.mean_compute_ms, m.max_compute_ms
        );
        let _ = writeln!(
            s,
            "chatter         {:.3} (mean |du/dt| of the command)",
            m.chatter
        );
        let _ = writeln!(
            s,
            "ESS / temp.     {:.1} mean / {:.4e} geometric mean",
            m.mean_effective_samples, m.mean_temperature
        );
        let _ = writeln!(
            s,
            "rollout cost    {:.2} least / {:.2} mean (per update, averaged)",
            m.mean_min_rollout_cost, m.mean_rollout_cost
        );
        if m.degenerate_updates > 0 {
            let _ = writeln!(s, "degenerate      {} updates", m.degenerate_updates);
        }
        for (k, v) in &self.extra {
            let _ = writeln!(s, "{k:<15} {v:.3}");
        }
        for f in &self.files {
            let _ = writeln!(s, "wrote           {}", f.display());
        }
        s
    }
}

/// Writes `episode.csv`: time, state..., control..., q, and the update that chose each
/// control: its effective sample size, temperature and least rollout cost.
///
/// With `plots`, also draws the updates' temperature and effective sample size over the
/// episode (`updates.png`, `updates.svg`).
fn write_episode<const NX: usize, const NU: usize>(
    ep: &Episode<NX, NU>,
    dir: &Path,
    state_names: &[&str],
    control_names: &[&str],
    plots: bool,
) -> Result<Vec<PathBuf>, Box<dyn Error>> {
    let mut text = String::from("t");
    for n in state_names.iter().chain(control_names.iter()) {
        text.push(',');
        text.push_str(n);
    }
    text.push_str(",q,ess,temperature,min_rollout_cost,mean_rollout_cost\n");
    for (k, (t, x)) in ep.times.iter().zip(ep.states.iter()).enumerate() {
        let _ = write!(text, "{t:.4}");
        for v in x.iter() {
            let _ = write!(text, ",{v:.6}");
        }
        // The control applied from this time on (none after the last state).
        for j in 0..NU {
            match ep.controls.get(k) {
                Some(u) => {
                    let _ = write!(text, ",{:.6}", u[j]);
                }
                None => text.push(','),
            }
        }
        match k.checked_sub(1).and_then(|i| ep.running_costs.get(i)) {
            Some(q) => {
                let _ = write!(text, ",{q:.6}");
            }
            None => text.push(','),
        }
        let update = (
            ep.effective_samples.get(k),
            ep.temperatures.get(k),
            ep.min_costs.get(k),
            ep.mean_costs.get(k),
        );
        match update {
            (Some(e), Some(tau), Some(m), Some(mean)) => {
                let _ = writeln!(text, ",{e:.4},{tau:e},{m:.6},{mean:.6}");
            }
            _ => text.push_str(",,,,\n"),
        }
    }
    let path = dir.join("episode.csv");
    crate::experiment::files::write_atomically(&path, text.as_bytes())?;
    let mut files = vec![path];
    if plots {
        let fig = UpdateFigure {
            times: ep.times.get(..ep.temperatures.len()).unwrap_or(&[]),
            temperatures: &ep.temperatures,
            effective_samples: &ep.effective_samples,
            title: "the updates: temperature and effective sample size".into(),
        };
        files.extend(draw(&fig, &dir.join("updates"))?);
    }
    Ok(files)
}

/// The engine for a scenario: [`make_engine`], wrapped in a [`FallbackEngine`] when the
/// experiment's policy is `fallback` and the engine is not already the CPU one. The selection
/// line goes into the report's summary (not printed here: sweeps run many).
fn build_engine<'a, D, C, M, const NX: usize, const NU: usize, const N: usize>(
    exp: &Experiment,
    kind: EngineKind,
    dynamics: D,
    cost: C,
    params: &MppiParams<f64, NU>,
    gpu: GpuSupport<M, C>,
) -> Result<(BoxedEngine<'a, C, NX, NU, N>, String), Box<dyn Error>>
where
    D: Dynamics<f64, NX, NU> + Clone + Sync + Send + 'a,
    C: Cost<f64, NX> + Clone + Sync + Send + 'a,
    M: GpuModel<NX, NU> + SimdSupport<C, NX, NU, N> + Clone + 'a,
{
    let policy = exp.engine_error_policy()?;
    let built = make_engine(kind, dynamics.clone(), cost, params, gpu)?;
    let engine: BoxedEngine<'a, C, NX, NU, N> =
        if policy == ErrorPolicy::Fallback && !built.engine.name().starts_with("cpu") {
            Box::new(FallbackEngine::new(
                built.engine,
                Box::new(move |c| cpu_engine(dynamics, c)),
            ))
        } else {
            built.engine
        };
    Ok((engine, built.describe))
}

/// The detail line of the report: the selection and any fallback.
fn detail<C, const NX: usize, const NU: usize, const N: usize>(
    describe: String,
    engine: &BoxedEngine<'_, C, NX, NU, N>,
) -> String {
    match engine.note() {
        Some(n) => format!("{describe}\n{n}"),
        None => describe,
    }
}

/// Checks `exp` as its scenario would build it, without building anything: the platform sections
/// ([`Experiment::check_sections`]), the controller parameters with the scenario's horizon and
/// default bounds, the controller's passes, the closed-loop settings and the initial state.
pub fn check(exp: &Experiment) -> Result<(), ConfigError> {
    exp.check_sections()?;
    exp.passes()?;
    match exp.scenario {
        Scenario::Cartpole => {
            cartpole_params(exp)?;
            exp.sim_settings::<4>()?;
            exp.initial_state(SVector::<f64, 4>::zeros())?;
        }
        Scenario::Racecar => {
            racecar_params(exp)?;
            exp.sim_settings::<8>()?;
            exp.initial_state(SVector::<f64, 8>::zeros())?;
        }
        Scenario::Quadrotor => {
            let model = Quadrotor::<f64>::default().hover_relative();
            let (lo, hi) = rotor_bounds::<4>(&model);
            exp.mppi_params::<4>(QUADROTOR_N, lo, hi, model.hover_control())?;
            exp.sim_settings::<QUAD_NX>()?;
            exp.initial_state(SVector::<f64, QUAD_NX>::zeros())?;
        }
        Scenario::Team => match exp.team.vehicles {
            3 => team_check::<3, 48, 12>(exp)?,
            9 => team_check::<9, 144, 36>(exp)?,
            n => {
                return Err(exp.error(
                    "team",
                    "vehicles",
                    format!("3 or 9 vehicles are built in, not {n}"),
                ));
            }
        },
    }
    Ok(())
}

fn team_check<const M: usize, const NX: usize, const NU: usize>(
    exp: &Experiment,
) -> Result<(), ConfigError> {
    let quad = Quadrotor::<f64>::default().hover_relative();
    let model = Team::<f64, M, NX, NU>::new(quad)
        .map_err(|e| exp.error("team", "vehicles", e.to_string()))?;
    let (lo, hi) = rotor_bounds::<NU>(&quad);
    exp.mppi_params::<NU>(TEAM_N, lo, hi, model.hover_control())?;
    exp.sim_settings::<NX>()?;
    exp.initial_state(SVector::<f64, NX>::zeros())?;
    Ok(())
}

fn cartpole_params(exp: &Experiment) -> Result<MppiParams<f64, 1>, ConfigError> {
    let inf = f64::INFINITY;
    exp.mppi_params::<1>(
        CARTPOLE_N,
        SVector::repeat(-inf),
        SVector::repeat(inf),
        SVector::zeros(),
    )
}

/// Steering within the limit, drive force within +-mu F_zR (what the rear tire transmits).
fn racecar_params(exp: &Experiment) -> Result<MppiParams<f64, 2>, ConfigError> {
    let model = RaceCar::<f64>::from_params(&exp.racecar);
    let f_max = model.friction * model.rear_load();
    let steer = exp.racecar.steer_limit;
    exp.mppi_params::<2>(
        RACECAR_N,
        SVector::<f64, 2>::new(-steer, -f_max),
        SVector::<f64, 2>::new(steer, f_max),
        SVector::zeros(),
    )
}

/// Runs `exp` with `overrides` on `engine`; with `out`, writes the CSV, plots and summary there.
pub fn run(
    exp: &Experiment,
    engine: EngineKind,
    overrides: &Overrides,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    let exp = overrides.apply(exp);
    check(&exp)?;
    if let Some(dir) = out {
        create_dir(dir)?;
    }
    let mut report = match exp.scenario {
        Scenario::Cartpole => cartpole(&exp, engine, out)?,
        Scenario::Racecar => racecar(&exp, engine, out)?,
        Scenario::Quadrotor => quadrotor(&exp, engine, out)?,
        Scenario::Team => match exp.team.vehicles {
            3 => team::<3, 48, 12>(&exp, engine, out)?,
            9 => team::<9, 144, 36>(&exp, engine, out)?,
            n => {
                return Err(Box::new(exp.error(
                    "team",
                    "vehicles",
                    format!("3 or 9 vehicles are built in, not {n}"),
                )));
            }
        },
    };
    if let Some(dir) = out {
        let path = dir.join("summary.txt");
        report.files.push(path.clone());
        crate::experiment::files::write_atomically(&path, report.summary().as_bytes())?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::cartpole::from_upright;
    use super::*;
    use crate::experiment::builtin;

    #[test]
    fn waypoint_is_carrot_ahead_at_goal_altitude_or_the_goal() {
        let g = Vector3::new(40.0, 0.0, 2.0);
        let w = waypoint(&Vector3::new(0.0, 0.0, 1.0), &g, 8.0);
        assert!((w - Vector3::new(8.0 * 40.0 / 1601f64.sqrt(), 0.0, 2.0)).norm() < 1e-12);
        assert_eq!(waypoint(&Vector3::new(35.0, 0.0, 2.0), &g, 8.0), g);
        assert_eq!(waypoint(&Vector3::new(0.0, 0.0, 2.0), &g, 0.0), g);
    }

    #[test]
    fn upright_distance_wraps() {
        assert!(from_upright(std::f64::consts::PI).abs() < 1e-12);
        assert!((from_upright(0.0) - std::f64::consts::PI).abs() < 1e-12);
        assert!((from_upright(3.0 * std::f64::consts::PI + 0.1) - 0.1).abs() < 1e-9);
    }

    /// Every scenario runs end to end (tiny settings) and writes its CSV, plots and summary.
    #[test]
    fn every_scenario_runs_and_writes_its_files() {
        let dir = std::env::temp_dir().join(format!("mppi-sim-scen-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for (s, extra) in [
            (Scenario::Cartpole, ""),
            (Scenario::Racecar, ""),
            (Scenario::Quadrotor, ""),
            (Scenario::Team, ""),
            (Scenario::Team, "vehicles9"),
        ] {
            let (name, text) = builtin(s);
            let mut e = Experiment::parse(text, Path::new(name)).unwrap();
            e.sim.duration = 0.06;
            e.sim.substeps = 2;
            if extra == "vehicles9" {
                e.team.vehicles = 9;
                e.forest.speed = 3.0;
            }
            let o = Overrides {
                rollouts: Some(3),
                nu: None,
                seed: Some(1),
            };
            let out = dir.join(format!("{}{extra}", s.name()));
            let r = run(&e, EngineKind::Cpu, &o, Some(&out)).unwrap();
            assert_eq!(r.metrics.steps, 3, "{}", s.name());
            assert_eq!(r.rollouts, 3);
            for f in &r.files {
                assert!(f.exists(), "{}", f.display());
            }
            assert!(
                r.files
                    .iter()
                    .any(|f| f.extension().is_some_and(|x| x == "png"))
            );
            assert!(r.summary().contains(s.name()));
        }
        let (name, text) = builtin(Scenario::Team);
        let mut e = Experiment::parse(text, Path::new(name)).unwrap();
        e.team.vehicles = 4;
        assert!(run(&e, EngineKind::Cpu, &Overrides::default(), None).is_err());
        // The forest scenarios are supported on the GPU engine: `auto` names no missing feature
        // (it takes the CPU engine without a hardware GPU, for that reason alone).
        for s in [Scenario::Quadrotor, Scenario::Team] {
            let (name, text) = builtin(s);
            let mut e = Experiment::parse(text, Path::new(name)).unwrap();
            e.sim.duration = 0.02;
            e.output.plots = false;
            e.forest.speed = 3.0;
            let tiny = Overrides {
                rollouts: Some(3),
                ..Overrides::default()
            };
            let r = run(&e, EngineKind::Auto, &tiny, None).unwrap();
            assert!(
                !r.engine_detail.contains("does not support"),
                "{}",
                r.engine_detail
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
