//! `mppi-sim`: run the paper's scenarios, experiment files and sweeps.
//!
//! ```text
//! mppi-sim cartpole                      # the Sec. VI.A swing-up: plots + summary in out/
//! mppi-sim racecar | quadrotor | team    # the other Sec. VI platforms
//! mppi-sim run experiments/x.toml        # any experiment file
//! mppi-sim sweep experiments/fig2.toml   # a sweep: CSV, table, plot; resumable
//! ```

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mppi_sim::engine::EngineKind;
use mppi_sim::experiment::{Experiment, Overrides, Scenario, Sweep, builtin, run, run_sweep};

#[derive(Parser)]
#[command(
    name = "mppi-sim",
    version,
    about = "MPPI (Williams et al. 2017) simulations: cart-pole, race car, quadrotor, teams"
)]
struct Cli {
    /// Rollout engine: cpu (the core's reference engine), gpu, or auto.
    #[arg(long, global = true)]
    engine: Option<String>,
    /// Output directory (default: the file's `[output] dir`, `out` for named scenarios).
    #[arg(long, global = true)]
    out: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args)]
struct Knobs {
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
    Cartpole(Knobs),
    /// Race car on the elliptical track (Sec. VI.B).
    Racecar(Knobs),
    /// Quadrotor through a forest (Sec. VI.C).
    Quadrotor(Knobs),
    /// Team of quadrotors through a forest (Sec. VI.D).
    Team(Knobs),
    /// Run an experiment file.
    Run {
        /// The experiment TOML.
        file: PathBuf,
        #[command(flatten)]
        knobs: Knobs,
    },
    /// MPPI against MPC-DDP, and the team success rates (Figs. 3-5, 7-10): a
    /// `fig*.toml` of kind fig3, fig4-5, fig7-8 or fig9-10 (see `mppi_sim::compare`).
    #[cfg(feature = "ddp")]
    Compare {
        /// The comparison TOML.
        file: PathBuf,
    },
    /// Run (or resume) a sweep file.
    Sweep {
        /// The sweep TOML.
        file: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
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

fn single(
    exp: &Experiment,
    cli_engine: Option<EngineKind>,
    knobs: &Knobs,
    out: &Path,
) -> Result<(), Box<dyn std::error::Error>> {
    let engine = exp.engine_kind(cli_engine)?;
    let o = Overrides {
        rollouts: knobs.rollouts,
        nu: knobs.nu,
        seed: knobs.seed,
    };
    let report = run(exp, engine, &o, Some(out))?;
    print!("{}", report.summary());
    Ok(())
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let cli = Cli::parse();
    let engine: Option<EngineKind> = cli.engine.as_deref().map(str::parse).transpose()?;
    let named = |s: Scenario| -> Result<Experiment, Box<dyn std::error::Error>> {
        let (name, text) = builtin(s);
        Ok(Experiment::parse(text, Path::new(name))?)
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
        Command::Run { file, knobs } => {
            let exp = Experiment::load(file)?;
            let out = cli.out.clone().unwrap_or_else(|| exp.output.dir.clone());
            single(&exp, engine, knobs, &out)
        }
        #[cfg(feature = "ddp")]
        Command::Compare { file } => {
            print!("{}", mppi_sim::compare::run_file(file, cli.out.as_deref())?);
            Ok(())
        }
        Command::Sweep { file, quiet } => {
            let sweep = Sweep::load(file)?;
            let engine = sweep.experiment.engine_kind(engine)?;
            let out = cli.out.clone().unwrap_or_else(|| sweep.spec.output.clone());
            let report = run_sweep(&sweep, engine, &out, !quiet)?;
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
    }
}
