//! Figs. 3-5: MPPI against MPC-DDP on the elliptical track (Sec. VI.B).
//!
//! Both controllers plan with the same Euler model ([`RaceCar`]'s `step`) at 50 Hz, with the
//! same state cost ([`RaceTrackCost`]), the same control cost `1/2 u^T R u`, `R = lambda
//! Sigma_u^-1`, and the same control bounds; the plant is the same model integrated with RK4.
//! The score of a run is the average state cost `q(x_t)` over its control ticks, capped at
//! `cap` (25 in the paper's Fig. 3).

use std::fmt::Write as _;
use std::path::Path;

use mppi_core::{Cost, MppiParams, Weighting};
use mppi_host_gpu::gpu::{Launch, WgslPlant};
use nalgebra::{SMatrix, SVector};

use super::controller::ControllerSettings;
use super::stats::summarize;
use super::{CompareError, draw, write_file};
use crate::costs::racecar::RaceTrackCost;
use crate::ddp::{DdpController, DdpSettings, MpcDdp};
use crate::engine::EngineKind;
use crate::engine::gpu::GpuSupport;
use crate::models::race_lap::RaceCarLap;
use crate::models::racecar::RaceCar;
use crate::plot::chart::{COLORS, color};
use crate::plot::{Chart, Mark, Series};
use crate::sim::{Controller, Monitor, SimError, SimSettings, run_episode};

/// Planning horizon of both controllers: 75 steps = 1.5 s at 50 Hz (the paper: about 2 s from
/// corner entry to exit; a shorter horizon keeps the CPU sweep affordable).
pub const RACE_N: usize = 75;

/// The race-car experiment's settings (`fig3.toml`, `fig4-5.toml`), each with its key in
/// the comparison file ([`mod@super::file`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RaceConfig {
    /// `comparison`: the comparison (`fig3` or `fig4-5`).
    pub kind: String,
    /// `sim.duration`: simulated time per run \[s\].
    pub duration: f64,
    /// `controller.dt`: control period \[s\] (0.02: 50 Hz).
    pub dt: f64,
    /// `sim.substeps`: RK4 substeps of the plant per control period.
    pub plant_substeps: usize,
    /// `controller.lambda`: MPPI temperature `lambda`.
    pub lambda: f64,
    /// `controller.noise_std[0]`: natural noise standard deviation of the steering command \[rad
    /// sqrt(s)\].
    pub sigma_steer: f64,
    /// `controller.noise_std[1]`: natural noise standard deviation of the drive-force command \[N
    /// sqrt(s)\].
    pub sigma_force: f64,
    /// `controller.steer_max`: steering command bound \[rad\].
    pub steer_max: f64,
    /// `controller.force_max`: drive-force command bound \[N\].
    pub force_max: f64,
    /// `sim.initial_state`: initial state `(x, y, psi, v_x, v_y, r, delta, F_x)`.
    pub x0: [f64; 8],
    /// `grid.nu`: exploration factors `nu` of the sweep.
    pub nu: Vec<f64>,
    /// `grid.rollouts`: rollout counts `K` of the sweep.
    pub rollouts: Vec<usize>,
    /// `grid.seeds`: seeded repetitions per `(nu, K)`.
    pub seeds: u64,
    /// `ddp.iterations`: MPC-DDP iterations per control tick.
    pub ddp_iterations: usize,
    /// `output.cap`: cap on a run's average cost (Fig. 3).
    pub cap: f64,
    /// MPPI's settings beyond the paper's (absent: the paper's; [`ControllerSettings`]).
    pub controller: ControllerSettings,
}

impl Default for RaceConfig {
    fn default() -> Self {
        Self {
            kind: "fig3".into(),
            duration: 10.0,
            dt: 0.02,
            plant_substeps: 2,
            lambda: 1e-4,
            sigma_steer: 0.003,
            sigma_force: 0.25,
            steer_max: 0.6,
            force_max: 60.0,
            x0: [0.0, -6.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0],
            nu: vec![50.0, 100.0, 200.0, 300.0],
            rollouts: vec![10, 100, 1000],
            seeds: 3,
            ddp_iterations: 5,
            cap: 25.0,
            controller: ControllerSettings::default(),
        }
    }
}

/// One closed-loop run.
#[derive(Clone, Debug, PartialEq)]
pub struct RaceRun {
    /// States `x_0 .. x_T` at the control ticks.
    pub states: Vec<SVector<f64, 8>>,
    /// Controls applied at each tick.
    pub controls: Vec<SVector<f64, 2>>,
    /// Average state cost `q(x_{t+1})` over the ticks.
    pub avg_cost: f64,
}

