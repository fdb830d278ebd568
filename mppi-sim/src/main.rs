//! `mppi-sim`: run the paper's scenarios, experiment files and sweeps.
//!
//! ```text
//! mppi-sim cartpole                      # the Sec. VI.A swing-up: plots + summary in out/
//! mppi-sim racecar | quadrotor | team    # the other Sec. VI platforms
//! mppi-sim run experiments/x.toml        # any experiment file: scenario, sweep or comparison
//! mppi-sim sweep experiments/fig2.toml   # a sweep: CSV, table, plot; resumable
//! mppi-sim sweep x.toml --shard 2/8      # one machine's share of it (1-based i/n)
//! mppi-sim merge x.toml out/shard-*      # the shards' CSVs as one sweep's
//! mppi-sim compare experiments/compare/fig3.toml   # MPPI against MPC-DDP, team success rates
//! mppi-sim bench --quick                 # the CPU engines' benchmark suite
//! mppi-sim gpu-bench --quick             # the GPU engine's (Fig. 11, diff-drive)
//! ```
//!
//! `--engine cpu|gpu|auto|reference|batch` (default `auto`: a hardware GPU if present, else the
//! threaded CPU engine) and `--on-engine-error stop|fallback` (default `stop`) apply to every
//! scenario.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mppi_sim::engine::EngineKind;
use mppi_sim::experiment::{
    Experiment, Overrides, Scenario, Shard, Sweep, builtin, merge, run, run_sweep_part,
};

#[derive(Parser)]
#[command(
    name = "mppi-sim",
    version,
    about = "MPPI (Williams et al. 2017) simulations: cart-pole, race car, quadrotor, teams"
)]
struct Cli {
    /// Rollout engine: cpu (threaded, all cores), gpu (any adapter, software included),
    /// auto (a hardware GPU, else cpu; the default), reference (the core's single-threaded
    /// engine) or batch (the SIMD CPU engine: f32 lanes, all cores, for the scenarios whose model
    /// is a plant). For `bench`: the benchmark's engines (repeatable).
    #[arg(long, global = true)]
    engine: Vec<String>,
    /// On an engine error mid-run: stop (the default) or fallback to the CPU engine.
    #[arg(long, global = true)]
    on_engine_error: Option<String>,
    /// Output directory (default: the file's `[output] dir`, `out` for named scenarios).
    #[arg(long, global = true)]
    out: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args)]
struct ScenarioArgs {
    /// Override the number of rollouts.
    #[arg(long)]
    rollouts: Option<usize>,
    /// Override the exploration factor nu.
    #[arg(long)]
    nu: Option<f64>,
    /// Override the seed.
    #[arg(long)]
    seed: Option<u64>,
}

