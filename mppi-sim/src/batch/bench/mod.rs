//! The whole-control-step benchmark suite of the CPU engines: timings, CSV and plots.
//!
//! Each case runs the controller in closed loop (one [`Mppi::step`] per control period, the
//! true system advanced by the model's Euler step) and times every control step. Reported:
//! median, p90 and minimum per step, and rollout-steps per second `K N / median`.
//!
//! Suites (see `docs/performance.md`):
//! 1. `diffdrive`: MPPI-Generic's CPU protocol, `K = 128 .. 16384`, `N = 100`;
//! 2. `quadrotor`: the paper's single quadrotor, `K = 1000, 4000`, `N = 100`, hand-written for
//!    the lanes (16 trunks scanned), and `quadrotor-plant`: the same task as the plant
//!    [`ForestFlight`], the trunks found by the ring search every engine shares;
//! 3. `cartpole`: the swing-up, `K = 256, 1024, 4096`, `N = 50`;
//! 4. `scaling-n` and `scaling-threads`: diff-drive time against `N` and the thread count
//!    (time against `K` is suite 1).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mppi_core::nalgebra::SVector;
use mppi_core::plant::PlantModel;
use mppi_core::update::Temperature;
use mppi_core::{Dynamics, Mppi, MppiParams, ParamError, ReferenceEngine, RolloutEngine};
use mppi_host_gpu::cpu::{BatchEngine, BatchModel, Isa, ThreadedEngine, Workers};

use super::{
    BenchQuadrotor, CartPole, CartPoleForceSwingUp, DiffDrive, DiffDriveToGoal, Flight,
    ForestFlight,
};

mod plot;

pub use plot::plot;

/// Lanes per block of the batched engine in the suite (the engine default: two AVX-512
/// registers per value, which gives the polynomial chains two independent streams).
pub const LANES: usize = 32;

/// ROS 2 nav2's CPU MPPI on the diff-drive protocol, as published by MPPI-Generic (Vlahov et
/// al. 2024) on an Intel i9-13900K: `(K, ms per control step)`.
pub const NAV2_PUBLISHED_MS: [(u32, f64); 3] = [(128, 0.393), (2048, 6.74), (16384, 62.26)];

/// The targets of the issue on a 2-core machine: `(suite, K, ms)`.
pub const TARGETS_MS: [(&str, u32, f64); 4] = [
    ("diffdrive", 2048, 3.0),
    ("diffdrive", 16384, 25.0),
    ("quadrotor", 4000, 5.0),
    ("cartpole", 4096, 0.5),
];

/// The engines a case can run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchEngine {
    /// [`BatchEngine`] with the widest instruction set available.
    Batch,
    /// [`BatchEngine`] forced to the baseline instruction set.
    BatchBaseline,
    /// [`ThreadedEngine`] (the core's scalar rollout, threaded).
    Threaded,
    /// The core's single-threaded [`ReferenceEngine`].
    Reference,
}

impl BenchEngine {
    /// Every engine, fastest first.
    pub const ALL: [BenchEngine; 4] = [
        BenchEngine::Batch,
        BenchEngine::BatchBaseline,
        BenchEngine::Threaded,
        BenchEngine::Reference,
    ];

    /// The engine of a name ([`BenchEngine::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|e| e.name() == name)
    }

    /// The name in the CSV and the plots.
    pub fn name(self) -> &'static str {
        match self {
            Self::Batch => "batch",
            Self::BatchBaseline => "batch-baseline",
            Self::Threaded => "threaded-scalar",
            Self::Reference => "reference-1-thread",
        }
    }
}

