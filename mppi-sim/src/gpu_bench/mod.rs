//! The GPU engine's benchmark (`mppi-sim gpu-bench`): Fig. 11 (time per MPPI iteration
//! against the number of rollouts for 1, 3 and 9 quadrotors, N = 100 at 50 Hz) and
//! MPPI-Generic's diff-drive benchmark, on whatever adapter is present. Writes CSV files and
//! PNG plots into the output folder; the adapter's name is in every row and in the plot titles.
//!
//! ```text
//! mppi-sim gpu-bench [--out DIR] [--quick] [--iters N] [--warmup N] [--only fig11|diffdrive]
//!                    [--workgroup N] [--team-launch per-vehicle|per-rollout]
//! ```
//!
//! `--workgroup` sets the per-rollout kernel's workgroup size (default 64); `--team-launch`
//! runs the 3- and 9-quadrotor teams with one invocation per rollout instead of per vehicle.
//! With the per-vehicle launch the teams are timed twice, with the joint weights (`fig11.csv`)
//! and with weights per vehicle (`GpuEngine::improve_groups`, `fig11_per_vehicle.csv`), in the
//! same run.
//!
//! A time is one control step, control step to control step: upload of state and plan, the
//! rollouts, the device update, the readback of the new plan, and the shift.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use mppi_core::nalgebra::SVector;
use mppi_core::{Mppi, MppiParams, Weighting};
use mppi_host_gpu::gpu::models::IndexedField;
use mppi_host_gpu::gpu::{
    AdapterPolicy, GpuContext, GpuEngine, GpuEngineOptions, GpuError, GpuModel, Launch,
    PerVehicleWeights, WgslPlant,
};

use crate::models::diff_drive::DiffDriveToGoal;
use crate::models::forest_flight::{ForestFlight, ForestFlightParams};
use crate::models::team_flight::{TeamFlight, TeamFlightParams};

mod plot;
use plot::plot;

const N: usize = 100;

/// What `mppi-sim gpu-bench` runs.
#[derive(Clone, Debug)]
pub struct GpuBenchOptions {
    /// Output folder (CSV, PNG, `adapter.txt`).
    pub out: PathBuf,
    /// The smallest sizes only, at most 3 timed iterations after 1 warm-up.
    pub quick: bool,
    /// Timed control steps per size (at least 1).
    pub iters: usize,
    /// Untimed control steps before them.
    pub warmup: usize,
    /// One suite only: `fig11` or `diffdrive`.
    pub only: Option<String>,
    /// The per-rollout kernel's workgroup size.
    pub workgroup: u32,
    /// How the 3- and 9-quadrotor teams are launched.
    pub team_launch: Launch,
}

impl Default for GpuBenchOptions {
    fn default() -> Self {
        Self {
            out: PathBuf::from("gpu-bench-out"),
            quick: false,
            iters: 50,
            warmup: 5,
            only: None,
            workgroup: 64,
            team_launch: Launch::PerVehicle,
        }
    }
}

impl GpuBenchOptions {
    /// The options as run: `quick` caps the iterations. Fails on zero iterations or an
    /// unknown suite, naming the option.
    fn resolved(&self) -> Result<Self, String> {
        let mut a = self.clone();
        if a.quick {
            a.iters = a.iters.min(3);
            a.warmup = a.warmup.min(1);
        }
        if a.iters == 0 {
            return Err("--iters must be at least 1".into());
        }
        if let Some(o) = a.only.as_deref()
            && !matches!(o, "fig11" | "diffdrive")
        {
            return Err(format!("--only {o}: must be fig11 or diffdrive"));
        }
        Ok(a)
    }
}

/// One configuration's times per control step.
#[derive(Clone, Copy)]
struct Timing {
    mean_ms: f64,
    median_ms: f64,
    p90_ms: f64,
}

/// One measured configuration.
struct Row {
    bench: &'static str,
    vehicles: usize,
    rollouts: usize,
    timing: Timing,
}

/// `a.iters` control steps of `model` from `x0` after `a.warmup` untimed ones.
fn time_model<M, const NX: usize, const NU: usize>(
    ctx: &GpuContext,
    model: M,
    params: MppiParams<f32, NU>,
    launch: Launch,
    x0: SVector<f32, NX>,
    a: &GpuBenchOptions,
) -> Result<Timing, GpuError>
where
    M: GpuModel<NX, NU>,
{
    let (mut engine, mut mppi) = build::<M, NX, NU>(ctx, model, params, launch, a)?;
    time_steps(a, || mppi.step(&mut engine, &x0, 0.0).map(drop))
}

