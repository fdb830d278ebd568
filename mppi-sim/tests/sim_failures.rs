//! The simulator under failure: an engine that fails mid-run (stop / fallback policies), a
//! model whose state blows up to NaN, and an interrupted sweep.

use mppi_core::{
    Config, Dynamics, Mppi, MppiParams, Plan, ReferenceEngine, RolloutEngine, UpdateStatus,
};
use mppi_sim::costs::cartpole::CartPoleCost;
use mppi_sim::engine::{CpuEngine, EngineError, FallbackEngine, SimEngine};
use mppi_sim::models::cartpole::CartPoleVelocity;
use mppi_sim::sim::{Monitor, MppiController, SimError, SimSettings, run_episode};
use nalgebra::{SMatrix, SVector};

const N: usize = 10;
type Model = CartPoleVelocity<f64>;
type Cp = CartPoleCost<f64>;

/// A test double: the reference engine, failing from its `fail_at`-th call on (like a lost
/// device, which stays lost).
struct FailsOn {
    inner: CpuEngine<Model, Cp, 1, N>,
    fail_at: u64,
    calls: u64,
}

impl RolloutEngine<f64, 4, 1, N> for FailsOn {
    type Error = EngineError;
    fn improve(
        &mut self,
        config: &Config<f64, 1>,
        x0: &SVector<f64, 4>,
        t0: f64,
        plan: &mut Plan<f64, 1, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<f64>, EngineError> {
        self.calls += 1;
        if self.calls >= self.fail_at {
            return Err(EngineError("GPU device lost: test double".into()));
        }
        self.inner.improve(config, x0, t0, plan, iteration)
    }
}

impl SimEngine<Cp, 4, 1, N> for FailsOn {
    fn name(&self) -> &'static str {
        "failing"
    }
    fn cost_mut(&mut self) -> &mut Cp {
        SimEngine::<Cp, 4, 1, N>::cost_mut(&mut self.inner)
    }
}

struct Swing(Cp);
impl Monitor<4> for Swing {
    fn cost(&self, x: &SVector<f64, 4>, _t: f64) -> f64 {
        self.0.q(x.x, x.y, x.z, x.w)
    }
}

fn params() -> MppiParams<f64, 1> {
    MppiParams::<f64, 1>::isotropic(1e-4, 100.0, 0.02, 16, 0.01)
}

fn settings(duration: f64) -> SimSettings {
    SimSettings {
        duration,
        substeps: 2,
        ..SimSettings::default()
    }
}

fn reference() -> CpuEngine<Model, Cp, 1, N> {
    CpuEngine(ReferenceEngine::new(Model::default(), Cp::default()))
}

fn failing(fail_at: u64) -> FailsOn {
    FailsOn {
        inner: reference(),
        fail_at,
        calls: 0,
    }
}

