//! Figs. 7-8: one quadrotor through forests of 3, 4 and 5 m average spacing (Sec. VI.C),
//! MPPI (crash indicator, [`ForestCost`]) against MPC-DDP (smooth obstacle term,
//! [`DdpForestCost`]).
//!
//! Both plan with the quadrotor's Euler step at 50 Hz with the same horizon, control cost
//! `R = lambda Sigma_u^-1` and rotor-speed bounds; the plant is the same model under RK4. A run
//! succeeds when the vehicle passes the forest's far edge (`x >= area.x_max`); it fails on a
//! crash (ground or trunk, inflated by the vehicle radius) or at the time limit. The "time to
//! navigate" is the time of the first tick past the edge.

use std::fmt::Write as _;
use std::path::Path;

use mppi_core::{MppiParams, Weighting};
use mppi_host_gpu::gpu::Launch;
use nalgebra::{SMatrix, SVector, Vector3};

use super::controller::ControllerSettings;
use super::stats::{summarize, wilson};
use super::{CompareError, draw, write_file};
use crate::costs::quadrotor::{ForestCost, ForestScene};
use crate::ddp::forest::DdpForestCost;
use crate::ddp::{DdpController, DdpSettings, MpcDdp};
use crate::engine::EngineKind;
use crate::engine::gpu::GpuSupport;
use crate::engine::gpu::forest::{gpu_quadrotor, sync_quadrotor};
use crate::env::forest::{Forest, ForestConfig};
use crate::env::obstacles::{ObstacleGrid, ObstacleIndex};
use crate::models::quadrotor::{QUAD_NU, QUAD_NX, Quadrotor};
use crate::plot::chart::COLORS;
use crate::plot::{Chart, Mark, Series};
use crate::sim::{Controller, Monitor, SimError, SimSettings, run_episode};

/// Planning horizon of both controllers: 50 steps = 1 s at 50 Hz.
pub const FOREST_N: usize = 50;

/// The forest experiment's settings (`fig7-8.toml`), each with its key in the comparison file
/// ([`mod@super::file`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ForestExperiment {
    /// `comparison`: the comparison (`fig7-8`).
    pub kind: String,
    /// `grid.spacings`: average trunk spacings \[m\].
    pub spacings: Vec<f64>,
    /// `grid.seeds`: forests (generator seeds) per spacing; MPPI noise seed = forest seed.
    pub forests: u64,
    /// `forest.length`: length of the forest along `x` \[m\].
    pub length: f64,
    /// `sim.duration`: time limit per run \[s\].
    pub time_limit: f64,
    /// `controller.dt`: control period \[s\].
    pub dt: f64,
    /// `sim.substeps`: RK4 substeps of the plant per period.
    pub plant_substeps: usize,
    /// `controller.rollouts`: MPPI rollouts.
    pub rollouts: usize,
    /// `controller.nu`: MPPI exploration factor.
    pub nu: f64,
    /// `controller.lambda`: MPPI temperature.
    pub lambda: f64,
    /// `controller.noise_std`: natural rotor-command noise standard deviation \[rpm sqrt(s)\].
    pub sigma_rpm: f64,
    /// `controller.rpm_max`: largest rotor command \[rpm\] (the smallest is 0).
    pub rpm_max: f64,
    /// `ddp.iterations`: MPC-DDP iterations per tick.
    pub ddp_iterations: usize,
    /// `output.path_spacing`: spacing whose paths are plotted (Fig. 7).
    pub path_spacing: f64,
    /// `controller.collective`: the collective part of MPPI's rotor noise: `Sigma_u = sigma^2 (I +
    /// c 1 1^T)` (0: the paper's independent rotors). DDP's `R` stays `lambda / sigma^2 I`.
    pub collective: f64,
    /// MPPI's settings beyond the paper's (absent: the paper's; [`ControllerSettings`]).
    pub controller: ControllerSettings,
}

impl Default for ForestExperiment {
    fn default() -> Self {
        Self {
            kind: "fig7-8".into(),
            spacings: vec![3.0, 4.0, 5.0],
            forests: 3,
            length: 40.0,
            time_limit: 20.0,
            dt: 0.02,
            plant_substeps: 4,
            rollouts: 1000,
            nu: 2.0,
            lambda: 0.1,
            sigma_rpm: 50.0,
            rpm_max: 6000.0,
            ddp_iterations: 3,
            path_spacing: 4.0,
            collective: 0.0,
            controller: ControllerSettings::default(),
        }
    }
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Passed the far edge.
    Through,
    /// Hit a trunk or the ground.
    Crashed,
    /// Still inside at the time limit.
    TimedOut,
}

