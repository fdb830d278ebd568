//! The batched SoA engine against the core's reference engine for every batched model, its
//! determinism across thread counts, and every instruction-set path.

use mppi_core::nalgebra::SVector;
use mppi_core::plant::PlantModel;
use mppi_core::{Cost, Dynamics, MppiParams, Plan, ReferenceEngine, RolloutEngine, Weighting};
use mppi_host_gpu::cpu::{BatchEngine, BatchModel, Isa, Workers, chunk_len};
use mppi_sim::batch::{
    BenchQuadrotor, CartPole, CartPoleForceSwingUp, DiffDriveToGoal, ForestFlight,
};
use mppi_sim::models::swing_up::CartPoleSwingUp;
use plants::Sled;

mod plants;

/// The plans after `iterations` improvements from `x0` (iteration numbers 0, 1, ...).
fn improve<E, const NX: usize, const NU: usize, const N: usize>(
    engine: &mut E,
    params: &MppiParams<f32, NU>,
    x0: &SVector<f32, NX>,
    iterations: u64,
) -> Plan<f32, NU, N>
where
    E: RolloutEngine<f32, NX, NU, N>,
{
    let cfg = params.validate(N).unwrap();
    let mut plan = Plan::filled(params.u_init);
    for it in 0..iterations {
        let _ = engine.improve(&cfg, x0, 0.0, &mut plan, it);
    }
    plan
}

fn improve64<M, const NX: usize, const NU: usize, const N: usize>(
    model: &M,
    params: &MppiParams<f32, NU>,
    x0: &SVector<f32, NX>,
    iterations: u64,
) -> Plan<f64, NU, N>
where
    M: Dynamics<f64, NX, NU> + Cost<f64, NX>,
{
    let p = MppiParams::<f64, NU> {
        lambda: params.lambda.into(),
        nu: params.nu.into(),
        dt: params.dt.into(),
        rollouts: params.rollouts,
        noise_cov: params.noise_cov.cast(),
        u_min: params.u_min.cast(),
        u_max: params.u_max.cast(),
        u_init: params.u_init.cast(),
        weighting: params.weighting,
        temperature: params.temperature.map(f64::from),
        control_rate_weight: params.control_rate_weight.into(),
        noise_correlation: params.noise_correlation.into(),
        seed: params.seed,
    };
    let cfg = p.validate(N).unwrap();
    let mut engine = ReferenceEngine::<_, _, f64, NU, N>::new(model, model);
    let mut plan = Plan::filled(p.u_init);
    let x0 = x0.cast::<f64>();
    for it in 0..iterations {
        let _ = engine.improve(&cfg, &x0, 0.0, &mut plan, it);
    }
    plan
}

fn max_diff<const NU: usize, const N: usize>(a: &Plan<f32, NU, N>, b: &Plan<f64, NU, N>) -> f64 {
    a.iter()
        .zip(b.iter())
        .flat_map(|(x, y)| {
            x.iter()
                .zip(y.iter())
                .map(|(p, q)| (f64::from(*p) - q).abs())
        })
        .fold(0.0, f64::max)
}

fn bits<const NU: usize, const N: usize>(p: &Plan<f32, NU, N>) -> Vec<u32> {
    p.iter()
        .flat_map(|u| u.iter().map(|v| v.to_bits()))
        .collect()
}

