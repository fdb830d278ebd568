//! `mppi-bench`: the CPU engines' whole-control-step benchmark suite.
//!
//! ```text
//! mppi-bench [--out DIR] [--quick] [--suite NAME]... [--engine NAME]... [--samples COUNT]
//! ```
//!
//! Writes `DIR/cpu_bench.csv` and SVG plots (default `DIR = target/mppi-bench`) and prints
//! one line per case. Suites: diffdrive, quadrotor, cartpole, scaling-n, scaling-threads.

use mppi_core::update::{EssTarget, Temperature};
use std::path::PathBuf;
use std::process::ExitCode;

use mppi_sim::batch::bench::{BenchEngine, BenchOptions, format_record, run_and_write};

fn main() -> ExitCode {
    let mut out = PathBuf::from("target/mppi-bench");
    let mut opts = BenchOptions::default();
    let mut suites = Vec::new();
    let mut engines = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--out" => match args.next() {
                Some(d) => out = PathBuf::from(d),
                None => return usage("--out needs a directory"),
            },
            "--quick" => opts = BenchOptions::quick(),
            "--suite" => match args.next() {
                Some(s) => suites.push(s),
                None => return usage("--suite needs a name"),
            },
            "--engine" => match args.next().as_deref().map(BenchEngine::from_name) {
                Some(Some(e)) => engines.push(e),
                _ => {
                    return usage(
                        "--engine needs one of batch, batch-baseline, threaded-scalar, reference-1-thread",
                    );
                }
            },
            "--samples" => match args.next().and_then(|n| n.parse::<usize>().ok()) {
                Some(n) if n > 0 => {
                    opts.min_samples = n;
                    opts.max_samples = n;
                    opts.budget = std::time::Duration::ZERO;
                }
                _ => return usage("--samples needs a positive count"),
            },
            "--ess-fraction" => match args.next().and_then(|f| f.parse::<f32>().ok()) {
                Some(f) if f > 0.0 && f <= 1.0 => {
                    opts.temperature = Temperature::Adaptive(EssTarget::Fraction(f));
                }
                _ => return usage("--ess-fraction needs a fraction in (0, 1]"),
            },
            "-h" | "--help" => return usage(""),
            other => return usage(&format!("unknown argument {other}")),
        }
    }
    opts.suites = suites;
    opts.engines = engines;
    let machine = mppi_sim::batch::bench::Machine::detect();
    println!(
        "machine: {} ({} threads, batched engine uses {})",
        machine.cpu, machine.threads, machine.isa
    );
    match run_and_write(&opts, &out, |r| println!("{}", format_record(r))) {
        Ok((_, _, files)) => {
            for f in files {
                println!("wrote {}", f.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("mppi-bench: {e}");
            ExitCode::FAILURE
        }
    }
}

fn usage(err: &str) -> ExitCode {
    if !err.is_empty() {
        eprintln!("mppi-bench: {err}");
    }
    eprintln!(
        "usage: mppi-bench [--out DIR] [--quick] [--suite diffdrive|quadrotor|cartpole|scaling-n|scaling-threads]... \
         [--engine batch|batch-baseline|threaded-scalar|reference-1-thread]... [--samples COUNT] [--ess-fraction F]"
    );
    if err.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    }
}
