//! `mppi-compare <experiment.toml> [out-dir]`: runs one MPPI-vs-DDP experiment of
//! `mppi-sim/experiments/compare/` (the same as `mppi-sim compare`) and prints its summary CSV. Output
//! defaults to `target/experiments/<file stem>`.

#[cfg(feature = "ddp")]
fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(file) = args.first() else {
        eprintln!("usage: mppi-compare <experiment.toml> [out-dir]");
        return std::process::ExitCode::from(2);
    };
    let start = std::time::Instant::now();
    let out = args.get(1).map(std::path::PathBuf::from);
    match mppi_sim::compare::run_file(std::path::Path::new(file), out.as_deref()) {
        Ok(summary) => {
            print!("{summary}");
            eprintln!("done in {:.1} s", start.elapsed().as_secs_f64());
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(not(feature = "ddp"))]
fn main() {
    eprintln!("mppi-compare needs the `ddp` feature");
}
