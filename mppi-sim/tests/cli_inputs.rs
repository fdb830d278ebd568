//! Hostile input to the CLI: every bad experiment file, flag or output directory is a non-zero
//! exit with a message naming the file, the field and the allowed range; never a panic, a hang,
//! an abort on a huge allocation, or a run that exits 0 having simulated nothing.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A small cart-pole experiment; tests replace one line of it.
const BASE: &str = "scenario = \"cartpole\"\n\
[controller]\n\
rollouts = 8\n\
nu = 10.0\n\
lambda = 1e-4\n\
noise_std = [0.01]\n\
dt = 0.02\n\
[sim]\n\
duration = 0.04\n\
substeps = 1\n\
[output]\n\
plots = false\n";

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mppi-sim-inputs-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `mppi-sim args...`, killing it after `limit` (a hang is a failure, not a stuck test).
fn mppi_sim(args: &[&std::ffi::OsStr], limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mppi-sim"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "mppi-sim {args:?} still running after {limit:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Writes `BASE` with `from` replaced by `to` and runs it; returns (success, stdout, stderr).
fn run_edited(tag: &str, from: &str, to: &str, extra: &[&str]) -> (bool, String, String) {
    assert!(BASE.contains(from), "{from}");
    let d = dir(tag);
    let file = d.join("x.toml");
    std::fs::write(&file, BASE.replace(from, to)).unwrap();
    let mut args: Vec<&std::ffi::OsStr> = vec!["--engine".as_ref(), "cpu".as_ref()];
    args.push("--out".as_ref());
    args.push(d.as_os_str());
    args.push("run".as_ref());
    args.push(file.as_os_str());
    args.extend(extra.iter().map(|a| std::ffi::OsStr::new(*a)));
    let out = mppi_sim(&args, Duration::from_secs(60));
    let _ = std::fs::remove_dir_all(&d);
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The run is refused with a message naming `x.toml:line` and `field`, and does not panic.
fn refused(tag: &str, from: &str, to: &str, field: &str, extra: &[&str]) -> String {
    let (ok, stdout, stderr) = run_edited(tag, from, to, extra);
    assert!(!ok, "{to}: accepted\n{stdout}");
    assert!(!stderr.contains("panicked"), "{to}: {stderr}");
    assert!(
        stderr.contains(&format!("field `{field}`")),
        "{to}: the error does not name {field}: {stderr}"
    );
    assert!(
        stderr.contains("x.toml:"),
        "{to}: no file and line: {stderr}"
    );
    stderr
}

#[test]
fn the_base_file_runs() {
    let (ok, stdout, stderr) = run_edited("base", "nu = 10.0", "nu = 10.0", &[]);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("steps           2"), "{stdout}");
}

#[test]
fn a_tiny_dt_is_refused_for_its_episode_length_not_a_capacity_overflow() {
    let err = refused("dt", "dt = 0.02", "dt = 1e-30", "sim.duration", &[]);
    assert!(err.contains("1..=1000000"), "{err}");
}

#[test]
fn zero_step_episodes_are_refused() {
    let err = refused("dt-huge", "dt = 0.02", "dt = 1e30", "sim.duration", &[]);
    assert!(err.contains("0 control periods"), "{err}");
    let err = refused(
        "short",
        "duration = 0.04",
        "duration = 1e-10",
        "sim.duration",
        &[],
    );
    assert!(err.contains("0 control periods"), "{err}");
}

#[test]
fn a_rollout_count_that_does_not_fit_in_memory_is_refused_with_the_reason() {
    let err = refused(
        "k-file",
        "rollouts = 8",
        "rollouts = 1000000000",
        "controller.rollouts",
        &[],
    );
    assert!(err.contains("GB") && err.contains("allowed 1..="), "{err}");
    // The flag lands in the same field (reported at the file's line of it).
    let err = refused(
        "k-flag",
        "nu = 10.0",
        "nu = 10.0",
        "controller.rollouts",
        &["--rollouts", "1000000000"],
    );
    assert!(err.contains("GB"), "{err}");
}

#[test]
fn a_huge_substep_count_is_refused_not_run_forever() {
    let err = refused(
        "substeps",
        "substeps = 1",
        "substeps = 18446744073709551615",
        "sim.substeps",
        &[],
    );
    assert!(err.contains("allowed 1..="), "{err}");
    refused(
        "warmup",
        "substeps = 1",
        "substeps = 1\nwarmup_iterations = 18446744073709551615",
        "sim.warmup_iterations",
        &[],
    );
}

#[test]
fn a_nan_lambda_next_to_control_weight_is_refused() {
    refused(
        "nan-lambda",
        "lambda = 1e-4",
        "lambda = nan\ncontrol_weight = [1.0]",
        "controller.lambda",
        &[],
    );
}

#[test]
fn non_finite_or_negative_model_and_sim_values_are_refused() {
    for (from, to, field) in [
        (
            "substeps = 1",
            "substeps = 1\nprocess_noise = [0.0, nan, 0.0, 0.0]",
            "sim.process_noise",
        ),
        (
            "substeps = 1",
            "substeps = 1\ninitial_state = [0.0, inf, 0.0, 0.0]",
            "sim.initial_state",
        ),
        (
            "plots = false",
            "plots = false\n[cartpole]\npole_length = nan",
            "cartpole.pole_length",
        ),
        (
            "plots = false",
            "plots = false\n[cartpole]\ngravity = -1e400",
            "cartpole.gravity",
        ),
    ] {
        refused("finite", from, to, field, &[]);
    }
}

#[test]
fn a_sampling_scale_that_overflows_f32_is_refused() {
    let err = refused("nu-huge", "nu = 10.0", "nu = 1e300", "controller.nu", &[]);
    assert!(err.contains("f32"), "{err}");
}

#[test]
fn a_state_running_away_stops_the_run_with_the_state_guard() {
    // nu = 1e24 passes the f32 check (samples ~ 7e12), but the unbounded velocity command
    // flings the cart far past the cart-pole's state guard.
    let (ok, stdout, stderr) = run_edited("runaway", "nu = 10.0", "nu = 1e24", &[]);
    assert!(!ok, "a runaway state exited 0:\n{stdout}");
    assert!(stderr.contains("state guard"), "{stderr}");
}

#[test]
fn a_type_error_names_the_field() {
    let err = refused(
        "type",
        "rollouts = 8",
        "rollouts = -5",
        "controller.rollouts",
        &[],
    );
    assert!(err.contains("-5"), "{err}");
    refused(
        "type-sim",
        "substeps = 1",
        "substeps = \"four\"",
        "sim.substeps",
        &[],
    );
}

#[test]
fn file_errors_carry_the_path_and_refuse_what_is_not_a_regular_file() {
    let d = dir("files");
    let missing = d.join("missing.toml");
    let out = mppi_sim(
        &["run".as_ref(), missing.as_os_str()],
        Duration::from_secs(30),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains(&*missing.to_string_lossy()), "{err}");

    // A directory, and a FIFO (which would block a plain read forever).
    let fifo = d.join("fifo.toml");
    let made = Command::new("mkfifo").arg(&fifo).status();
    for path in [
        Some(d.clone()),
        made.ok().filter(|s| s.success()).map(|_| fifo),
    ]
    .into_iter()
    .flatten()
    {
        let out = mppi_sim(&["run".as_ref(), path.as_os_str()], Duration::from_secs(30));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(err.contains("not a regular file"), "{err}");
        assert!(err.contains(&*path.to_string_lossy()), "{err}");
    }

    // An oversized file: refused before it is read whole.
    let big = d.join("big.toml");
    let mut text = BASE.to_string();
    let pad = format!("# {}\n", "x".repeat(1000));
    while text.len() <= 2 << 20 {
        text.push_str(&pad);
    }
    std::fs::write(&big, text).unwrap();
    let out = mppi_sim(
        &[
            "--engine".as_ref(),
            "cpu".as_ref(),
            "--out".as_ref(),
            d.as_os_str(),
            "run".as_ref(),
            big.as_os_str(),
        ],
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a 2 MiB experiment file was read");
    assert!(err.contains("big.toml") && err.contains("MiB"), "{err}");

    // An output directory that cannot be created names itself.
    let file = d.join("x.toml");
    std::fs::write(&file, BASE).unwrap();
    let blocked = d.join("plain-file");
    std::fs::write(&blocked, "").unwrap();
    let out_dir = blocked.join("out");
    let out = mppi_sim(
        &[
            "--engine".as_ref(),
            "cpu".as_ref(),
            "--out".as_ref(),
            out_dir.as_os_str(),
            "run".as_ref(),
            file.as_os_str(),
        ],
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains(&*out_dir.to_string_lossy()), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

/// A sweep file next to a copy of `BASE`.
fn sweep_dir(tag: &str, grid: &str) -> (PathBuf, PathBuf) {
    let d = dir(tag);
    std::fs::write(d.join("base.toml"), BASE).unwrap();
    let sweep = d.join("sweep.toml");
    std::fs::write(
        &sweep,
        format!("experiment = \"base.toml\"\n[grid]\n{grid}\n"),
    )
    .unwrap();
    (d, sweep)
}

fn sweep(d: &Path, file: &Path) -> Output {
    let out = d.join("out");
    mppi_sim(
        &[
            "--engine".as_ref(),
            "cpu".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
            "sweep".as_ref(),
            file.as_os_str(),
            "--quiet".as_ref(),
        ],
        Duration::from_secs(120),
    )
}

#[test]
fn a_sweep_grid_is_checked_before_any_run() {
    for (grid, field) in [
        ("nu = [1.0]\nrollouts = [4, 1000000000]", "grid.rollouts"),
        ("nu = [1.0, 1e300]\nrollouts = [4]", "grid.nu"),
        ("nu = [1.0]\nrollouts = [-5]", "grid.rollouts"),
        ("nu = [1.0, 1.0]\nrollouts = [4]", "grid.nu"),
        ("nu = [1.0]\nrollouts = [4, 4]", "grid.rollouts"),
        ("nu = [1.0]\nrollouts = [4]\nseeds = [3, 3]", "grid.seeds"),
    ] {
        let (d, file) = sweep_dir("grid", grid);
        let out = sweep(&d, &file);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{grid}: accepted");
        assert!(!err.contains("panicked"), "{grid}: {err}");
        assert!(err.contains(&format!("field `{field}`")), "{grid}: {err}");
        assert!(err.contains("sweep.toml:"), "{grid}: {err}");
        assert!(
            !d.join("out").join("results.csv").exists(),
            "{grid}: ran before refusing"
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}

#[test]
fn a_sweep_into_a_locked_directory_names_the_holder() {
    let (d, file) = sweep_dir("lock", "nu = [1.0]\nrollouts = [4]");
    let out_dir = d.join("out");
    std::fs::create_dir_all(&out_dir).unwrap();
    // This test process is alive: its lock is not stale.
    std::fs::write(
        out_dir.join("mppi-sim.lock"),
        format!(
            "pid {}\nhost {}\ncommand mppi-sim sweep other.toml\n",
            std::process::id(),
            hostname()
        ),
    )
    .unwrap();
    let out = sweep(&d, &file);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "ran into a locked directory");
    assert!(
        err.contains(&format!("pid {}", std::process::id())) && err.contains("other.toml"),
        "{err}"
    );
    assert!(!out_dir.join("results.csv").exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// This machine's name as the lock records it.
fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "unknown".into())
}

/// `mppi-sim compare` reads its file like `run` does: a FIFO, a directory, `/dev/zero`,
/// `/dev/urandom` and a file over the 1 MiB limit are refused at once, with the path (and the
/// limit), never read without end.
#[cfg(feature = "ddp")]
#[test]
fn compare_refuses_what_is_not_a_bounded_regular_file() {
    let d = dir("compare-files");
    let fifo = d.join("fifo.toml");
    let made = Command::new("mkfifo").arg(&fifo).status();
    let big = d.join("big.toml");
    let mut text = "comparison = \"fig3\"\n".to_string();
    while text.len() <= 2 << 20 {
        text.push_str(&format!("# {}\n", "x".repeat(1000)));
    }
    std::fs::write(&big, text).unwrap();
    let mut cases = vec![
        (d.clone(), "not a regular file"),
        (PathBuf::from("/dev/zero"), "not a regular file"),
        (PathBuf::from("/dev/urandom"), "not a regular file"),
        (big, "1.0 MiB limit"),
    ];
    if made.is_ok_and(|s| s.success()) {
        cases.push((fifo, "not a regular file"));
    }
    for (path, why) in cases {
        let out = mppi_sim(
            &[
                "--out".as_ref(),
                d.join("out").as_os_str(),
                "compare".as_ref(),
                path.as_os_str(),
            ],
            Duration::from_secs(30),
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{}: accepted", path.display());
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.contains(&*path.to_string_lossy()), "{err}");
        assert!(err.contains(why), "{}: {err}", path.display());
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// `run` takes every kind of experiment file: a scenario, a sweep (as `sweep` runs it) and a
/// comparison (as `compare` runs it); the flags that set a scenario's `[controller]` are refused
/// for the other two, naming them.
#[cfg(feature = "ddp")]
#[test]
fn run_takes_a_scenario_a_sweep_or_a_comparison_file() {
    let (d, sweep_file) = sweep_dir("run-any", "nu = [10.0]\nrollouts = [8]\nseeds = 2");
    let race = d.join("race.toml");
    std::fs::write(
        &race,
        "comparison = \"fig3\"\n[grid]\nnu = [100.0]\nrollouts = [5]\nseeds = 1\n\
         [sim]\nduration = 0.04\n",
    )
    .unwrap();
    let limit = Duration::from_secs(120);
    for (file, wrote) in [
        (d.join("base.toml"), "episode.csv"),
        (sweep_file.clone(), "results.csv"),
        (race.clone(), "fig3_summary.csv"),
    ] {
        let out = d.join(format!("out-{wrote}"));
        let o = mppi_sim(
            &[
                "--engine".as_ref(),
                "cpu".as_ref(),
                "--out".as_ref(),
                out.as_os_str(),
                "run".as_ref(),
                file.as_os_str(),
            ],
            limit,
        );
        assert!(o.status.success(), "{}: {o:?}", file.display());
        assert!(out.join(wrote).is_file(), "{}: no {wrote}", file.display());
    }
    for file in [&sweep_file, &race] {
        let o = mppi_sim(
            &[
                "run".as_ref(),
                file.as_os_str(),
                "--nu".as_ref(),
                "3".as_ref(),
            ],
            limit,
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("--nu"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
