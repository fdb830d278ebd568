//! The quadrotor in the forest (the `ForestFlight` plant) and the quadrotor teams (the
//! `TeamFlight` plant), their WGSL generated, on the GPU engine against mppi-sim's `Quadrotor`,
//! `ForestCost`, `Team` and `TeamForestCost`, the teams in both launch modes: with absolute
//! rotor commands in a static forest against an `f32` copy of the host model, and with the
//! simulator's hover-relative controls in static and moving (3 m/s) forests against the host's
//! own `f64` model and cost, the device model built by the simulator's mapping
//! (`mppi_sim::engine::gpu::forest`).

mod gpu_common;

use gpu_common::agree::{Tolerances, check_rollouts, check_update};
use mppi_core::nalgebra::{SMatrix, SVector, Vector3};
use mppi_core::{MppiParams, Plan, Weighting};
use mppi_host_gpu::gpu::models::{IndexedField, ObstacleField};
use mppi_host_gpu::gpu::{GpuEngineOptions, Launch, WgslPlant};
use mppi_sim::costs::quadrotor::{ForestCost, ForestScene};
use mppi_sim::costs::team::TeamForestCost;
use mppi_sim::env::forest::{Forest, ForestConfig};
use mppi_sim::env::obstacles::GridLayout;
use mppi_sim::models::forest_flight::{ForestFlight, ForestFlightParams};
use mppi_sim::models::quadrotor::Quadrotor as SimQuad;
use mppi_sim::models::team::Team;
use mppi_sim::models::team_flight::{TeamFlight, TeamFlightParams};

const N: usize = 30;

/// The crash indicator makes the cost discontinuous: rollouts that graze a trunk within f32
/// rounding may crash on one side only. The scenario keeps clear of that; the tolerance is for
/// 30 steps of a stiff 16-state model in f32 (sin/cos/exp of the device vs libm).
const TOL: Tolerances = Tolerances {
    du_rel: 2e-5,
    cost_rel: 1e-3,
};

fn field(forest: &Forest) -> ObstacleField {
    let a = forest.config.area;
    let layout = GridLayout::<f64>::covering(&a, forest.config.spacing);
    ObstacleField {
        origin: [a.x_min as f32, a.y_min as f32],
        cell: forest.config.spacing as f32,
        cells: [layout.nx as u32, layout.ny as u32],
        cylinders: forest
            .trunks
            .iter()
            .map(|c| [c.x as f32, c.y as f32, c.radius as f32])
            .collect(),
        ..ObstacleField::default()
    }
}

fn params<const NU: usize>(k: usize, weighting: Weighting) -> MppiParams<f32, NU> {
    let mut p = MppiParams::<f32, NU>::isotropic(1.0, 2.0, 0.02, k, 10.0);
    p.weighting = weighting;
    p.seed = 5;
    p.u_min = SVector::<f32, NU>::repeat(0.0);
    p.u_max = SVector::<f32, NU>::repeat(6000.0);
    p
}

#[test]
fn quadrotor_in_the_forest_matches_mppi_sim() {
    let Some(ctx) = gpu_common::context("quadrotor_in_the_forest_matches_mppi_sim") else {
        return;
    };
    let forest = Forest::generate(ForestConfig::default());
    let grid = forest.grid::<f32>(0.0).unwrap();
    let quad = SimQuad::<f32>::default();
    let cost = ForestCost {
        scene: ForestScene::new(grid.view()),
        goal: Vector3::new(43.0, 0.0, 2.0),
    };
    // The plant written once, its WGSL generated.
    let model = WgslPlant::new(ForestFlight {
        params: ForestFlightParams::default(),
        trunks: IndexedField::new(&field(&forest)).unwrap(),
    })
    .unwrap();
    // Flying into the forest at 4 m/s, 1.5 m above the ground.
    let mut x0 = quad.hover_state(-1.0, 0.3, 1.5);
    x0[3] = 4.0;
    let plan = Plan::<f32, 4, N>::filled(quad.hover_control());
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        let cfg = params::<4>(128, weighting).validate(N).unwrap();
        let (worst, mut engine) = check_rollouts(
            &ctx,
            model.clone(),
            &quad,
            &cost,
            &cfg,
            GpuEngineOptions::default(),
            x0,
            plan,
            TOL,
        );
        eprintln!(
            "quadrotor {weighting:?}: worst du {:e}, cost {:e}",
            worst.du, worst.cost
        );
        let err = check_update(&mut engine, &cfg, x0, plan, 1e-4);
        eprintln!("quadrotor {weighting:?}: worst update error {err:e}");
    }
}

