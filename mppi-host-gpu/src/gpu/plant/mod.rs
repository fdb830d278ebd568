//! A [`Plant`] written once in Rust, run on the GPU engine: its WGSL generated from the Rust.
//!
//! [`Wgsl`] is a recording [`ModelScalar`](mppi_core::plant::ModelScalar) (`symbolic.rs`):
//! evaluating a plant's functions on it builds their expression graph (one node per distinct
//! operation, shared by hash-consing) instead of computing numbers. [`WgslPlant`] evaluates the plant's step, running and terminal cost and
//! crash test once on inputs that stand for `(*x)[i]`, `v[i]`, `t`, `dt`, `f32(step)` and
//! `params.<name>`, and writes each function's reachable nodes as WGSL `let`s, in order. A
//! query of the plant's [`Environment`] becomes a call of its WGSL function, whose source (the
//! environment's `WGSL`) is copied in, and the environment's data is the model's `grid`. Nothing
//! is folded or reordered, so the device evaluates the same expression tree as the CPU engines
//! (to the driver's rounding of `sin`, `cos`, `exp`, ...).
//!
//! ```
//! use mppi_core::plant::{ModelScalar, NoEnvironment, Of, Plant, PlantCost, PlantParams};
//! use mppi_host_gpu::gpu::WgslPlant;
//!
//! mppi_core::parameters! {
//!     /// A spring's constants.
//!     pub struct SpringParams / SpringParamsOf {
//!         /// Stiffness [1/s^2].
//!         pub k = 4.0,
//!     }
//! }
//!
//! #[derive(Clone, Default)]
//! struct Spring(SpringParams);
//!
//! impl PlantParams for Spring {
//!     type Params = SpringParams;
//!     type Env = NoEnvironment;
//!     const NAME: &'static str = "spring";
//!     fn params(&self) -> &SpringParams {
//!         &self.0
//!     }
//!     fn env(&self) -> &NoEnvironment {
//!         &NoEnvironment
//!     }
//! }
//!
//! impl PlantCost<2> for Spring {
//!     fn running<S: ModelScalar>(_p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 2], _step: S) -> S {
//!         x[0] * x[0]
//!     }
//! }
//!
//! impl Plant<2, 1> for Spring {
//!     fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2], u: &[S; 1], _t: S) -> [S; 2] {
//!         [x[1], u[0] - p.k * x[0]]
//!     }
//! }
//!
//! let model = WgslPlant::new(Spring::default()).unwrap();
//! assert!(model.wgsl_source().contains("params.k"));
//! ```

use std::fmt::Write as _;

use mppi_core::plant::{Environment, Of, Parameters, Plant, PlantParams};

mod symbolic;

use symbolic::{Arena, Node, emit, record};
pub use symbolic::{Wgsl, WgslMask};

use crate::gpu::{GpuError, GpuModel, VehicleBlock};

/// Most parameters a [`WgslPlant`] uploads (its block is `[f32; MAX_PARAMS]`).
pub const MAX_PARAMS: usize = 64;

const SIG_STEP: &str =
    "fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32)";
const SIG_RUNNING: &str = "fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32";
const SIG_TERMINAL: &str = "fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32";
const SIG_TERMINATED: &str =
    "fn model_terminated(x: ptr<function, array<f32, NX>>, steps: u32) -> bool";

/// The generated module's head: its source, `struct Params` (the plant's [`Parameters::NAMES`])
/// and the environment's queries.
fn header<P: PlantParams>() -> String {
    let names = <P::Params as Parameters>::NAMES;
    let mut src = format!(
        "// Generated from the Rust plant `{}` (mppi_host_gpu::gpu::plant).\n\nstruct Params {{\n",
        P::NAME
    );
    if names.is_empty() {
        src.push_str("    unused: f32,\n");
    }
    for n in names {
        let _ = writeln!(src, "    {n}: f32,");
    }
    src.push_str("}\n\n");
    let queries = <P::Env as Environment>::WGSL;
    if !queries.is_empty() {
        let _ = writeln!(
            src,
            "// The environment's queries.\n{}\n",
            queries.trim_end()
        );
    }
    src
}

