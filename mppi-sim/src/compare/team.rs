//! Figs. 9-10: teams of 3 and 9 quadrotors through a forest with static trunks and with trunks
//! moving at 3 m/s (Sec. VI.D). MPPI only: the paper compares no DDP here.
//!
//! The team is one system ([`Team`], 48 or 144 states) with the coupled [`TeamForestCost`];
//! each vehicle flies to its own formation slot beyond the forest. A run succeeds when every
//! vehicle passes the far edge with no crash (trunk, ground or another vehicle) within the time
//! limit. The success rate over seeded runs (forest seed = noise seed) is reported with its
//! Wilson 95% interval, against the number of rollouts.

use std::fmt::Write as _;
use std::path::Path;

use mppi_core::{MppiParams, Weighting};
use nalgebra::{SMatrix, SVector, Vector3};
use serde::Deserialize;

use super::controller::{ControllerSettings, MppiSetup, Weights};
use super::stats::wilson;
use super::team_runs::{RUNS_FILE, RunRow, runs_csv};
use super::{CompareError, draw, write_file};
use crate::costs::quadrotor::ForestScene;
use crate::costs::team::TeamForestCost;
use crate::engine::batch::GroupAdapter;
use crate::engine::gpu::GpuSupport;
use crate::engine::gpu::forest::{gpu_team, sync_team, sync_team_flight, team_flight, team_launch};
use crate::engine::gpu::groups::GpuGroupAdapter;
use crate::engine::groups::ScalarGroupAdapter;
use crate::engine::{BoxedEngine, EngineError, EngineKind};
use crate::env::forest::{Forest, ForestConfig, OwnedGrid};
use crate::experiment::Shard;
use crate::experiment::hash::fnv1a64;
use crate::models::quadrotor::{QUAD_NU, QUAD_NX, Quadrotor};
use crate::models::team::Team;
use crate::models::team_flight::formation_slot;
use crate::plot::chart::color;
use crate::plot::{Chart, Mark, Series};
use crate::sim::{Monitor, SimError, SimSettings, run_episode};
use mppi_host_gpu::select::{DeviceChoice, Selection, select_engine};

/// The team's host cost.
type HostCost<const M: usize, const NX: usize> = TeamForestCost<f64, OwnedGrid<f64>, M, NX>;

/// The engine of the joint weights. The SIMD CPU and GPU engines run the team as a plant
/// ([`TeamFlight`](crate::models::team_flight::TeamFlight), per vehicle on the GPU when the
/// noise allows), the scalar ones the team and cost.
fn joint_engine<'a, const M: usize, const NX: usize, const NU: usize>(
    setup: &MppiSetup<NX, NU, TEAM_N>,
    team: Team<f64, M, NX, NU>,
    quad: &Quadrotor<f64>,
    cost: HostCost<M, NX>,
) -> Result<BoxedEngine<'a, HostCost<M, NX>, NX, NU, TEAM_N>, CompareError> {
    let plant = match setup.kind() {
        EngineKind::Batch | EngineKind::Gpu => match gpu_team::<_, M, NX, NU>(quad, &cost) {
            Ok(model) => GpuSupport::Supported {
                model,
                sync: sync_team::<OwnedGrid<f64>, M, NX, NU>,
                launch: team_launch(setup.params()),
            },
            Err(gap) => GpuSupport::Missing(gap),
        },
        _ => GpuSupport::not_built(),
    };
    setup.engine_with(team, cost, plant)
}

