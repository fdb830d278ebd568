//! Micro-benchmarks of the CPU engines' building blocks: lane noise against the core's
//! per-rollout streams, the branch-free lane functions against libm, and one iteration of the
//! batched and threaded engines on a small model. Whole control steps of the paper's models are
//! in `mppi-bench` (mppi-sim).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::noise::NormalStream;
use mppi_core::{Cost, Dynamics, MppiParams, Plan, RolloutEngine};
use mppi_host_gpu::cpu::lanes::{self, Arith, Unfused};
use mppi_host_gpu::cpu::{BatchEngine, BatchModel, Isa, LaneNormals, ThreadedEngine};

/// A pendulum with a torque input, in scalar and lane form.
#[derive(Clone, Copy)]
struct Pendulum;

impl Dynamics<f32, 2, 1> for Pendulum {
    const ACTUATED_START: usize = 1;
    fn drift(&self, x: &SVector<f32, 2>, _t: f32) -> SVector<f32, 2> {
        SVector::<f32, 2>::new(x[1], -9.81 * x[0].sin())
    }
    fn control_matrix(&self, _x: &SVector<f32, 2>, _t: f32) -> SMatrix<f32, 2, 1> {
        SMatrix::<f32, 2, 1>::new(0.0, 1.0)
    }
}

impl Cost<f32, 2> for Pendulum {
    fn running(&self, x: &SVector<f32, 2>, _step: usize) -> f32 {
        (1.0 + x[0].cos()) * 10.0 + 0.1 * x[1] * x[1]
    }
}

impl<const L: usize> BatchModel<2, 1, L> for Pendulum {
    #[inline(always)]
    fn step<A: Arith>(&self, x: &mut [[f32; L]; 2], v: &[[f32; L]; 1], _t: f32, dt: f32) {
        let [th, om] = x;
        for i in 0..L {
            let (s, _) = lanes::sin_cos::<A>(th[i]);
            let w = om[i];
            th[i] += w * dt;
            om[i] += (-9.81 * s + v[0][i]) * dt;
        }
    }
    #[inline(always)]
    fn running<A: Arith>(&self, x: &[[f32; L]; 2], _step: usize) -> [f32; L] {
        let mut q = [0.0; L];
        for (i, q) in q.iter_mut().enumerate() {
            *q = (1.0 + lanes::cos::<A>(x[0][i])) * 10.0 + 0.1 * x[1][i] * x[1][i];
        }
        q
    }
}

fn noise(c: &mut Criterion) {
    let mut g = c.benchmark_group("noise");
    g.throughput(Throughput::Elements(1024));
    g.bench_function("core NormalStream, 1024 normals", |b| {
        b.iter(|| {
            let mut s = NormalStream::<f32>::new(1, 2, 3);
            let mut acc = 0.0;
            for _ in 0..1024 {
                acc += s.next_normal();
            }
            black_box(acc)
        })
    });
    g.bench_function("LaneNormals<16>, 1024 normals", |b| {
        b.iter(|| {
            let mut s = LaneNormals::<16>::new(1, 2, 0);
            let mut acc = [0.0f32; 16];
            for _ in 0..64 {
                for (a, z) in acc.iter_mut().zip(s.next_normal::<Unfused>()) {
                    *a += z;
                }
            }
            black_box(acc)
        })
    });
    g.finish();
}

/// Element-wise into a buffer (a loop the compiler vectorises; at the bench binary's baseline
/// width, as no target feature is enabled here).
fn lane_math(c: &mut Criterion) {
    let xs: Vec<f32> = (0..1024).map(|i| (i as f32) * 0.01 - 5.0).collect();
    let mut out = vec![0.0f32; 1024];
    let mut g = c.benchmark_group("lane math (baseline width)");
    g.throughput(Throughput::Elements(1024));
    let mut run = |name: &str, f: fn(f32) -> f32| {
        g.bench_function(name, |b| {
            b.iter(|| {
                for (o, x) in out.iter_mut().zip(&xs) {
                    *o = f(*x);
                }
                black_box(&out);
            })
        });
    };
    run("libm expf", f32::exp);
    run("lanes::exp", lanes::exp::<Unfused>);
    run("libm sinf + cosf", |x| x.sin() + x.cos());
    run("lanes::sin_cos", |x| {
        let (s, c) = lanes::sin_cos::<Unfused>(x);
        s + c
    });
    run("libm logf", f32::ln);
    run("lanes::ln", lanes::ln::<Unfused>);
    g.finish();
}

fn engines(c: &mut Criterion) {
    const N: usize = 50;
    let mut p = MppiParams::<f32, 1>::isotropic(1.0, 10.0, 0.02, 1024, 1.0);
    p.seed = 1;
    let cfg = p.validate(N).unwrap();
    let x0 = SVector::<f32, 2>::new(0.1, 0.0);
    let mut g = c.benchmark_group("improve, pendulum, K = 1024, N = 50");
    g.throughput(Throughput::Elements(1024 * N as u64));
    g.sample_size(30);
    for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
        let mut e = BatchEngine::<_, 1, N, 16>::new(Pendulum);
        if e.set_isa(isa).is_err() {
            continue;
        }
        g.bench_function(format!("batch, {isa}"), |b| {
            let mut plan = Plan::<f32, 1, N>::filled(SVector::zeros());
            b.iter(|| black_box(e.improve(&cfg, &x0, 0.0, &mut plan, 0)))
        });
    }
    let mut t = ThreadedEngine::<_, _, f32, 1, N>::new(Pendulum, Pendulum);
    g.bench_function("threaded scalar", |b| {
        let mut plan = Plan::<f32, 1, N>::filled(SVector::zeros());
        b.iter(|| black_box(t.improve(&cfg, &x0, 0.0, &mut plan, 0)))
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(300))
        .measurement_time(std::time::Duration::from_secs(1));
    targets = noise, lane_math, engines
}
criterion_main!(benches);