/// How long and what to measure.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Measuring time per case (after warm-up).
    pub budget: Duration,
    /// Fewest timed control steps per case.
    pub min_samples: usize,
    /// Most timed control steps per case.
    pub max_samples: usize,
    /// Untimed control steps before measuring.
    pub warmup: usize,
    /// A smoke run for CI: the smallest sizes only.
    pub quick: bool,
    /// Suites to run (`diffdrive`, `quadrotor`, `quadrotor-plant`, `cartpole`, `scaling-n`, `scaling-threads`);
    /// empty means all.
    pub suites: Vec<String>,
    /// Engines to compare in the model suites; empty means all.
    pub engines: Vec<BenchEngine>,
    /// The weights' temperature of every case (default: the paper's, coupled to `lambda`); an
    /// adaptive one measures what its fit and stored-cost update cost.
    pub temperature: Temperature<f32>,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            budget: Duration::from_millis(400),
            min_samples: 15,
            max_samples: 400,
            warmup: 3,
            quick: false,
            suites: Vec::new(),
            engines: Vec::new(),
            temperature: Temperature::Coupled,
        }
    }
}

impl BenchOptions {
    /// The CI smoke settings: a few steps of the smallest cases.
    pub fn quick() -> Self {
        Self {
            budget: Duration::from_millis(5),
            min_samples: 3,
            max_samples: 5,
            warmup: 1,
            quick: true,
            suites: Vec::new(),
            engines: Vec::new(),
            temperature: Temperature::Coupled,
        }
    }

    fn wants(&self, suite: &str) -> bool {
        self.suites.is_empty() || self.suites.iter().any(|s| s == suite)
    }
}

/// One measured case.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchRecord {
    /// Suite name.
    pub suite: &'static str,
    /// Model name.
    pub model: &'static str,
    /// Engine name ([`BenchEngine::name`]).
    pub engine: &'static str,
    /// Instruction set of the hot loop (`scalar` for the non-batched engines).
    pub isa: &'static str,
    /// Worker threads.
    pub threads: usize,
    /// Rollouts `K`.
    pub rollouts: u32,
    /// Horizon `N`.
    pub horizon: usize,
    /// Timed control steps.
    pub samples: usize,
    /// Median time per control step (ms).
    pub median_ms: f64,
    /// 90th percentile (ms).
    pub p90_ms: f64,
    /// Fastest step (ms).
    pub min_ms: f64,
    /// `K N / median`, rollout-steps per second.
    pub rollout_steps_per_s: f64,
}

/// The machine the suite ran on.
#[derive(Clone, Debug, PartialEq)]
pub struct Machine {
    /// `model name` from `/proc/cpuinfo` (what `lscpu` prints), or `unknown`.
    pub cpu: String,
    /// Hardware threads available to this process.
    pub threads: usize,
    /// The instruction set the batched engine picked.
    pub isa: &'static str,
}

impl Machine {
    /// Describes the running machine.
    pub fn detect() -> Self {
        // About 1 KiB per hardware thread: 16 MiB covers thousands of them.
        let cpu = crate::experiment::files::read_text(Path::new("/proc/cpuinfo"), 16 << 20)
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split(':').nth(1))
                    .map(|v| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".to_string());
        Self {
            cpu,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            isa: Isa::detect().name(),
        }
    }
}

/// Why the suite could not finish.
#[derive(Debug)]
#[non_exhaustive]
pub enum BenchError {
    /// A benchmark's parameters were refused.
    Params(ParamError),
    /// The worker threads could not be started.
    Engine(mppi_host_gpu::cpu::CpuEngineError),
    /// Writing the CSV failed.
    Io(std::io::Error),
    /// Drawing a plot failed.
    Plot(String),
}

impl core::fmt::Display for BenchError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Params(e) => write!(f, "benchmark parameters: {e}"),
            Self::Engine(e) => write!(f, "engine: {e}"),
            Self::Io(e) => write!(f, "writing results: {e}"),
            Self::Plot(e) => write!(f, "plotting: {e}"),
        }
    }
}

impl std::error::Error for BenchError {}

impl From<ParamError> for BenchError {
    fn from(e: ParamError) -> Self {
        Self::Params(e)
    }
}
impl From<mppi_host_gpu::cpu::CpuEngineError> for BenchError {
    fn from(e: mppi_host_gpu::cpu::CpuEngineError) -> Self {
        Self::Engine(e)
    }
}
impl From<std::io::Error> for BenchError {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e)
    }
}