impl RaceConfig {
    fn noise_cov(&self) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::from_diagonal(&SVector::<f64, 2>::new(
            self.sigma_steer.powi(2),
            self.sigma_force.powi(2),
        ))
    }
    fn bounds(&self) -> (SVector<f64, 2>, SVector<f64, 2>) {
        let hi = SVector::<f64, 2>::new(self.steer_max, self.force_max);
        (-hi, hi)
    }
    /// `R = lambda Sigma_u^-1`, MPPI's control weight, used by DDP too.
    pub fn control_weight(&self) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::from_diagonal(&SVector::<f64, 2>::new(
            self.lambda / self.sigma_steer.powi(2),
            self.lambda / self.sigma_force.powi(2),
        ))
    }
}

/// The track's state cost `q(x)` on the true car (no crash, no goal: the run lasts `duration`).
struct RaceMonitor(RaceTrackCost<f64>);

impl Monitor<8> for RaceMonitor {
    fn cost(&self, x: &SVector<f64, 8>, _t: f64) -> f64 {
        self.0.running(x, 0)
    }
}

/// One closed-loop run of `controller` ([`run_episode`]). A run whose state blows up or runs
/// away has no average cost (NaN: Fig. 3 counts it at the cap).
fn closed_loop<C>(cfg: &RaceConfig, controller: &mut C) -> Result<RaceRun, CompareError>
where
    C: Controller<8, 2>,
    C::Error: core::fmt::Display,
{
    let settings = SimSettings {
        duration: cfg.duration,
        substeps: cfg.plant_substeps.max(1),
        ..SimSettings::default()
    };
    let monitor = RaceMonitor(RaceTrackCost::default());
    let x0 = SVector::<f64, 8>::from(cfg.x0);
    let car = RaceCar::<f64>::default();
    match run_episode(&car, controller, &monitor, &x0, &settings, |_, _, _| {}) {
        Ok(ep) => Ok(RaceRun {
            avg_cost: ep.running_costs.iter().sum::<f64>() / ep.metrics.steps.max(1) as f64,
            states: ep.states,
            controls: ep.controls,
        }),
        Err(SimError::NonFinite { .. } | SimError::StateGuard { .. }) => Ok(RaceRun {
            states: vec![x0],
            controls: Vec::new(),
            avg_cost: f64::NAN,
        }),
        Err(e) => Err(CompareError::Run(e.to_string())),
    }
}

/// One MPPI run with exploration `nu`, `k` rollouts and noise seed `seed`.
pub fn run_mppi(cfg: &RaceConfig, nu: f64, k: usize, seed: u64) -> Result<RaceRun, CompareError> {
    let (lo, hi) = cfg.bounds();
    let params = MppiParams {
        lambda: cfg.lambda,
        nu,
        dt: cfg.dt,
        rollouts: k,
        noise_cov: cfg.noise_cov(),
        u_min: lo,
        u_max: hi,
        u_init: SVector::zeros(),
        weighting: Weighting::CostToGo,
        temperature: Default::default(),
        control_rate_weight: 0.0,
        noise_correlation: 0.0,
        seed,
    };
    let mut setup = cfg.controller.build::<8, 2, RACE_N>(params)?;
    setup.joint_only("the race car (Figs. 3-5)")?;
    // The scalar engines run `RaceCar` and `RaceTrackCost`, the SIMD CPU and GPU engines the
    // plant both evaluate (`RaceCarLap`, its defaults theirs).
    let plant = match setup.kind() {
        EngineKind::Batch | EngineKind::Gpu => match WgslPlant::new(RaceCarLap::default()) {
            Ok(model) => GpuSupport::Supported {
                model,
                sync: |_, _| false,
                launch: Launch::PerRollout,
            },
            Err(e) => GpuSupport::Missing(e.to_string()),
        },
        _ => GpuSupport::not_built(),
    };
    let mut engine = setup.engine_with(
        RaceCar::<f64>::default(),
        RaceTrackCost::<f64>::default(),
        plant,
    )?;
    closed_loop(cfg, &mut setup.controller(&mut *engine))
}

/// One MPC-DDP run.
pub fn run_ddp(cfg: &RaceConfig) -> Result<RaceRun, CompareError> {
    let (lo, hi) = cfg.bounds();
    let settings = DdpSettings {
        iterations: cfg.ddp_iterations,
        ..DdpSettings::default()
    };
    let mpc = MpcDdp::<8, 2>::new(
        settings,
        cfg.dt,
        RACE_N,
        cfg.control_weight(),
        lo,
        hi,
        SVector::zeros(),
    )
    .map_err(CompareError::from_debug)?;
    closed_loop(
        cfg,
        &mut DdpController {
            mpc,
            model: RaceCar::<f64>::default(),
            cost: RaceTrackCost::<f64>::default(),
        },
    )
}