/// The engine of the weights per vehicle: the team plant
/// ([`TeamFlight`](crate::models::team_flight::TeamFlight)) on the SIMD CPU engine
/// ([`GroupAdapter`]), on the GPU's per-vehicle launch ([`GpuGroupAdapter`]) or, in `f64`, on
/// the reference and threaded engines ([`ScalarGroupAdapter`]).
fn per_vehicle_engine<'a, const M: usize, const NX: usize, const NU: usize>(
    setup: &MppiSetup<NX, NU, TEAM_N>,
    quad: &Quadrotor<f64>,
    cost: HostCost<M, NX>,
) -> Result<BoxedEngine<'a, HostCost<M, NX>, NX, NU, TEAM_N>, CompareError> {
    let named = |e: EngineError| CompareError::Run(format!("controller.weights: {e}"));
    if setup.kind() == EngineKind::Gpu {
        let model = gpu_team::<_, M, NX, NU>(quad, &cost).map_err(CompareError::Run)?;
        let selection = select_engine(DeviceChoice::Gpu)
            .map_err(|e| CompareError::Run(format!("controller.engine = \"gpu\": {e}")))?;
        let Selection::Gpu(ctx) = &selection else {
            return Err(CompareError::Run(
                "controller.engine = \"gpu\": no GPU was selected".into(),
            ));
        };
        let adapter = GpuGroupAdapter::<_, _, NX, NU, TEAM_N, M, QUAD_NU>::new(
            ctx,
            model,
            cost,
            sync_team::<OwnedGrid<f64>, M, NX, NU>,
            setup.params(),
        )
        .map_err(named)?;
        return Ok(Box::new(adapter));
    }
    let flight = team_flight::<_, M, NX, NU>(quad, &cost).map_err(CompareError::Run)?;
    let sync = sync_team_flight::<OwnedGrid<f64>, M, NX, NU>;
    Ok(match setup.kind() {
        EngineKind::Batch => Box::new(
            GroupAdapter::<_, _, NX, NU, TEAM_N, M, QUAD_NX, QUAD_NU>::new(
                flight,
                cost,
                sync,
                setup.params(),
            )
            .map_err(named)?,
        ),
        kind => Box::new(
            ScalarGroupAdapter::<_, _, NX, NU, TEAM_N, M, QUAD_NX, QUAD_NU>::new(
                flight,
                cost,
                sync,
                setup.params(),
                kind != EngineKind::Reference,
            )
            .map_err(named)?,
        ),
    })
}

/// Planning horizon: 50 steps = 1 s at 50 Hz.
pub const TEAM_N: usize = 50;

/// The team experiment's settings (`fig9-10.toml`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TeamExperiment {
    /// Experiment kind (`fig9-10`).
    pub kind: String,
    /// Team sizes to run (3 and/or 9).
    pub teams: Vec<usize>,
    /// Rollout counts.
    pub rollouts: Vec<usize>,
    /// Trunk speeds \[m/s\] (0: static; the paper: 3).
    pub speeds: Vec<f64>,
    /// Seeded runs per point.
    pub seeds: u64,
    /// Average trunk spacing \[m\].
    pub spacing: f64,
    /// Forest length along `x` \[m\].
    pub length: f64,
    /// Time limit per run \[s\].
    pub time_limit: f64,
    /// Control period \[s\].
    pub dt: f64,
    /// RK4 substeps of the plant.
    pub plant_substeps: usize,
    /// Exploration factor.
    pub nu: f64,
    /// Temperature.
    pub lambda: f64,
    /// Natural rotor-command noise \[rpm sqrt(s)\].
    pub sigma_rpm: f64,
    /// Largest rotor command \[rpm\].
    pub rpm_max: f64,
    /// The collective part of each vehicle's rotor noise: `Sigma_v = sigma^2 (I + c 1 1^T)` for
    /// its four rotors (0: independent rotors, the paper's); vehicles stay independent.
    pub collective: f64,
    /// Whether to write every flight's paths (`fig9-10_paths.csv`: each vehicle's position at
    /// each tick); they change no result, so the settings hash leaves them out.
    pub paths: bool,
    /// MPPI's settings beyond the paper's (`[controller]`; absent: the paper's).
    pub controller: ControllerSettings,
}

impl Default for TeamExperiment {
    fn default() -> Self {
        Self {
            kind: "fig9-10".into(),
            teams: vec![3, 9],
            rollouts: vec![100, 300, 1000],
            speeds: vec![0.0, 3.0],
            seeds: 4,
            spacing: 5.0,
            length: 30.0,
            time_limit: 15.0,
            dt: 0.02,
            plant_substeps: 4,
            nu: 1.0,
            lambda: 0.1,
            sigma_rpm: 20.0,
            rpm_max: 6000.0,
            collective: 0.0,
            paths: false,
            controller: ControllerSettings::default(),
        }
    }
}

/// One team flight.
#[derive(Clone, Debug, PartialEq)]
pub struct TeamFlight {
    /// Every vehicle's positions at the ticks.
    pub paths: Vec<Vec<Vector3<f64>>>,
    /// Whether every vehicle got through uncrashed.
    pub success: bool,
    /// End time \[s\].
    pub time: f64,
    /// How it ended: `through`, `trunk`, `ground`, `collision`, `diverged` or `timed_out`.
    pub reason: &'static str,
    /// The vehicle that crashed (for a collision, the first of the pair), if one did.
    pub vehicle: Option<usize>,
    /// The lowest altitude any vehicle reached at a tick \[m\] (none for a diverged flight,
    /// whose paths are not kept).
    pub min_altitude: Option<f64>,
}

