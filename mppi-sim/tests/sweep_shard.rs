//! A sweep over several machines: `--shard i/n` runs one share of the grid into its own
//! directory, `merge` joins the shards' CSVs into the CSV one machine would have written, refuses
//! a point with two different results, and leaves a partial merge that `sweep --out` completes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mppi_sim::engine::EngineKind;
use mppi_sim::experiment::resume::Row;
use mppi_sim::experiment::shard::Conflict;
use mppi_sim::experiment::sweep::read_rows;
use mppi_sim::experiment::{MergeError, Shard, Sweep, merge, run_sweep, run_sweep_part};

/// A tiny cart-pole experiment (two control steps of 4 rollouts).
const BASE: &str = "scenario = \"cartpole\"\n[controller]\nrollouts = 4\nnu = 10.0\n\
                    lambda = 1e-4\nnoise_std = [0.01]\n[sim]\nduration = 0.04\nsubsteps = 1\n\
                    [output]\nplots = false\n";

/// 2 nu x 1 rollouts x 3 seeds = 6 points.
const GRID: &str = "nu = [1.0, 100.0]\nrollouts = [4]\nseeds = [0, 1, 2]";

/// A scratch directory with `base.toml` and `sweep.toml` (whose `output` is `<dir>/out`).
fn setup(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mppi-sim-shard-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("base.toml"), BASE).unwrap();
    let out = d.join("out");
    std::fs::write(
        d.join("sweep.toml"),
        format!(
            "experiment = \"base.toml\"\n[output]\ndir = {:?}\n[grid]\n{GRID}\n",
            out.to_str().unwrap()
        ),
    )
    .unwrap();
    d
}

fn load(d: &Path) -> Sweep {
    Sweep::load(&d.join("sweep.toml")).unwrap()
}

/// Runs shard `i/n` into `<dir>/out/shard-i-of-n`; returns that directory.
fn shard(d: &Path, i: usize, n: usize) -> PathBuf {
    let s = Shard::new(i, n).unwrap();
    let out = d.join("out").join(s.dir_name());
    run_sweep_part(&load(d), EngineKind::Cpu, &out, Some(s), false).unwrap();
    out
}

/// Everything of a row but its compute time (a measurement of the machine, not a result).
fn results(rows: &[Row]) -> Vec<String> {
    rows.iter()
        .map(|r| {
            Row {
                mean_compute_ms: 0.0,
                ..r.clone()
            }
            .to_csv()
        })
        .collect()
}