/// What a case measures: model, parameters and start state.
struct Case<'a, M, const NX: usize, const NU: usize> {
    suite: &'static str,
    name: &'static str,
    model: &'a M,
    params: MppiParams<f32, NU>,
    x0: SVector<f32, NX>,
}

/// Times closed-loop control steps of `engine`.
fn time_steps<E, M, const NX: usize, const NU: usize, const N: usize>(
    engine: &mut E,
    case: &Case<'_, M, NX, NU>,
    opts: &BenchOptions,
) -> Result<Vec<f64>, BenchError>
where
    E: RolloutEngine<f32, NX, NU, N>,
    M: Dynamics<f32, NX, NU>,
{
    let mut params = case.params;
    params.temperature = opts.temperature;
    let mut mppi = Mppi::<f32, NX, NU, N>::new(params)?;
    let dt = case.params.dt;
    let mut x = case.x0;
    let mut t = 0.0f32;
    let mut samples = Vec::new();
    let mut spent = Duration::ZERO;
    let mut step = 0usize;
    loop {
        let start = Instant::now();
        let out = mppi.step(engine, &x, t);
        let took = start.elapsed();
        let Ok(out) = out else { break };
        x = case.model.step(&x, &out.control, t, dt);
        t += dt;
        if x.iter().any(|v| !v.is_finite()) {
            x = case.x0;
        }
        step += 1;
        if step > opts.warmup {
            samples.push(took.as_secs_f64() * 1e3);
            spent += took;
        }
        let enough = samples.len() >= opts.min_samples && spent >= opts.budget;
        if enough || samples.len() >= opts.max_samples {
            break;
        }
    }
    Ok(samples)
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    let (a, b) = (
        sorted.get(lo).copied().unwrap_or(f64::NAN),
        sorted.get(hi).copied().unwrap_or(f64::NAN),
    );
    a + (b - a) * (pos - lo as f64)
}

/// Runs one case on one engine and summarises it.
fn run_case<M, const NX: usize, const NU: usize, const N: usize>(
    case: &Case<'_, M, NX, NU>,
    kind: BenchEngine,
    threads: Option<usize>,
    opts: &BenchOptions,
) -> Result<BenchRecord, BenchError>
where
    M: BatchModel<NX, NU, LANES> + Dynamics<f32, NX, NU> + mppi_core::Cost<f32, NX> + Clone + Sync,
{
    let workers = match threads {
        Some(n) => Workers::with_threads(n)?,
        None => Workers::global(),
    };
    let used_threads = workers.threads();
    let (samples, isa, threads) = match kind {
        BenchEngine::Batch | BenchEngine::BatchBaseline => {
            let mut e = BatchEngine::<M, NU, N, LANES>::with_workers(case.model.clone(), workers);
            if kind == BenchEngine::BatchBaseline {
                e.set_isa(Isa::Baseline)?;
            }
            let isa = e.isa().name();
            (
                time_steps::<_, _, NX, NU, N>(&mut e, case, opts)?,
                isa,
                used_threads,
            )
        }
        BenchEngine::Threaded => {
            let mut e =
                ThreadedEngine::<_, _, f32, NU, N>::with_workers(case.model, case.model, workers);
            (
                time_steps::<_, _, NX, NU, N>(&mut e, case, opts)?,
                "scalar",
                used_threads,
            )
        }
        BenchEngine::Reference => {
            let mut e = ReferenceEngine::<_, _, f32, NU, N>::new(case.model, case.model);
            (
                time_steps::<_, _, NX, NU, N>(&mut e, case, opts)?,
                "scalar",
                1,
            )
        }
    };
    let mut sorted = samples.clone();
    sorted.sort_by(f64::total_cmp);
    let median = quantile(&sorted, 0.5);
    let k = case.params.rollouts as u32;
    Ok(BenchRecord {
        suite: case.suite,
        model: case.name,
        engine: kind.name(),
        isa,
        threads,
        rollouts: k,
        horizon: N,
        samples: samples.len(),
        median_ms: median,
        p90_ms: quantile(&sorted, 0.9),
        min_ms: sorted.first().copied().unwrap_or(f64::NAN),
        rollout_steps_per_s: f64::from(k) * N as f64 / (median * 1e-3),
    })
}

