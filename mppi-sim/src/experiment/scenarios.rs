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
use crate::costs::cartpole::CartPoleCost;
use crate::costs::quadrotor::{ForestCost, ForestScene};
use crate::costs::racecar::RaceTrackCost;
use crate::costs::team::TeamForestCost;
use crate::engine::gpu::forest::{gpu_quadrotor, gpu_team, sync_quadrotor, sync_team};
use crate::engine::{
    BoxedEngine, EngineKind, ErrorPolicy, FallbackEngine, GpuSupport, cpu_engine, make_engine,
};
use crate::env::forest::{Forest, OwnedGrid};
use crate::models::cartpole::CartPoleVelocity;
use crate::models::quadrotor::{QUAD_NU, QUAD_NX, Quadrotor};
use crate::models::team::{BODY_NX, Team};
use crate::plot::{CartPoleFigure, ForestFigure, PathFigure, UpdateFigure};
use crate::sim::{Episode, Metrics, Monitor, run_episode};
use mppi_core::{Dynamics, MppiParams};
use mppi_host_gpu::gpu::GpuModel;
use mppi_host_gpu::gpu::Launch;
use mppi_host_gpu::gpu::models::{CartPole, CartPoleParams, RaceCar, RaceCarParams};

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
    M: GpuModel<NX, NU> + Clone + 'a,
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

/// The per-vehicle launch (Sec. V.A) needs each vehicle's noise independent of the others'.
fn per_vehicle_launch<const NU: usize>(params: &MppiParams<f64, NU>) -> Launch {
    let cov = &params.noise_cov;
    let coupled =
        (0..NU).any(|r| (0..NU).any(|c| r / QUAD_NU != c / QUAD_NU && cov[(r, c)] != 0.0));
    if coupled {
        Launch::PerRollout
    } else {
        Launch::PerVehicle
    }
}