impl TeamExperiment {
    fn forest(&self, speed: f64, seed: u64) -> Forest {
        let base = ForestConfig::default();
        let mut area = base.area;
        area.x_max = area.x_min + self.length;
        Forest::generate(ForestConfig {
            spacing: self.spacing,
            area,
            speed,
            seed,
            keep_clear: 2.5,
            goal: [area.x_max + 4.0, 0.0, base.goal[2]],
            ..base
        })
    }
}

/// What the closed loop watches in a team flight: a crash (two vehicles colliding, any vehicle
/// in a trunk or on the ground) and every vehicle past the far edge; its cost is the team's.
struct TeamMonitor<const M: usize, const NX: usize, const NU: usize> {
    team: Team<f64, M, NX, NU>,
    cost: TeamForestCost<f64, OwnedGrid<f64>, M, NX>,
    x_max: f64,
}

impl<const M: usize, const NX: usize, const NU: usize> TeamMonitor<M, NX, NU> {
    fn positions(&self, x: &SVector<f64, NX>) -> [Vector3<f64>; M] {
        core::array::from_fn(|i| {
            let v = self.team.vehicle(x, i);
            Vector3::new(v[0], v[1], v[2])
        })
    }

    /// Why the team crashed at `x` (time `t`), if it did: `ground`, `trunk` or `collision`, and
    /// the first vehicle found so (for a collision, the first of the pair).
    fn crash(&self, x: &SVector<f64, NX>, t: f64) -> Option<(&'static str, usize)> {
        let p = self.positions(x);
        let scene = &self.cost.scene;
        if let Some(i) = p.iter().position(|p| p.z <= scene.ground_height) {
            return Some(("ground", i));
        }
        if let Some(i) = p.iter().position(|p| scene.crashed(p, t)) {
            return Some(("trunk", i));
        }
        self.cost.colliding_vehicle(x).map(|i| ("collision", i))
    }
}

impl<const M: usize, const NX: usize, const NU: usize> Monitor<NX> for TeamMonitor<M, NX, NU> {
    fn cost(&self, x: &SVector<f64, NX>, t: f64) -> f64 {
        self.cost.running_at(x, t)
    }
    fn crashed(&self, x: &SVector<f64, NX>, t: f64) -> bool {
        self.crash(x, t).is_some()
    }
    fn reached(&self, x: &SVector<f64, NX>, _t: f64) -> bool {
        self.positions(x).iter().all(|p| p.x >= self.x_max)
    }
}