/// Prints a record as one line (the binary's progress output).
pub fn format_record(r: &BenchRecord) -> String {
    format!(
        "{:<16} {:<10} {:<19} {:<8} thr {:>2}  K {:>5}  N {:>3}  median {:>9.3} ms  p90 {:>9.3} ms  {:>8.1} M rollout-steps/s",
        r.suite,
        r.model,
        r.engine,
        r.isa,
        r.threads,
        r.rollouts,
        r.horizon,
        r.median_ms,
        r.p90_ms,
        r.rollout_steps_per_s / 1e6
    )
}

/// Runs the selected suites, calling `progress` after each case.
pub fn run_suite(
    opts: &BenchOptions,
    mut progress: impl FnMut(&BenchRecord),
) -> Result<Vec<BenchRecord>, BenchError> {
    let mut out = Vec::new();
    let mut push = |r: BenchRecord, out: &mut Vec<BenchRecord>| {
        progress(&r);
        out.push(r);
    };
    let all: Vec<BenchEngine> = BenchEngine::ALL
        .into_iter()
        .filter(|e| opts.engines.is_empty() || opts.engines.contains(e))
        .collect();
    let dd: DiffDrive = PlantModel(DiffDriveToGoal::benchmark());
    let dd_case = |suite, k| Case {
        suite,
        name: "diffdrive",
        model: &dd,
        params: DiffDriveToGoal::benchmark_params(k),
        x0: DiffDriveToGoal::benchmark_start(),
    };
    if opts.wants("diffdrive") {
        let ks: &[usize] = if opts.quick {
            &[128]
        } else {
            &[128, 256, 512, 1024, 2048, 4096, 8192, 16384]
        };
        for &k in ks {
            for &kind in &all {
                let r = run_case::<_, 3, 2, 100>(&dd_case("diffdrive", k), kind, None, opts)?;
                push(r, &mut out);
            }
        }
    }
    if opts.wants("quadrotor") {
        let q = BenchQuadrotor::benchmark();
        let ks: &[usize] = if opts.quick { &[64] } else { &[1000, 4000] };
        for &k in ks {
            let case = Case {
                suite: "quadrotor",
                name: "quadrotor",
                model: &q,
                params: q.benchmark_params(k),
                x0: q.hover_state(),
            };
            for &kind in &all {
                push(
                    run_case::<_, 16, 4, 100>(&case, kind, None, opts)?,
                    &mut out,
                );
            }
        }
    }
    if opts.wants("quadrotor-plant") {
        // The same forest as the plant: its trunks found by the ring search every engine
        // shares rather than scanned in lanes.
        let f = ForestFlight::benchmark();
        let plant: Flight = PlantModel(f.clone());
        let ks: &[usize] = if opts.quick { &[64] } else { &[1000, 4000] };
        for &k in ks {
            let case = Case {
                suite: "quadrotor-plant",
                name: "quadrotor-plant",
                model: &plant,
                params: f.benchmark_params(k),
                x0: f.benchmark_start(),
            };
            for &kind in &all {
                push(
                    run_case::<_, 16, 4, 100>(&case, kind, None, opts)?,
                    &mut out,
                );
            }
        }
    }
    if opts.wants("cartpole") {
        let c = CartPole::default();
        let ks: &[usize] = if opts.quick {
            &[64]
        } else {
            &[256, 1024, 4096]
        };
        for &k in ks {
            let case = Case {
                suite: "cartpole",
                name: "cartpole",
                model: &c,
                params: CartPoleForceSwingUp::benchmark_params(k),
                x0: SVector::zeros(),
            };
            for &kind in &all {
                push(run_case::<_, 5, 1, 50>(&case, kind, None, opts)?, &mut out);
            }
        }
    }
    if opts.wants("scaling-n") {
        let k = if opts.quick { 64 } else { 2048 };
        let case = dd_case("scaling-n", k);
        let b = BenchEngine::Batch;
        push(run_case::<_, 3, 2, 25>(&case, b, None, opts)?, &mut out);
        push(run_case::<_, 3, 2, 50>(&case, b, None, opts)?, &mut out);
        push(run_case::<_, 3, 2, 100>(&case, b, None, opts)?, &mut out);
        push(run_case::<_, 3, 2, 200>(&case, b, None, opts)?, &mut out);
        push(run_case::<_, 3, 2, 400>(&case, b, None, opts)?, &mut out);
    }
    if opts.wants("scaling-threads") {
        let max = std::thread::available_parallelism().map_or(1, |n| n.get());
        let mut counts: Vec<usize> = (0..)
            .map(|p| 1usize << p)
            .take_while(|&n| n <= max)
            .collect();
        if counts.last() != Some(&max) {
            counts.push(max);
        }
        let ks: &[usize] = if opts.quick { &[64] } else { &[2048, 16384] };
        for &k in ks {
            for &n in &counts {
                let case = dd_case("scaling-threads", k);
                push(
                    run_case::<_, 3, 2, 100>(&case, BenchEngine::Batch, Some(n), opts)?,
                    &mut out,
                );
            }
        }
    }
    Ok(out)
}