/// A step function `sig` from state inputs `x` to `next`: every new component first, then the
/// writes (they read the old state); a component that does not change is not written.
fn write_step(
    nodes: &[Node],
    sig: &str,
    x: &[Wgsl],
    next: &[Wgsl],
    src: &mut String,
) -> Result<(), String> {
    let _ = writeln!(src, "{sig} {{");
    let ids: Vec<u32> = next.iter().map(|w| w.0).collect();
    let outs = emit(nodes, &ids, src)?;
    for (i, (out, (old, new))) in outs.iter().zip(x.iter().zip(next)).enumerate() {
        if old != new {
            let _ = writeln!(src, "    (*x)[{i}] = {out};");
        }
    }
    src.push_str("}\n\n");
    Ok(())
}

/// The plant's parameters as recorded reads of `params.<name>`; `Err` names a parameter
/// without a name.
fn lifted_params<P: PlantParams>(params: &P::Params) -> (Of<P, Wgsl>, Option<usize>) {
    let names = <P::Params as Parameters>::NAMES;
    let mut missing = None;
    let p = params.lift(|i, _| match names.get(i) {
        Some(n) => Wgsl::input(format!("params.{n}")),
        None => {
            missing.get_or_insert(i);
            Wgsl::input("0.0f".into())
        }
    });
    (p, missing)
}

/// The WGSL of plant `P` (the [`GpuModel`] contract: `struct Params` and the four `model_`
/// functions).
fn generate<P: Plant<NX, NU>, const NX: usize, const NU: usize>(
    params: &P::Params,
    env: &P::Env,
) -> Result<String, String> {
    let recorded = record(|| {
        let (p, missing) = lifted_params::<P>(params);
        let x: [Wgsl; NX] = core::array::from_fn(|i| Wgsl::input(format!("(*x)[{i}]")));
        let v: [Wgsl; NU] = core::array::from_fn(|i| Wgsl::input(format!("v[{i}]")));
        let t = Wgsl::input("t".into());
        let dt = Wgsl::input("dt".into());
        let step = Wgsl::input("f32(step)".into());
        let steps = Wgsl::input("f32(steps)".into());
        let next = P::step(&p, &x, &v, t, dt);
        let running = P::running(&p, env, &x, step);
        let terminal = P::terminal(&p, env, &x);
        let terminated = P::CAN_TERMINATE.then(|| P::terminated(&p, env, &x, steps));
        (missing, x, next, running, terminal, terminated)
    });
    let ((missing, x, next, running, terminal, terminated), arena) = recorded?;
    let nodes = &checked(missing, &arena)?.nodes;
    let mut src = header::<P>();
    write_step(nodes, SIG_STEP, &x, &next, &mut src)?;
    write_function(
        nodes,
        &format!("{SIG_RUNNING} {{"),
        Some(running.0),
        &mut src,
    )?;
    write_function(
        nodes,
        &format!("{SIG_TERMINAL} {{"),
        Some(terminal.0),
        &mut src,
    )?;
    write_function(
        nodes,
        &format!("{SIG_TERMINATED} {{"),
        terminated.map(|m| m.0),
        &mut src,
    )?;
    Ok(src)
}

/// The recording, unless a parameter had no name or it failed.
fn checked(missing: Option<usize>, arena: &Arena) -> Result<&Arena, String> {
    if let Some(i) = missing {
        return Err(format!("parameter {i} has no name in NAMES"));
    }
    match &arena.error {
        Some(e) => Err(e.clone()),
        None => Ok(arena),
    }
}

/// A function returning the expression `out` (`false` for none: a crash test that never holds);
/// `head` is its signature and opening brace, with any lines the body reads first.
fn write_function(
    nodes: &[Node],
    head: &str,
    out: Option<u32>,
    src: &mut String,
) -> Result<(), String> {
    let _ = writeln!(src, "{head}");
    let ret = match out {
        Some(o) => emit(nodes, &[o], src)?.concat(),
        None => "false".into(),
    };
    let _ = writeln!(src, "    return {ret};\n}}\n");
    Ok(())
}

