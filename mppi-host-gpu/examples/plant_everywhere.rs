//! A model written once in Rust, run on every engine: the reference engine, the SIMD CPU engine
//! and the GPU engine (its WGSL generated from the same source). The plant is a user's own: a
//! pendulum on a cart-less pivot with a torque limit and a crash stop, using only the public API.
//! Its cost also looks up the user's own environment: a table of extra cost over the angle (a
//! region to swing through quickly), one Rust lookup and one WGSL function.
//!
//! ```text
//! cargo run --release -p mppi-host-gpu --example plant_everywhere
//! ```
//!
//! Prints each engine's first control after three iterations from the same start and seed, and
//! their differences (the engines' `f32` rounding differs: the core's, the lanes' and the
//! driver's sine). Without a GPU adapter the GPU line says so.

use std::error::Error;

use mppi_core::nalgebra::SVector;
use mppi_core::plant::{
    Environment, ModelScalar, Of, Plant, PlantCost, PlantModel, PlantParams, Query,
};
use mppi_core::{MppiParams, Plan, ReferenceEngine, RolloutEngine};
use mppi_host_gpu::cpu::BatchEngine;
use mppi_host_gpu::gpu::{AdapterPolicy, GpuContext, GpuEngine, WgslPlant};

mppi_core::parameters! {
    /// The pendulum's constants: the one place they are written.
    pub struct PendulumParams / PendulumParamsOf {
        /// Gravity over length \[1/s^2\].
        pub g_over_l = 9.81,
        /// Viscous damping \[1/s\].
        pub damping = 0.2,
        /// Torque limit (the motor saturates beyond it).
        pub torque_limit = 4.0,
        /// Angular speed at which the stop is hit (a crash: the rollout freezes).
        pub crash_speed = 12.0,
    }
}

/// Extra cost over the angle: `values[i]` at `theta = -pi + i * step`, linear in between and
/// held beyond the ends.
#[derive(Clone, Debug)]
struct AngleTable {
    step: f32,
    values: Vec<f32>,
}

impl AngleTable {
    /// A bump of height 50 around `theta = pi / 2` (a sector to swing through quickly), in
    /// 5-degree cells.
    fn bump() -> Self {
        let step = 5f32.to_radians();
        let cells = (2.0 * std::f32::consts::PI / step).round() as usize + 1;
        let values = (0..cells)
            .map(|i| {
                let theta = -std::f32::consts::PI + i as f32 * step;
                let d = (theta - std::f32::consts::FRAC_PI_2) / 0.3;
                50.0 * (-d * d).exp()
            })
            .collect();
        Self { step, values }
    }
}

impl Environment for AngleTable {
    // grid = [step, cells (u32 bits), values...]; the same operations as `query`.
    const WGSL: &'static str = "fn angle_table(theta: f32) -> f32 {
    let n = bitcast<u32>(grid[1]);
    let g = clamp((theta + 3.14159274f) / grid[0], 0.0, f32(n - 1u));
    let i = u32(g);
    let j = min(i + 1u, n - 1u);
    let a = grid[2u + i];
    return a + (g - f32(i)) * (grid[2u + j] - a);
}";
    fn grid(&self, push: &mut dyn FnMut(f32)) {
        push(self.step);
        push(f32::from_bits(self.values.len() as u32));
        self.values.iter().for_each(|&v| push(v));
    }
}

impl Query<1> for AngleTable {
    const WGSL_NAME: &'static str = "angle_table";
    fn query(&self, [theta]: [f32; 1]) -> f32 {
        let last = self.values.len().saturating_sub(1);
        let g = ((theta + std::f32::consts::PI) / self.step).clamp(0.0, last as f32);
        let (i, f) = (g as usize, g - (g as usize) as f32);
        let at = |k: usize| self.values.get(k).copied().unwrap_or(0.0);
        at(i) + f * (at((i + 1).min(last)) - at(i))
    }
}

/// `x = (theta, omega)`, `theta = 0` hanging; `u` = commanded torque.
#[derive(Clone, Debug)]
struct Pendulum(PendulumParams, AngleTable);

