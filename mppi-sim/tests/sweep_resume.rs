//! Resuming a sweep: rows are keyed on the hash of the fully resolved experiment, so an edited
//! base file reruns; rows of points no longer in the grid, duplicated rows and damaged lines
//! leave the results (and are kept aside, not lost); the output directory is locked.

use std::path::{Path, PathBuf};

use mppi_sim::engine::EngineKind;
use mppi_sim::experiment::{Sweep, SweepReport, run_sweep};

const BASE: &str = "scenario = \"cartpole\"\n[controller]\nrollouts = 4\nnu = 10.0\n\
                    lambda = 1e-4\nnoise_std = [0.01]\n[sim]\nduration = 0.04\nsubsteps = 1\n\
                    [output]\nplots = false\n";

fn setup(tag: &str, base: &str, grid: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mppi-sim-resume-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("base.toml"), base).unwrap();
    write_grid(&d, grid);
    d
}

fn write_grid(d: &Path, grid: &str) {
    std::fs::write(
        d.join("sweep.toml"),
        format!("experiment = \"base.toml\"\n[grid]\n{grid}\n"),
    )
    .unwrap();
}

fn sweep(d: &Path) -> SweepReport {
    let s = Sweep::load(&d.join("sweep.toml")).unwrap();
    run_sweep(&s, EngineKind::Cpu, &d.join("out"), false).unwrap()
}

fn csv(d: &Path) -> String {
    std::fs::read_to_string(d.join("out").join("results.csv")).unwrap()
}

#[test]
fn an_edited_base_experiment_reruns_every_point() {
    let d = setup(
        "edit",
        BASE,
        "nu = [1.0, 100.0]\nrollouts = [4]\nseeds = [0, 1]",
    );
    let first = sweep(&d);
    assert_eq!((first.ran, first.skipped), (4, 0));
    assert!(csv(&d).lines().next().unwrap().contains("experiment_hash"));
    assert_eq!((sweep(&d).ran, sweep(&d).skipped), (0, 4));
    for edit in [
        ("duration = 0.04", "duration = 0.06"),
        ("noise_std = [0.01]", "noise_std = [0.02]"),
    ] {
        std::fs::write(d.join("base.toml"), BASE.replace(edit.0, edit.1)).unwrap();
        let again = sweep(&d);
        assert_eq!((again.ran, again.skipped), (4, 0), "{edit:?}");
        assert_eq!(again.rows.len(), 4);
        assert_eq!(csv(&d).lines().count(), 5, "{}", csv(&d));
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn rows_of_points_no_longer_in_the_grid_leave_the_results_and_are_kept_aside() {
    let d = setup("shrink", BASE, "nu = [1.0, 100.0]\nrollouts = [4]");
    sweep(&d);
    write_grid(&d, "nu = [1.0]\nrollouts = [4]");
    let report = sweep(&d);
    assert_eq!((report.ran, report.skipped), (0, 1));
    assert_eq!(report.rows.len(), 1);
    assert!(
        !report.markdown().contains("| 100 |"),
        "{}",
        report.markdown()
    );
    assert_eq!(csv(&d).lines().count(), 2, "{}", csv(&d));
    let aside = std::fs::read_to_string(d.join("out").join("results.stale.csv")).unwrap();
    assert!(aside.lines().any(|l| l.contains(",100,")), "{aside}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_duplicated_row_counts_once() {
    let d = setup("dup", BASE, "nu = [1.0]\nrollouts = [4]\nseeds = [0, 1]");
    sweep(&d);
    let text = csv(&d);
    let row = text.lines().nth(1).unwrap().to_string();
    std::fs::write(d.join("out").join("results.csv"), format!("{text}{row}\n")).unwrap();
    let report = sweep(&d);
    assert_eq!((report.ran, report.skipped), (0, 2));
    let cells = report.table();
    let cell = cells.get(&4).unwrap().first().unwrap();
    assert_eq!(cell.runs, 2, "{}", report.markdown());
    assert_eq!(csv(&d).lines().count(), 3);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn repeated_grid_values_are_refused() {
    let d = setup("repeat", BASE, "nu = [1.0, 1.0]\nrollouts = [4]");
    let err = Sweep::load(&d.join("sweep.toml")).unwrap_err();
    assert_eq!(
        (err.field.as_deref(), err.line),
        (Some("grid.nu"), Some(3)),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_lock_of_a_live_process_is_refused_and_a_stale_one_taken_over() {
    let d = setup("lock", BASE, "nu = [1.0]\nrollouts = [4]");
    let out = d.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let lock = out.join("mppi-sim.lock");
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into());
    std::fs::write(
        &lock,
        format!(
            "pid {}\nhost {host}\ncommand first sweep\n",
            std::process::id()
        ),
    )
    .unwrap();
    let s = Sweep::load(&d.join("sweep.toml")).unwrap();
    let err = run_sweep(&s, EngineKind::Cpu, &out, false).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains(&format!("pid {}", std::process::id())) && msg.contains("first sweep"),
        "{msg}"
    );
    assert!(lock.exists(), "the holder's lock was removed");
    if Path::new("/proc/self").exists() {
        // No process has pid 2^22 + 1 (Linux pids stop at 2^22): a stale lock.
        std::fs::write(
            &lock,
            format!("pid 4194305\nhost {host}\ncommand crashed sweep\n"),
        )
        .unwrap();
        let report = run_sweep(&s, EngineKind::Cpu, &out, false).unwrap();
        assert_eq!(report.ran, 1);
    } else {
        std::fs::remove_file(&lock).unwrap();
        run_sweep(&s, EngineKind::Cpu, &out, false).unwrap();
    }
    assert!(!lock.exists(), "the lock outlived the sweep");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn damaged_lines_are_kept_aside_and_their_points_rerun() {
    let d = setup("damage", BASE, "nu = [1.0, 100.0]\nrollouts = [4]");
    sweep(&d);
    let text = csv(&d);
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let half = lines[1].len() / 2;
    lines[1].truncate(half);
    lines.push("garbage,,,".into());
    std::fs::write(d.join("out").join("results.csv"), lines.join("\n") + "\n").unwrap();
    let report = sweep(&d);
    assert_eq!((report.ran, report.skipped), (1, 1));
    assert_eq!(csv(&d).lines().count(), 3);
    let aside = std::fs::read_to_string(d.join("out").join("results.stale.csv")).unwrap();
    assert!(
        aside.contains("garbage,,,") && aside.contains(&lines[1]),
        "{aside}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