fn team_check<const M: usize, const NX: usize, const NU: usize>(launch: Launch) {
    let Some(ctx) = gpu_common::context("quadrotor_team_matches_mppi_sim") else {
        return;
    };
    let forest = Forest::generate(ForestConfig::default());
    let grid = forest.grid::<f32>(0.0).unwrap();
    let quad = SimQuad::<f32>::default();
    let team = Team::<f32, M, NX, NU>::new(quad).unwrap();
    let goals: [Vector3<f32>; M] =
        std::array::from_fn(|j| Vector3::new(43.0, j as f32 * 1.2 - 1.0, 2.0));
    let cost = TeamForestCost::<f32, _, M, NX>::new(ForestScene::new(grid.view()), goals).unwrap();
    // The plant written once, its WGSL generated for both launches.
    let mut p = TeamFlightParams::formation(ForestFlightParams::default(), M);
    for (d, g) in p.goals.iter_mut().zip(&goals) {
        *d = [g.x, g.y, g.z].map(f64::from);
    }
    let plant = TeamFlight::<_, M, NX, NU>::new(p, IndexedField::new(&field(&forest)).unwrap());
    let model = WgslPlant::team(plant.unwrap()).unwrap();
    // The vehicles 1.1 m apart (inside the 1 m separation band after a few steps of drift).
    let vehicles: [SVector<f32, 16>; M] = std::array::from_fn(|j| {
        let mut s = quad.hover_state(-1.0, j as f32 * 1.1 - 1.0, 1.5 + 0.1 * j as f32);
        s[3] = 3.0;
        s
    });
    let x0 = team.stack(&vehicles);
    let plan = Plan::<f32, NU, N>::filled(team.hover_control());
    let opts = GpuEngineOptions {
        launch,
        ..GpuEngineOptions::default()
    };
    // The last case adds the control-rate penalty (each vehicle's share on the per-vehicle
    // launch).
    // The last case has time-correlated noise with a collective part per vehicle
    // (block-diagonal across vehicles, as the per-vehicle launch needs).
    for (weighting, rate, corr) in [
        (Weighting::CostToGo, 0.0, 0.0),
        (Weighting::Total, 0.0, 0.0),
        (Weighting::CostToGo, 1e-4, 0.0),
        (Weighting::CostToGo, 0.0, 0.5),
    ] {
        let mut p = params::<NU>(64, weighting);
        p.control_rate_weight = rate;
        p.noise_correlation = corr;
        if corr != 0.0 {
            let s2 = p.noise_cov[(0, 0)];
            p.noise_cov = SMatrix::<f32, NU, NU>::from_fn(|r, c| {
                let same = r / 4 == c / 4;
                s2 * (f32::from(u8::from(r == c)) + if same { 0.5 } else { 0.0 })
            });
        }
        let cfg = p.validate(N).unwrap();
        let (worst, mut engine) =
            check_rollouts(&ctx, model.clone(), &team, &cost, &cfg, opts, x0, plan, TOL);
        eprintln!(
            "team of {M} {launch:?} {weighting:?} rate {rate} a {corr}: worst du {:e}, cost {:e}",
            worst.du, worst.cost
        );
        let err = check_update(&mut engine, &cfg, x0, plan, 1e-4);
        eprintln!("team of {M} {launch:?} {weighting:?}: worst update error {err:e}");
    }
}

#[test]
fn team_of_three_per_rollout_matches_mppi_sim() {
    team_check::<3, 48, 12>(Launch::PerRollout);
}

#[test]
fn team_of_three_per_vehicle_matches_mppi_sim() {
    team_check::<3, 48, 12>(Launch::PerVehicle);
}

#[test]
fn team_of_nine_per_vehicle_matches_mppi_sim() {
    team_check::<9, 144, 36>(Launch::PerVehicle);
}

