//! The quadrotor team scenario (Sec. VI.D).

use super::*;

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

pub(super) fn position<const NX: usize>(x: &SVector<f64, NX>, i: usize) -> Vector3<f64> {
    let at = |k: usize| x.get(BODY_NX * i + k).copied().unwrap_or(0.0);
    Vector3::new(at(0), at(1), at(2))
}

pub(super) fn team<const M: usize, const NX: usize, const NU: usize>(
    exp: &Experiment,
    kind: EngineKind,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    let quad = Quadrotor::<f64>::default().hover_relative();
    let model = Team::<f64, M, NX, NU>::new(quad)?;
    let (lo, hi) = rotor_bounds::<NU>(&quad);
    let params = exp.mppi_params::<NU>(TEAM_N, lo, hi, model.hover_control())?;
    let mut settings = exp.sim_settings::<NX>()?;
    let passes = exp.passes()?;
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
    let gpu = match gpu_team::<_, M, NX, NU>(&quad, &cost) {
        Ok(model) => GpuSupport::Supported {
            model,
            sync: sync_team::<OwnedGrid<f64>, M, NX, NU>,
            launch: team_launch(&params),
        },
        Err(gap) => GpuSupport::Missing(gap),
    };
    let (mut engine, describe) =
        build_engine::<_, _, _, NX, NU, TEAM_N>(exp, kind, model, cost, &params, gpu)?;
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