/// One closed-loop flight.
#[derive(Clone, Debug, PartialEq)]
pub struct Flight {
    /// Positions at the ticks.
    pub path: Vec<Vector3<f64>>,
    /// How it ended.
    pub outcome: Outcome,
    /// Time of the end \[s\].
    pub time: f64,
    /// Smallest clearance to a trunk surface along the way \[m\].
    pub min_clearance: f64,
    /// Mean speed \[m/s\].
    pub mean_speed: f64,
}

impl ForestExperiment {
    /// The forest of `spacing` and `seed`.
    pub fn forest(&self, spacing: f64, seed: u64) -> Forest {
        let base = ForestConfig::default();
        let mut area = base.area;
        area.x_max = area.x_min + self.length;
        Forest::generate(ForestConfig {
            spacing,
            area,
            seed,
            goal: [area.x_max + 3.0, 0.0, base.goal[2]],
            ..base
        })
    }
    fn control_weight(&self) -> SMatrix<f64, QUAD_NU, QUAD_NU> {
        SMatrix::<f64, QUAD_NU, QUAD_NU>::identity() * (self.lambda / self.sigma_rpm.powi(2))
    }
    /// Bounds on the deviation from hover that keep rotor speeds in `[0, rpm_max]`.
    fn bounds(&self) -> (SVector<f64, QUAD_NU>, SVector<f64, QUAD_NU>) {
        let hover = SVector::repeat(Quadrotor::<f64>::default().hover_rpm());
        (-hover, SVector::repeat(self.rpm_max) - hover)
    }
}

/// What the closed loop watches in a forest flight: a crash (ground or trunk, inflated by the
/// vehicle radius) and the far edge; its cost is the vehicle's forest cost toward the goal.
struct ForestMonitor<G> {
    scene: ForestScene<f64, G>,
    goal: Vector3<f64>,
    x_max: f64,
}

fn position(x: &SVector<f64, QUAD_NX>) -> Vector3<f64> {
    Vector3::new(x[0], x[1], x[2])
}

impl<G: ObstacleIndex<f64>> Monitor<QUAD_NX> for ForestMonitor<G> {
    fn cost(&self, x: &SVector<f64, QUAD_NX>, t: f64) -> f64 {
        let v = Vector3::new(x[3], x[4], x[5]);
        self.scene
            .vehicle_cost(&position(x), &v, x[8], &self.goal, t)
    }
    fn crashed(&self, x: &SVector<f64, QUAD_NX>, t: f64) -> bool {
        self.scene.crashed(&position(x), t)
    }
    fn reached(&self, x: &SVector<f64, QUAD_NX>, _t: f64) -> bool {
        x[0] >= self.x_max
    }
}

/// One flight of `controller` through `forest` ([`run_episode`]); `date(controller, t)` sets the
/// rollouts' clock before each tick. The controllers command the deviation from hover
/// ([`Quadrotor::hover_relative`]). A flight whose state blows up counts as crashed where it was
/// found (its path is not kept).
fn fly<C>(
    exp: &ForestExperiment,
    forest: &Forest,
    controller: &mut C,
    mut date: impl FnMut(&mut C, f64),
) -> Result<Flight, CompareError>
where
    C: Controller<QUAD_NX, QUAD_NU>,
    C::Error: core::fmt::Display,
{
    let quad = Quadrotor::<f64>::default();
    let plant = quad.hover_relative();
    let grid = forest.grid::<f64>(0.0).map_err(CompareError::from_debug)?;
    let g = forest.config.goal;
    let monitor = ForestMonitor {
        scene: ForestScene::new(grid.view()),
        goal: Vector3::new(g[0], g[1], g[2]),
        x_max: forest.config.area.x_max,
    };
    let s = forest.config.start;
    let x0 = quad.hover_state(s[0], s[1], s[2]);
    let settings = SimSettings {
        duration: exp.time_limit,
        substeps: exp.plant_substeps.max(1),
        stop_at_goal: true,
        ..SimSettings::default()
    };
    let ep = match run_episode(&plant, controller, &monitor, &x0, &settings, |c, t, _| {
        date(c, t);
    }) {
        Ok(ep) => ep,
        Err(SimError::NonFinite { time, .. } | SimError::StateGuard { time, .. }) => {
            return Ok(Flight {
                path: vec![position(&x0)],
                outcome: Outcome::Crashed,
                time,
                min_clearance: f64::NAN,
                mean_speed: f64::NAN,
            });
        }
        Err(e) => return Err(CompareError::Run(e.to_string())),
    };
    let m = &ep.metrics;
    let (outcome, time) = match (m.crashed, m.time_to_goal) {
        (true, _) => (Outcome::Crashed, ep.times.last().copied().unwrap_or(0.0)),
        (false, Some(t)) => (Outcome::Through, t),
        (false, None) => (Outcome::TimedOut, exp.time_limit),
    };
    let after = || ep.states.iter().zip(&ep.times).skip(1);
    let min_clearance = after()
        .map(|(x, t)| monitor.scene.clearance(x[0], x[1], *t))
        .fold(f64::INFINITY, f64::min);
    let speed: f64 = after()
        .map(|(x, _)| Vector3::new(x[3], x[4], x[5]).norm())
        .fold(0.0, |a, v| a + v);
    Ok(Flight {
        path: ep.states.iter().map(position).collect(),
        outcome,
        time,
        min_clearance,
        mean_speed: speed / ep.states.len().saturating_sub(1).max(1) as f64,
    })
}