/// The CSV of the records (with the machine in a leading comment line).
pub fn to_csv(machine: &Machine, records: &[BenchRecord]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# cpu: {}; threads: {}; batched isa: {}",
        machine.cpu, machine.threads, machine.isa
    );
    s.push_str("suite,model,engine,isa,threads,rollouts,horizon,samples,median_ms,p90_ms,min_ms,rollout_steps_per_s\n");
    for r in records {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{:.6},{:.6},{:.6},{:.0}",
            r.suite,
            r.model,
            r.engine,
            r.isa,
            r.threads,
            r.rollouts,
            r.horizon,
            r.samples,
            r.median_ms,
            r.p90_ms,
            r.min_ms,
            r.rollout_steps_per_s
        );
    }
    s
}

/// A line series for a plot.
/// Runs the suites and writes `cpu_bench.csv` and the plots into `dir` (created if missing).
pub fn run_and_write(
    opts: &BenchOptions,
    dir: &Path,
    progress: impl FnMut(&BenchRecord),
) -> Result<(Machine, Vec<BenchRecord>, Vec<PathBuf>), BenchError> {
    std::fs::create_dir_all(dir)?;
    let machine = Machine::detect();
    let records = run_suite(opts, progress)?;
    let csv = dir.join("cpu_bench.csv");
    std::fs::write(&csv, to_csv(&machine, &records))?;
    let mut files = vec![csv];
    files.extend(plot(dir, &machine, &records)?);
    Ok((machine, records, files))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert!((quantile(&v, 0.9) - 4.6).abs() < 1e-12);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn quick_suite_writes_csv_and_plots() {
        let dir = std::env::temp_dir().join(format!("mppi-bench-test-{}", std::process::id()));
        let mut opts = BenchOptions::quick();
        opts.suites = vec!["cartpole".into(), "scaling-threads".into()];
        let (_, records, files) = run_and_write(&opts, &dir, |_| {}).unwrap();
        assert!(records.iter().all(|r| r.median_ms > 0.0 && r.samples >= 3));
        let csv = std::fs::read_to_string(dir.join("cpu_bench.csv")).unwrap();
        assert_eq!(csv.lines().count(), 2 + records.len());
        assert!(files.iter().all(|f| f.exists()));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
