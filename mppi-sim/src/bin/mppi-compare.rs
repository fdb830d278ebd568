//! `mppi-compare <experiment.toml> [out-dir]`: runs one MPPI-vs-DDP experiment of
//! `mppi-sim/experiments/` and prints its summary CSV. Output defaults to
//! `target/experiments/<file stem>`.

#[cfg(feature = "ddp")]
fn main() -> std::process::ExitCode {
    use std::path::PathBuf;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(file) = args.first() else {
        eprintln!("usage: mppi-compare <experiment.toml> [out-dir]");
        return std::process::ExitCode::from(2);
    };
    let path = PathBuf::from(file);
    let out = args.get(1).map(PathBuf::from).unwrap_or_else(|| {
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        PathBuf::from("target/experiments").join(stem.unwrap_or_else(|| "out".into()))
    });
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("{}: {e}", path.display());
            return std::process::ExitCode::from(2);
        }
    };
    let start = std::time::Instant::now();
    match mppi_sim::compare::run_toml(&text, &out) {
        Ok(summary) => {
            print!("{summary}");
            eprintln!(
                "wrote {} in {:.1} s",
                out.display(),
                start.elapsed().as_secs_f64()
            );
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