/// MPPI's flight through `forest` with noise seed `seed`.
pub fn fly_mppi(
    exp: &ForestExperiment,
    forest: &Forest,
    seed: u64,
) -> Result<Flight, CompareError> {
    let quad = Quadrotor::<f64>::default();
    let (lo, hi) = exp.bounds();
    let params = MppiParams {
        lambda: exp.lambda,
        nu: exp.nu,
        dt: exp.dt,
        rollouts: exp.rollouts,
        noise_cov: SMatrix::<f64, QUAD_NU, QUAD_NU>::from_fn(|r, c| {
            (f64::from(u8::from(r == c)) + exp.collective) * exp.sigma_rpm.powi(2)
        }),
        u_min: lo,
        u_max: hi,
        u_init: SVector::zeros(),
        weighting: Weighting::CostToGo,
        temperature: Default::default(),
        control_rate_weight: 0.0,
        noise_correlation: 0.0,
        seed,
    };
    let mut setup = exp.controller.build::<QUAD_NX, QUAD_NU, FOREST_N>(params)?;
    setup.joint_only("the single quadrotor (Figs. 7-8)")?;
    let grid = forest.grid::<f64>(0.0).map_err(CompareError::from_debug)?;
    let g = forest.config.goal;
    let mut scene = ForestScene::new(grid.view());
    scene.dt = exp.dt;
    let cost = ForestCost {
        scene,
        goal: Vector3::new(g[0], g[1], g[2]),
    };
    let model = quad.hover_relative();
    // The SIMD CPU and GPU engines run the quadrotor as its plant (`ForestFlight`), the others
    // the scalar model and cost.
    let plant = match setup.kind() {
        EngineKind::Batch | EngineKind::Gpu => match gpu_quadrotor(&model, &cost) {
            Ok(plant) => GpuSupport::Supported {
                model: plant,
                sync: sync_quadrotor::<ObstacleGrid<'_, f64>>,
                launch: Launch::PerRollout,
            },
            Err(e) => GpuSupport::Missing(e),
        },
        _ => GpuSupport::not_built(),
    };
    let mut engine = setup.engine_with(model, cost, plant)?;
    let mut controller = setup.controller(&mut *engine);
    fly(exp, forest, &mut controller, |c, t| {
        c.engine.cost_mut().scene.start_time = t;
    })
}

/// MPC-DDP's flight through `forest`.
pub fn fly_ddp(exp: &ForestExperiment, forest: &Forest) -> Result<Flight, CompareError> {
    let quad = Quadrotor::<f64>::default();
    let (lo, hi) = exp.bounds();
    let settings = DdpSettings {
        iterations: exp.ddp_iterations,
        ..DdpSettings::default()
    };
    let mpc = MpcDdp::<QUAD_NX, QUAD_NU>::new(
        settings,
        exp.dt,
        FOREST_N,
        exp.control_weight(),
        lo,
        hi,
        SVector::zeros(),
    )
    .map_err(CompareError::from_debug)?;
    let a = forest.config.area;
    let bounds = forest.is_moving().then_some(a);
    let mut cost = DdpForestCost::new(forest.config.goal, forest.trunks.clone(), bounds);
    cost.dt = exp.dt;
    let mut controller = DdpController {
        mpc,
        model: quad.hover_relative(),
        cost,
    };
    fly(exp, forest, &mut controller, |c, t| c.cost.start_time = t)
}

