//! The offload host: connects to the firmware's UART (QEMU `-serial tcp:...,server=on`) and
//! answers its rollout requests for the cart-pole swing-up.
//!
//! ```text
//! offload-host --connect 127.0.0.1:4321 [--retry-secs 20] [--corrupt-every N] [--stale-every N]
//!              [--delay-every N --delay-ms MS] [--exit-after N] [--max-rollouts K]
//!              [--key-file PATH] [--engine reference|threaded]
//! ```
//!
//! `--engine` picks the engine whose sampler computes the costs: the core's single-threaded
//! `ReferenceEngine` (the default) or the threaded CPU engine over the same model (the same
//! costs bit for bit, on every core).
//!
//! `--key-file` names a file holding the link's MAC key as 64 hex digits (the firmware's
//! `key=`): every frame is then authenticated and replayed requests are refused. The key is read
//! from a file, not the command line, so that it does not show in the process list.
//!
//! The model comes from the firmware's portable scenario (`mppi-sim`'s no_std cart-pole), so both
//! sides simulate the same code; `mppi-host-gpu` itself stays generic over the model.

use std::net::TcpStream;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use mppi_core::{ReferenceEngine, Sampler};
use mppi_firmware::client::parse_key;
use mppi_firmware::scenario::{self, HORIZON};
use mppi_host_gpu::cpu::ThreadedEngine;
use mppi_host_gpu::offload::{Faults, OffloadServer};
use mppi_sim::experiment::files::read_text;

/// The largest key file read \[bytes\]: 64 hex digits and some white space.
const KEY_FILE_LIMIT: u64 = 4096;

struct Options {
    addr: String,
    retry: u64,
    faults: Faults,
    max_rollouts: Option<u32>,
    key_file: Option<String>,
    threaded: bool,
}

fn parse(args: &[String]) -> Result<Options, String> {
    let mut addr = String::from("127.0.0.1:4321");
    let mut retry = 20;
    let (mut max_rollouts, mut key_file, mut threaded) = (None, None, false);
    let mut f = Faults::default();
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let mut value = || {
            it.next()
                .ok_or_else(|| format!("{flag} needs a value"))
                .cloned()
        };
        let num = |v: String| v.parse::<u64>().map_err(|e| format!("{flag} {v}: {e}"));
        match flag.as_str() {
            "--connect" => addr = value()?,
            "--retry-secs" => retry = num(value()?)?,
            "--corrupt-every" => f.corrupt_every = num(value()?)? as u32,
            "--stale-every" => f.stale_every = num(value()?)? as u32,
            "--delay-every" => f.delay_every = num(value()?)? as u32,
            "--delay-ms" => f.delay = Duration::from_millis(num(value()?)?),
            "--exit-after" => f.exit_after = num(value()?)?,
            "--max-rollouts" => max_rollouts = Some(num(value()?)? as u32),
            "--key-file" => key_file = Some(value()?),
            "--engine" => {
                threaded = match value()?.as_str() {
                    "reference" => false,
                    "threaded" => true,
                    v => return Err(format!("--engine {v}: expected reference or threaded")),
                }
            }
            other => return Err(format!("unknown argument {other}")),
        }
    }
    Ok(Options {
        addr,
        retry,
        faults: f,
        max_rollouts,
        key_file,
        threaded,
    })
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let options = match parse(&args) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("offload-host: {e}");
            return ExitCode::from(2);
        }
    };
    let (model, cost) = (scenario::model(), scenario::cost());
    if options.threaded {
        run(
            ThreadedEngine::<_, _, f32, 1, HORIZON>::new(model, cost),
            options,
        )
    } else {
        run(
            ReferenceEngine::<_, _, f32, 1, HORIZON>::new(model, cost),
            options,
        )
    }
}

/// Serves the firmware with `engine`'s costs.
fn run<S>(engine: S, options: Options) -> ExitCode
where
    S: Sampler<f32, 4, 1, HORIZON>,
    S::Error: std::error::Error + Send + Sync + 'static,
{
    let Options {
        addr,
        retry,
        faults,
        max_rollouts,
        key_file,
        ..
    } = options;
    let params = scenario::params(1024, 0);
    let server = OffloadServer::<_, 4, 1, HORIZON>::new(engine, params);
    let mut server = match server {
        Ok(s) => s.with_faults(faults).with_model_id(scenario::model_id()),
        Err(e) => {
            eprintln!("offload-host: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(max) = max_rollouts {
        server = server.with_max_rollouts(max);
    }
    if let Some(path) = key_file {
        // A regular file of 64 hex digits (and a newline): anything larger, a FIFO or a device
        // is refused, never read without end.
        let key = read_text(Path::new(&path), KEY_FILE_LIMIT)
            .map_err(|e| e.to_string())
            .and_then(|t| parse_key(t.trim()).ok_or_else(|| "not 64 hex digits".to_string()));
        match key {
            Ok(k) => server = server.with_key(k),
            Err(e) => {
                eprintln!("offload-host: key file {path}: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let start = Instant::now();
    let stream = loop {
        match TcpStream::connect(&addr) {
            Ok(s) => break s,
            Err(e) if start.elapsed() < Duration::from_secs(retry) => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => {
                eprintln!("offload-host: cannot connect to {addr}: {e}");
                return ExitCode::from(1);
            }
        }
    };
    let _ = stream.set_nodelay(true);
    eprintln!("offload-host: connected to {addr}, faults {faults:?}");
    match server.serve(stream) {
        Ok(s) => {
            eprintln!("offload-host: done: {s:?}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("offload-host: {e}");
            ExitCode::from(1)
        }
    }
}
