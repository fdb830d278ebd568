//! Closed loop of this project's controller (`mppi_core::Mppi` on the single-threaded
//! `ReferenceEngine`) on the diff-drive protocol of `mppi_sim::models::diff_drive`, for
//! comparison with the peer libraries' closed loops (`bench/peers/README.md`).
//!
//! `cargo run --release -p mppi-sim --example peers_reference -- map` prints the costmap's
//! checksum and a few lookups (`bench/peers/check_models.py --map` prints the same for the
//! Python copy); `... -- K STEPS [cost-to-go|total]` prints one CSV line:
//! `K,steps,weighting,final_goal_distance,final_heading,first_step_within_0.2m,max_map_value,distance_at_200`.

use mppi_core::nalgebra::SVector;
use mppi_core::plant::PlantModel;
use mppi_core::{Dynamics, Mppi, ReferenceEngine, Weighting};
use mppi_sim::env::costmap::Costmap;
use mppi_sim::models::diff_drive::DiffDriveToGoal;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("map") {
        // Cross-check of bench/peers/protocol.py's map: the f64 sum of the cell values and the
        // lookups at fixed points (`check_models.py` prints the same).
        let m = Costmap::benchmark();
        let sum: f64 = m.values().iter().map(|&v| f64::from(v)).sum();
        let weighted: f64 = m
            .values()
            .iter()
            .enumerate()
            .map(|(i, &v)| f64::from(v) * (i + 1) as f64)
            .sum();
        println!("sum {sum:.10}");
        println!("weighted {weighted:.6}");
        for (x, y) in [
            (0.0f32, 0.0f32),
            (0.93, -0.41),
            (1.2, 0.3),
            (-0.9, 2.6),
            (2.1, -2.2),
            (2.9, 2.31),
            (-6.0, 7.0),
        ] {
            println!("lookup {x} {y} {:.9}", m.at(x, y));
        }
        return;
    }
    let k: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(256);
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2000);
    let weighting = match args.get(3).map(String::as_str) {
        Some("total") => Weighting::Total,
        _ => Weighting::CostToGo,
    };
    let task = DiffDriveToGoal::benchmark();
    let model = PlantModel(task.clone());
    let mut params = DiffDriveToGoal::benchmark_params(k);
    params.weighting = weighting;
    let mut mppi = match Mppi::<f32, 3, 2, 100>::new(params) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("bad parameters: {e:?}");
            std::process::exit(2);
        }
    };
    let mut engine = ReferenceEngine::<_, _, f32, 2, 100>::new(&model, &model);
    let mut x = DiffDriveToGoal::benchmark_start();
    let mut t = 0.0f32;
    let dist = |x: &SVector<f32, 3>| ((x[0] - 4.0).powi(2) + (x[1] - 4.0).powi(2)).sqrt();
    let mut worst = task.map.at(x[0], x[1]);
    let mut reached = None;
    let mut at200 = f32::NAN;
    for i in 0..steps {
        let out = match mppi.step(&mut engine, &x, t) {
            Ok(o) => o,
            Err(e) => {
                eprintln!("step {i}: {e:?}");
                std::process::exit(1);
            }
        };
        x = model.step(&x, &out.control, t, 0.02);
        t += 0.02;
        worst = worst.max(task.map.at(x[0], x[1]));
        if reached.is_none() && dist(&x) < 0.2 {
            reached = Some(i + 1);
        }
        if i + 1 == 200 {
            at200 = dist(&x);
        }
    }
    let w = match weighting {
        Weighting::Total => "total",
        Weighting::CostToGo => "cost-to-go",
    };
    let r = reached.map(|s| s.to_string()).unwrap_or_default();
    println!(
        "{k},{steps},{w},{:.4},{:.4},{r},{worst:.3},{at200:.4}",
        dist(&x),
        x[2]
    );
}
