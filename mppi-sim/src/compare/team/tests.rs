//! The team flights, their monitor and the team's dynamics.

use mppi_core::Dynamics;
use nalgebra::{SVector, Vector3};

use super::flight::TeamMonitor;
use super::*;
use crate::compare::controller::{ControllerSettings, Weights};
use crate::costs::quadrotor::ForestScene;
use crate::costs::team::TeamForestCost;
use crate::integrate::rk4;
use crate::models::quadrotor::{QUAD_NX, Quadrotor};
use crate::models::team::Team;
use crate::models::team_flight::formation_slot;
use crate::sim::Monitor;

#[test]
fn hovering_team_stays_put_under_the_plant() {
    let quad = Quadrotor::<f64>::default();
    let team = Team::<f64, 3, 48, 12>::new(quad).unwrap();
    let starts: [SVector<f64, QUAD_NX>; 3] = core::array::from_fn(|i| {
        quad.hover_state(-3.0 + formation_slot(i, 3).0, formation_slot(i, 3).1, 2.0)
    });
    let mut x = team.stack(&starts);
    let u = team.hover_control();
    for tick in 0..50 {
        x = rk4(&team, &x, &u, tick as f64 * 0.02, 0.02, 4);
    }
    for i in 0..3 {
        let v = team.vehicle(&x, i);
        assert!((v[2] - 2.0).abs() < 1e-6, "quad {i} at z = {}", v[2]);
    }
}