/// Checks `exp` as its scenario would build it, without building anything: the platform sections
/// ([`Experiment::check_sections`]), the controller parameters with the scenario's horizon and
/// default bounds, the closed-loop settings and the initial state.
pub fn check(exp: &Experiment) -> Result<(), ConfigError> {
    exp.check_sections()?;
    match exp.scenario {
        Scenario::Cartpole => {
            cartpole_params(exp)?;
            exp.sim_settings::<4>()?;
            exp.initial_state(CartPoleVelocity::hanging())?;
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
    let model = exp.racecar.model();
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

/// The pole angle's distance from upright, wrapped into `[0, pi]`.
fn from_upright(theta: f64) -> f64 {
    let d = (theta - std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

struct CartPoleMonitor(CartPoleCost<f64>);

impl Monitor<4> for CartPoleMonitor {
    fn cost(&self, x: &SVector<f64, 4>, _t: f64) -> f64 {
        self.0.q(x.x, x.y, x.z, x.w)
    }
    /// Swung up: within 0.3 rad of upright and turning slower than 2 rad/s.
    fn reached(&self, x: &SVector<f64, 4>, _t: f64) -> bool {
        from_upright(x.y) < 0.3 && x.w.abs() < 2.0
    }
}

fn cartpole(
    exp: &Experiment,
    kind: EngineKind,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    let model = exp.cartpole.model();
    let cost = CartPoleCost::<f64>::default();
    let params = cartpole_params(exp)?;
    let settings = exp.sim_settings::<4>()?;
    let x0 = exp.initial_state(CartPoleVelocity::hanging())?;
    let mut mppi = Mppi::<f64, 4, 1, CARTPOLE_N>::new(params)?;
    let gpu = GpuSupport::Supported {
        model: CartPole {
            params: CartPoleParams {
                gravity: model.gravity as f32,
                length: model.pole_length as f32,
                gain: model.velocity_gain as f32,
                w_p: cost.position as f32,
                w_theta: cost.angle as f32,
                w_thetadot: cost.angular_velocity as f32,
                w_pdot: cost.velocity as f32,
                w_terminal: 0.0,
            },
        },
        sync: |_, _| false,
        launch: Launch::PerRollout,
    };
    let (mut engine, describe) =
        build_engine::<_, _, _, 4, 1, CARTPOLE_N>(exp, kind, model, cost, &params, gpu)?;
    let ep = run_episode(
        &model,
        &mut mppi,
        &mut *engine,
        &CartPoleMonitor(cost),
        &x0,
        &settings,
        |_, _, _| {},
    )?;

    // Share of the second half of the episode spent within 0.3 rad of upright.
    let half = ep.states.len() / 2;
    let late = ep.states.get(half..).unwrap_or(&[]);
    let upright =
        late.iter().filter(|x| from_upright(x.y) < 0.3).count() as f64 / late.len().max(1) as f64;
    let mut files = Vec::new();
    if let Some(dir) = out {
        files.extend(write_episode(
            &ep,
            dir,
            &["p", "theta", "p_dot", "theta_dot"],
            &["u"],
            exp.output.plots,
        )?);
        if exp.output.plots {
            let angles: Vec<f64> = ep.states.iter().map(|x| x.y).collect();
            let controls: Vec<f64> = ep.controls.iter().map(|u| u[0]).collect();
            let fig = CartPoleFigure {
                times: ep.times.get(..controls.len()).unwrap_or(&[]),
                angles: angles.get(..controls.len()).unwrap_or(&[]),
                controls: &controls,
                title: format!(
                    "cart-pole swing-up, K = {}, nu = {}",
                    params.rollouts, params.nu
                ),
            };
            files.extend(draw(&fig, &dir.join("cartpole"))?);
        }
    }
    Ok(RunReport {
        scenario: Scenario::Cartpole,
        engine: engine.name(),
        engine_detail: detail(describe, &engine),
        rollouts: params.rollouts,
        nu: params.nu,
        lambda: params.lambda,
        dt: params.dt,
        extra: vec![("upright share", upright)],
        metrics: ep.metrics,
        files,
    })
}

struct RaceMonitor(RaceTrackCost<f64>);

impl Monitor<8> for RaceMonitor {
    fn cost(&self, x: &SVector<f64, 8>, _t: f64) -> f64 {
        self.0.running(x, 0)
    }
}

fn racecar(
    exp: &Experiment,
    kind: EngineKind,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    let model = exp.racecar.model();
    let cost = RaceTrackCost::<f64>::default();
    let params = racecar_params(exp)?;
    let settings = exp.sim_settings::<8>()?;
    // On the track at its bottom, heading +x (counter-clockwise), at 3 m/s.
    let x0 = exp.initial_state(SVector::<f64, 8>::from([
        0.0, -6.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0,
    ]))?;
    let mut mppi = Mppi::<f64, 8, 2, RACECAR_N>::new(params)?;
    let gpu = GpuSupport::Supported {
        model: RaceCar {
            params: RaceCarParams {
                mass: model.mass as f32,
                yaw_inertia: model.yaw_inertia as f32,
                front_axle: model.front_axle as f32,
                rear_axle: model.rear_axle as f32,
                cornering_stiffness: model.cornering_stiffness as f32,
                friction: model.friction as f32,
                steer_gain: model.steer_gain as f32,
                force_gain: model.force_gain as f32,
                min_speed: model.min_speed as f32,
                gravity: model.gravity as f32,
                semi_axis_x: cost.semi_axis_x as f32,
                semi_axis_y: cost.semi_axis_y as f32,
                w_track: cost.track as f32,
                target_speed: cost.target_speed as f32,
                w_speed: cost.speed as f32,
                pad: 0.0,
            },
        },
        sync: |_, _| false,
        launch: Launch::PerRollout,
    };
    let (mut engine, describe) =
        build_engine::<_, _, _, 8, 2, RACECAR_N>(exp, kind, model, cost, &params, gpu)?;
    let ep = run_episode(
        &model,
        &mut mppi,
        &mut *engine,
        &RaceMonitor(cost),
        &x0,
        &settings,
        |_, _, _| {},
    )?;

    // Laps: the unwrapped polar angle of the (normalised) position.
    let mut angle = 0.0;
    let mut prev: Option<f64> = None;
    for x in &ep.states {
        let a = (x[1] / 6.0).atan2(x[0] / 13.0);
        if let Some(p) = prev {
            let mut d = a - p;
            d -= std::f64::consts::TAU * (d / std::f64::consts::TAU).round();
            angle += d;
        }
        prev = Some(a);
    }
    let speeds: Vec<f64> = ep.states.iter().map(|x| x[3]).collect();
    let mean_speed = speeds.iter().sum::<f64>() / speeds.len().max(1) as f64;
    let max_d = ep
        .states
        .iter()
        .map(|x| cost.track_error(x[0], x[1]))
        .fold(0.0, f64::max);
    let mut files = Vec::new();
    if let Some(dir) = out {
        files.extend(write_episode(
            &ep,
            dir,
            &["x", "y", "psi", "v_x", "v_y", "r", "delta", "F_x"],
            &["delta_des", "F_x_des"],
            exp.output.plots,
        )?);
        if exp.output.plots {
            let path: Vec<(f64, f64)> = ep.states.iter().map(|x| (x[0], x[1])).collect();
            let track: Vec<(f64, f64)> = (0..=200)
                .map(|k| {
                    let a = f64::from(k) / 200.0 * std::f64::consts::TAU;
                    (13.0 * a.cos(), 6.0 * a.sin())
                })
                .collect();
            let fig = PathFigure {
                path: &path,
                value: &speeds,
                reference: &track,
                title: format!("race car, K = {}, nu = {}", params.rollouts, params.nu),
            };
            files.extend(draw(&fig, &dir.join("racecar"))?);
        }
    }
    Ok(RunReport {
        scenario: Scenario::Racecar,
        engine: engine.name(),
        engine_detail: detail(describe, &engine),
        rollouts: params.rollouts,
        nu: params.nu,
        lambda: params.lambda,
        dt: params.dt,
        extra: vec![
            ("laps", angle / std::f64::consts::TAU),
            ("mean v_x [m/s]", mean_speed),
            ("max track d", max_d),
        ],
        metrics: ep.metrics,
        files,
    })
}

/// The forest, the controller's cost over an owned grid, and the monitor's copy.
struct ForestSetup {
    forest: Forest,
    grid: OwnedGrid<f64>,
}

impl ForestSetup {
    fn new(exp: &Experiment) -> Result<Self, Box<dyn Error>> {
        let forest = Forest::generate(exp.forest.forest_config());
        let grid = forest.grid::<f64>(0.0)?;
        Ok(Self { forest, grid })
    }

    fn scene(&self, dt: f64) -> ForestScene<f64, OwnedGrid<f64>> {
        let mut scene = ForestScene::new(self.grid.clone());
        scene.dt = dt;
        scene
    }

    /// Trunks at time `t` as `(x, y, r)`.
    fn trunks_at(&self, t: f64) -> Vec<(f64, f64, f64)> {
        let bounds = self.forest.config.area;
        self.forest
            .trunks
            .iter()
            .map(|c| {
                let (x, y) = c.position_at(t, self.forest.is_moving().then_some(&bounds));
                (x, y, c.radius)
            })
            .collect()
    }
}

/// The desired position `p^des` handed to the cost: the goal itself, or with `carrot > 0` the
/// point `carrot` metres from `p` towards the goal (at the goal's altitude) while the goal is
/// farther than that.
fn waypoint(p: &Vector3<f64>, goal: &Vector3<f64>, carrot: f64) -> Vector3<f64> {
    let to_goal = goal - p;
    let dist = to_goal.norm();
    if carrot > 0.0 && dist > carrot {
        let mut w = p + to_goal * (carrot / dist);
        w.z = goal.z;
        w
    } else {
        *goal
    }
}

/// Dates the rollouts and re-buckets moving trunks before each replan.
fn date_scene(scene: &mut ForestScene<f64, OwnedGrid<f64>>, t: f64, moving: bool) {
    scene.start_time = t;
    if moving {
        // Cannot fail: the layout and buffers were validated when the grid was built.
        let _ = scene.grid.rebuild(t);
    }
}

/// The forest tasks count as done when the vehicle is through the forest: past its far edge
/// (`x >= area x_max`) or within `goal_radius` of the goal. Fig. 8's measure is the "time to
/// navigate forest", not the time to stop at a point.
struct QuadMonitor {
    scene: ForestScene<f64, OwnedGrid<f64>>,
    goal: Vector3<f64>,
    goal_radius: f64,
    finish_x: f64,
}

impl Monitor<QUAD_NX> for QuadMonitor {
    fn cost(&self, x: &SVector<f64, QUAD_NX>, t: f64) -> f64 {
        let p = Vector3::new(x[0], x[1], x[2]);
        let v = Vector3::new(x[3], x[4], x[5]);
        self.scene.vehicle_cost(&p, &v, x[8], &self.goal, t)
    }
    fn crashed(&self, x: &SVector<f64, QUAD_NX>, t: f64) -> bool {
        self.scene.crashed(&Vector3::new(x[0], x[1], x[2]), t)
    }
    fn reached(&self, x: &SVector<f64, QUAD_NX>, _t: f64) -> bool {
        let p = Vector3::new(x[0], x[1], x[2]);
        p.x >= self.finish_x || (p - self.goal).norm() < self.goal_radius
    }
}

/// Rotor commands relative to hover within `[0, 2 hover]` rpm.
fn rotor_bounds<const NU: usize>(quad: &Quadrotor<f64>) -> (SVector<f64, NU>, SVector<f64, NU>) {
    let h = quad.hover_rpm();
    (SVector::repeat(-h), SVector::repeat(h))
}

fn quadrotor(
    exp: &Experiment,
    kind: EngineKind,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    let model = Quadrotor::<f64>::default().hover_relative();
    let (lo, hi) = rotor_bounds::<4>(&model);
    let params = exp.mppi_params::<4>(QUADROTOR_N, lo, hi, model.hover_control())?;
    let mut settings = exp.sim_settings::<QUAD_NX>()?;
    settings.stop_at_goal = true;
    let setup = ForestSetup::new(exp)?;
    let [sx, sy, sz] = exp.forest.start;
    let x0 = exp.initial_state(model.hover_state(sx, sy, sz))?;
    let goal = Vector3::from(exp.forest.goal);
    let cost = ForestCost {
        scene: setup.scene(params.dt),
        goal,
    };
    let monitor = QuadMonitor {
        scene: setup.scene(params.dt),
        goal,
        goal_radius: exp.forest.goal_radius,
        finish_x: exp.forest.area[1],
    };
    let moving = setup.forest.is_moving();
    let carrot = exp.forest.carrot;
    let mut mppi = Mppi::<f64, QUAD_NX, 4, QUADROTOR_N>::new(params)?;
    // The device mirrors the hover-relative model and the forest cost; the sync copies the
    // goal, the scene's clock and the re-bucketed trunks before every iteration.
    let gpu = GpuSupport::Supported {
        model: gpu_quadrotor(&model, &cost),
        sync: sync_quadrotor::<OwnedGrid<f64>>,
        launch: Launch::PerRollout,
    };
    let (mut engine, describe) =
        build_engine::<_, _, _, QUAD_NX, 4, QUADROTOR_N>(exp, kind, model, cost, &params, gpu)?;
    let ep = run_episode(
        &model,
        &mut mppi,
        &mut *engine,
        &monitor,
        &x0,
        &settings,
        |e, t, x| {
            let cost = e.cost_mut();
            date_scene(&mut cost.scene, t, moving);
            cost.goal = waypoint(&Vector3::new(x[0], x[1], x[2]), &goal, carrot);
        },
    )?;

    let clearance = ep
        .states
        .iter()
        .zip(ep.times.iter())
        .map(|(x, t)| monitor.scene.clearance(x[0], x[1], *t))
        .fold(f64::INFINITY, f64::min);
    let speed = ep
        .states
        .iter()
        .map(|x| Vector3::new(x[3], x[4], x[5]).norm())
        .fold(0.0, f64::max);
    let mut files = Vec::new();
    if let Some(dir) = out {
        let names: Vec<String> = [
            "px", "py", "pz", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "w1", "w2",
            "w3", "w4",
        ]
        .iter()
        .map(|s| (*s).to_string())
        .collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        files.extend(write_episode(
            &ep,
            dir,
            &names,
            &["u1", "u2", "u3", "u4"],
            exp.output.plots,
        )?);
        if exp.output.plots {
            let t_end = ep.times.last().copied().unwrap_or(0.0);
            let path: Vec<(f64, f64)> = ep.states.iter().map(|x| (x[0], x[1])).collect();
            let fig = ForestFigure {
                trunks: &setup.trunks_at(t_end),
                paths: &[path],
                start: (sx, sy),
                goal: (goal.x, goal.y),
                title: format!(
                    "quadrotor, {} m forest{}, K = {}, nu = {}",
                    exp.forest.spacing,
                    if moving { " (moving)" } else { "" },
                    params.rollouts,
                    params.nu
                ),
            };
            files.extend(draw(&fig, &dir.join("quadrotor"))?);
        }
    }
    Ok(RunReport {
        scenario: Scenario::Quadrotor,
        engine: engine.name(),
        engine_detail: detail(describe, &engine),
        rollouts: params.rollouts,
        nu: params.nu,
        lambda: params.lambda,
        dt: params.dt,
        extra: vec![
            ("min clearance [m]", clearance),
            ("max speed [m/s]", speed),
            ("trunks", setup.forest.trunks.len() as f64),
        ],
        metrics: ep.metrics,
        files,
    })
}

/// Done when every vehicle is through the forest (see [`QuadMonitor`]).
struct TeamMonitor<const M: usize, const NX: usize> {
    cost: TeamForestCost<f64, OwnedGrid<f64>, M, NX>,
    goal_radius: f64,
    finish_x: f64,
}

impl<const M: usize, const NX: usize> Monitor<NX> for TeamMonitor<M, NX> {
    fn cost(&self, x: &SVector<f64, NX>, t: f64) -> f64 {
        self.cost.running_at(x, t)
    }
    fn crashed(&self, x: &SVector<f64, NX>, t: f64) -> bool {
        let s = &self.cost.scene;
        (0..M).any(|i| s.crashed(&position(x, i), t)) || self.cost.collided(x)
    }
    fn reached(&self, x: &SVector<f64, NX>, _t: f64) -> bool {
        self.cost.goals.iter().enumerate().all(|(i, g)| {
            let p = position(x, i);
            p.x >= self.finish_x || (p - g).norm() < self.goal_radius
        })
    }
}

fn position<const NX: usize>(x: &SVector<f64, NX>, i: usize) -> Vector3<f64> {
    let at = |k: usize| x.get(BODY_NX * i + k).copied().unwrap_or(0.0);
    Vector3::new(at(0), at(1), at(2))
}

fn team<const M: usize, const NX: usize, const NU: usize>(
    exp: &Experiment,
    kind: EngineKind,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    let quad = Quadrotor::<f64>::default().hover_relative();
    let model = Team::<f64, M, NX, NU>::new(quad)?;
    let (lo, hi) = rotor_bounds::<NU>(&quad);
    let params = exp.mppi_params::<NU>(TEAM_N, lo, hi, model.hover_control())?;
    let mut settings = exp.sim_settings::<NX>()?;
    settings.stop_at_goal = true;
    let setup = ForestSetup::new(exp)?;
    // Line abreast across y, centred on the start and on the goal.
    let spacing = exp.team.formation_spacing;
    let offset = |i: usize| (i as f64 - (M as f64 - 1.0) / 2.0) * spacing;
    let [sx, sy, sz] = exp.forest.start;
    let [gx, gy, gz] = exp.forest.goal;
    let vehicles: [SVector<f64, QUAD_NX>; M] =
        core::array::from_fn(|i| quad.hover_state(sx, sy + offset(i), sz));
    let goals: [Vector3<f64>; M] = core::array::from_fn(|i| Vector3::new(gx, gy + offset(i), gz));
    let x0 = exp.initial_state(model.stack(&vehicles))?;
    let cost = TeamForestCost::<f64, _, M, NX>::new(setup.scene(params.dt), goals)?;
    let monitor = TeamMonitor {
        cost: TeamForestCost::<f64, _, M, NX>::new(setup.scene(params.dt), goals)?,
        goal_radius: exp.forest.goal_radius,
        finish_x: exp.forest.area[1],
    };
    let moving = setup.forest.is_moving();
    let carrot = exp.forest.carrot;
    let mut mppi = Mppi::<f64, NX, NU, TEAM_N>::new(params)?;
    let gpu = match gpu_team(&quad, &cost) {
        Ok(model) => GpuSupport::Supported {
            model,
            sync: sync_team::<OwnedGrid<f64>, M, NX>,
            launch: per_vehicle_launch(&params),
        },
        Err(gap) => GpuSupport::Missing(gap),
    };
    let (mut engine, describe) =
        build_engine::<_, _, _, NX, NU, TEAM_N>(exp, kind, model, cost, &params, gpu)?;
    let ep = run_episode(
        &model,
        &mut mppi,
        &mut *engine,
        &monitor,
        &x0,
        &settings,
        |e, t, x| {
            let cost = e.cost_mut();
            date_scene(&mut cost.scene, t, moving);
            for (i, (g, fin)) in cost.goals.iter_mut().zip(goals.iter()).enumerate() {
                *g = waypoint(&position(x, i), fin, carrot);
            }
        },
    )?;

    let mut files = Vec::new();
    if let Some(dir) = out {
        let names: Vec<String> = (0..NX).map(|k| format!("x{k}")).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let unames: Vec<String> = (0..NU).map(|k| format!("u{k}")).collect();
        let unames: Vec<&str> = unames.iter().map(String::as_str).collect();
        files.extend(write_episode(&ep, dir, &names, &unames, exp.output.plots)?);
        if exp.output.plots {
            let t_end = ep.times.last().copied().unwrap_or(0.0);
            let paths: Vec<Vec<(f64, f64)>> = (0..M)
                .map(|i| {
                    ep.states
                        .iter()
                        .map(|x| (position(x, i).x, position(x, i).y))
                        .collect()
                })
                .collect();
            let fig = ForestFigure {
                trunks: &setup.trunks_at(t_end),
                paths: &paths,
                start: (sx, sy),
                goal: (gx, gy),
                title: format!(
                    "{M} quadrotors, {} m forest{}, K = {}, nu = {}",
                    exp.forest.spacing,
                    if moving { " (moving)" } else { "" },
                    params.rollouts,
                    params.nu
                ),
            };
            files.extend(draw(&fig, &dir.join("team"))?);
        }
    }
    Ok(RunReport {
        scenario: Scenario::Team,
        engine: engine.name(),
        engine_detail: detail(describe, &engine),
        rollouts: params.rollouts,
        nu: params.nu,
        lambda: params.lambda,
        dt: params.dt,
        extra: vec![("vehicles", M as f64)],
        metrics: ep.metrics,
        files,
    })
}

#[cfg(test)]
mod tests {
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
    fn teams_launch_per_vehicle_unless_the_noise_couples_vehicles() {
        let mut p = MppiParams::<f64, 12>::isotropic(1.0, 2.0, 0.02, 8, 5.0);
        // Coupling inside one vehicle's block is fine.
        p.noise_cov[(0, 3)] = 0.5;
        p.noise_cov[(3, 0)] = 0.5;
        assert_eq!(per_vehicle_launch(&p), Launch::PerVehicle);
        p.noise_cov[(0, 4)] = 0.5;
        p.noise_cov[(4, 0)] = 0.5;
        assert_eq!(per_vehicle_launch(&p), Launch::PerRollout);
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
