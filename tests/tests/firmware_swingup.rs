//! The firmware's local scenario, run on the host with the same code: the controller swings the
//! cart-pole up with the rollout counts the MCU uses.

use mppi_core::ReferenceEngine;
use mppi_firmware::scenario::{self, CartPoleMppi, DT, HORIZON, SwingUpMonitor};

fn swing_up(k: usize, seed: u64, max_steps: u32) -> SwingUpMonitor {
    let mut mppi = CartPoleMppi::new(scenario::params(k, seed)).unwrap();
    let mut engine =
        ReferenceEngine::<_, _, f32, 1, HORIZON>::new(scenario::model(), scenario::cost());
    let mut x = scenario::start();
    let mut mon = SwingUpMonitor::default();
    for step in 0..max_steps {
        let t = step as f32 * DT;
        let Ok(out) = mppi.step(&mut engine, &x, t);
        x = scenario::plant_step(&x, out.control[0], t);
        mon.record(&x);
        if mon.passed() {
            break;
        }
    }
    mon
}

#[test]
fn local_scenario_swings_up_with_64_rollouts() {
    let mon = swing_up(64, 1, 500);
    assert!(mon.passed(), "{mon:?}");
}

/// Slow in a debug build: `scripts/firmware-ci.sh` runs it in release (`--include-ignored`).
#[test]
#[ignore]
fn local_scenario_swings_up_for_more_seeds() {
    for seed in [2, 3, 4] {
        let mon = swing_up(64, seed, 500);
        println!("K=64 seed {seed}: {mon:?}");
        assert!(mon.passed(), "seed {seed}: {mon:?}");
    }
}

/// Slow in a debug build: `scripts/firmware-ci.sh` runs it in release (`--include-ignored`).
#[test]
#[ignore]
fn swings_up_with_the_offload_rollout_count_too() {
    let mon = swing_up(1024, 1, 500);
    println!("K=1024: {mon:?}");
    assert!(mon.passed(), "{mon:?}");
}