/// A [`Plant`] as a [`GpuModel`]: its WGSL generated from the Rust (see the [module docs](self)),
/// its parameters uploaded as `f32`s in [`Parameters::NAMES`] order.
///
/// The uploaded block is always `[f32; MAX_PARAMS]` (zeros past the last parameter); the
/// generated `struct Params` declares only the plant's fields, which read its start.
///
/// The WGSL depends only on the plant's type (the parameters are read from the uploaded block),
/// so new parameters go to a running engine by [`set_plant`](WgslPlant::set_plant) on a clone of
/// [`GpuEngine::model`](crate::gpu::GpuEngine::model) and
/// [`GpuEngine::set_model`](crate::gpu::GpuEngine::set_model).
#[derive(Clone, Debug)]
pub struct WgslPlant<P> {
    plant: P,
    wgsl: String,
    /// The per-vehicle layout and WGSL of a [`TeamPlant`](mppi_core::plant::TeamPlant)
    /// ([`WgslPlant::team`]).
    vehicles: Option<VehicleBlock>,
}

impl<P: PlantParams> WgslPlant<P> {
    /// Generates `plant`'s WGSL. Fails if the plant has more than [`MAX_PARAMS`] parameters or
    /// one that is not a finite `f32`, or if its functions use a constant that is not one.
    pub fn new<const NX: usize, const NU: usize>(plant: P) -> Result<Self, GpuError>
    where
        P: Plant<NX, NU>,
    {
        Self::check(&plant)?;
        let wgsl = generate::<P, NX, NU>(plant.params(), plant.env())
            .map_err(|e| GpuError::Shader(format!("plant {}: {e}", P::NAME)))?;
        Ok(Self {
            plant,
            wgsl,
            vehicles: None,
        })
    }

    fn check(plant: &P) -> Result<(), GpuError> {
        let names = <P::Params as Parameters>::NAMES;
        if names.len() > MAX_PARAMS {
            return Err(GpuError::Config(format!(
                "plant {} has {} parameters; the GPU block holds at most {MAX_PARAMS}",
                P::NAME,
                names.len()
            )));
        }
        for (i, name) in names.iter().enumerate() {
            let v = plant.params().value(i);
            if !v.is_some_and(|v| (v as f32).is_finite()) {
                return Err(GpuError::Config(format!(
                    "plant {}: parameter {name} = {v:?} is not a finite f32",
                    P::NAME
                )));
            }
        }
        Ok(())
    }

    /// The plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// Replaces the plant (its parameters), with the checks of [`new`](WgslPlant::new); the
    /// WGSL stays (it does not depend on the values).
    pub fn set_plant(&mut self, plant: P) -> Result<(), GpuError> {
        Self::check(&plant)?;
        self.plant = plant;
        Ok(())
    }

    /// The generated WGSL.
    pub fn wgsl_source(&self) -> &str {
        &self.wgsl
    }
}

impl<P: Plant<NX, NU>, const NX: usize, const NU: usize> GpuModel<NX, NU> for WgslPlant<P> {
    type Params = [f32; MAX_PARAMS];

    fn name(&self) -> &str {
        P::NAME
    }

    fn wgsl(&self) -> String {
        self.wgsl.clone()
    }

    fn params(&self) -> [f32; MAX_PARAMS] {
        let p = self.plant.params();
        core::array::from_fn(|i| p.value(i).map_or(0.0, |v| v as f32))
    }

    /// The environment's data, which its queries' WGSL reads.
    fn grid(&self) -> Vec<f32> {
        let mut grid = Vec::new();
        self.plant.env().grid(&mut |v| grid.push(v));
        grid
    }

    /// A team's per-vehicle functions ([`WgslPlant::team`]); `None` for any other plant.
    fn vehicles(&self) -> Option<VehicleBlock> {
        self.vehicles.clone()
    }
}

mod team;

#[cfg(test)]
mod tests;