fn mppi_sim(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mppi-sim"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn three_shards_merged_give_the_rows_of_the_whole_sweep() {
    let d = setup("whole");
    let whole = run_sweep(&load(&d), EngineKind::Cpu, &d.join("whole"), false).unwrap();
    assert_eq!(whole.rows.len(), 6);
    let dirs: Vec<PathBuf> = (1..=3).map(|i| shard(&d, i, 3)).collect();
    // Each shard ran its share, and no point twice.
    let mut hashes: Vec<String> = Vec::new();
    for dir in &dirs {
        let rows = read_rows(&dir.join("results.csv")).unwrap();
        assert_eq!(rows.len(), 2, "{}", dir.display());
        hashes.extend(rows.into_iter().map(|r| r.hash));
        assert!(!dir.join("sweep.png").exists(), "a shard draws no plot");
        assert!(dir.join("table.md").exists());
    }
    hashes.sort();
    hashes.dedup();
    assert_eq!(hashes.len(), 6);

    let merged = d.join("merged");
    let report = merge(&load(&d), EngineKind::Cpu, &dirs, &merged).unwrap();
    assert!(report.is_complete(), "{:?}", report.missing);
    assert!(report.notes.is_empty(), "{:?}", report.notes);
    let rows = read_rows(&merged.join("results.csv")).unwrap();
    // Same points, in the same (grid) order, with the same results.
    let h = |rows: &[Row]| rows.iter().map(|r| r.hash.clone()).collect::<Vec<_>>();
    assert_eq!(h(&rows), h(&whole.rows));
    assert_eq!(results(&rows), results(&whole.rows));
    assert_eq!(report.markdown(), whole.markdown());
    let header = |p: &Path| {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .next()
            .map(String::from)
    };
    assert_eq!(
        header(&merged.join("results.csv")),
        header(&d.join("whole").join("results.csv"))
    );
    assert_eq!(
        std::fs::read_to_string(merged.join("table.md")).unwrap(),
        whole.markdown()
    );
    assert!(!merged.join("mppi-sim.lock").exists());
    // The merged directory is a complete sweep: a rerun into it runs nothing.
    let again = run_sweep(&load(&d), EngineKind::Cpu, &merged, false).unwrap();
    assert_eq!((again.ran, again.skipped), (0, 6));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_point_with_two_different_results_is_refused_naming_it_and_both_files() {
    let d = setup("dup");
    let dirs: Vec<PathBuf> = (1..=2).map(|i| shard(&d, i, 2)).collect();
    // Copy shard 1's first row into shard 2's CSV, first as is: kept once, with a note.
    let csv = |i: usize| dirs[i].join("results.csv");
    let first = std::fs::read_to_string(csv(0)).unwrap();
    let row = first.lines().nth(1).unwrap().to_string();
    let second = std::fs::read_to_string(csv(1)).unwrap();
    std::fs::write(csv(1), format!("{second}{row}\n")).unwrap();
    // And a row of no point of the grid (another experiment's hash) into shard 1's.
    let foreign = row.rsplit_once(',').unwrap().0.to_string() + ",00000000000000ab";
    std::fs::write(csv(0), format!("{first}{foreign}\n")).unwrap();
    let merged = d.join("merged");
    let report = merge(&load(&d), EngineKind::Cpu, &dirs, &merged).unwrap();
    assert_eq!(report.rows.len(), 6);
    assert!(
        report.notes.iter().any(|n| n.contains("identical rows")),
        "{:?}",
        report.notes
    );
    assert!(
        report.notes.iter().any(|n| n.contains("1 lines of")
            && n.contains("not merged")
            && n.contains(&*csv(0).to_string_lossy())),
        "{:?}",
        report.notes
    );
    assert!(
        !std::fs::read_to_string(merged.join("results.csv"))
            .unwrap()
            .contains("00000000000000ab")
    );
    // Then with a different cost: refused, and nothing written.
    let parsed = Row::parse(&row).unwrap();
    let changed = Row {
        mean_cost: parsed.mean_cost + 1.0,
        ..parsed.clone()
    };
    std::fs::write(csv(1), format!("{second}{}\n", changed.to_csv())).unwrap();
    let before = std::fs::read_to_string(merged.join("results.csv")).unwrap();
    let err = merge(&load(&d), EngineKind::Cpu, &dirs, &merged).unwrap_err();
    let MergeError::Conflict(c) = &err else {
        panic!("{err}");
    };
    let Conflict {
        point,
        first: (a, _),
        second: (b, _),
        more,
    } = &**c;
    assert_eq!(point.hash, parsed.hash);
    assert_eq!((a, b, *more), (&csv(0), &csv(1), 0));
    let msg = err.to_string();
    for part in [
        parsed.hash.as_str(),
        &format!("seed = {}", parsed.seed),
        &csv(0).display().to_string(),
        &csv(1).display().to_string(),
    ] {
        assert!(msg.contains(part), "{part}: {msg}");
    }
    assert_eq!(
        std::fs::read_to_string(merged.join("results.csv")).unwrap(),
        before,
        "a refused merge wrote"
    );
    assert!(!merged.join("mppi-sim.lock").exists());
    // The CLI says the same, with a non-zero exit.
    let out = mppi_sim(&[
        "--engine".as_ref(),
        "cpu".as_ref(),
        "--out".as_ref(),
        merged.as_os_str(),
        "merge".as_ref(),
        d.join("sweep.toml").as_os_str(),
        dirs[0].as_os_str(),
        dirs[1].as_os_str(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains(&parsed.hash) && stderr.contains("different results"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_missing_shard_gives_a_partial_merge_that_a_sweep_completes() {
    let d = setup("partial");
    let file = d.join("sweep.toml");
    let cli = |args: &[&std::ffi::OsStr]| {
        let mut all: Vec<&std::ffi::OsStr> = vec!["--engine".as_ref(), "cpu".as_ref()];
        all.extend_from_slice(args);
        let out = mppi_sim(&all);
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {stdout}{stderr}");
        stdout
    };
    // Shards 1 and 3 of 3, into their default directories; shard 2 never ran.
    for i in [1, 3] {
        let flag = format!("{i}/3");
        let stdout = cli(&[
            "sweep".as_ref(),
            file.as_os_str(),
            "--quiet".as_ref(),
            "--shard".as_ref(),
            flag.as_ref(),
        ]);
        assert!(stdout.contains("2 runs done"), "{stdout}");
    }
    let out = d.join("out");
    let shard_dir = |i: usize| out.join(format!("shard-{i}-of-3"));
    assert!(!shard_dir(2).exists());
    let merged = d.join("merged");
    let stdout = cli(&[
        "--out".as_ref(),
        merged.as_os_str(),
        "merge".as_ref(),
        file.as_os_str(),
        shard_dir(1).as_os_str(),
        shard_dir(3).as_os_str(),
    ]);
    // Shard 2's points are points 1 and 4: seed 1 of each nu.
    let sweep = load(&d);
    let points = sweep.points(EngineKind::Cpu);
    let missing: Vec<&str> = [1, 4].iter().map(|&j| points[j].1.hash.as_str()).collect();
    assert!(stdout.contains("merged 4 of 6 points"), "{stdout}");
    assert!(
        stdout.contains("partial merge: 2 of 6 points missing"),
        "{stdout}"
    );
    assert!(stdout.contains("shard 2/3"), "{stdout}");
    for h in &missing {
        assert!(stdout.contains(h), "{h}: {stdout}");
    }
    assert_eq!(read_rows(&merged.join("results.csv")).unwrap().len(), 4);
    // The library says the same.
    let report = merge(
        &sweep,
        EngineKind::Cpu,
        &[shard_dir(1), shard_dir(3)],
        &merged,
    )
    .unwrap();
    let listed: Vec<&str> = report.missing.iter().map(|p| p.hash.as_str()).collect();
    assert_eq!(listed, missing);
    // `--complete` refuses a partial merge (after writing it).
    let refused = mppi_sim(&[
        "--engine".as_ref(),
        "cpu".as_ref(),
        "--out".as_ref(),
        merged.as_os_str(),
        "merge".as_ref(),
        file.as_os_str(),
        shard_dir(1).as_os_str(),
        "--complete".as_ref(),
    ]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--complete"));
    // A sweep into the merged directory runs exactly the missing points.
    let stdout = cli(&[
        "--out".as_ref(),
        merged.as_os_str(),
        "sweep".as_ref(),
        file.as_os_str(),
        "--quiet".as_ref(),
    ]);
    assert!(
        stdout.contains("2 runs done, 4 already in the CSV"),
        "{stdout}"
    );
    let rows = read_rows(&merged.join("results.csv")).unwrap();
    let hashes: Vec<&str> = rows.iter().map(|r| r.hash.as_str()).collect();
    let all: Vec<&str> = points.iter().map(|(_, p)| p.hash.as_str()).collect();
    assert_eq!(hashes, all, "grid order, every point once");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_shard_values_are_refused_naming_the_flag() {
    let d = setup("bad");
    for bad in ["0/3", "4/3", "1/0", "x", "1/", "-1/3"] {
        let out = mppi_sim(&[
            "--engine".as_ref(),
            "cpu".as_ref(),
            "sweep".as_ref(),
            d.join("sweep.toml").as_os_str(),
            "--quiet".as_ref(),
            "--shard".as_ref(),
            bad.as_ref(),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bad}: accepted");
        assert!(!stderr.contains("panicked"), "{bad}: {stderr}");
        assert!(
            stderr.contains(&format!(
                "--shard: expected i/n with 1 <= i <= n, got {bad}"
            )),
            "{bad}: {stderr}"
        );
    }
    assert!(!d.join("out").exists(), "ran before refusing");
    let _ = std::fs::remove_dir_all(&d);
}

/// The team comparison through the CLI: `compare --shard i/n` into the default shard
/// directories, `merge` of the comparison file joins them into the single-machine summary, and
/// `--shard` on a comparison that runs whole is refused naming the flag.
#[test]
fn team_comparison_shards_merge_through_the_cli() {
    let d = setup("team");
    let file = d.join("team.toml");
    std::fs::write(
        &file,
        "comparison = \"fig9-10\"\n[grid]\nteams = [1]\nrollouts = [4]\nspeeds = [0.0, 3.0]\n\
         seeds = 2\n[sim]\nduration = 0.04\n",
    )
    .unwrap();
    let out = d.join("team-out");
    let whole = mppi_sim(&[
        "--out".as_ref(),
        d.join("whole").as_os_str(),
        "compare".as_ref(),
        file.as_os_str(),
    ]);
    assert!(whole.status.success(), "{whole:?}");
    let mut dirs = Vec::new();
    for s in ["1/2", "2/2"] {
        let shard_out = out.join(format!("shard-{}-of-2", &s[..1]));
        let o = mppi_sim(&[
            "--out".as_ref(),
            shard_out.as_os_str(),
            "compare".as_ref(),
            file.as_os_str(),
            "--shard".as_ref(),
            s.as_ref(),
        ]);
        assert!(o.status.success(), "{o:?}");
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("2 of the grid's 4 flights"),
            "{o:?}"
        );
        dirs.push(shard_out);
    }
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "--out".as_ref(),
        out.as_os_str(),
        "merge".as_ref(),
        file.as_os_str(),
    ];
    args.extend(dirs.iter().map(|p| p.as_os_str()));
    let merged = mppi_sim(&args);
    assert!(merged.status.success(), "{merged:?}");
    let said = String::from_utf8_lossy(&merged.stdout);
    assert!(
        said.contains("merged 4 of 4 flights from 2 inputs"),
        "{said}"
    );
    let read = |p: PathBuf| std::fs::read_to_string(&p).unwrap();
    assert_eq!(
        read(out.join("fig10_summary.csv")),
        read(d.join("whole").join("fig10_summary.csv"))
    );
    // One shard: a partial merge, which `--complete` turns into a failure after writing.
    let partial = mppi_sim(&[
        "--out".as_ref(),
        d.join("partial").as_os_str(),
        "merge".as_ref(),
        file.as_os_str(),
        dirs[0].as_os_str(),
        "--complete".as_ref(),
    ]);
    assert!(!partial.status.success());
    let said = String::from_utf8_lossy(&partial.stdout);
    assert!(said.contains("partial merge: 2 flights missing"), "{said}");
    assert!(d.join("partial").join("fig9-10_runs.csv").is_file());
    // A race-car comparison runs whole.
    let race = d.join("race.toml");
    std::fs::write(&race, "comparison = \"fig3\"\n").unwrap();
    let o = mppi_sim(&[
        "compare".as_ref(),
        race.as_os_str(),
        "--shard".as_ref(),
        "1/2".as_ref(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--shard") && err.contains("fig3"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}