/// The batched engine is as close to the f64 reference as the f32 reference engine is: its
/// error is at most `factor` times the f32 reference's plus `slack` (in control units).
#[allow(clippy::too_many_arguments)]
fn check_agreement<M, const NX: usize, const NU: usize, const N: usize>(
    name: &str,
    model: M,
    params: MppiParams<f32, NU>,
    x0: SVector<f32, NX>,
    iterations: u64,
    factor: f64,
    slack: f64,
) where
    M: BatchModel<NX, NU, 8> + Dynamics<f32, NX, NU> + Cost<f32, NX>,
    M: Dynamics<f64, NX, NU> + Cost<f64, NX> + Clone,
{
    let want = improve64::<M, NX, NU, N>(&model, &params, &x0, iterations);
    let mut reference = ReferenceEngine::<_, _, f32, NU, N>::new(model.clone(), model.clone());
    let ref32 = improve::<_, NX, NU, N>(&mut reference, &params, &x0, iterations);
    let mut batch = BatchEngine::<M, NU, N, 8>::new(model);
    let got = improve::<_, NX, NU, N>(&mut batch, &params, &x0, iterations);
    let (e_ref, e_batch) = (max_diff(&ref32, &want), max_diff(&got, &want));
    let moved = want
        .iter()
        .flat_map(|u| {
            u.iter()
                .zip(params.u_init.iter())
                .map(|(a, b)| (a - f64::from(*b)).abs())
        })
        .fold(0.0, f64::max);
    eprintln!(
        "{name}: plan moved {moved:.3e}; f32 reference error {e_ref:.3e}, batch error {e_batch:.3e}"
    );
    assert!(moved > 0.0, "{name}: the update did nothing");
    assert!(
        e_batch <= factor * e_ref + slack,
        "{name}: batch {e_batch} vs reference {e_ref}"
    );
}

#[test]
fn cartpole_agrees_with_the_reference() {
    for w in [Weighting::CostToGo, Weighting::Total] {
        let mut p = CartPoleForceSwingUp::benchmark_params(300);
        p.weighting = w;
        check_agreement::<_, 5, 1, 50>(
            "cart-pole",
            CartPole::default(),
            p,
            SVector::zeros(),
            2,
            4.0,
            1e-3,
        );
    }
    // The paper's lambda = 1e-4 puts all weight on the best rollout; a warmer temperature
    // checks the weights themselves.
    let mut p = CartPoleForceSwingUp::benchmark_params(300);
    p.lambda = 1.0;
    check_agreement::<_, 5, 1, 50>(
        "cart-pole lambda 1",
        CartPole::default(),
        p,
        SVector::zeros(),
        2,
        4.0,
        1e-3,
    );
}

#[test]
fn diffdrive_agrees_with_the_reference() {
    for w in [Weighting::CostToGo, Weighting::Total] {
        let mut p = DiffDriveToGoal::benchmark_params(300);
        p.weighting = w;
        check_agreement::<_, 3, 2, 100>(
            "diff-drive",
            PlantModel(DiffDriveToGoal::benchmark()),
            p,
            DiffDriveToGoal::benchmark_start(),
            2,
            4.0,
            1e-4,
        );
    }
}

#[test]
fn quadrotor_agrees_with_the_reference() {
    let q = BenchQuadrotor::benchmark();
    let p = q.benchmark_params(200);
    let x0 = q.hover_state();
    check_agreement::<_, 16, 4, 100>("quadrotor", q, p, x0, 2, 4.0, 1e-2);
}

#[test]
fn quadrotor_crashes_freeze_like_the_reference() {
    // Start just above the ground, falling: most rollouts crash; costs must still agree.
    let q = BenchQuadrotor::benchmark();
    let p = q.benchmark_params(100);
    let mut x0 = q.hover_state();
    x0[2] = 0.05;
    x0[5] = -2.0;
    check_agreement::<_, 16, 4, 30>("quadrotor crash", q, p, x0, 1, 4.0, 1e-2);
}

#[test]
fn forest_flight_plant_agrees_with_the_reference() {
    let f = ForestFlight::benchmark();
    let p = f.benchmark_params(200);
    let x0 = f.benchmark_start();
    check_agreement::<_, 16, 4, 100>("forest flight", PlantModel(f.clone()), p, x0, 2, 4.0, 1e-2);
    // Just above the ground, falling: most rollouts crash and freeze.
    let mut x0 = f.benchmark_start();
    x0[2] = 0.05;
    x0[5] = -2.0;
    let p = f.benchmark_params(100);
    check_agreement::<_, 16, 4, 30>("forest flight crash", PlantModel(f), p, x0, 1, 4.0, 1e-2);
}