#[derive(Subcommand)]
enum Command {
    /// Cart-pole swing-up (Sec. VI.A).
    Cartpole(ScenarioArgs),
    /// Race car on the elliptical track (Sec. VI.B).
    Racecar(ScenarioArgs),
    /// Quadrotor through a forest (Sec. VI.C).
    Quadrotor(ScenarioArgs),
    /// Team of quadrotors through a forest (Sec. VI.D).
    Team(ScenarioArgs),
    /// Run an experiment file: a scenario file, a sweep file (as `sweep` does) or a comparison
    /// file (as `compare` does).
    Run {
        /// The experiment TOML.
        file: PathBuf,
        #[command(flatten)]
        flags: ScenarioArgs,
    },
    /// MPPI against MPC-DDP, and the team success rates (Figs. 3-5, 7-10): a
    /// `fig*.toml` with `comparison = "fig3"`, fig4-5, fig7-8 or fig9-10 (see
    /// `mppi_sim::compare::file`).
    #[cfg(feature = "ddp")]
    Compare {
        /// The comparison TOML.
        file: PathBuf,
        /// Fly only shard I of N of the team runs (fig9-10; flight j is shard j % N + 1),
        /// into `<output>/shard-I-of-N` unless `--out` is given; `merge` joins them.
        #[arg(long, value_name = "I/N", allow_hyphen_values = true)]
        shard: Option<String>,
    },
    /// Run (or resume) a sweep file.
    Sweep {
        /// The sweep TOML.
        file: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Run only shard I of N (1 <= I <= N; point j of the grid is shard j % N + 1), into
        /// `<output>/shard-I-of-N` unless `--out` is given; no plot (`merge` draws it).
        #[arg(long, value_name = "I/N", allow_hyphen_values = true)]
        shard: Option<String>,
    },
    /// Merge the CSVs of a sweep's shards (or any of its output directories) into one
    /// (default: the sweep's `output`); a missing point leaves a partial merge, which
    /// `sweep --out <that directory>` completes. Given a team comparison (fig9-10), joins its
    /// shards' runs.
    Merge {
        /// The sweep TOML (or team comparison) the shards ran.
        file: PathBuf,
        /// The shards' output directories (or their results CSVs).
        #[arg(required = true, value_name = "SHARD_DIR")]
        dirs: Vec<PathBuf>,
        /// Exit 1 (after writing) unless every point is present.
        #[arg(long)]
        complete: bool,
    },
    /// The CPU engines' whole-control-step benchmark (the engines by
    /// `--engine batch|batch-baseline|threaded-scalar|reference-1-thread`; output in `--out`,
    /// default `target/mppi-bench`).
    Bench {
        /// A smoke run: the smallest sizes only.
        #[arg(long)]
        quick: bool,
        /// Suites: diffdrive, quadrotor, quadrotor-plant, cartpole, scaling-n, scaling-threads
        /// (repeatable; default all).
        #[arg(long)]
        suite: Vec<String>,
        /// Exactly this many timed control steps per case.
        #[arg(long)]
        samples: Option<usize>,
        /// Weight with the adaptive temperature at this effective-sample-size fraction of K,
        /// in (0, 1] (default: the paper's coupled temperature).
        #[arg(long)]
        ess_fraction: Option<f32>,
    },
    /// The GPU engine's benchmark on whatever adapter is present: Fig. 11 (1, 3 and 9
    /// quadrotors) and the diff-drive protocol; CSV and PNG in `--out` (default
    /// `gpu-bench-out`).
    GpuBench {
        /// The smallest sizes only, at most 3 timed iterations.
        #[arg(long)]
        quick: bool,
        /// Timed control steps per size.
        #[arg(long, default_value_t = 50)]
        iters: usize,
        /// Untimed control steps before them.
        #[arg(long, default_value_t = 5)]
        warmup: usize,
        /// One suite only: fig11 or diffdrive.
        #[arg(long)]
        only: Option<String>,
        /// The per-rollout kernel's workgroup size.
        #[arg(long, default_value_t = 64)]
        workgroup: u32,
        /// The teams' launch: per-vehicle (the default) or per-rollout.
        #[arg(long, default_value = "per-vehicle")]
        team_launch: String,
    },
}

