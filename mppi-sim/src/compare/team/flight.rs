//! One team flight through the one closed loop: the engine of the joint weights or of the
//! weights per vehicle, the monitor that names how a flight ended, and the flight itself.

use mppi_core::{MppiParams, Weighting};
use nalgebra::{SMatrix, SVector, Vector3};

use super::{TEAM_N, TeamExperiment};
use crate::compare::CompareError;
use crate::compare::controller::{MppiSetup, Weights};
use crate::costs::quadrotor::ForestScene;
use crate::costs::team::TeamForestCost;
use crate::engine::batch::GroupAdapter;
use crate::engine::gpu::GpuSupport;
use crate::engine::gpu::forest::{gpu_team, sync_team, sync_team_flight, team_flight, team_launch};
use crate::engine::gpu::groups::GpuGroupAdapter;
use crate::engine::groups::ScalarGroupAdapter;
use crate::engine::{BoxedEngine, EngineError, EngineKind};
use crate::env::forest::{Forest, ForestConfig, OwnedGrid};
use crate::models::quadrotor::{QUAD_NU, QUAD_NX, Quadrotor};
use crate::models::team::Team;
use crate::models::team_flight::formation_slot;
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
            .map_err(|e| CompareError::Run(format!("engine = \"gpu\": {e}")))?;
        let Selection::Gpu(ctx) = &selection else {
            return Err(CompareError::Run(
                "engine = \"gpu\": no GPU was selected".into(),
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
    /// The forest of a flight at trunk speed `speed` from `seed`.
    pub(super) fn forest(&self, speed: f64, seed: u64) -> Forest {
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
pub(super) struct TeamMonitor<const M: usize, const NX: usize, const NU: usize> {
    pub(super) team: Team<f64, M, NX, NU>,
    pub(super) cost: TeamForestCost<f64, OwnedGrid<f64>, M, NX>,
    pub(super) x_max: f64,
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
    pub(super) fn crash(&self, x: &SVector<f64, NX>, t: f64) -> Option<(&'static str, usize)> {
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

/// [`fly_team`] for a team of `m` vehicles (1, 3 or 9).
pub(super) fn fly_team_of_size(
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