/// One flight of an `M`-vehicle team (`NX = 16 M`, `NU = 4 M`) through the one closed loop
/// ([`run_episode`]). The controller commands each rotor's deviation from hover
/// ([`Quadrotor::hover_relative`]).
/// A flight whose state blows up ends `diverged` where it was found (its paths are not kept).
pub fn fly_team<const M: usize, const NX: usize, const NU: usize>(
    exp: &TeamExperiment,
    rollouts: usize,
    speed: f64,
    seed: u64,
) -> Result<TeamFlight, CompareError> {
    let quad = Quadrotor::<f64>::default().hover_relative();
    let team = Team::<f64, M, NX, NU>::new(quad).map_err(CompareError::from_debug)?;
    let forest = exp.forest(speed, seed + 1);
    let grid = forest.grid::<f64>(0.0).map_err(CompareError::from_debug)?;
    let (s, g) = (forest.config.start, forest.config.goal);
    let starts: [SVector<f64, QUAD_NX>; M] = core::array::from_fn(|i| {
        let (dx, dy) = formation_slot(i, M);
        quad.hover_state(s[0] + dx, s[1] + dy, s[2])
    });
    let goals: [Vector3<f64>; M] = core::array::from_fn(|i| {
        let (dx, dy) = formation_slot(i, M);
        Vector3::new(g[0] + dx, g[1] + dy, g[2])
    });
    // The rotors' absolute speeds stay in `[0, rpm_max]`.
    let hover = SVector::<f64, NU>::repeat(quad.hover_rpm());
    // Block-diagonal: each vehicle's four rotors share a collective component.
    let noise_cov = SMatrix::<f64, NU, NU>::from_fn(|r, c| {
        let same_vehicle = r / 4 == c / 4;
        let v = if r == c { 1.0 } else { 0.0 } + if same_vehicle { exp.collective } else { 0.0 };
        v * exp.sigma_rpm.powi(2)
    });
    let params = MppiParams {
        lambda: exp.lambda,
        nu: exp.nu,
        dt: exp.dt,
        rollouts,
        noise_cov,
        u_min: -hover,
        u_max: SVector::repeat(exp.rpm_max) - hover,
        u_init: SVector::zeros(),
        weighting: Weighting::CostToGo,
        temperature: Default::default(),
        control_rate_weight: 0.0,
        noise_correlation: 0.0,
        seed,
    };
    let mut setup = exp.controller.build::<NX, NU, TEAM_N>(params)?;
    let mut scene = ForestScene::new(grid.clone());
    scene.dt = exp.dt;
    let cost =
        TeamForestCost::<f64, _, M, NX>::new(scene, goals).map_err(CompareError::from_debug)?;
    // The monitor's copy stays bucketed at time 0: the nearest-trunk search is exact at any
    // time (it widens by the trunks' drift), so it sees what the rollouts' re-bucketed copy sees.
    let monitor = TeamMonitor {
        team,
        cost: cost.clone(),
        x_max: forest.config.area.x_max,
    };
    // Either way the host's cost is what the hook dates.
    let mut engine = if setup.weights() == Weights::PerVehicle {
        per_vehicle_engine::<M, NX, NU>(&setup, &quad, cost)?
    } else {
        joint_engine::<M, NX, NU>(&setup, team, &quad, cost)?
    };
    let mut controller = setup.controller(&mut *engine);
    let x0 = team.stack(&starts);
    let settings = SimSettings {
        duration: exp.time_limit,
        substeps: exp.plant_substeps.max(1),
        stop_at_goal: true,
        ..SimSettings::default()
    };
    let moving = forest.is_moving();
    let mut rebuilt = Ok(());
    let episode = run_episode(
        &team,
        &mut controller,
        &monitor,
        &x0,
        &settings,
        |c, t, _| {
            let scene = &mut c.engine.cost_mut().scene;
            scene.start_time = t;
            if moving && rebuilt.is_ok() {
                rebuilt = scene.grid.rebuild(t);
            }
        },
    );
    rebuilt.map_err(CompareError::from_debug)?;
    let ep = match episode {
        Ok(ep) => ep,
        Err(SimError::NonFinite { time, .. } | SimError::StateGuard { time, .. }) => {
            return Ok(TeamFlight {
                paths: starts
                    .iter()
                    .map(|v| vec![Vector3::new(v[0], v[1], v[2])])
                    .collect(),
                success: false,
                time,
                reason: "diverged",
                vehicle: None,
                min_altitude: None,
            });
        }
        Err(e) => return Err(CompareError::Run(e.to_string())),
    };
    let m = &ep.metrics;
    let end = ep.times.last().copied().unwrap_or(0.0);
    let (reason, vehicle, time) = match (m.crashed, m.time_to_goal) {
        (true, _) => {
            let last = ep.states.last().copied().unwrap_or(x0);
            // The monitor stopped the run on this state at this time, so `crash` finds what it
            // found; the `trunk` with no vehicle is never reached.
            let (reason, vehicle) = monitor
                .crash(&last, end)
                .map_or(("trunk", None), |(r, v)| (r, Some(v)));
            (reason, vehicle, end)
        }
        (false, Some(t)) => ("through", None, t),
        (false, None) => ("timed_out", None, exp.time_limit),
    };
    let paths: Vec<Vec<Vector3<f64>>> = (0..M)
        .map(|i| {
            ep.states
                .iter()
                .map(|x| {
                    let v = team.vehicle(x, i);
                    Vector3::new(v[0], v[1], v[2])
                })
                .collect()
        })
        .collect();
    let min_altitude = paths.iter().flatten().map(|p| p.z).reduce(f64::min);
    Ok(TeamFlight {
        paths,
        success: reason == "through",
        time,
        reason,
        vehicle,
        min_altitude,
    })
}

fn fly_team_of_size(
    exp: &TeamExperiment,
    m: usize,
    k: usize,
    speed: f64,
    seed: u64,
) -> Result<TeamFlight, CompareError> {
    match m {
        1 => fly_team::<1, 16, 4>(exp, k, speed, seed),
        3 => fly_team::<3, 48, 12>(exp, k, speed, seed),
        9 => fly_team::<9, 144, 36>(exp, k, speed, seed),
        other => Err(CompareError::Run(format!(
            "team size {other} not built (1, 3 or 9)"
        ))),
    }
}

