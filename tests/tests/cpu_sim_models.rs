//! The CPU engines on the simulator's models (`mppi_sim::models`): the threaded engine agrees
//! with the reference engine for every model, and the batched models' equations agree with the
//! simulator's independent implementations.

use mppi_core::nalgebra::SVector;
use mppi_core::{Cost, Dynamics, MppiParams, Plan, Real, ReferenceEngine, RolloutEngine};
use mppi_host_gpu::cpu::{CHUNK, ThreadedEngine, Workers};
use mppi_sim::batch;
use mppi_sim::costs::cartpole::CartPoleCost;
use mppi_sim::costs::racecar::RaceTrackCost;
use mppi_sim::models::cartpole::{CartPoleForce, CartPoleVelocity};
use mppi_sim::models::quadrotor::Quadrotor;
use mppi_sim::models::racecar::RaceCar;

const N: usize = 30;

fn run<T: Real, E: RolloutEngine<T, NX, NU, N>, const NX: usize, const NU: usize>(
    engine: &mut E,
    params: &MppiParams<T, NU>,
    x0: &SVector<T, NX>,
) -> Plan<T, NU, N> {
    let cfg = params.validate(N).unwrap();
    let mut plan = Plan::filled(params.u_init);
    for it in 0..2 {
        let _ = engine.improve(&cfg, x0, T::zero(), &mut plan, it);
    }
    plan
}

/// Threaded vs reference in f64: bitwise with one chunk, within `1e-9` (relative to the
/// largest control) with many; and the same bits in f32 for 1, 2 and 4 threads.
#[allow(clippy::too_many_arguments)]
fn check<D, C, D32, C32, const NX: usize, const NU: usize>(
    name: &str,
    dynamics: impl Fn() -> D,
    cost: impl Fn() -> C,
    dynamics32: impl Fn() -> D32,
    cost32: impl Fn() -> C32,
    params: MppiParams<f64, NU>,
    x0: SVector<f64, NX>,
) where
    D: Dynamics<f64, NX, NU> + Sync,
    C: Cost<f64, NX> + Sync,
    D32: Dynamics<f32, NX, NU> + Sync,
    C32: Cost<f32, NX> + Sync,
{
    for k in [CHUNK, 5 * CHUNK + 3] {
        let mut p = params;
        p.rollouts = k;
        let mut r = ReferenceEngine::<_, _, f64, NU, N>::new(dynamics(), cost());
        let mut t = ThreadedEngine::<_, _, f64, NU, N>::new(dynamics(), cost());
        let (a, b) = (run(&mut r, &p, &x0), run(&mut t, &p, &x0));
        let scale = a.iter().map(|u| u.amax()).fold(1.0, f64::max);
        for (x, y) in a.iter().zip(b.iter()) {
            if k == CHUNK {
                assert_eq!(x, y, "{name}: one chunk must be bitwise the reference");
            } else {
                assert!((x - y).amax() <= 1e-9 * scale, "{name}: {x} vs {y}");
            }
        }
    }
    let p32 = MppiParams::<f32, NU> {
        lambda: params.lambda as f32,
        nu: params.nu as f32,
        dt: params.dt as f32,
        rollouts: 4 * CHUNK + 5,
        noise_cov: params.noise_cov.cast(),
        u_min: params.u_min.cast(),
        u_max: params.u_max.cast(),
        u_init: params.u_init.cast(),
        weighting: params.weighting,
        temperature: params.temperature.map(|v| v as f32),
        control_rate_weight: params.control_rate_weight as f32,
        noise_correlation: params.noise_correlation as f32,
        seed: params.seed,
    };
    let x32 = x0.cast::<f32>();
    let plans: Vec<Vec<u32>> = [1, 2, 4]
        .into_iter()
        .map(|n| {
            let w = Workers::with_threads(n).unwrap();
            let mut e = ThreadedEngine::<_, _, f32, NU, N>::with_workers(dynamics32(), cost32(), w);
            let plan = run(&mut e, &p32, &x32);
            plan.iter()
                .flat_map(|u| u.iter().map(|v| v.to_bits()))
                .collect()
        })
        .collect();
    assert_eq!(plans[0], plans[1], "{name}");
    assert_eq!(plans[0], plans[2], "{name}");
}