fn main() -> ExitCode {
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn bench(
    quick: bool,
    suites: &[String],
    engines: &[String],
    samples: Option<usize>,
    ess_fraction: Option<f32>,
    out: &Path,
) -> Result<(), Box<dyn std::error::Error>> {
    use mppi_core::update::{EssTarget, Temperature};
    use mppi_sim::batch::bench::{self, BenchOptions};
    let mut opts = if quick {
        BenchOptions::quick()
    } else {
        BenchOptions::default()
    };
    opts.suites = suites.to_vec();
    opts.engines = engines
        .iter()
        .map(|e| {
            bench::BenchEngine::from_name(e).ok_or_else(|| {
                format!(
                    "bench: unknown engine `{e}` (expected batch, batch-baseline, \
                     threaded-scalar or reference-1-thread)"
                )
            })
        })
        .collect::<Result<_, _>>()?;
    match samples {
        Some(0) => return Err("--samples needs a positive count".into()),
        Some(n) => {
            opts.min_samples = n;
            opts.max_samples = n;
            opts.budget = std::time::Duration::ZERO;
        }
        None => {}
    }
    match ess_fraction {
        Some(f) if f > 0.0 && f <= 1.0 => {
            opts.temperature = Temperature::Adaptive(EssTarget::Fraction(f));
        }
        Some(f) => return Err(format!("--ess-fraction {f}: must be in (0, 1]").into()),
        None => {}
    }
    let machine = bench::Machine::detect();
    println!(
        "machine: {} ({} threads, batched engine uses {})",
        machine.cpu, machine.threads, machine.isa
    );
    let (_, _, files) =
        bench::run_and_write(&opts, out, |r| println!("{}", bench::format_record(r)))?;
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

fn with_policy(mut exp: Experiment, policy: Option<&str>) -> Experiment {
    if let Some(p) = policy {
        exp.on_engine_error = Some(p.to_string());
    }
    exp
}

fn single(
    exp: &Experiment,
    cli_engine: Option<EngineKind>,
    flags: &ScenarioArgs,
    out: &Path,
) -> Result<(), Box<dyn std::error::Error>> {
    let engine = exp.engine_kind(cli_engine)?;
    let o = Overrides {
        rollouts: flags.rollouts,
        nu: flags.nu,
        seed: flags.seed,
    };
    let report = run(exp, engine, &o, Some(out))?;
    print!("{}", report.summary());
    Ok(())
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let cli = Cli::parse();
    match &cli.command {
        Command::Bench {
            quick,
            suite,
            samples,
            ess_fraction,
        } => {
            let out = cli
                .out
                .clone()
                .unwrap_or_else(|| PathBuf::from("target/mppi-bench"));
            return bench(*quick, suite, &cli.engine, *samples, *ess_fraction, &out);
        }
        Command::GpuBench {
            quick,
            iters,
            warmup,
            only,
            workgroup,
            team_launch,
        } => {
            use mppi_host_gpu::gpu::Launch;
            use mppi_sim::gpu_bench::{GpuBenchError, GpuBenchOptions};
            let team_launch = match team_launch.as_str() {
                "per-vehicle" => Ok(Launch::PerVehicle),
                "per-rollout" => Ok(Launch::PerRollout),
                other => Err(GpuBenchError::Options(format!(
                    "--team-launch {other}: must be per-vehicle or per-rollout"
                ))),
            };
            let result = team_launch.and_then(|team_launch| {
                mppi_sim::gpu_bench::run(&GpuBenchOptions {
                    out: cli.out.clone().unwrap_or_else(|| "gpu-bench-out".into()),
                    quick: *quick,
                    iters: *iters,
                    warmup: *warmup,
                    only: only.clone(),
                    workgroup: *workgroup,
                    team_launch,
                })
            });
            return match result {
                Err(GpuBenchError::Options(e)) => {
                    eprintln!("{e}");
                    std::process::exit(2);
                }
                other => Ok(other?),
            };
        }
        _ => {}
    }
    let engine: Option<EngineKind> = match cli.engine.as_slice() {
        [] => None,
        [one] => Some(one.parse()?),
        _ => return Err("--engine is given more than once".into()),
    };
    let policy = cli.on_engine_error.as_deref();
    if let Some(p) = policy {
        p.parse::<mppi_sim::engine::ErrorPolicy>()?;
    }
    let named = |s: Scenario| -> Result<Experiment, Box<dyn std::error::Error>> {
        let (name, text) = builtin(s);
        Ok(with_policy(
            Experiment::parse(text, Path::new(name))?,
            policy,
        ))
    };
    match &cli.command {
        Command::Cartpole(k) | Command::Racecar(k) | Command::Quadrotor(k) | Command::Team(k) => {
            let scenario = match &cli.command {
                Command::Cartpole(_) => Scenario::Cartpole,
                Command::Racecar(_) => Scenario::Racecar,
                Command::Quadrotor(_) => Scenario::Quadrotor,
                _ => Scenario::Team,
            };
            let exp = named(scenario)?;
            let out = cli.out.clone().unwrap_or_else(|| PathBuf::from("out"));
            single(&exp, engine, k, &out)
        }
        Command::Run { file, flags } => {
            #[cfg(feature = "ddp")]
            if is_comparison_file(file) {
                refuse_scenario_flags(flags, "comparison")?;
                print!(
                    "{}",
                    mppi_sim::compare::run_file(file, cli.out.as_deref(), engine)?
                );
                return Ok(());
            }
            if is_sweep_file(file) {
                refuse_scenario_flags(flags, "sweep")?;
                return sweep_file(file, false, None, engine, policy, cli.out.as_deref());
            }
            let exp = with_policy(Experiment::load(file)?, policy);
            let out = cli.out.clone().unwrap_or_else(|| exp.output.dir.clone());
            single(&exp, engine, flags, &out)
        }
        #[cfg(feature = "ddp")]
        Command::Compare { file, shard } => {
            let shard: Option<Shard> = shard.as_deref().map(str::parse).transpose()?;
            print!(
                "{}",
                mppi_sim::compare::run_file_part(file, cli.out.as_deref(), engine, shard)?
            );
            Ok(())
        }
        Command::Sweep { file, quiet, shard } => {
            // Checked before the sweep loads: a bad flag is refused at once.
            let shard: Option<Shard> = shard.as_deref().map(str::parse).transpose()?;
            sweep_file(file, *quiet, shard, engine, policy, cli.out.as_deref())
        }
        Command::Merge {
            file,
            dirs,
            complete,
        } => {
            #[cfg(feature = "ddp")]
            if is_comparison_file(file) {
                return merge_comparison(file, dirs, cli.out.as_deref(), engine, *complete);
            }
            let sweep = Sweep::load(file)?;
            let engine = sweep.experiment.engine_kind(engine)?;
            let out = cli
                .out
                .clone()
                .unwrap_or_else(|| sweep.spec.output.dir.clone());
            let report = merge(&sweep, engine, dirs, &out)?;
            for note in &report.notes {
                println!("note: {note}");
            }
            println!(
                "merged {} of {} points from {} inputs into {}{}",
                report.rows.len(),
                report.points,
                dirs.len(),
                out.display(),
                if report.is_complete() {
                    ""
                } else {
                    " (a partial merge: the missing points are listed below)"
                }
            );
            print!("{}", report.markdown());
            for f in &report.files {
                println!("wrote {}", f.display());
            }
            if report.is_complete() {
                return Ok(());
            }
            const SHOWN: usize = 100;
            println!(
                "partial merge: {} of {} points missing:",
                report.missing.len(),
                report.points
            );
            for p in report.missing.iter().take(SHOWN) {
                println!("  missing {}", mppi_sim::experiment::shard::name_point(p));
            }
            if report.missing.len() > SHOWN {
                println!("  ... and {} more", report.missing.len() - SHOWN);
            }
            println!(
                "`mppi-sim sweep {} --out {}` runs just these",
                file.display(),
                out.display()
            );
            if *complete {
                return Err(format!(
                    "--complete: {} of {} points are missing",
                    report.missing.len(),
                    report.points
                )
                .into());
            }
            Ok(())
        }
        Command::Bench { .. } | Command::GpuBench { .. } => Ok(()),
    }
}

/// `sweep`: runs (or resumes) the sweep file `file`, or its shard.
fn sweep_file(
    file: &Path,
    quiet: bool,
    shard: Option<Shard>,
    engine: Option<EngineKind>,
    policy: Option<&str>,
    out: Option<&Path>,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut sweep = Sweep::load(file)?;
    sweep.experiment = with_policy(sweep.experiment, policy);
    let engine = sweep.experiment.engine_kind(engine)?;
    let out = out.map_or_else(
        || match shard {
            Some(s) => sweep.spec.output.dir.join(s.dir_name()),
            None => sweep.spec.output.dir.clone(),
        },
        Path::to_path_buf,
    );
    let report = run_sweep_part(&sweep, engine, &out, shard, !quiet)?;
    for note in &report.notes {
        println!("note: {note}");
    }
    if let Some(s) = shard {
        let points = sweep.points(engine).len();
        println!(
            "shard {s}: {} of the grid's {points} points",
            s.share(points)
        );
    }
    println!(
        "{} runs done, {} already in the CSV",
        report.ran, report.skipped
    );
    print!("{}", report.markdown());
    for f in &report.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// Refuses `run`'s flags that set a scenario file's `[controller]` for a `what` file, which
/// sweeps its `[grid]` instead.
fn refuse_scenario_flags(flags: &ScenarioArgs, what: &str) -> Result<(), String> {
    if flags.rollouts.is_some() || flags.nu.is_some() || flags.seed.is_some() {
        return Err(format!(
            "run: --rollouts, --nu and --seed set a scenario file's [controller]; a {what} file \
             sweeps its [grid]"
        ));
    }
    Ok(())
}

/// Whether `file` is a sweep (a top-level `experiment`); an unreadable file is left to the
/// scenario loader, which names the problem.
fn is_sweep_file(file: &Path) -> bool {
    mppi_sim::experiment::files::read_text(file, mppi_sim::experiment::files::TOML_LIMIT).is_ok_and(
        |t| toml::from_str::<toml::Table>(&t).is_ok_and(|t| t.contains_key("experiment")),
    )
}

/// Whether `file` is a comparison (a top-level `comparison`) rather than a sweep or a scenario; an
/// unreadable file is left to the other loaders, which name the problem.
#[cfg(feature = "ddp")]
fn is_comparison_file(file: &Path) -> bool {
    mppi_sim::experiment::files::read_text(file, mppi_sim::experiment::files::TOML_LIMIT)
        .is_ok_and(|t| mppi_sim::compare::is_comparison(&t))
}

/// `merge` of a team comparison's shards.
#[cfg(feature = "ddp")]
fn merge_comparison(
    file: &Path,
    dirs: &[PathBuf],
    out: Option<&Path>,
    engine: Option<EngineKind>,
    complete: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let (out, report) = mppi_sim::compare::merge_file(file, dirs, out, engine)?;
    for note in &report.notes {
        println!("note: {note}");
    }
    println!(
        "merged {} of {} flights from {} inputs into {}",
        report.merged,
        report.flights,
        dirs.len(),
        out.display()
    );
    print!("{}", report.summary);
    if report.is_complete() {
        return Ok(());
    }
    println!(
        "partial merge: {} flights missing (their points are left out of the summary):",
        report.missing.len()
    );
    for key in report.missing.iter().take(100) {
        println!("  missing {key}");
    }
    if report.missing.len() > 100 {
        println!("  ... and {} more", report.missing.len() - 100);
    }
    if complete {
        return Err(format!("--complete: {} flights are missing", report.missing.len()).into());
    }
    Ok(())
}