/// One flight of the Figs. 9-10 grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightKey {
    /// Vehicles in the team.
    pub team: usize,
    /// Trunk speed \[m/s\].
    pub speed: f64,
    /// Rollouts `K`.
    pub rollouts: usize,
    /// Forest and noise seed.
    pub seed: u64,
}

impl core::fmt::Display for FlightKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "team = {}, speed = {}, K = {}, seed = {}",
            self.team, self.speed, self.rollouts, self.seed
        )
    }
}

impl TeamExperiment {
    /// Every flight of the grid in the order it is flown: team, then trunk speed, then `K`,
    /// then seed. Flight `j` is shard `j % n + 1`'s ([`team_runs`](super::team_runs)).
    pub fn flights(&self) -> Vec<FlightKey> {
        let mut v = Vec::new();
        for &team in &self.teams {
            for &speed in &self.speeds {
                for &rollouts in &self.rollouts {
                    for seed in 0..self.seeds {
                        v.push(FlightKey {
                            team,
                            speed,
                            rollouts,
                            seed,
                        });
                    }
                }
            }
        }
        v
    }

    /// The flight whose paths Fig. 9 draws: the largest team at the largest `K` in the first
    /// static forest (none when the grid has no static forest).
    pub fn shown_flight(&self) -> Option<FlightKey> {
        let key = FlightKey {
            team: self.teams.iter().copied().max()?,
            speed: 0.0,
            rollouts: self.rollouts.iter().copied().max()?,
            seed: 0,
        };
        (self.speeds.contains(&0.0) && self.seeds > 0).then_some(key)
    }

    /// 16 hex digits of FNV-1a over the settings a flight's result depends on: every field but
    /// the grid (`teams`, `rollouts`, `speeds`, `seeds`), the controller and its engine included.
    pub fn settings_hash(&self) -> String {
        let settings = Self {
            teams: Vec::new(),
            rollouts: Vec::new(),
            speeds: Vec::new(),
            seeds: 0,
            paths: false,
            ..self.clone()
        };
        let text = format!("mppi-sim fig9-10 v1 {settings:?}");
        format!("{:016x}", fnv1a64(text.as_bytes()))
    }
}

/// Figs. 9-10: success rate against rollouts for each team size and trunk speed. Writes
/// `fig9-10_runs.csv`, `fig10_summary.csv`, `fig10.png`/`.svg` and `fig9.png`/`.svg` (the largest
/// team's paths in the first static forest at the largest `K`).
pub fn fig9_10(exp: &TeamExperiment, out: &Path) -> Result<String, CompareError> {
    fig9_10_part(exp, out, None)
}

/// [`fig9_10`], or with `shard` only that shard's flights: their `fig9-10_runs.csv`, and Fig. 9
/// when its flight is the shard's; the summary and Fig. 10 come from
/// [`merge`](super::team_runs::merge). Returns the summary CSV, or for a shard a line saying
/// what it flew.
pub fn fig9_10_part(
    exp: &TeamExperiment,
    out: &Path,
    shard: Option<Shard>,
) -> Result<String, CompareError> {
    let hash = exp.settings_hash();
    let shown = exp.shown_flight();
    let flights = exp.flights();
    let mut rows = Vec::new();
    let mut paths = String::from(PATHS_HEADER);
    for (j, &key) in flights.iter().enumerate() {
        if shard.is_some_and(|s| !s.owns(j)) {
            continue;
        }
        let f = fly_team_of_size(exp, key.team, key.rollouts, key.speed, key.seed)?;
        rows.push(RunRow {
            key,
            success: f.success,
            time: f.time,
            end: f.reason.to_string(),
            vehicle: f.vehicle,
            min_altitude: f.min_altitude,
            hash: hash.clone(),
        });
        if exp.paths {
            push_paths(&mut paths, &key, &f, exp.dt);
        }
        if Some(key) == shown {
            draw_fig9(exp, &key, &f, out)?;
        }
    }
    write_file(&out.join(RUNS_FILE), &runs_csv(&rows))?;
    if exp.paths {
        write_file(&out.join(PATHS_FILE), &paths)?;
    }
    match shard {
        None => summarize(exp, &rows, out),
        Some(s) => Ok(format!(
            "shard {s}: {} of the grid's {} flights into {}\n",
            rows.len(),
            flights.len(),
            out.display()
        )),
    }
}