/// Fig. 3: the `(nu, K)` sweep of MPPI with `seeds` repetitions, and MPC-DDP (deterministic,
/// one run). Writes `fig3_runs.csv`, `fig3_summary.csv` and `fig3.png`/`.svg` into `out`.
pub fn fig3(cfg: &RaceConfig, out: &Path) -> Result<String, CompareError> {
    let ddp = run_ddp(cfg)?;
    let ddp_cost = ddp.avg_cost.min(cfg.cap);
    let mut runs = String::from("controller,nu,rollouts,seed,avg_cost,capped\n");
    let _ = writeln!(runs, "ddp,,,,{},{}", ddp.avg_cost, ddp_cost);
    let mut summary = String::from("controller,nu,rollouts,n,mean_capped,ci95\n");
    let _ = writeln!(summary, "ddp,,,1,{ddp_cost},0");
    let mut plot = Chart {
        title: "Fig. 3: race car, average cost (capped at 25)".into(),
        xlabel: "rollouts K".into(),
        ylabel: "average state cost".into(),
        log_x: true,
        ..Chart::default()
    };
    for (ci, &nu) in cfg.nu.iter().enumerate() {
        let mut pts = Vec::new();
        for &k in &cfg.rollouts {
            let mut capped = Vec::new();
            for seed in 0..cfg.seeds {
                let r = run_mppi(cfg, nu, k, seed)?;
                let c = r.avg_cost.min(cfg.cap);
                let _ = writeln!(runs, "mppi,{nu},{k},{seed},{},{c}", r.avg_cost);
                capped.push(if c.is_finite() { c } else { cfg.cap });
            }
            let s = summarize(&capped);
            let _ = writeln!(summary, "mppi,{nu},{k},{},{},{}", s.n, s.mean, s.ci95);
            pts.push((k as f64, s.mean, s.ci95));
        }
        plot.series.push(Series {
            name: format!("MPPI nu={nu}"),
            color: color(ci),
            points: pts,
            mark: Mark::Points,
        });
    }
    let (k0, k1) = (
        cfg.rollouts.iter().copied().min().unwrap_or(10) as f64,
        cfg.rollouts.iter().copied().max().unwrap_or(1000) as f64,
    );
    plot.series.push(Series {
        name: "MPC-DDP".into(),
        color: crate::plot::Rgb::BLACK,
        points: vec![(k0, ddp_cost, 0.0), (k1, ddp_cost, 0.0)],
        mark: Mark::Line,
    });
    write_file(&out.join("fig3_runs.csv"), &runs)?;
    write_file(&out.join("fig3_summary.csv"), &summary)?;
    draw(&plot, &out.join("fig3"))?;
    Ok(summary)
}