#[test]
fn threaded_engine_agrees_on_the_cartpoles() {
    let mut p = MppiParams::<f64, 1>::isotropic(1.0, 100.0, 0.02, 1, 0.5);
    p.seed = 3;
    check(
        "cart-pole (velocity)",
        CartPoleVelocity::<f64>::default,
        CartPoleCost::<f64>::default,
        CartPoleVelocity::<f32>::default,
        CartPoleCost::<f32>::default,
        p,
        SVector::zeros(),
    );
    check(
        "cart-pole (force)",
        CartPoleForce::<f64>::default,
        CartPoleCost::<f64>::default,
        CartPoleForce::<f32>::default,
        CartPoleCost::<f32>::default,
        p,
        SVector::zeros(),
    );
}

#[test]
fn threaded_engine_agrees_on_the_race_car() {
    let mut p = MppiParams::<f64, 2>::isotropic(1.0, 10.0, 0.02, 1, 0.3);
    p.seed = 5;
    let mut x0 = SVector::<f64, 8>::zeros();
    x0[4] = 3.0;
    check(
        "race car",
        RaceCar::<f64>::default,
        RaceTrackCost::<f64>::default,
        RaceCar::<f32>::default,
        RaceTrackCost::<f32>::default,
        p,
        x0,
    );
}

#[test]
fn threaded_engine_agrees_on_the_quadrotor() {
    // The simulator's quadrotor (hover-relative controls) with the batched module's forest
    // cost (it has the same form as the simulator's ForestCost, without an obstacle index).
    let forest = batch::BenchQuadrotor::benchmark();
    let mut p = MppiParams::<f64, 4>::isotropic(100.0, 1.0, 0.02, 1, 10.0);
    p.seed = 9;
    let x0 = forest.hover_state().cast::<f64>();
    check(
        "quadrotor",
        || Quadrotor::<f64>::default().hover_relative(),
        || forest.clone(),
        || Quadrotor::<f32>::default().hover_relative(),
        || forest.clone(),
        p,
        x0,
    );
}

fn states<const NX: usize>(scale: f64) -> impl Iterator<Item = SVector<f64, NX>> {
    (0..50).map(move |i| {
        SVector::<f64, NX>::from_fn(|j, _| scale * ((i * 7 + j * 13) as f64 * 0.37).sin())
    })
}

#[test]
fn batched_cartpole_equations_match_the_simulators() {
    let mine = batch::CartPole::default();
    // Same state order: (x, x_dot, theta, theta_dot, f).
    let theirs = CartPoleForce::<f64>::default();
    for x in states::<5>(2.0) {
        let a = Dynamics::<f64, 5, 1>::drift(&mine, &x, 0.0);
        let b = theirs.drift(&x, 0.0);
        // The batched model stores its constants in f32 (0.01 and 9.81 are not exact there).
        assert!((a - b).amax() <= 1e-6 * (1.0 + b.amax()), "{a} vs {b}");
        let u = SVector::<f64, 1>::new(x[0]);
        let (ga, gb) = (
            Dynamics::<f64, 5, 1>::control_effect(&mine, &x, &u, 0.0),
            theirs.control_effect(&x, &u, 0.0),
        );
        assert!((ga - gb).amax() <= 1e-12, "{ga} vs {gb}");
        let (ca, cb) = (
            Cost::<f64, 5>::running(&mine, &x, 0),
            Cost::<f64, 5>::running(&CartPoleCost::<f64>::default(), &x, 0),
        );
        assert!((ca - cb).abs() <= 1e-9 * (1.0 + cb.abs()), "{ca} vs {cb}");
    }
}

#[test]
fn batched_quadrotor_equations_match_the_simulators() {
    let mine = batch::BenchQuadrotor::benchmark();
    let theirs = Quadrotor::<f64>::default().hover_relative();
    let hover = f64::from(mine.hover_rpm());
    for mut x in states::<16>(0.6) {
        for i in 12..16 {
            x[i] = hover * (1.0 + 0.1 * x[i]);
        }
        let a = Dynamics::<f64, 16, 4>::drift(&mine, &x, 0.0);
        let b = theirs.drift(&x, 0.0);
        // The constants are stored in f32 in the batched model: compare to f32 precision.
        assert!((a - b).amax() <= 1e-4 * (1.0 + b.amax()), "{a} vs {b}");
    }
}
