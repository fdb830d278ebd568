//! The threaded CPU engine against the core's reference engine, and its determinism.

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{
    Cost, Dynamics, MppiParams, Plan, Real, ReferenceEngine, RolloutEngine, Weighting,
};
use mppi_host_gpu::cpu::{CHUNK, ThreadedEngine, Workers};

/// A damped pendulum on a cart-like torque input; crashes when |theta| > 3.
struct Pendulum;
impl<T: Real> Dynamics<T, 2, 1> for Pendulum {
    const ACTUATED_START: usize = 1;
    fn drift(&self, x: &SVector<T, 2>, _t: T) -> SVector<T, 2> {
        SVector::<T, 2>::new(x[1], -T::c(9.81) * x[0].sin() - T::c(0.1) * x[1])
    }
    fn control_matrix(&self, _x: &SVector<T, 2>, _t: T) -> SMatrix<T, 2, 1> {
        SMatrix::<T, 2, 1>::new(T::zero(), T::one())
    }
}
impl<T: Real> Cost<T, 2> for Pendulum {
    fn running(&self, x: &SVector<T, 2>, _step: usize) -> T {
        let e = x[0] - T::c(1.0);
        e * e + T::c(0.1) * x[1] * x[1]
    }
    fn terminal(&self, x: &SVector<T, 2>) -> T {
        T::c(10.0) * (x[0] - T::c(1.0)).abs()
    }
    fn terminated(&self, x: &SVector<T, 2>) -> bool {
        x[0].abs() > T::c(3.0)
    }
}

const N: usize = 20;

fn params<T: Real>(rollouts: usize, weighting: Weighting) -> MppiParams<T, 1> {
    let mut p =
        MppiParams::<T, 1>::isotropic(T::c(0.5), T::c(20.0), T::c(0.05), rollouts, T::c(1.5));
    p.weighting = weighting;
    p.u_min = SVector::<T, 1>::new(T::c(-4.0));
    p.u_max = SVector::<T, 1>::new(T::c(4.0));
    p.seed = 7;
    p
}

fn run<T, E>(
    engine: &mut E,
    rollouts: usize,
    weighting: Weighting,
    iterations: u64,
) -> Plan<T, 1, N>
where
    T: Real,
    E: RolloutEngine<T, 2, 1, N>,
{
    let cfg = params::<T>(rollouts, weighting).validate(N).unwrap();
    let x0 = SVector::<T, 2>::new(T::c(0.2), T::zero());
    let mut plan = Plan::filled(SVector::<T, 1>::new(T::c(0.3)));
    for it in 0..iterations {
        let _ = engine.improve(&cfg, &x0, T::zero(), &mut plan, it);
    }
    plan
}

fn bits(p: &Plan<f32, 1, N>) -> Vec<u32> {
    p.iter().map(|u| u[0].to_bits()).collect()
}

#[test]
fn one_chunk_is_bitwise_the_reference_engine() {
    for w in [Weighting::Total, Weighting::CostToGo] {
        let mut reference = ReferenceEngine::<_, _, f32, 1, N>::new(Pendulum, Pendulum);
        let mut threaded = ThreadedEngine::<_, _, f32, 1, N>::new(Pendulum, Pendulum);
        let a = run(&mut reference, CHUNK, w, 3);
        let b = run(&mut threaded, CHUNK, w, 3);
        assert_eq!(bits(&a), bits(&b), "{w:?}");
    }
}

#[test]
fn many_chunks_agree_with_the_reference_engine() {
    // Tolerance: one iteration's merge reorders the f64 sums over K = 1000 rollouts; the
    // plans differ by rounding only (1e-12 relative to the O(1) controls).
    for w in [Weighting::Total, Weighting::CostToGo] {
        let mut reference = ReferenceEngine::<_, _, f64, 1, N>::new(Pendulum, Pendulum);
        let mut threaded = ThreadedEngine::<_, _, f64, 1, N>::new(Pendulum, Pendulum);
        let a = run(&mut reference, 1000, w, 1);
        let b = run(&mut threaded, 1000, w, 1);
        for (x, y) in a.iter().zip(b.iter()) {
            assert!((x[0] - y[0]).abs() < 1e-12, "{w:?}: {x} vs {y}");
        }
    }
}

#[test]
fn the_plan_is_bitwise_independent_of_the_thread_count() {
    for w in [Weighting::Total, Weighting::CostToGo] {
        let plans: Vec<Vec<u32>> = [1, 2, 4]
            .into_iter()
            .map(|threads| {
                let workers = Workers::with_threads(threads).unwrap();
                assert_eq!(workers.threads(), threads);
                let mut e =
                    ThreadedEngine::<_, _, f32, 1, N>::with_workers(Pendulum, Pendulum, workers);
                bits(&run(&mut e, 1000, w, 3))
            })
            .collect();
        assert_eq!(plans[0], plans[1], "{w:?}");
        assert_eq!(plans[0], plans[2], "{w:?}");
    }
}

#[test]
fn zero_threads_is_a_typed_error() {
    assert!(Workers::with_threads(0).is_err());
}
