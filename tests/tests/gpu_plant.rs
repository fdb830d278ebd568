//! A plant written once in Rust that uses every `ModelScalar` operation and crashes, run on the
//! GPU through its generated WGSL (`WgslPlant`): rollouts and update agree with the reference
//! engine on the same plant (`PlantModel`). (The cart-pole swing-ups, the main job's plants,
//! are checked the same way in gpu_cartpole.rs.)

mod gpu_common;
mod plants;

use std::cell::Cell;

use gpu_common::agree::{Tolerances, check_rollouts, check_update};
use mppi_core::nalgebra::SVector;
use mppi_core::plant::{PlantModel, PlantParams};
use mppi_core::rollout::{RolloutBuffers, simulate};
use mppi_core::{Config, Cost, MppiParams, Plan, RolloutEngine, Weighting};
use mppi_host_gpu::gpu::{GpuEngine, GpuEngineOptions, GpuModel, WgslPlant};
use plants::Sled;

const N: usize = 50;

/// gpu_cartpole.rs's tolerances.
const TOL: Tolerances = Tolerances {
    du_rel: 2e-5,
    cost_rel: 2e-4,
};

fn plan() -> Plan<f32, 1, N> {
    Plan::from_steps(std::array::from_fn(|i| {
        SVector::<f32, 1>::new((i as f32 * 0.3).sin())
    }))
}

fn device_rollouts<M: GpuModel<NX, 1>, const NX: usize>(
    engine: &mut GpuEngine<M, NX, 1, N>,
    cfg: &Config<f32, 1>,
    x0: SVector<f32, NX>,
) -> mppi_host_gpu::gpu::RolloutData {
    let mut p = plan();
    engine.improve(cfg, &x0, 0.0, &mut p, 7).unwrap();
    engine.read_rollouts().unwrap()
}

/// Counts the reference rollouts that crash.
struct Crashes<'a, C> {
    inner: &'a C,
    crashed: Cell<bool>,
}

impl<C: Cost<f32, 2>> Cost<f32, 2> for Crashes<'_, C> {
    fn running(&self, x: &SVector<f32, 2>, step: usize) -> f32 {
        self.inner.running(x, step)
    }
    fn terminal(&self, x: &SVector<f32, 2>) -> f32 {
        self.inner.terminal(x)
    }
    fn terminated(&self, x: &SVector<f32, 2>) -> bool {
        let c = self.inner.terminated(x);
        self.crashed.set(self.crashed.get() || c);
        c
    }
}

#[test]
fn a_generated_plant_with_every_op_and_a_crash_matches_the_reference_engine() {
    let Some(ctx) = gpu_common::context("a_generated_plant_with_every_op") else {
        return;
    };
    let plant = Sled::default();
    let model = WgslPlant::new(plant).unwrap();
    let src = model.wgsl_source();
    eprintln!("{src}");
    for op in [
        "select(",
        "min(",
        "max(",
        "sqrt(",
        "abs(",
        "atan(",
        "exp(",
        " < ",
        " > ",
        " & ",
        " | ",
        "!",
        "f32(step)",
    ] {
        assert!(src.contains(op), "{op} missing from the generated WGSL");
    }
    let reference = PlantModel(plant);
    let x0 = SVector::<f32, 2>::new(0.8, 0.3);
    for weighting in [Weighting::CostToGo, Weighting::Total] {
        let mut p = MppiParams::<f32, 1>::isotropic(0.5, 1.0, 0.05, 256, 1.0);
        p.weighting = weighting;
        p.seed = 9;
        let cfg = p.validate(N).unwrap();
        let (worst, mut engine) = check_rollouts(
            &ctx,
            model.clone(),
            &reference,
            &reference,
            &cfg,
            GpuEngineOptions::default(),
            x0,
            plan(),
            TOL,
        );
        // How many of the compared rollouts crashed, reaching the freeze and the saturations.
        let watch = Crashes {
            inner: &reference,
            crashed: Cell::new(false),
        };
        let mut buf = RolloutBuffers::<f32, 1, N>::default();
        let mut crashed = 0;
        for k in 0..cfg.rollouts() {
            watch.crashed.set(false);
            simulate(&reference, &watch, &cfg, &x0, 0.0, &plan(), 3, k, &mut buf);
            crashed += usize::from(watch.crashed.get());
        }
        eprintln!(
            "sled {weighting:?}: worst du {:e}, worst cost {:e}; {crashed} of {} rollouts crashed",
            worst.du,
            worst.cost,
            cfg.rollouts()
        );
        assert!(
            crashed > 10 && crashed + 10 < cfg.rollouts() as usize,
            "{crashed}"
        );
        let err = check_update(&mut engine, &cfg, x0, plan(), 1e-4);
        eprintln!("sled {weighting:?}: worst update error {err:e}");
    }
    // New parameters reach a running engine through set_model, with the same pipelines.
    let cfg = MppiParams::<f32, 1>::isotropic(0.5, 1.0, 0.05, 64, 1.0)
        .validate(N)
        .unwrap();
    let mut engine =
        GpuEngine::<_, 2, 1, N>::new(&ctx, model.clone(), &cfg, Default::default()).unwrap();
    let mut moved = model.clone();
    let mut params = *plant.params();
    params.goal = -0.4;
    moved.set_plant(Sled(params)).unwrap();
    engine.set_model(moved).unwrap();
    let got = device_rollouts(&mut engine, &cfg, x0);
    let mut fresh = GpuEngine::<_, 2, 1, N>::new(
        &ctx,
        WgslPlant::new(Sled(params)).unwrap(),
        &cfg,
        Default::default(),
    )
    .unwrap();
    assert_eq!(
        got.cost_to_go,
        device_rollouts(&mut fresh, &cfg, x0).cost_to_go
    );
}