/// [`time_model`] for a team of `G` vehicles of `NUV` controls, each weighed by its own share
/// (the per-vehicle launch).
fn time_team_weights<M, const NX: usize, const NU: usize, const NUV: usize, const G: usize>(
    ctx: &GpuContext,
    model: M,
    params: MppiParams<f32, NU>,
    x0: SVector<f32, NX>,
    a: &GpuBenchOptions,
) -> Result<Timing, GpuError>
where
    M: GpuModel<NX, NU>,
{
    let (mut engine, mut mppi) = build::<M, NX, NU>(ctx, model, params, Launch::PerVehicle, a)?;
    let mut weighed = PerVehicleWeights::<M, NX, NU, N, NUV, G>::new(&mut engine);
    time_steps(a, || mppi.step(&mut weighed, &x0, 0.0).map(drop))
}

/// The engine and the controller of one configuration.
fn build<M, const NX: usize, const NU: usize>(
    ctx: &GpuContext,
    model: M,
    params: MppiParams<f32, NU>,
    launch: Launch,
    a: &GpuBenchOptions,
) -> Result<(GpuEngine<M, NX, NU, N>, Mppi<f32, NX, NU, N>), GpuError>
where
    M: GpuModel<NX, NU>,
{
    let cfg = params
        .validate(N)
        .map_err(|e| GpuError::Config(e.to_string()))?;
    let opts = GpuEngineOptions {
        launch,
        workgroup_size: a.workgroup,
    };
    let engine = GpuEngine::<M, NX, NU, N>::new(ctx, model, &cfg, opts)?;
    let mppi = Mppi::<f32, NX, NU, N>::new(params).map_err(|e| GpuError::Config(e.to_string()))?;
    Ok((engine, mppi))
}

