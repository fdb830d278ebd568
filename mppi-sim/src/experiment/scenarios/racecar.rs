//! The race-car scenario (Sec. VI.B).

use super::*;

struct RaceMonitor(PlantModel<RaceCarLap>);

impl Monitor<8> for RaceMonitor {
    fn cost(&self, x: &SVector<f64, 8>, _t: f64) -> f64 {
        Cost::<f64, 8>::running(&self.0, x, 0)
    }
}

pub(super) fn racecar(
    exp: &Experiment,
    kind: EngineKind,
    out: Option<&Path>,
) -> Result<RunReport, Box<dyn Error>> {
    // One definition for every engine: the plant on f64 (CPU engines, the true system) and
    // its generated WGSL (GPU).
    let plant = PlantModel(RaceCarLap(exp.racecar));
    let params = racecar_params(exp)?;
    let settings = exp.sim_settings::<8>()?;
    let passes = exp.passes()?;
    // On the track at its bottom, heading +x (counter-clockwise), at 3 m/s.
    let x0 = exp.initial_state(SVector::<f64, 8>::from([
        0.0, -6.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0,
    ]))?;
    let mut mppi = Mppi::<f64, 8, 2, RACECAR_N>::new(params)?;
    let gpu = GpuSupport::Supported {
        model: WgslPlant::new(plant.0)?,
        sync: |_, _| false,
        launch: Launch::PerRollout,
    };
    let (mut engine, describe) =
        build_engine::<_, _, _, 8, 2, RACECAR_N>(exp, kind, plant, plant, &params, gpu)?;
    let mut controller = MppiController::new(&mut mppi, &mut *engine).with_passes(&passes);
    let ep = run_episode(
        &plant,
        &mut controller,
        &RaceMonitor(plant),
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
    let track = RaceTrackCost::<f64>::from_params(&exp.racecar);
    let max_d = ep
        .states
        .iter()
        .map(|x| track.track_error(x[0], x[1]))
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
