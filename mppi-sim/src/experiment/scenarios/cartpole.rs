//! The cart-pole swing-up scenario (Sec. VI.A).

use super::*;

/// The pole angle's distance from upright, wrapped into `[0, pi]`.
pub(super) fn from_upright(theta: f64) -> f64 {
    let d = (theta - std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

struct CartPoleMonitor(PlantModel<CartPoleSwingUp>);

impl Monitor<4> for CartPoleMonitor {
    fn cost(&self, x: &SVector<f64, 4>, _t: f64) -> f64 {
        Cost::<f64, 4>::running(&self.0, x, 0)
    }
    /// Swung up: within 0.3 rad of upright and turning slower than 2 rad/s.
    fn reached(&self, x: &SVector<f64, 4>, _t: f64) -> bool {
        from_upright(x.y) < 0.3 && x.w.abs() < 2.0
    }
}

pub(super) fn cartpole(
    exp: &Experiment,
    kind: EngineKind,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    // One definition for every engine: the plant on f64 (reference, threaded CPU, the true
    // system) and its generated WGSL (GPU).
    let plant = PlantModel(CartPoleSwingUp(exp.cartpole));
    let params = cartpole_params(exp)?;
    let settings = exp.sim_settings::<4>()?;
    let passes = exp.passes()?;
    let x0 = exp.initial_state(SVector::zeros())?;
    let mut mppi = Mppi::<f64, 4, 1, CARTPOLE_N>::new(params)?;
    let gpu = GpuSupport::Supported {
        model: WgslPlant::new(plant.0)?,
        sync: |_, _| false,
        launch: Launch::PerRollout,
    };
    let (mut engine, describe) =
        build_engine::<_, _, _, 4, 1, CARTPOLE_N>(exp, kind, plant, plant, &params, gpu)?;
    let mut controller = MppiController::new(&mut mppi, &mut *engine).with_passes(&passes);
    let ep = run_episode(
        &plant,
        &mut controller,
        &CartPoleMonitor(plant),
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