/// Trunks moving at 3 m/s across the vehicle's path, the field dated 0.4 s before the
/// rollouts start: the lanes date every step's crash test and cost as the reference does.
#[test]
fn forest_flight_plant_in_a_moving_forest_agrees_with_the_reference() {
    use mppi_host_gpu::gpu::models::{HostCylinder, IndexedField, ObstacleField};
    let mut f = ForestFlight::benchmark();
    let trunks: Vec<HostCylinder> = (0..24)
        .map(|k| {
            let s = f64::from(k);
            HostCylinder {
                x: 1.0 + 0.8 * s,
                y: 6.0 * (s * 1.3).sin(),
                radius: 0.3,
                vx: 0.0,
                vy: if k % 2 == 0 { 3.0 } else { -3.0 },
            }
        })
        .collect();
    let bounds = Some([0.0, 24.0, -8.0, 8.0]);
    let field = ObstacleField::at_time([0.0, -8.0], 2.0, [12, 8], &trunks, bounds, 1.1);
    f.trunks = IndexedField::new(&field).unwrap();
    f.params.field_age = 0.4;
    f.params.vehicle_radius = 0.15;
    let mut x0 = f.benchmark_start();
    x0[3] = 3.0;
    let p = f.benchmark_params(200);
    check_agreement::<_, 16, 4, 60>("forest flight, moving", PlantModel(f), p, x0, 2, 4.0, 1e-2);
}

/// Plans that must agree bit for bit: the same thread-independent order, and the same kind of
/// multiply-add (`Isa::fused`); across kinds, within `tol` of the largest control.
fn check_paths(all: &[((usize, Isa), Vec<u32>)], tol: f32) {
    for fused in [false, true] {
        let group: Vec<_> = all
            .iter()
            .filter(|((_, i), _)| i.fused() == fused)
            .collect();
        if group.is_empty() {
            eprintln!("no available instruction set with fused = {fused}: that group skipped");
        }
        for (what, b) in group.iter().skip(1) {
            assert_eq!(b, &group[0].1, "{what:?} differs from {:?}", group[0].0);
        }
    }
    let floats = |b: &[u32]| b.iter().map(|v| f32::from_bits(*v)).collect::<Vec<_>>();
    let first = floats(&all[0].1);
    let scale = first.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
    for (what, b) in &all[1..] {
        let worst = floats(b)
            .iter()
            .zip(&first)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        eprintln!(
            "{what:?} vs {:?}: worst difference {:.2e} of {scale:.3}",
            all[0].0, worst
        );
        assert!(worst <= tol * scale, "{what:?}: {worst} > {tol} x {scale}");
    }
}