#[test]
fn per_vehicle_mode_refuses_a_coupled_noise_covariance() {
    let Some(ctx) = gpu_common::context("per_vehicle_mode_refuses_coupled_noise") else {
        return;
    };
    let mut p = params::<12>(16, Weighting::Total);
    p.noise_cov = SMatrix::<f32, 12, 12>::identity() * 100.0;
    p.noise_cov[(0, 4)] = 1.0;
    p.noise_cov[(4, 0)] = 1.0;
    let cfg = p.validate(N).unwrap();
    let opts = GpuEngineOptions {
        launch: Launch::PerVehicle,
        ..GpuEngineOptions::default()
    };
    let params = TeamFlightParams::formation(ForestFlightParams::default(), 3);
    let team = TeamFlight::<_, 3, 48, 12>::new(params, IndexedField::empty()).unwrap();
    let model = WgslPlant::team(team).unwrap();
    let mut engine =
        mppi_host_gpu::gpu::GpuEngine::<_, 48, 12, N>::new(&ctx, model, &cfg, opts).unwrap();
    let mut plan = Plan::<f32, 12, N>::filled(SVector::<f32, 12>::repeat(3000.0));
    let err = mppi_core::RolloutEngine::improve(
        &mut engine,
        &cfg,
        &SVector::<f32, 48>::zeros(),
        0.0,
        &mut plan,
        0,
    )
    .unwrap_err();
    assert!(err.to_string().contains("block-diagonal"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Hover-relative controls, static and moving forests, against the host's f64 model and cost.

mod hover_relative {
    use super::*;
    use gpu_common::agree::{F64Report, check_rollouts_f64};
    use mppi_core::Cost;
    use mppi_host_gpu::gpu::models::HostCylinder;
    use mppi_sim::engine::gpu::forest::{gpu_quadrotor, gpu_team};
    use mppi_sim::env::forest::OwnedGrid;

    /// States closer than this (m) to a crash boundary (trunk surface plus vehicle radius, the
    /// ground, two vehicles' contact distance) are where an f32 rounding may flip the crash
    /// indicator; rollouts that come that close are counted and left out of the cost check.
    const MARGIN: f64 = 1e-4;
    /// Start time of the rollouts: long enough that most trunks have reflected off a wall.
    const T0: f64 = 7.3;

    fn params<const NU: usize>(k: usize, weighting: Weighting, hover: f32) -> MppiParams<f32, NU> {
        let mut p = MppiParams::<f32, NU>::isotropic(1.0, 2.0, 0.02, k, 10.0);
        p.weighting = weighting;
        p.seed = 11;
        p.u_min = SVector::<f32, NU>::repeat(-hover);
        p.u_max = SVector::<f32, NU>::repeat(hover);
        p
    }

    fn forest(speed: f64) -> Forest {
        Forest::generate(ForestConfig {
            speed,
            ..ForestConfig::default()
        })
    }

    fn scene(forest: &Forest, built_at: f64, t0: f64) -> ForestScene<f64, OwnedGrid<f64>> {
        let mut s = ForestScene::new(forest.grid::<f64>(built_at).unwrap());
        s.start_time = t0;
        s.dt = f64::from(0.02f32);
        s
    }

    /// A trunk that stays well inside the area over the next second from `t0`, and a point
    /// beside its path: `ahead` m ahead of it and `aside` m off its line (surface to point),
    /// so a moving trunk sweeps past a vehicle hovering there `ahead / 3` s later; and the unit
    /// normal of its path pointing away from it (a static trunk "moves" along +x). The first
    /// such pair `accept` takes.
    fn beside_a_trunk(
        forest: &Forest,
        t0: f64,
        ahead: f64,
        aside: f64,
        accept: impl Fn([f64; 2], [f64; 2]) -> bool,
    ) -> ([f64; 2], [f64; 2]) {
        let a = forest.config.area;
        let b = Some([a.x_min, a.x_max, a.y_min, a.y_max]);
        for c in &forest.trunks {
            let h = HostCylinder {
                x: c.x,
                y: c.y,
                radius: c.radius,
                vx: c.vx,
                vy: c.vy,
            };
            let (p, v) = h.state_at(t0, b);
            let inside = |s: f64| {
                let (x, y) = (p[0] + v[0] * s, p[1] + v[1] * s);
                x > a.x_min + 2.0 && x < a.x_max - 2.0 && y > a.y_min + 2.0 && y < a.y_max - 2.0
            };
            let speed = v[0].hypot(v[1]);
            let (ux, uy) = if speed > 0.0 {
                (v[0] / speed, v[1] / speed)
            } else {
                (1.0, 0.0)
            };
            let r = c.radius + aside;
            let point = [p[0] + ahead * ux - r * uy, p[1] + ahead * uy + r * ux];
            let normal = [-uy, ux];
            if [0.0, 0.5, 1.0].into_iter().all(inside) && accept(point, normal) {
                return (point, normal);
            }
        }
        panic!("no trunk fits");
    }

    /// Whether `(x, y)` is at least `d` m from every trunk surface of `forest` at `t`.
    fn clear_of(forest: &Forest, x: f64, y: f64, t: f64, d: f64) -> bool {
        let g = forest.grid::<f64>(t).unwrap();
        let view = g.view();
        view.nearest(x, y, t).is_none_or(|n| n.distance >= d)
    }

    /// Distance of vehicle position `p` at time `t` to the crash boundaries of `scene`.
    fn vehicle_margin(scene: &ForestScene<f64, OwnedGrid<f64>>, p: [f64; 3], t: f64) -> f64 {
        let c = scene.clearance(p[0], p[1], t);
        (c - scene.vehicle_radius)
            .abs()
            .min((p[2] - scene.ground_height).abs())
    }

    fn report(what: &str, r: &F64Report, k: usize) {
        eprintln!(
            "{what}: worst du {:e}, cost {:e}; {} of {k} rollouts crashed, {} marginal (worst \
             cost error there {:e})",
            r.worst.du, r.worst.cost, r.crashed, r.marginal, r.marginal_cost
        );
        assert!(r.marginal * 10 <= k, "{what}: too many marginal rollouts");
    }

    fn single(
        ctx: &mppi_host_gpu::gpu::GpuContext,
        what: &str,
        forest: &Forest,
        built_at: f64,
        x0: SVector<f64, 16>,
        k: usize,
    ) -> F64Report {
        let quad = SimQuad::<f64>::default().hover_relative();
        let cost = ForestCost {
            scene: scene(forest, built_at, T0),
            goal: Vector3::new(43.0, 0.0, 2.0),
        };
        assert!(!cost.terminated(&x0), "{what}: the start is clear");
        let model = gpu_quadrotor(&quad, &cost).unwrap();
        assert_eq!(model.plant().params.control_offset, quad.hover_rpm());
        let margin = |x: &SVector<f64, 16>, step: Option<usize>| {
            let t = step.map_or(cost.scene.start_time, |i| cost.scene.time_of(i));
            vehicle_margin(&cost.scene, [x[0], x[1], x[2]], t)
        };
        let hover = quad.hover_rpm() as f32;
        let x = x0.cast::<f32>();
        // A plan a little above hover (zero is hover with the offset).
        let plan = Plan::<f32, 4, N>::filled(SVector::<f32, 4>::new(3.0, 4.0, 3.0, 2.0));
        let mut out = F64Report::default();
        for weighting in [Weighting::CostToGo, Weighting::Total] {
            let cfg = params::<4>(k, weighting, hover).validate(N).unwrap();
            let r = check_rollouts_f64(
                ctx,
                model.clone(),
                &quad,
                &cost,
                &margin,
                MARGIN,
                &cfg,
                GpuEngineOptions::default(),
                x,
                T0 as f32,
                plan,
                TOL,
            );
            report(&format!("{what} {weighting:?}"), &r, k);
            out = r;
        }
        out
    }

    #[test]
    fn hover_relative_quadrotor_in_a_static_forest_matches_the_f64_host() {
        let Some(ctx) = gpu_common::context("hover_relative_quadrotor_in_a_static_forest") else {
            return;
        };
        let quad = SimQuad::<f64>::default();
        // Flying at 1 m/s along a trunk, 2 cm outside the crash distance: some rollouts drift
        // into it.
        let still = forest(0.0);
        let ([x, y], _) = beside_a_trunk(&still, T0, 0.0, 0.15 + 0.02, |_, _| true);
        let mut x0 = quad.hover_state(x, y, 1.5);
        x0[3] = 1.0;
        let r = single(&ctx, "static forest", &still, 0.0, x0, 128);
        assert!(r.crashed >= 5 && r.crashed < 123, "{} crashes", r.crashed);
    }

    #[test]
    fn hover_relative_quadrotor_in_a_moving_forest_matches_the_f64_host() {
        let Some(ctx) = gpu_common::context("hover_relative_quadrotor_in_a_moving_forest") else {
            return;
        };
        let moving = forest(3.0);
        let quad = SimQuad::<f64>::default();
        // Hovering 2 cm outside the crash distance of a trunk's path, 1.2 m ahead of it, and
        // at least 0.8 m from every trunk surface at t0.
        let ([x, y], _) = beside_a_trunk(&moving, T0, 1.2, 0.15 + 0.02, |p, _| {
            clear_of(&moving, p[0], p[1], T0, 0.8)
        });
        let x0 = quad.hover_state(x, y, 1.5);
        // The field dated at the rollout start (what the simulator's sync uploads), and dated
        // at time zero with the clock at T0 (the device folds 7.3 s of motion itself).
        let synced = single(&ctx, "moving, field at t0", &moving, T0, x0, 128);
        let old = single(&ctx, "moving, field at 0", &moving, 0.0, x0, 128);
        assert_eq!(synced.crashed, old.crashed);
        // Rollouts crash into the passing trunk, and none would with the trunks frozen where
        // they are at t0: the device must see them move.
        assert!(synced.crashed >= 5, "{} crashes", synced.crashed);
        assert!(synced.crashed < 128, "every rollout crashed");
        let frozen = Forest {
            trunks: moving
                .trunks
                .iter()
                .map(|c| {
                    let (x, y) = c.position_at(T0, Some(&moving.config.area));
                    mppi_sim::env::obstacles::Cylinder::fixed(x, y, c.radius)
                })
                .collect(),
            config: ForestConfig {
                speed: 0.0,
                ..moving.config
            },
        };
        let still = single(&ctx, "trunks frozen at t0", &frozen, T0, x0, 128);
        assert_eq!(still.crashed, 0, "the crashes come from the trunk's motion");
    }

    fn team_moving<const M: usize, const NX: usize, const NU: usize>(
        launch: Launch,
        k: usize,
    ) -> Option<F64Report> {
        let ctx = gpu_common::context("hover_relative_team_in_a_moving_forest")?;
        let moving = forest(3.0);
        let quad = SimQuad::<f64>::default().hover_relative();
        let team = Team::<f64, M, NX, NU>::new(quad).unwrap();
        // Vehicle 0 beside the trunk's path, the others in a line 0.9 m apart away from it
        // (inside the 1 m separation band), each a little higher, all clear of the trunks.
        let spot = |p: [f64; 2], n: [f64; 2], j: usize| {
            let s = 0.9 * j as f64;
            [p[0] + s * n[0], p[1] + s * n[1]]
        };
        let (p0, n) = beside_a_trunk(&moving, T0, 1.2, 0.15 + 0.02, |p, n| {
            (0..M).all(|j| {
                let q = spot(p, n, j);
                clear_of(&moving, q[0], q[1], T0, 0.8)
            })
        });
        let vehicles: [SVector<f64, 16>; M] = std::array::from_fn(|j| {
            let q = spot(p0, n, j);
            quad.hover_state(q[0], q[1], 1.5 + 0.1 * j as f64)
        });
        let x0 = team.stack(&vehicles);
        let goals: [Vector3<f64>; M] =
            std::array::from_fn(|j| Vector3::new(43.0, j as f64 * 1.2 - 1.0, 2.0));
        let cost = TeamForestCost::<f64, _, M, NX>::new(scene(&moving, T0, T0), goals).unwrap();
        assert!(!cost.terminated(&x0), "the start is clear");
        let model = gpu_team::<_, M, NX, NU>(&quad, &cost).unwrap();
        let scene = &cost.scene;
        let margin = |x: &SVector<f64, NX>, step: Option<usize>| {
            let t = step.map_or(scene.start_time, |i| scene.time_of(i));
            let p = |j: usize| [x[12 * j], x[12 * j + 1], x[12 * j + 2]];
            let mut m = f64::INFINITY;
            for j in 0..M {
                m = m.min(vehicle_margin(scene, p(j), t));
                for l in j + 1..M {
                    let (a, b) = (p(j), p(l));
                    let r = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2))
                        .sqrt();
                    m = m.min((r - 2.0 * scene.vehicle_radius).abs());
                }
            }
            m
        };
        let hover = quad.hover_rpm() as f32;
        let plan = Plan::<f32, NU, N>::filled(SVector::<f32, NU>::from_fn(|i, _| {
            [3.0, 4.0, 3.0, 2.0][i % 4]
        }));
        let opts = GpuEngineOptions {
            launch,
            ..GpuEngineOptions::default()
        };
        let cfg = params::<NU>(k, Weighting::CostToGo, hover)
            .validate(N)
            .unwrap();
        let r = check_rollouts_f64(
            &ctx,
            model,
            &team,
            &cost,
            &margin,
            MARGIN,
            &cfg,
            opts,
            x0.cast::<f32>(),
            T0 as f32,
            plan,
            TOL,
        );
        report(&format!("team of {M}, {launch:?}, moving"), &r, k);
        Some(r)
    }

    #[test]
    fn hover_relative_team_of_three_in_a_moving_forest_matches_the_f64_host() {
        for launch in [Launch::PerVehicle, Launch::PerRollout] {
            if let Some(r) = team_moving::<3, 48, 12>(launch, 64) {
                assert!(r.crashed >= 3, "{} crashes", r.crashed);
            }
        }
    }

    #[test]
    fn hover_relative_team_of_nine_in_a_moving_forest_matches_the_f64_host() {
        if let Some(r) = team_moving::<9, 144, 36>(Launch::PerVehicle, 32) {
            assert!(r.crashed >= 2, "{} crashes", r.crashed);
        }
    }
}