#[test]
fn stop_policy_ends_the_episode_naming_the_step_and_time() {
    let model = Model::default();
    let mut mppi = Mppi::<f64, 4, 1, N>::new(params()).unwrap();
    let mut engine = failing(5);
    let x0 = SVector::<f64, 4>::new(0.0, 0.2, 0.0, 0.0);
    let err = run_episode(
        &model,
        &mut MppiController::new(&mut mppi, &mut engine),
        &Swing(Cp::default()),
        &x0,
        &settings(0.4),
        |_, _, _| {},
    )
    .unwrap_err();
    match &err {
        SimError::Engine { step, time, error } => {
            assert_eq!(*step, 4);
            assert!((time - 0.08).abs() < 1e-12);
            assert!(error.0.contains("device lost"));
        }
        other => panic!("{other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("step 4") && msg.contains("t = 0.080 s"),
        "{msg}"
    );
    assert!(msg.contains("device lost"), "{msg}");
}

#[test]
fn fallback_policy_continues_on_the_cpu_engine_and_matches_it() {
    let model = Model::default();
    let x0 = SVector::<f64, 4>::new(0.0, 0.2, 0.0, 0.0);
    let run = |engine: &mut dyn SimEngine<Cp, 4, 1, N>| {
        let mut mppi = Mppi::<f64, 4, 1, N>::new(params()).unwrap();
        run_episode(
            &model,
            &mut MppiController::new(&mut mppi, engine),
            &Swing(Cp::default()),
            &x0,
            &settings(0.4),
            |_, _, _| {},
        )
        .unwrap()
    };
    let mut fallback = FallbackEngine::new(
        Box::new(failing(5)),
        Box::new(|cost| Box::new(CpuEngine(ReferenceEngine::new(Model::default(), cost)))),
    );
    let got = run(&mut fallback);
    assert_eq!(got.metrics.steps, 20);
    assert_eq!(fallback.name(), "cpu-reference");
    let note = fallback.note().unwrap();
    assert!(
        note.contains("failing failed on iteration call 5") && note.contains("device lost"),
        "{note}"
    );
    // The failed iteration is retried from the same plan with the same iteration number, and
    // the primary computed what the reference does until then: the episode is the reference's.
    let want = run(&mut reference());
    assert_eq!(got.states, want.states);
    assert_eq!(got.controls, want.controls);
}

/// The cart-pole whose drift turns NaN after `t > 1 s`.
#[derive(Clone, Copy)]
struct BlowsUp(Model);

impl Dynamics<f64, 4, 1> for BlowsUp {
    const ACTUATED_START: usize = <Model as Dynamics<f64, 4, 1>>::ACTUATED_START;
    fn drift(&self, x: &SVector<f64, 4>, t: f64) -> SVector<f64, 4> {
        if t > 1.0 {
            SVector::repeat(f64::NAN)
        } else {
            self.0.drift(x, t)
        }
    }
    fn control_matrix(&self, x: &SVector<f64, 4>, t: f64) -> SMatrix<f64, 4, 1> {
        self.0.control_matrix(x, t)
    }
}

#[test]
fn a_model_blowing_up_in_the_rollouts_stops_the_episode_with_its_step_and_time() {
    let m = BlowsUp(Model::default());
    let mut mppi = Mppi::<f64, 4, 1, N>::new(params()).unwrap();
    let mut engine = mppi_sim::engine::CpuEngine(ReferenceEngine::new(m, Cp::default()));
    let err = run_episode(
        &m,
        &mut MppiController::new(&mut mppi, &mut engine),
        &Swing(Cp::default()),
        &SVector::zeros(),
        &settings(2.0),
        |_, _, _| {},
    )
    .unwrap_err();
    let SimError::NonFinite { step, time, what } = &err else {
        panic!("{err:?}");
    };
    // The rollouts from t0 reach t0 + (N - 1) dt: NaN everywhere once that passes 1 s.
    assert!((40..=42).contains(step), "step {step}");
    assert!((time - *step as f64 * 0.02).abs() < 1e-9);
    assert!(
        what.contains("all 16 rollout costs were non-finite"),
        "{what}"
    );
    let msg = err.to_string();
    assert!(msg.contains(&format!("step {step}")), "{msg}");
}

#[test]
fn a_plant_blowing_up_stops_the_episode_with_its_step_and_time() {
    // The controller's model is sound; only the true system blows up.
    let plant = BlowsUp(Model::default());
    let mut mppi = Mppi::<f64, 4, 1, N>::new(params()).unwrap();
    let mut engine = reference();
    let err = run_episode(
        &plant,
        &mut MppiController::new(&mut mppi, &mut engine),
        &Swing(Cp::default()),
        &SVector::zeros(),
        &settings(2.0),
        |_, _, _| {},
    )
    .unwrap_err();
    let SimError::NonFinite { step, time, what } = &err else {
        panic!("{err:?}");
    };
    // The period [1.00, 1.02] is the first whose RK4 evaluates t > 1.
    assert_eq!(*step, 50);
    assert!((time - 1.02).abs() < 1e-9);
    assert!(what.contains("true state became non-finite"), "{what}");
}

#[test]
fn an_interrupted_sweep_leaves_no_half_written_csv_and_resumes() {
    use mppi_sim::engine::EngineKind;
    use mppi_sim::experiment::{Sweep, run_sweep};
    let dir = std::env::temp_dir().join(format!("mppi-sim-interrupt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("base.toml"),
        "scenario = \"cartpole\"\n[controller]\nrollouts = 4\nnu = 10.0\nlambda = 1e-4\n\
         noise_std = [0.01]\n[sim]\nduration = 0.06\nsubsteps = 1\n[output]\nplots = false\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("sweep.toml"),
        "experiment = \"base.toml\"\n[grid]\nnu = [1.0, 100.0]\nrollouts = [4]\nseeds = [0]\n",
    )
    .unwrap();
    let sweep = Sweep::load(&dir.join("sweep.toml")).unwrap();
    let out = dir.join("out");
    let first = run_sweep(&sweep, EngineKind::Cpu, &out, false).unwrap();
    assert_eq!(first.ran, 2);
    let csv = out.join("results.csv");
    let full = std::fs::read_to_string(&csv).unwrap();
    // A kill between writing the temporary and the rename: a torn temporary next to the last
    // complete CSV (which lost its last row, as if that run had not finished).
    let mut lines: Vec<&str> = full.lines().collect();
    lines.pop();
    let kept = lines.join("\n") + "\n";
    std::fs::write(&csv, &kept).unwrap();
    let torn = &full[..full.len() / 2];
    std::fs::write(out.join("results.csv.tmp"), torn).unwrap();
    let second = run_sweep(&sweep, EngineKind::Cpu, &out, false).unwrap();
    assert_eq!((second.ran, second.skipped), (1, 1));
    let after = std::fs::read_to_string(&csv).unwrap();
    // The same rows (the re-run one differs only in its wall-time column).
    assert_eq!(after.lines().count(), full.lines().count());
    assert!(after.starts_with(&kept), "{after}");
    assert!(!out.join("results.csv.tmp").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_engine_error_policy_parses_from_toml_and_names_a_bad_value() {
    use mppi_sim::engine::ErrorPolicy;
    use mppi_sim::experiment::Experiment;
    let base = "scenario = \"cartpole\"\n[controller]\nrollouts = 4\nnu = 1.0\nlambda = 1e-4\n\
                noise_std = [0.01]\n";
    let path = std::path::Path::new("x.toml");
    let e = Experiment::parse(base, path).unwrap();
    assert_eq!(e.engine_error_policy().unwrap(), ErrorPolicy::Stop);
    let e = Experiment::parse(&format!("on_engine_error = \"fallback\"\n{base}"), path).unwrap();
    assert_eq!(e.engine_error_policy().unwrap(), ErrorPolicy::Fallback);
    let e = Experiment::parse(&format!("on_engine_error = \"retry\"\n{base}"), path).unwrap();
    let err = e.engine_error_policy().unwrap_err();
    assert_eq!(
        (err.field.as_deref(), err.line),
        (Some("on_engine_error"), Some(1))
    );
    assert!(err.message.contains("stop or fallback"), "{}", err.message);
}

fn episode_with<P: Dynamics<f64, 4, 1>>(
    plant: &P,
    dt: f64,
    settings: &SimSettings,
) -> Result<mppi_sim::sim::Episode<4, 1>, SimError<std::convert::Infallible>> {
    let mut p = params();
    p.dt = dt;
    let mut mppi = Mppi::<f64, 4, 1, N>::new(p).unwrap();
    let mut engine = ReferenceEngine::new(Model::default(), Cp::default());
    run_episode(
        plant,
        &mut MppiController::new(&mut mppi, &mut engine),
        &Swing(Cp::default()),
        &SVector::zeros(),
        settings,
        |_, _, _| {},
    )
}

#[test]
fn an_episode_of_zero_or_too_many_steps_is_refused_not_run() {
    let model = Model::default();
    // 1e-10 s at 50 Hz rounds to no control period at all: nothing would be measured.
    let err = episode_with(&model, 0.02, &settings(1e-10)).unwrap_err();
    assert!(err.to_string().contains("0 control periods"), "{err}");
    // 1 s at dt = 1e-30 is 1e30 periods: refused before anything is allocated.
    let err = episode_with(&model, 1e-30, &settings(1.0)).unwrap_err();
    assert!(err.to_string().contains("1..=1000000"), "{err}");
}

#[test]
fn a_huge_substep_count_is_refused() {
    let s = SimSettings {
        substeps: usize::MAX,
        ..settings(0.04)
    };
    let err = episode_with(&Model::default(), 0.02, &s).unwrap_err();
    assert!(err.to_string().contains("substeps"), "{err}");
}

/// A plant whose state grows as `e^(50 t)`: finite for the whole episode, but far past any
/// physical cart-pole after a second.
#[derive(Clone, Copy)]
struct RunsAway;

impl Dynamics<f64, 4, 1> for RunsAway {
    const ACTUATED_START: usize = <Model as Dynamics<f64, 4, 1>>::ACTUATED_START;
    fn drift(&self, x: &SVector<f64, 4>, _t: f64) -> SVector<f64, 4> {
        x * 50.0 + SVector::repeat(1.0)
    }
    fn control_matrix(&self, _x: &SVector<f64, 4>, _t: f64) -> SMatrix<f64, 4, 1> {
        SMatrix::zeros()
    }
}

#[test]
fn a_finite_but_runaway_state_trips_the_state_guard() {
    let err = episode_with(&RunsAway, 0.02, &settings(10.0)).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("state guard"), "{msg}");
    // e^(50 t) / 50 passes 1e6 between t = 0.34 s and 0.36 s.
    assert!(msg.contains("t = 0.3"), "{msg}");
}