fn outcome_name(o: Outcome) -> &'static str {
    match o {
        Outcome::Through => "through",
        Outcome::Crashed => "crashed",
        Outcome::TimedOut => "timed_out",
    }
}

/// Figs. 7-8: every spacing x forest for both controllers. Writes `fig7-8_runs.csv`,
/// `fig8_summary.csv`, `fig8.png`/`.svg` (time to navigate) and `fig7.png`/`.svg` (paths in the first forest
/// of `path_spacing`).
pub fn fig7_8(exp: &ForestExperiment, out: &Path) -> Result<String, CompareError> {
    let mut runs =
        String::from("controller,spacing,forest,outcome,time,min_clearance,mean_speed\n");
    let mut summary = String::from(
        "controller,spacing,n,through,success_low95,success_high95,mean_time_through,ci95\n",
    );
    let mut series = [
        ("MPPI", COLORS[1], Vec::new()),
        ("MPC-DDP", COLORS[0], Vec::new()),
    ];
    let mut path_plot = None;
    for &spacing in &exp.spacings {
        let mut results: [Vec<Flight>; 2] = [Vec::new(), Vec::new()];
        for seed in 0..exp.forests {
            let forest = exp.forest(spacing, seed + 1);
            let m = fly_mppi(exp, &forest, seed)?;
            let d = fly_ddp(exp, &forest)?;
            for (name, f) in [("mppi", &m), ("ddp", &d)] {
                let _ = writeln!(
                    runs,
                    "{name},{spacing},{},{},{},{},{}",
                    seed + 1,
                    outcome_name(f.outcome),
                    f.time,
                    f.min_clearance,
                    f.mean_speed
                );
            }
            if seed == 0 && (spacing - exp.path_spacing).abs() < 1e-9 {
                path_plot = Some((forest.clone(), m.clone(), d.clone()));
            }
            results[0].push(m);
            results[1].push(d);
        }
        for (i, name) in ["mppi", "ddp"].iter().enumerate() {
            let times: Vec<f64> = results[i]
                .iter()
                .filter(|f| f.outcome == Outcome::Through)
                .map(|f| f.time)
                .collect();
            let s = summarize(&times);
            let (lo, hi) = wilson(times.len(), results[i].len());
            let _ = writeln!(
                summary,
                "{name},{spacing},{},{},{lo},{hi},{},{}",
                results[i].len(),
                times.len(),
                s.mean,
                s.ci95
            );
            if let Some(se) = series.get_mut(i) {
                se.2.push((spacing, s.mean, s.ci95));
            }
        }
    }
    let p8 = Chart {
        title: "Fig. 8: time to navigate the forest (successful runs)".into(),
        xlabel: "average trunk spacing [m]".into(),
        ylabel: "time [s]".into(),
        series: series
            .into_iter()
            .map(|(n, c, p)| Series {
                name: n.into(),
                color: c,
                points: p,
                mark: Mark::Points,
            })
            .collect(),
        ..Chart::default()
    };
    write_file(&out.join("fig7-8_runs.csv"), &runs)?;
    write_file(&out.join("fig8_summary.csv"), &summary)?;
    draw(&p8, &out.join("fig8"))?;
    if let Some((forest, m, d)) = path_plot {
        let xy = |f: &Flight| f.path.iter().map(|p| (p.x, p.y, 0.0)).collect::<Vec<_>>();
        let p7 = Chart {
            title: format!("Fig. 7: paths through a {} m forest", exp.path_spacing),
            xlabel: "x [m]".into(),
            ylabel: "y [m]".into(),
            equal_aspect: true,
            circles: forest.trunks.iter().map(|c| (c.x, c.y, c.radius)).collect(),
            series: vec![
                Series {
                    name: format!("MPC-DDP ({})", outcome_name(d.outcome)),
                    color: COLORS[0],
                    points: xy(&d),
                    mark: Mark::Line,
                },
                Series {
                    name: format!("MPPI ({})", outcome_name(m.outcome)),
                    color: COLORS[1],
                    points: xy(&m),
                    mark: Mark::Line,
                },
            ],
            ..Chart::default()
        };
        draw(&p7, &out.join("fig7"))?;
    }
    Ok(summary)
}