impl Default for Pendulum {
    fn default() -> Self {
        Self(PendulumParams::default(), AngleTable::bump())
    }
}

impl PlantParams for Pendulum {
    type Params = PendulumParams;
    type Env = AngleTable;
    const NAME: &'static str = "pendulum";
    fn params(&self) -> &PendulumParams {
        &self.0
    }
    fn env(&self) -> &AngleTable {
        &self.1
    }
}

impl PlantCost<2> for Pendulum {
    const CAN_TERMINATE: bool = true;
    fn running<S: ModelScalar>(_p: &Of<Self, S>, table: &AngleTable, x: &[S; 2], _step: S) -> S {
        // Swing up: (1 + cos theta)^2 is 4 hanging and 0 upright; plus the table's cost.
        let up = S::constant(1.0) + x[0].sincos().1;
        S::constant(10.0) * up * up + S::constant(0.1) * x[1] * x[1] + S::query(table, [x[0]])
    }
    fn terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        _env: &AngleTable,
        x: &[S; 2],
        _steps: S,
    ) -> S::Mask {
        x[1].abs().gt(p.crash_speed)
    }
}

impl Plant<2, 1> for Pendulum {
    const ACTUATED_START: usize = 1;
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2], u: &[S; 1], _t: S) -> [S; 2] {
        let (sin, _) = x[0].sincos();
        // A saturating motor: a select, not an `if`, so lanes and the GPU run it too.
        let torque = u[0].clamp_to(-p.torque_limit, p.torque_limit);
        [x[1], torque - p.g_over_l * sin - p.damping * x[1]]
    }
}

const N: usize = 60;

fn first_control<E>(engine: &mut E, params: &MppiParams<f32, 1>) -> Result<f32, Box<dyn Error>>
where
    E: RolloutEngine<f32, 2, 1, N>,
    E::Error: std::fmt::Debug,
{
    let cfg = params.validate(N)?;
    let x0 = SVector::<f32, 2>::new(0.1, 0.0);
    let mut plan = Plan::filled(params.u_init);
    for it in 0..3 {
        engine
            .improve(&cfg, &x0, 0.0, &mut plan, it)
            .map_err(|e| format!("iteration {it}: {e:?}"))?;
    }
    Ok(plan.iter().next().map_or(f32::NAN, |u| u[0]))
}

fn main() -> Result<(), Box<dyn Error>> {
    let plant = Pendulum::default();
    let mut params = MppiParams::<f32, 1>::isotropic(1.0, 4.0, 0.02, 2048, 1.0);
    params.seed = 7;

    let mut reference = ReferenceEngine::<_, _, f32, 1, N>::new(
        PlantModel(plant.clone()),
        PlantModel(plant.clone()),
    );
    let u_ref = first_control(&mut reference, &params)?;
    println!("reference engine  u0 = {u_ref:+.6}");

    let mut batch = BatchEngine::<_, 1, N>::new(PlantModel(plant.clone()));
    let u_batch = first_control(&mut batch, &params)?;
    println!(
        "SIMD CPU engine   u0 = {u_batch:+.6}  ({:.1e} from the reference)",
        (u_batch - u_ref).abs()
    );

    let cfg = params.validate(N)?;
    match GpuContext::new(AdapterPolicy::Any) {
        Ok(ctx) => {
            let model = WgslPlant::new(plant)?;
            println!(
                "generated WGSL ({} lines) for `{}`",
                model.wgsl_source().lines().count(),
                Pendulum::NAME
            );
            match GpuEngine::<_, 2, 1, N>::new(&ctx, model, &cfg, Default::default()) {
                Ok(mut gpu) => {
                    let u_gpu = first_control(&mut gpu, &params)?;
                    println!(
                        "GPU engine        u0 = {u_gpu:+.6}  ({:.1e} from the reference; {})",
                        (u_gpu - u_ref).abs(),
                        ctx.adapter_description()
                    );
                }
                Err(e) => println!("GPU engine: could not be built: {e}"),
            }
        }
        Err(e) => println!("GPU engine: skipped, no adapter ({e})"),
    }
    Ok(())
}
