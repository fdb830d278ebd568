//! The quadrotor forest scenario (Sec. VI.C).

use super::*;

/// The forest, the controller's cost over an owned grid, and the monitor's copy.
pub(super) struct ForestSetup {
    pub(super) forest: Forest,
    grid: OwnedGrid<f64>,
}

impl ForestSetup {
    pub(super) fn new(exp: &Experiment) -> Result<Self, Box<dyn Error>> {
        let forest = Forest::generate(exp.forest.forest_config());
        let grid = forest.grid::<f64>(0.0)?;
        Ok(Self { forest, grid })
    }

    pub(super) fn scene(&self, dt: f64) -> ForestScene<f64, OwnedGrid<f64>> {
        let mut scene = ForestScene::new(self.grid.clone());
        scene.dt = dt;
        scene
    }

    /// Trunks at time `t` as `(x, y, r)`.
    pub(super) fn trunks_at(&self, t: f64) -> Vec<(f64, f64, f64)> {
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
pub(super) fn waypoint(p: &Vector3<f64>, goal: &Vector3<f64>, carrot: f64) -> Vector3<f64> {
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
pub(super) fn date_scene(scene: &mut ForestScene<f64, OwnedGrid<f64>>, t: f64, moving: bool) {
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
pub(super) fn rotor_bounds<const NU: usize>(
    quad: &Quadrotor<f64>,
) -> (SVector<f64, NU>, SVector<f64, NU>) {
    let h = quad.hover_rpm();
    (SVector::repeat(-h), SVector::repeat(h))
}

pub(super) fn quadrotor(
    exp: &Experiment,
    kind: EngineKind,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    let model = Quadrotor::<f64>::default().hover_relative();
    let (lo, hi) = rotor_bounds::<4>(&model);
    let params = exp.mppi_params::<4>(QUADROTOR_N, lo, hi, model.hover_control())?;
    let mut settings = exp.sim_settings::<QUAD_NX>()?;
    let passes = exp.passes()?;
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
        model: gpu_quadrotor(&model, &cost)?,
        sync: sync_quadrotor::<OwnedGrid<f64>>,
        launch: Launch::PerRollout,
    };
    let (mut engine, describe) =
        build_engine::<_, _, _, QUAD_NX, 4, QUADROTOR_N>(exp, kind, model, cost, &params, gpu)?;
    let mut controller = MppiController::new(&mut mppi, &mut *engine).with_passes(&passes);
    let ep = run_episode(
        &model,
        &mut controller,
        &monitor,
        &x0,
        &settings,
        |c, t, x| {
            let cost = c.engine.cost_mut();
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
