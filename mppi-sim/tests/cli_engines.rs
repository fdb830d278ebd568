//! The CLI's engine flags: the selection line on stdout, a refused engine is a non-zero exit
//! with the reason on stderr, and `bench` runs.

use std::process::Command;

fn mppi_sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mppi-sim"))
}

fn tmp(tag: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("mppi-sim-cli-{tag}-{}", std::process::id()))
}

#[test]
fn gpu_runs_the_moving_forest_or_names_the_missing_adapter() {
    // The forest scenarios are supported on the GPU engine (hover-relative controls, moving
    // trunks): `--engine gpu` runs them on any adapter, and without one fails for that reason,
    // never for a missing feature.
    let dir = tmp("quad");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("quad.toml");
    std::fs::write(
        &file,
        "scenario = \"quadrotor\"\n[controller]\nrollouts = 4\nnu = 18.0\nlambda = 0.01\n\
         noise_std = [5.0]\n[sim]\nduration = 0.04\nsubsteps = 2\n[forest]\nspeed = 3.0\n\
         [output]\nplots = false\n",
    )
    .unwrap();
    let out = mppi_sim()
        .args(["--engine", "gpu", "--out"])
        .arg(&dir)
        .arg("run")
        .arg(&file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("does not support"), "{err}");
    if out.status.success() {
        assert!(stdout.contains("engine          gpu"), "{stdout}");
    } else {
        assert!(err.contains("adapter"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cpu_run_says_which_engine_and_why_and_a_bad_policy_is_refused() {
    let dir = tmp("run");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("tiny.toml");
    std::fs::write(
        &file,
        "scenario = \"cartpole\"\n[controller]\nrollouts = 8\nnu = 10.0\nlambda = 1e-4\n\
         noise_std = [0.01]\n[sim]\nduration = 0.04\nsubsteps = 1\n[output]\nplots = false\n",
    )
    .unwrap();
    let out = mppi_sim()
        .args(["--engine", "cpu", "--on-engine-error", "fallback", "--out"])
        .arg(&dir)
        .arg("run")
        .arg(&file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("engine          cpu-threaded"), "{stdout}");
    assert!(
        stdout.contains("engine: cpu (asked for with --engine cpu)"),
        "{stdout}"
    );
    let bad = mppi_sim()
        .args(["--on-engine-error", "retry", "run"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("stop or fallback"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_runs_one_small_case_and_refuses_an_unknown_engine() {
    let dir = tmp("bench");
    let out = mppi_sim()
        .args(["bench", "--quick", "--suite", "cartpole", "--samples", "1"])
        .args(["--engine", "threaded-scalar", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("threaded-scalar"), "{stdout}");
    assert!(dir.join("cpu_bench.csv").exists());
    let _ = std::fs::remove_dir_all(&dir);
    let out = mppi_sim()
        .args(["bench", "--engine", "warp-drive"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("threaded-scalar"));
}

/// The comparisons (the race car of Figs. 3-5, the quadrotors of Figs. 7-10) run on the SIMD CPU
/// engine and on the GPU engine (their plants). Without an adapter the GPU runs fail naming it
/// (under `CI` they must run: lavapipe is installed).
#[test]
fn the_comparisons_run_on_the_batch_and_gpu_engines() {
    let dir = tmp("compare");
    std::fs::create_dir_all(&dir).unwrap();
    let forest = dir.join("forest.toml");
    std::fs::write(
        &forest,
        "comparison = \"fig7-8\"\n[grid]\nspacings = [5.0]\nseeds = 1\n[controller]\n\
         rollouts = 8\n[sim]\nduration = 0.1\n[output]\npath_spacing = 5.0\n",
    )
    .unwrap();
    let team = dir.join("team.toml");
    std::fs::write(
        &team,
        "comparison = \"fig9-10\"\n[grid]\nteams = [3]\nrollouts = [8]\nspeeds = [3.0]\n\
         seeds = 1\n[sim]\nduration = 0.06\n",
    )
    .unwrap();
    let race = dir.join("race.toml");
    std::fs::write(
        &race,
        "comparison = \"fig3\"\n[grid]\nnu = [100.0]\nrollouts = [5]\nseeds = 1\n\
         [sim]\nduration = 0.1\n",
    )
    .unwrap();
    let run = |engine: &str, file: &std::path::Path| {
        mppi_sim()
            .args(["--engine", engine, "--out"])
            .arg(dir.join(format!("out-{engine}")))
            .arg("compare")
            .arg(file)
            .output()
            .unwrap()
    };
    for file in [&forest, &team, &race] {
        let o = run("batch", file);
        assert!(o.status.success(), "{}: {o:?}", file.display());
        let o = run("gpu", file);
        let err = String::from_utf8_lossy(&o.stderr);
        if o.status.success() {
            eprintln!("{}: ran on the GPU engine", file.display());
        } else if std::env::var_os("CI").is_some() {
            panic!("{}: CI has an adapter, but: {err}", file.display());
        } else {
            assert!(err.contains("adapter"), "{err}");
            eprintln!("{}: GPU part SKIPPED ({err})", file.display());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