/// `paths = true` writes every vehicle's position at every tick of every flight, the same
/// positions the flight ended at, and leaves the runs and the settings hash as they were.
#[test]
fn the_paths_file_holds_every_vehicle_at_every_tick_and_changes_no_result() {
    let exp = TeamExperiment {
        teams: vec![3],
        rollouts: vec![5],
        speeds: vec![3.0],
        seeds: 2,
        time_limit: 0.1,
        ..TeamExperiment::default()
    };
    let with = TeamExperiment {
        paths: true,
        ..exp.clone()
    };
    assert_eq!(with.settings_hash(), exp.settings_hash());
    let dir = std::env::temp_dir().join(format!("mppi-team-paths-{}", std::process::id()));
    let (a, b) = (dir.join("without"), dir.join("with"));
    fig9_10(&exp, &a).unwrap();
    fig9_10(&with, &b).unwrap();
    assert!(!a.join(PATHS_FILE).exists());
    let runs = |d: &Path| std::fs::read_to_string(d.join(RUNS_FILE)).unwrap();
    assert_eq!(runs(&a), runs(&b));
    let text = std::fs::read_to_string(b.join(PATHS_FILE)).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(PATHS_HEADER.trim_end()));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    for seed in 0..2u64 {
        let f = fly_team::<3, 48, 12>(&exp, 5, 3.0, seed).unwrap();
        let mine: Vec<&Vec<f64>> = rows.iter().filter(|r| r[3] == seed as f64).collect();
        assert_eq!(mine.len(), 3 * f.paths[0].len(), "seed {seed}");
        for (v, path) in f.paths.iter().enumerate() {
            let of_v: Vec<_> = mine.iter().filter(|r| r[4] == v as f64).collect();
            assert_eq!(of_v.len(), path.len());
            for (i, (r, p)) in of_v.iter().zip(path).enumerate() {
                assert!((r[5] - i as f64 * exp.dt).abs() < 1e-12);
                assert_eq!([r[6], r[7], r[8]], [p.x, p.y, p.z]);
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Weights per vehicle fly on the reference and threaded engines: the same flight bit for
/// bit within one chunk of rollouts (the threaded engine's update is the core's there),
/// and not the joint weights' flight.
#[test]
fn per_vehicle_weights_fly_the_same_on_the_reference_and_threaded_engines() {
    let exp = |engine: &str, weights: &str| TeamExperiment {
        teams: vec![3],
        rollouts: vec![24],
        speeds: vec![3.0],
        seeds: 1,
        time_limit: 0.2,
        controller: ControllerSettings {
            engine: engine.into(),
            weights: match weights {
                "per-vehicle" => Weights::PerVehicle,
                _ => Weights::Joint,
            },
            ess_fraction: Some(0.1),
            ..ControllerSettings::default()
        },
        ..TeamExperiment::default()
    };
    let fly = |engine: &str, weights: &str| {
        fly_team::<3, 48, 12>(&exp(engine, weights), 24, 3.0, 1).unwrap()
    };
    let reference = fly("reference", "per-vehicle");
    let threaded = fly("cpu", "per-vehicle");
    assert_eq!(reference.paths, threaded.paths);
    assert!(
        reference.paths[0].len() > 5,
        "{} ticks",
        reference.paths[0].len()
    );
    let joint = fly("reference", "joint");
    assert_ne!(reference.paths, joint.paths);
}

/// The monitor tells a crash on the ground from one in a trunk and from a collision, and
/// names the vehicle (the first found; for a collision, the first of the pair).
#[test]
fn the_monitor_names_how_and_which_vehicle_crashed() {
    let exp = TeamExperiment::default();
    let forest = exp.forest(0.0, 1);
    let trunk = forest.trunks[forest.trunks.len() / 2];
    let scene = ForestScene::new(forest.grid::<f64>(0.0).unwrap());
    let quad = Quadrotor::<f64>::default();
    let clear: [Vector3<f64>; 3] =
        core::array::from_fn(|i| Vector3::new(-20.0, 3.0 * i as f64, 2.0));
    let cost = TeamForestCost::<f64, _, 3, 48>::new(scene, clear).unwrap();
    let monitor = TeamMonitor {
        team: Team::<f64, 3, 48, 12>::new(quad).unwrap(),
        cost,
        x_max: forest.config.area.x_max,
    };
    let state = |p: [Vector3<f64>; 3]| {
        let s: [SVector<f64, QUAD_NX>; 3] =
            core::array::from_fn(|i| quad.hover_state(p[i].x, p[i].y, p[i].z));
        monitor.team.stack(&s)
    };
    assert_eq!(monitor.crash(&state(clear), 0.0), None);
    let mut low = clear;
    low[2].z = -0.01;
    assert_eq!(monitor.crash(&state(low), 0.0), Some(("ground", 2)));
    let mut struck = clear;
    struck[1] = Vector3::new(trunk.x, trunk.y, 2.0);
    assert_eq!(monitor.crash(&state(struck), 0.0), Some(("trunk", 1)));
    // A vehicle on the ground is reported before another in a trunk.
    let mut both = struck;
    both[2].z = -0.01;
    assert_eq!(monitor.crash(&state(both), 0.0), Some(("ground", 2)));
    let mut close = clear;
    close[2] = close[1] + Vector3::new(0.01, 0.0, 0.0);
    assert_eq!(monitor.crash(&state(close), 0.0), Some(("collision", 1)));
    assert!(monitor.crashed(&state(close), 0.0));
    assert!(!monitor.crashed(&state(clear), 0.0));
}

#[test]
fn each_vehicle_responds_to_its_own_rotors_only() {
    let quad = Quadrotor::<f64>::default();
    let team = Team::<f64, 3, 48, 12>::new(quad).unwrap();
    let starts: [SVector<f64, QUAD_NX>; 3] =
        core::array::from_fn(|i| quad.hover_state(0.0, 2.0 * i as f64, 2.0));
    let x = team.stack(&starts);
    let mut u = team.hover_control();
    u[5] += 200.0;
    u[7] -= 200.0;
    let mut y = x;
    for k in 0..25 {
        y = team.step(&y, &u, k as f64 * 0.02, 0.02);
    }
    let single = {
        let mut s = starts[1];
        let mut us = quad.hover_control();
        us[1] += 200.0;
        us[3] -= 200.0;
        for k in 0..25 {
            s = quad.step(&s, &us, k as f64 * 0.02, 0.02);
        }
        s
    };
    let v1 = team.vehicle(&y, 1);
    assert!((v1 - single).amax() < 1e-9, "{v1} vs {single}");
    assert!((team.vehicle(&y, 0) - starts[0]).amax() < 1e-9);
    assert!((team.vehicle(&y, 2) - starts[2]).amax() < 1e-9);
}

/// A team of hover-relative vehicles is the offset-free team at the shifted commands, bit
/// for bit, as one hover-relative vehicle is.
#[test]
fn a_team_adds_the_offset_as_each_vehicle_does() {
    let raw = Quadrotor::<f64>::default();
    let rel = Team::<f64, 3, 48, 12>::new(raw.hover_relative()).unwrap();
    let off = Team::<f64, 3, 48, 12>::new(raw).unwrap();
    let starts: [SVector<f64, QUAD_NX>; 3] = core::array::from_fn(|i| {
        let mut s = raw.hover_state(0.0, 2.0 * i as f64, 2.0);
        s[7] = 0.05 * i as f64;
        s[12 + i] += 30.0;
        s
    });
    let x = rel.stack(&starts);
    let du = SVector::<f64, 12>::from_fn(|j, _| (j as f64 - 5.0) * 7.0);
    let shifted = du.add_scalar(raw.hover_rpm());
    assert_eq!(rel.hover_control(), SVector::<f64, 12>::zeros());
    assert_eq!(
        rel.vector_field(&x, &du, 0.0),
        off.vector_field(&x, &shifted, 0.0)
    );
    assert_eq!(
        rel.step(&x, &du, 0.0, 0.02),
        off.step(&x, &shifted, 0.0, 0.02)
    );
    for (i, start) in starts.iter().enumerate() {
        let single = raw
            .hover_relative()
            .step(start, &rel.control_of(&du, i), 0.0, 0.02);
        assert_eq!(rel.vehicle(&rel.step(&x, &du, 0.0, 0.02), i), single);
    }
}