/// `a.iters` timed calls of `step` after `a.warmup` untimed ones.
fn time_steps(
    a: &GpuBenchOptions,
    mut step: impl FnMut() -> Result<(), GpuError>,
) -> Result<Timing, GpuError> {
    for _ in 0..a.warmup {
        step()?;
    }
    let mut ms = Vec::with_capacity(a.iters);
    for _ in 0..a.iters {
        let t = Instant::now();
        step()?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    let pick = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    Ok(Timing {
        mean_ms: mean,
        median_ms: pick(0.5),
        p90_ms: pick(0.9),
    })
}

fn quad_params<const NU: usize>(k: usize) -> MppiParams<f32, NU> {
    let mut p = MppiParams::<f32, NU>::isotropic(1.0, 2.0, 0.02, k, 50.0);
    p.weighting = Weighting::CostToGo;
    p.u_min = SVector::<f32, NU>::repeat(0.0);
    p.u_max = SVector::<f32, NU>::repeat(6000.0);
    let hover = ForestFlightParams::default().hover_rpm() as f32;
    p.u_init = SVector::<f32, NU>::repeat(hover);
    p
}

/// `m` vehicles side by side at 2 m altitude, hovering, in mppi-sim's partitioned team layout
/// (bodies, then rotors; for one vehicle that is the quadrotor's own layout), zero-padded.
fn quad_state(m: usize) -> SVector<f32, 144> {
    let hover = ForestFlightParams::default().hover_rpm() as f32;
    let mut x = SVector::<f32, 144>::zeros();
    for j in 0..m {
        x[12 * j + 1] = j as f32 * 1.5;
        x[12 * j + 2] = 2.0;
        for r in 0..4 {
            x[12 * m + 4 * j + r] = hover;
        }
    }
    x
}

/// `M` quadrotors in an empty forest, vehicle `j`'s goal `1.5 j` m across, as it starts.
fn team<const M: usize, const NX: usize, const NU: usize>()
-> Result<WgslPlant<TeamFlight<IndexedField, M, NX, NU>>, GpuError> {
    let vehicle = ForestFlightParams::default();
    let mut params = TeamFlightParams::formation(vehicle, M);
    for (j, g) in params.goals.iter_mut().enumerate() {
        *g = [vehicle.goal_x, j as f64 * 1.5, vehicle.goal_z];
    }
    let plant = TeamFlight::new(params, IndexedField::empty())
        .map_err(|e| GpuError::Config(e.to_string()))?;
    WgslPlant::team(plant)
}

fn fig11(ctx: &GpuContext, a: &GpuBenchOptions, rows: &mut Vec<Row>) -> Result<(), GpuError> {
    let ks: &[usize] = if a.quick {
        &[64, 256]
    } else {
        &[128, 256, 512, 1024, 2048, 3000, 4096, 6000, 8192]
    };
    for &k in ks {
        let x = quad_state(1);
        let x1 = SVector::<f32, 16>::from_fn(|i, _| x[i]);
        // Every model is a plant, its WGSL generated.
        let one = WgslPlant::new(ForestFlight {
            params: ForestFlightParams::default(),
            trunks: IndexedField::empty(),
        })?;
        let timing = time_model::<_, 16, 4>(ctx, one, quad_params(k), Launch::PerRollout, x1, a)?;
        report(rows, "fig11", 1, k, timing);
        let x = quad_state(3);
        let x3 = SVector::<f32, 48>::from_fn(|i, _| x[i]);
        let timing = time_model::<_, 48, 12>(
            ctx,
            team::<3, 48, 12>()?,
            quad_params(k),
            a.team_launch,
            x3,
            a,
        )?;
        report(rows, "fig11", 3, k, timing);
        let x9 = quad_state(9);
        let timing = time_model::<_, 144, 36>(
            ctx,
            team::<9, 144, 36>()?,
            quad_params(k),
            a.team_launch,
            x9,
            a,
        )?;
        report(rows, "fig11", 9, k, timing);
        if a.team_launch == Launch::PerVehicle {
            let timing = time_team_weights::<_, 48, 12, 4, 3>(
                ctx,
                team::<3, 48, 12>()?,
                quad_params(k),
                x3,
                a,
            )?;
            report(rows, PER_VEHICLE, 3, k, timing);
            let timing = time_team_weights::<_, 144, 36, 4, 9>(
                ctx,
                team::<9, 144, 36>()?,
                quad_params(k),
                x9,
                a,
            )?;
            report(rows, PER_VEHICLE, 9, k, timing);
        }
    }
    Ok(())
}

/// The teams with weights per vehicle.
const PER_VEHICLE: &str = "fig11-per-vehicle";

fn diffdrive(ctx: &GpuContext, a: &GpuBenchOptions, rows: &mut Vec<Row>) -> Result<(), GpuError> {
    let ks: &[usize] = if a.quick {
        &[128, 256]
    } else {
        &[128, 256, 512, 1024, 2048, 4096, 8192, 16384]
    };
    for &k in ks {
        // MPPI-Generic's protocol: lambda 1, control std 0.2, dt 0.02, 100 steps.
        let mut p = DiffDriveToGoal::benchmark_params(k);
        p.weighting = Weighting::Total;
        let x0 = DiffDriveToGoal::benchmark_start();
        let timing = time_model::<_, 3, 2>(
            ctx,
            WgslPlant::new(DiffDriveToGoal::benchmark())?,
            p,
            Launch::PerRollout,
            x0,
            a,
        )?;
        report(rows, "diffdrive", 1, k, timing);
    }
    Ok(())
}

fn report(rows: &mut Vec<Row>, bench: &'static str, vehicles: usize, rollouts: usize, t: Timing) {
    println!(
        "{bench:9} vehicles {vehicles} rollouts {rollouts:6}: median {:9.3} ms, mean {:9.3} ms, \
         p90 {:9.3} ms",
        t.median_ms, t.mean_ms, t.p90_ms
    );
    rows.push(Row {
        bench,
        vehicles,
        rollouts,
        timing: t,
    });
}

fn write_csv(path: &Path, rows: &[&Row], adapter: &str) -> std::io::Result<()> {
    let mut s = String::from("bench,vehicles,rollouts,horizon,mean_ms,median_ms,p90_ms,adapter\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{N},{:.4},{:.4},{:.4},\"{}\"",
            r.bench,
            r.vehicles,
            r.rollouts,
            r.timing.mean_ms,
            r.timing.median_ms,
            r.timing.p90_ms,
            adapter
        );
    }
    std::fs::write(path, s)
}

/// How a benchmark run ended.
#[derive(Debug)]
pub enum GpuBenchError {
    /// An option is out of range (exit status 2).
    Options(String),
    /// No adapter, or a suite or an output file failed (exit status 1); what failed was
    /// printed.
    Failed(String),
}

impl std::fmt::Display for GpuBenchError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Options(e) | Self::Failed(e) => f.write_str(e),
        }
    }
}

impl std::error::Error for GpuBenchError {}