#[test]
fn plans_are_bitwise_independent_of_threads_and_of_paths_with_the_same_arithmetic() {
    let q = BenchQuadrotor::benchmark();
    let p = q.benchmark_params(1000);
    let x0 = q.hover_state();
    let mut all = Vec::new();
    for threads in [1, 2, 4] {
        for isa in Isa::ALL {
            if !isa.is_available() {
                eprintln!("skipped instruction set {isa}: not available on this processor");
                continue;
            }
            let mut e = BatchEngine::<_, 4, 40, 8>::with_workers(
                q.clone(),
                Workers::with_threads(threads).unwrap(),
            );
            e.set_isa(isa).unwrap();
            all.push((
                (threads, isa),
                bits(&improve::<_, 16, 4, 40>(&mut e, &p, &x0, 2)),
            ));
        }
    }
    check_paths(&all, 1e-3);
    // Diff-drive (cost-to-go weighting, bounds active) and a rollout count that is not a
    // multiple of the lane width nor of the chunk size.
    let p = DiffDriveToGoal::benchmark_params(1001);
    let x0 = DiffDriveToGoal::benchmark_start();
    let mut all = Vec::new();
    for threads in [1, 2, 4] {
        for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
            // The default lane width (32).
            let mut e = BatchEngine::<_, 2, 100>::with_workers(
                PlantModel(DiffDriveToGoal::benchmark()),
                Workers::with_threads(threads).unwrap(),
            );
            e.set_isa(isa).unwrap();
            all.push((
                (threads, isa),
                bits(&improve::<_, 3, 2, 100>(&mut e, &p, &x0, 2)),
            ));
        }
    }
    check_paths(&all, 1e-3);
    // Cart-pole at K = 4100: chunks of 256 rollouts (`chunk_len`), the last one partial, on a
    // thread count that does not divide the chunk count.
    let p = CartPoleForceSwingUp::benchmark_params(4100);
    assert_eq!(chunk_len(4100), 256);
    let x0 = SVector::<f32, 5>::new(0.1, 0.0, 0.3, 0.0, 0.0);
    let mut all = Vec::new();
    for threads in [1, 3] {
        for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
            let mut e = BatchEngine::<_, 1, 50>::with_workers(
                CartPole::default(),
                Workers::with_threads(threads).unwrap(),
            );
            e.set_isa(isa).unwrap();
            all.push((
                (threads, isa),
                bits(&improve::<_, 5, 1, 50>(&mut e, &p, &x0, 3)),
            ));
        }
    }
    check_paths(&all, 1e-3);
}

#[test]
fn lane_width_does_not_change_the_update_beyond_rounding() {
    // L = 4 and L = 8 reduce the weights in different orders; the plans agree to rounding.
    let p = DiffDriveToGoal::benchmark_params(500);
    let x0 = DiffDriveToGoal::benchmark_start();
    let mut e4 = BatchEngine::<_, 2, 100, 4>::new(PlantModel(DiffDriveToGoal::benchmark()));
    let mut e8 = BatchEngine::<_, 2, 100, 8>::new(PlantModel(DiffDriveToGoal::benchmark()));
    let a = improve::<_, 3, 2, 100>(&mut e4, &p, &x0, 1);
    let b = improve::<_, 3, 2, 100>(&mut e8, &p, &x0, 1);
    for (x, y) in a.iter().zip(b.iter()) {
        assert!((x - y).norm() < 1e-5, "{x} vs {y}");
    }
}

#[test]
fn unavailable_instruction_sets_are_refused() {
    let mut e = BatchEngine::<_, 1, 50, 8>::new(CartPole::default());
    for isa in Isa::ALL {
        assert_eq!(e.set_isa(isa).is_ok(), isa.is_available());
    }
}

/// Plants written once (mppi_core::plant) run on the batched engine through `PlantModel`
/// (the force swing-up is `CartPole` above): the velocity swing-up and the sled that uses
/// every `ModelScalar` operation and crashes, as close to the f64 reference as the f32
/// reference engine is.
#[test]
fn plants_agree_with_the_reference() {
    let mut p = MppiParams::<f32, 1>::isotropic(1.0, 10.0, 0.02, 300, 1.0);
    p.u_min = SVector::<f32, 1>::new(-10.0);
    p.u_max = SVector::<f32, 1>::new(10.0);
    p.seed = 5;
    check_agreement::<_, 4, 1, 50>(
        "velocity swing-up plant",
        PlantModel(CartPoleSwingUp::default()),
        p,
        SVector::<f32, 4>::new(0.1, -0.2, 0.3, 0.5),
        2,
        4.0,
        1e-3,
    );
    let mut p = MppiParams::<f32, 1>::isotropic(0.5, 4.0, 0.05, 256, 1.0);
    p.seed = 9;
    // From 0.8 heading out at 0.3 (the speed limit allows 1.2 over the horizon): rollouts that
    // cross |x0| = 1 freeze.
    check_agreement::<_, 2, 1, 40>(
        "sled plant",
        PlantModel(Sled::default()),
        p,
        SVector::<f32, 2>::new(0.8, 0.3),
        2,
        4.0,
        1e-3,
    );
}