/// The paths file's name, written when [`TeamExperiment::paths`] is set.
pub const PATHS_FILE: &str = "fig9-10_paths.csv";
const PATHS_HEADER: &str = "team,speed,rollouts,seed,vehicle,t,x,y,z\n";

/// Appends flight `k`'s paths, one row per vehicle and tick (tick `i` at `t = i dt`).
fn push_paths(s: &mut String, k: &FlightKey, f: &TeamFlight, dt: f64) {
    for (v, path) in f.paths.iter().enumerate() {
        for (i, p) in path.iter().enumerate() {
            let t = i as f64 * dt;
            let _ = writeln!(
                s,
                "{},{},{},{},{v},{t},{},{},{}",
                k.team, k.speed, k.rollouts, k.seed, p.x, p.y, p.z
            );
        }
    }
}

/// The ways a flight ends short of `through`, counted in the summary's columns.
const ENDS: [&str; 5] = ["trunk", "ground", "collision", "timed_out", "diverged"];

/// Writes `fig10_summary.csv` and Fig. 10 from `rows`, for every point of the grid whose seeds
/// are all there; returns the summary CSV.
pub fn summarize(
    exp: &TeamExperiment,
    rows: &[RunRow],
    out: &Path,
) -> Result<String, CompareError> {
    let mut summary = format!(
        "team,speed,rollouts,n,successes,rate,low95,high95,{}\n",
        ENDS.join(",")
    );
    let mut plot = Chart {
        title: "Fig. 10: team success rate".into(),
        xlabel: "rollouts K".into(),
        ylabel: "success rate".into(),
        log_x: true,
        y_range: Some((-0.05, 1.05)),
        ..Chart::default()
    };
    for (mi, &m) in exp.teams.iter().enumerate() {
        for (si, &speed) in exp.speeds.iter().enumerate() {
            let mut pts = Vec::new();
            for &k in &exp.rollouts {
                let point: Vec<&RunRow> = rows
                    .iter()
                    .filter(|r| r.key.team == m && r.key.speed == speed && r.key.rollouts == k)
                    .collect();
                let n = exp.seeds as usize;
                if point.len() != n {
                    continue;
                }
                let ok = point.iter().filter(|r| r.success).count();
                let (lo, hi) = wilson(ok, n);
                let rate = ok as f64 / n.max(1) as f64;
                let ends = ENDS.map(|e| point.iter().filter(|r| r.end == e).count().to_string());
                let _ = writeln!(
                    summary,
                    "{m},{speed},{k},{n},{ok},{rate},{lo},{hi},{}",
                    ends.join(",")
                );
                // Error bar: the wider side of the Wilson interval.
                pts.push((k as f64, rate, (hi - rate).max(rate - lo)));
            }
            plot.series.push(Series {
                name: format!("{m} quads, {speed} m/s"),
                color: color(2 * mi + si),
                points: pts,
                mark: Mark::Points,
            });
        }
    }
    write_file(&out.join("fig10_summary.csv"), &summary)?;
    draw(&plot, &out.join("fig10"))?;
    Ok(summary)
}