/// Figs. 4-5: one MPPI run (`nu[0]`, `rollouts[0]`, seed 0) and the MPC-DDP run: paths on the
/// track and forward speeds. Writes `fig4-5_traj.csv`, `fig4.png`/`.svg`, `fig5.png`/`.svg`.
pub fn fig4_5(cfg: &RaceConfig, out: &Path) -> Result<String, CompareError> {
    let nu = cfg.nu.first().copied().unwrap_or(300.0);
    let k = cfg.rollouts.first().copied().unwrap_or(1000);
    let mppi = run_mppi(cfg, nu, k, 0)?;
    let ddp = run_ddp(cfg)?;
    let mut csv = String::from("controller,t,x,y,psi,v_x,v_y,r,delta,F_x,u_steer,u_force\n");
    for (name, run) in [("mppi", &mppi), ("ddp", &ddp)] {
        for (i, x) in run.states.iter().enumerate() {
            let u = run.controls.get(i).copied().unwrap_or_else(SVector::zeros);
            let _ = write!(csv, "{name},{}", i as f64 * cfg.dt);
            for v in x.iter().chain(u.iter()) {
                let _ = write!(csv, ",{v}");
            }
            csv.push('\n');
        }
    }
    let ellipse = |scale: f64| Series {
        name: String::new(),
        color: crate::plot::Rgb(0xbb, 0xbb, 0xbb),
        points: (0..=200)
            .map(|i| {
                let a = i as f64 / 200.0 * std::f64::consts::TAU;
                // Level sets (x/13)^2 + (y/6)^2 = scale bound the track band.
                (
                    13.0 * scale.sqrt() * a.cos(),
                    6.0 * scale.sqrt() * a.sin(),
                    0.0,
                )
            })
            .collect(),
        mark: Mark::Line,
    };
    let path = |r: &RaceRun| {
        r.states
            .iter()
            .map(|x| (x[0], x[1], 0.0))
            .collect::<Vec<_>>()
    };
    let mut track = vec![ellipse(0.9), ellipse(1.1)];
    track[0].name = "d = 0.1 band".into();
    let mut p4 = Chart {
        title: format!("Fig. 4: paths (MPPI nu={nu}, K={k}; DDP)"),
        xlabel: "x [m]".into(),
        ylabel: "y [m]".into(),
        equal_aspect: true,
        series: track,
        ..Chart::default()
    };
    p4.series.push(Series {
        name: "MPC-DDP".into(),
        color: COLORS[0],
        points: path(&ddp),
        mark: Mark::Line,
    });
    p4.series.push(Series {
        name: "MPPI".into(),
        color: COLORS[1],
        points: path(&mppi),
        mark: Mark::Line,
    });
    let speed = |r: &RaceRun| {
        r.states
            .iter()
            .enumerate()
            .map(|(i, x)| (i as f64 * cfg.dt, x[3], 0.0))
            .collect::<Vec<_>>()
    };
    let p5 = Chart {
        title: "Fig. 5: forward speed v_x".into(),
        xlabel: "t [s]".into(),
        ylabel: "v_x [m/s]".into(),
        series: vec![
            Series {
                name: "MPC-DDP".into(),
                color: COLORS[0],
                points: speed(&ddp),
                mark: Mark::Line,
            },
            Series {
                name: "MPPI".into(),
                color: COLORS[1],
                points: speed(&mppi),
                mark: Mark::Line,
            },
        ],
        ..Chart::default()
    };
    write_file(&out.join("fig4-5_traj.csv"), &csv)?;
    draw(&p4, &out.join("fig4"))?;
    draw(&p5, &out.join("fig5"))?;
    let stats = |r: &RaceRun| {
        let v: Vec<f64> = r.states.iter().map(|x| x[3]).collect();
        let vmin = v.iter().copied().fold(f64::INFINITY, f64::min);
        let slip = r
            .states
            .iter()
            .map(|x| (x[4] / x[3].max(0.5)).atan().abs())
            .fold(0.0, f64::max);
        (summarize(&v).mean, vmin, slip)
    };
    let (mv, mn, ms) = stats(&mppi);
    let (dv, dn, ds) = stats(&ddp);
    Ok(format!(
        "controller,avg_cost,mean_vx,min_vx,max_sideslip_rad\nmppi,{},{mv},{mn},{ms}\nddp,{},{dv},{dn},{ds}\n",
        mppi.avg_cost, ddp.avg_cost
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The race car's MPPI run on the SIMD CPU engine (the plant, `f32` lanes) against the
    /// threaded `f64` engine (the scalar model and cost): every command of the first five
    /// ticks within 0.1% of its channel's sampling standard deviation.
    #[test]
    fn the_race_car_runs_on_the_simd_engine_as_on_the_cpu_engine() {
        let file = |engine: &str| -> RaceConfig {
            let text =
                format!("comparison = \"fig3\"\nengine = \"{engine}\"\n[sim]\nduration = 0.1\n");
            match crate::compare::ComparisonFile::parse(&text)
                .unwrap()
                .settings
            {
                crate::compare::Comparison::Race(c) => c,
                other => panic!("{other:?}"),
            }
        };
        let (cpu, simd) = (file("cpu"), file("batch"));
        let a = run_mppi(&cpu, 10.0, 256, 3).unwrap();
        let b = run_mppi(&simd, 10.0, 256, 3).unwrap();
        assert_eq!((a.controls.len(), b.controls.len()), (5, 5));
        let tol = [cpu.sigma_steer, cpu.sigma_force].map(|s| 1e-3 * s);
        let mut worst = [0.0f64; 2];
        for (u, v) in a.controls.iter().zip(&b.controls) {
            for c in 0..2 {
                let d = (u[c] - v[c]).abs();
                worst[c] = worst[c].max(d);
                assert!(d <= tol[c], "channel {c}: {} vs {}", u[c], v[c]);
            }
        }
        eprintln!("race car, first 5 ticks: worst |u_simd - u_cpu| {worst:?} (tolerance {tol:?})");
        assert!(a.avg_cost.is_finite() && b.avg_cost.is_finite());
    }
}
