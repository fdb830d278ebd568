//! Benchmarks of the streaming update (K = 1024, N = 50, NU = 1 and 4) and of the reference
//! controller on a small model, and the adaptive temperature's fit (K = 1024 to 16384). `cargo bench -p mppi-core`; figures in docs/performance.md.
#![allow(missing_docs)]

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use mppi_core::noise::PerturbationStream;
use mppi_core::update::{Accumulator, fit_temperature};
use mppi_core::{Cost, Dynamics, Mppi, MppiParams, ReferenceEngine, Weighting};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;

const K: usize = 1024;
const N: usize = 50;

fn update_for<const NU: usize>(c: &mut Criterion, weighting: Weighting) {
    let mut p = MppiParams::<f32, NU>::isotropic(1e-2, 10.0, 0.02, K, 0.1);
    p.weighting = weighting;
    let cfg = p.validate(N).unwrap();
    let costs: Vec<f32> = (0..K).map(|k| 1.0 + (k as f32 * 0.618).fract()).collect();
    let plan = mppi_core::Plan::<f32, NU, N>::filled(SVector::zeros());
    let mut group = c.benchmark_group("update");
    group.throughput(Throughput::Elements((K * N) as u64));
    let name = format!("{weighting:?}/regenerate+accumulate");
    group.bench_function(BenchmarkId::new(name, format!("NU={NU}")), |b| {
        b.iter(|| {
            let mut acc = Accumulator::<f32, NU, N>::for_config(&cfg);
            for (k, c) in costs.iter().enumerate() {
                let mut s = PerturbationStream::new(&cfg, 0, k as u32);
                let ctg = [*c; N];
                let dus = plan.iter().map(|u| s.next_clamped(u));
                match weighting {
                    Weighting::Total => acc.add_total(*c, dus),
                    Weighting::CostToGo => acc.add_cost_to_go(&ctg, dus),
                }
            }
            black_box(acc.status())
        })
    });
    // The accumulation alone, on stored perturbations.
    let stored: Vec<[SVector<f32, NU>; N]> = (0..K)
        .map(|k| {
            let mut s = PerturbationStream::new(&cfg, 0, k as u32);
            core::array::from_fn(|_| s.next_raw())
        })
        .collect();
    group.bench_function(
        BenchmarkId::new(format!("{weighting:?}/accumulate"), format!("NU={NU}")),
        |b| {
            b.iter(|| {
                let mut acc = Accumulator::<f32, NU, N>::for_config(&cfg);
                for (c, du) in costs.iter().zip(&stored) {
                    match weighting {
                        Weighting::Total => acc.add_total(*c, du.iter().copied()),
                        Weighting::CostToGo => acc.add_cost_to_go(&[*c; N], du.iter().copied()),
                    }
                }
                black_box(acc.status())
            })
        },
    );
    group.finish();
}

/// A double integrator with a quadratic cost: the smallest model worth timing.
struct DoubleIntegrator;
impl Dynamics<f32, 2, 1> for DoubleIntegrator {
    const ACTUATED_START: usize = 1;
    fn drift(&self, x: &SVector<f32, 2>, _t: f32) -> SVector<f32, 2> {
        SVector::<f32, 2>::new(x[1], 0.0)
    }
    fn control_matrix(&self, _x: &SVector<f32, 2>, _t: f32) -> SMatrix<f32, 2, 1> {
        SMatrix::<f32, 2, 1>::new(0.0, 1.0)
    }
}
struct ToOrigin;
impl Cost<f32, 2> for ToOrigin {
    fn running(&self, x: &SVector<f32, 2>, _step: usize) -> f32 {
        x[0] * x[0] + 0.1 * x[1] * x[1]
    }
}

fn controller(c: &mut Criterion) {
    let mut group = c.benchmark_group("reference_controller");
    group.throughput(Throughput::Elements((K * N) as u64));
    for weighting in [Weighting::Total, Weighting::CostToGo] {
        let mut p = MppiParams::<f32, 1>::isotropic(0.1, 5.0, 0.02, K, 0.5);
        p.weighting = weighting;
        let mut ctrl = Mppi::<f32, 2, 1, N>::new(p).unwrap();
        let mut engine = ReferenceEngine::<_, _, f32, 1, N>::new(DoubleIntegrator, ToOrigin);
        let x0 = SVector::<f32, 2>::new(1.0, 0.0);
        group.bench_function(
            BenchmarkId::new("double_integrator_step", format!("{weighting:?}")),
            |b| b.iter(|| black_box(ctrl.step(&mut engine, &x0, 0.0).unwrap().control)),
        );
    }
    group.finish();
}

/// The adaptive temperature's search: one fit to `K` costs (of a spread like the cart-pole's),
/// for an effective sample size of 1 % and 10 % of `K`.
fn temperature_fit(c: &mut Criterion) {
    let mut group = c.benchmark_group("temperature_fit");
    for k in [1024usize, 4096, 16384] {
        let costs: Vec<f32> = (0..k)
            .map(|i| 300.0 + 500.0 * (i as f32 * 0.618).fract().powi(2))
            .collect();
        group.throughput(Throughput::Elements(k as u64));
        for frac in [0.01f32, 0.1] {
            let target = frac * k as f32;
            group.bench_function(BenchmarkId::new(format!("ess={frac}K"), k), |b| {
                b.iter(|| black_box(fit_temperature(black_box(&costs), target)))
            });
        }
    }
    group.finish();
}

fn benches(c: &mut Criterion) {
    temperature_fit(c);
    for w in [Weighting::Total, Weighting::CostToGo] {
        update_for::<1>(c, w);
        update_for::<4>(c, w);
    }
    controller(c);
}

criterion_group! {
    name = core_benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(2));
    targets = benches
}
criterion_main!(core_benches);