/// Fig. 9: the paths of flight `key` among the trunks of its forest at time 0.
fn draw_fig9(
    exp: &TeamExperiment,
    key: &FlightKey,
    f: &TeamFlight,
    out: &Path,
) -> Result<(), CompareError> {
    let forest = exp.forest(key.speed, key.seed + 1);
    let p9 = Chart {
        title: format!(
            "Fig. 9: {} quadrotors, K = {} ({})",
            key.team,
            key.rollouts,
            if f.success { "success" } else { "failure" }
        ),
        xlabel: "x [m]".into(),
        ylabel: "y [m]".into(),
        equal_aspect: true,
        circles: forest.trunks.iter().map(|c| (c.x, c.y, c.radius)).collect(),
        series: f
            .paths
            .iter()
            .enumerate()
            .map(|(i, p)| Series {
                name: format!("quad {i}"),
                color: color(i),
                points: p.iter().map(|q| (q.x, q.y, 0.0)).collect(),
                mark: Mark::Line,
            })
            .collect(),
        ..Chart::default()
    };
    draw(&p9, &out.join("fig9"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4;

    #[test]
    fn hovering_team_stays_put_under_the_plant() {
        let quad = Quadrotor::<f64>::default();
        let team = Team::<f64, 3, 48, 12>::new(quad).unwrap();
        let starts: [SVector<f64, QUAD_NX>; 3] = core::array::from_fn(|i| {
            quad.hover_state(-3.0 + formation_slot(i, 3).0, formation_slot(i, 3).1, 2.0)
        });
        let mut x = team.stack(&starts);
        let u = team.hover_control();
        for tick in 0..50 {
            x = rk4(&team, &x, &u, tick as f64 * 0.02, 0.02, 4);
        }
        for i in 0..3 {
            let v = team.vehicle(&x, i);
            assert!((v[2] - 2.0).abs() < 1e-6, "quad {i} at z = {}", v[2]);
        }
    }
}

#[cfg(test)]
mod more_tests {
    use super::*;
    use mppi_core::Dynamics;

    /// `paths = true` writes every vehicle's position at every tick of every flight, the same
    /// positions the flight ended at, and leaves the runs and the settings hash as they were.
    #[test]
    fn the_paths_file_holds_every_vehicle_at_every_tick_and_changes_no_result() {
        let exp = TeamExperiment {
            teams: vec![3],
            rollouts: vec![5],
            speeds: vec![3.0],
            seeds: 2,
            time_limit: 0.1,
            ..TeamExperiment::default()
        };
        let with = TeamExperiment {
            paths: true,
            ..exp.clone()
        };
        assert_eq!(with.settings_hash(), exp.settings_hash());
        let dir = std::env::temp_dir().join(format!("mppi-team-paths-{}", std::process::id()));
        let (a, b) = (dir.join("without"), dir.join("with"));
        fig9_10(&exp, &a).unwrap();
        fig9_10(&with, &b).unwrap();
        assert!(!a.join(PATHS_FILE).exists());
        let runs = |d: &Path| std::fs::read_to_string(d.join(RUNS_FILE)).unwrap();
        assert_eq!(runs(&a), runs(&b));
        let text = std::fs::read_to_string(b.join(PATHS_FILE)).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(PATHS_HEADER.trim_end()));
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        for seed in 0..2u64 {
            let f = fly_team::<3, 48, 12>(&exp, 5, 3.0, seed).unwrap();
            let mine: Vec<&Vec<f64>> = rows.iter().filter(|r| r[3] == seed as f64).collect();
            assert_eq!(mine.len(), 3 * f.paths[0].len(), "seed {seed}");
            for (v, path) in f.paths.iter().enumerate() {
                let of_v: Vec<_> = mine.iter().filter(|r| r[4] == v as f64).collect();
                assert_eq!(of_v.len(), path.len());
                for (i, (r, p)) in of_v.iter().zip(path).enumerate() {
                    assert!((r[5] - i as f64 * exp.dt).abs() < 1e-12);
                    assert_eq!([r[6], r[7], r[8]], [p.x, p.y, p.z]);
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Weights per vehicle fly on the reference and threaded engines: the same flight bit for
    /// bit within one chunk of rollouts (the threaded engine's update is the core's there),
    /// and not the joint weights' flight.
    #[test]
    fn per_vehicle_weights_fly_the_same_on_the_reference_and_threaded_engines() {
        let exp = |engine: &str, weights: &str| TeamExperiment {
            teams: vec![3],
            rollouts: vec![24],
            speeds: vec![3.0],
            seeds: 1,
            time_limit: 0.2,
            controller: toml::from_str(&format!(
                "engine = \"{engine}\"\nweights = \"{weights}\"\ness_fraction = 0.1"
            ))
            .unwrap(),
            ..TeamExperiment::default()
        };
        let fly = |engine: &str, weights: &str| {
            fly_team::<3, 48, 12>(&exp(engine, weights), 24, 3.0, 1).unwrap()
        };
        let reference = fly("reference", "per-vehicle");
        let threaded = fly("cpu", "per-vehicle");
        assert_eq!(reference.paths, threaded.paths);
        assert!(
            reference.paths[0].len() > 5,
            "{} ticks",
            reference.paths[0].len()
        );
        let joint = fly("reference", "joint");
        assert_ne!(reference.paths, joint.paths);
    }

    /// The monitor tells a crash on the ground from one in a trunk and from a collision, and
    /// names the vehicle (the first found; for a collision, the first of the pair).
    #[test]
    fn the_monitor_names_how_and_which_vehicle_crashed() {
        let exp = TeamExperiment::default();
        let forest = exp.forest(0.0, 1);
        let trunk = forest.trunks[forest.trunks.len() / 2];
        let scene = ForestScene::new(forest.grid::<f64>(0.0).unwrap());
        let quad = Quadrotor::<f64>::default();
        let clear: [Vector3<f64>; 3] =
            core::array::from_fn(|i| Vector3::new(-20.0, 3.0 * i as f64, 2.0));
        let cost = TeamForestCost::<f64, _, 3, 48>::new(scene, clear).unwrap();
        let monitor = TeamMonitor {
            team: Team::<f64, 3, 48, 12>::new(quad).unwrap(),
            cost,
            x_max: forest.config.area.x_max,
        };
        let state = |p: [Vector3<f64>; 3]| {
            let s: [SVector<f64, QUAD_NX>; 3] =
                core::array::from_fn(|i| quad.hover_state(p[i].x, p[i].y, p[i].z));
            monitor.team.stack(&s)
        };
        assert_eq!(monitor.crash(&state(clear), 0.0), None);
        let mut low = clear;
        low[2].z = -0.01;
        assert_eq!(monitor.crash(&state(low), 0.0), Some(("ground", 2)));
        let mut struck = clear;
        struck[1] = Vector3::new(trunk.x, trunk.y, 2.0);
        assert_eq!(monitor.crash(&state(struck), 0.0), Some(("trunk", 1)));
        // A vehicle on the ground is reported before another in a trunk.
        let mut both = struck;
        both[2].z = -0.01;
        assert_eq!(monitor.crash(&state(both), 0.0), Some(("ground", 2)));
        let mut close = clear;
        close[2] = close[1] + Vector3::new(0.01, 0.0, 0.0);
        assert_eq!(monitor.crash(&state(close), 0.0), Some(("collision", 1)));
        assert!(monitor.crashed(&state(close), 0.0));
        assert!(!monitor.crashed(&state(clear), 0.0));
    }

    #[test]
    fn each_vehicle_responds_to_its_own_rotors_only() {
        let quad = Quadrotor::<f64>::default();
        let team = Team::<f64, 3, 48, 12>::new(quad).unwrap();
        let starts: [SVector<f64, QUAD_NX>; 3] =
            core::array::from_fn(|i| quad.hover_state(0.0, 2.0 * i as f64, 2.0));
        let x = team.stack(&starts);
        let mut u = team.hover_control();
        u[5] += 200.0;
        u[7] -= 200.0;
        let mut y = x;
        for k in 0..25 {
            y = team.step(&y, &u, k as f64 * 0.02, 0.02);
        }
        let single = {
            let mut s = starts[1];
            let mut us = quad.hover_control();
            us[1] += 200.0;
            us[3] -= 200.0;
            for k in 0..25 {
                s = quad.step(&s, &us, k as f64 * 0.02, 0.02);
            }
            s
        };
        let v1 = team.vehicle(&y, 1);
        assert!((v1 - single).amax() < 1e-9, "{v1} vs {single}");
        assert!((team.vehicle(&y, 0) - starts[0]).amax() < 1e-9);
        assert!((team.vehicle(&y, 2) - starts[2]).amax() < 1e-9);
    }

    /// A team of hover-relative vehicles is the offset-free team at the shifted commands, bit
    /// for bit, as one hover-relative vehicle is.
    #[test]
    fn a_team_adds_the_offset_as_each_vehicle_does() {
        let raw = Quadrotor::<f64>::default();
        let rel = Team::<f64, 3, 48, 12>::new(raw.hover_relative()).unwrap();
        let off = Team::<f64, 3, 48, 12>::new(raw).unwrap();
        let starts: [SVector<f64, QUAD_NX>; 3] = core::array::from_fn(|i| {
            let mut s = raw.hover_state(0.0, 2.0 * i as f64, 2.0);
            s[7] = 0.05 * i as f64;
            s[12 + i] += 30.0;
            s
        });
        let x = rel.stack(&starts);
        let du = SVector::<f64, 12>::from_fn(|j, _| (j as f64 - 5.0) * 7.0);
        let shifted = du.add_scalar(raw.hover_rpm());
        assert_eq!(rel.hover_control(), SVector::<f64, 12>::zeros());
        assert_eq!(
            rel.vector_field(&x, &du, 0.0),
            off.vector_field(&x, &shifted, 0.0)
        );
        assert_eq!(
            rel.step(&x, &du, 0.0, 0.02),
            off.step(&x, &shifted, 0.0, 0.02)
        );
        for (i, start) in starts.iter().enumerate() {
            let single = raw
                .hover_relative()
                .step(start, &rel.control_of(&du, i), 0.0, 0.02);
            assert_eq!(rel.vehicle(&rel.step(&x, &du, 0.0, 0.02), i), single);
        }
    }
}