/// Runs the benchmark: prints a line per size and writes `fig11.csv`, `diffdrive.csv`, their
/// plots and `adapter.txt` into `opts.out`.
pub fn run(opts: &GpuBenchOptions) -> Result<(), GpuBenchError> {
    let args = opts.resolved().map_err(GpuBenchError::Options)?;
    let ctx = GpuContext::new(AdapterPolicy::Any)
        .map_err(|e| GpuBenchError::Failed(format!("gpu-bench: {e}")))?;
    let adapter = ctx.adapter_description();
    let note = if ctx.is_software() {
        " (software adapter: a functional run, not a speed figure)"
    } else {
        ""
    };
    println!("adapter: {adapter}{note}");
    std::fs::create_dir_all(&args.out).map_err(|e| {
        GpuBenchError::Failed(format!(
            "gpu-bench: cannot create {}: {e}",
            args.out.display()
        ))
    })?;
    let _ = std::fs::write(args.out.join("adapter.txt"), format!("{adapter}{note}\n"));
    let mut rows = Vec::new();
    let want = |name: &str| args.only.as_deref().is_none_or(|o| o == name);
    let mut failed = false;
    if want("fig11")
        && let Err(e) = fig11(&ctx, &args, &mut rows)
    {
        eprintln!("gpu-bench fig11: {e}");
        failed = true;
    }
    if want("diffdrive")
        && let Err(e) = diffdrive(&ctx, &args, &mut rows)
    {
        eprintln!("gpu-bench diffdrive: {e}");
        failed = true;
    }
    let fig: Vec<&Row> = rows.iter().filter(|r| r.bench == "fig11").collect();
    let dd: Vec<&Row> = rows.iter().filter(|r| r.bench == "diffdrive").collect();
    let pv: Vec<&Row> = rows.iter().filter(|r| r.bench == PER_VEHICLE).collect();
    for (name, set) in [
        ("fig11.csv", &fig),
        ("diffdrive.csv", &dd),
        ("fig11_per_vehicle.csv", &pv),
    ] {
        if !set.is_empty()
            && let Err(e) = write_csv(&args.out.join(name), set, &adapter)
        {
            eprintln!("gpu-bench: writing {name}: {e}");
            failed = true;
        }
    }
    if !fig.is_empty() {
        let line = |set: &[&Row], m: usize| -> Vec<(f64, f64)> {
            set.iter()
                .filter(|r| r.vehicles == m)
                .map(|r| (r.rollouts as f64, r.timing.median_ms))
                .collect()
        };
        let mut series: Vec<(String, Vec<(f64, f64)>)> = [1, 3, 9]
            .iter()
            .map(|&m| {
                (
                    format!("{m} quadrotor(s), {} states", 16 * m),
                    line(&fig, m),
                )
            })
            .collect();
        for m in [3, 9] {
            if pv.iter().any(|r| r.vehicles == m) {
                series.push((format!("{m} quadrotors, weights per vehicle"), line(&pv, m)));
            }
        }
        // What the paper reports in the text of Sec. VI.D: the 20 ms crossings of 1, 3 and 9
        // quadrotors at about 4000, 1200 and 500 rollouts; 9 at 6000 about six times real time.
        let paper = vec![(
            "paper (Sec. VI.D text): 20 ms at 4000 / 1200 / 500; 9 at 6000 = 6x".to_string(),
            vec![
                (4000.0, 20.0),
                (1200.0, 20.0),
                (500.0, 20.0),
                (6000.0, 120.0),
            ],
        )];
        let title = format!("Fig. 11: time per iteration, N = {N}, on {adapter}");
        if let Err(e) = plot(&args.out.join("fig11"), &title, &series, &paper, Some(20.0)) {
            eprintln!("gpu-bench: fig11.png/.svg: {e}");
            failed = true;
        }
    }
    if !dd.is_empty() {
        let ours = vec![(
            "diff-drive, this engine".to_string(),
            dd.iter()
                .map(|r| (r.rollouts as f64, r.timing.median_ms))
                .collect(),
        )];
        let theirs = vec![(
            "MPPI-Generic, RTX 4090".to_string(),
            vec![(128.0, 0.123), (2048.0, 0.146), (16384.0, 0.389)],
        )];
        let title = format!("Diff-drive benchmark, N = {N}, on {adapter}");
        if let Err(e) = plot(&args.out.join("diffdrive"), &title, &ours, &theirs, None) {
            eprintln!("gpu-bench: diffdrive.png/.svg: {e}");
            failed = true;
        }
    }
    println!("wrote {}", args.out.display());
    if failed {
        return Err(GpuBenchError::Failed(
            "gpu-bench: a suite or a file failed".into(),
        ));
    }
    Ok(())
}
