//! A [`Plant`] written once in Rust, run on the GPU engine: its WGSL generated from the Rust.
//!
//! [`Wgsl`] is a recording [`ModelScalar`]: evaluating a plant's functions on it builds their
//! expression graph (one node per distinct operation, shared by hash-consing) instead of
//! computing numbers. [`WgslPlant`] evaluates the plant's step, running and terminal cost and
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

use core::cell::RefCell;
use core::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};
use std::collections::HashMap;
use std::fmt::Write as _;

use mppi_core::plant::{Environment, ModelScalar, Of, Parameters, Plant, PlantParams, Query};

use crate::gpu::{GpuError, GpuModel, VehicleBlock};

/// Most parameters a [`WgslPlant`] uploads (its block is `[f32; MAX_PARAMS]`).
pub const MAX_PARAMS: usize = 64;

/// A WGSL `f32` expression being recorded: an index into this thread's expression arena.
///
/// Only meaningful while [`WgslPlant`] records a plant (the arena is reset for each plant);
/// values kept from one recording and used in another refer to the wrong nodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Wgsl(u32);

/// A WGSL `bool` expression being recorded (a [`Wgsl`] comparison).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct WgslMask(u32);

/// One operation. Operands are arena indices, always smaller than the node's own (a node is
/// built after its operands), so the arena is in evaluation order.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Node {
    /// A read: `(*x)[0]`, `v[0]`, `t`, `dt`, `f32(step)`, `params.k`.
    Input(String),
    /// An `f32` constant, by its bits (so `0.0` and `-0.0` stay apart).
    Const(u32),
    /// The `bool` constant `false`.
    False,
    /// A one-argument builtin (`sin`, `cos`, `sqrt`, `abs`, `exp`, `atan`, `tan`).
    Call1(&'static str, u32),
    /// A two-argument builtin (`min`, `max`).
    Call2(&'static str, u32, u32),
    /// `-a`.
    Neg(u32),
    /// `a op b` (`+ - * /` on `f32`, `< >` giving `bool`, `& |` on `bool`).
    Bin(&'static str, u32, u32),
    /// `!a` on `bool`.
    Not(u32),
    /// `if m { a } else { b }`: fields (m, a, b).
    Select(u32, u32, u32),
    /// A call of an environment's query function.
    Query(&'static str, Vec<u32>),
}

impl Node {
    fn operands(&self) -> Vec<u32> {
        match self {
            Node::Input(_) | Node::Const(_) | Node::False => Vec::new(),
            Node::Call1(_, a) | Node::Neg(a) | Node::Not(a) => vec![*a],
            Node::Call2(_, a, b) | Node::Bin(_, a, b) => vec![*a, *b],
            Node::Select(m, a, b) => vec![*m, *a, *b],
            Node::Query(_, args) => args.clone(),
        }
    }
}

#[derive(Default)]
struct Arena {
    nodes: Vec<Node>,
    ids: HashMap<Node, u32>,
    /// The first reason the recording cannot become WGSL (a non-finite constant, ...).
    error: Option<String>,
}

impl Arena {
    fn fail(&mut self, why: String) {
        self.error.get_or_insert(why);
    }

    fn intern(&mut self, node: Node) -> u32 {
        if let Some(&id) = self.ids.get(&node) {
            return id;
        }
        let Ok(id) = u32::try_from(self.nodes.len()) else {
            self.fail("the plant's expression has more than 2^32 nodes".into());
            return u32::MAX;
        };
        self.nodes.push(node.clone());
        self.ids.insert(node, id);
        id
    }
}

thread_local! {
    static ARENA: RefCell<Arena> = RefCell::new(Arena::default());
}

/// Adds `node` to this thread's arena (or finds its twin). Returns an out-of-range index, which
/// the generator refuses, if the arena is unavailable (it is only borrowed inside this module,
/// never across a call into the plant, so that does not happen).
fn intern(node: Node) -> u32 {
    ARENA
        .try_with(|a| match a.try_borrow_mut() {
            Ok(mut a) => a.intern(node),
            Err(_) => u32::MAX,
        })
        .unwrap_or(u32::MAX)
}

fn fail(why: String) {
    let _ = ARENA.try_with(|a| {
        if let Ok(mut a) = a.try_borrow_mut() {
            a.fail(why);
        }
    });
}

/// Runs `f` on a fresh arena and returns its result with the arena it recorded.
fn record<R>(f: impl FnOnce() -> R) -> Result<(R, Arena), String> {
    let reset = || {
        ARENA
            .try_with(|a| {
                a.try_borrow_mut()
                    .map(|mut a| core::mem::take(&mut *a))
                    .ok()
            })
            .ok()
            .flatten()
            .ok_or_else(|| String::from("the WGSL recording arena is in use"))
    };
    reset()?;
    let r = f();
    Ok((r, reset()?))
}

impl Wgsl {
    fn input(expr: String) -> Self {
        Wgsl(intern(Node::Input(expr)))
    }
}

macro_rules! binary {
    ($tr:ident, $f:ident, $op:literal) => {
        impl $tr for Wgsl {
            type Output = Wgsl;
            fn $f(self, rhs: Wgsl) -> Wgsl {
                Wgsl(intern(Node::Bin($op, self.0, rhs.0)))
            }
        }
    };
}
binary!(Add, add, "+");
binary!(Sub, sub, "-");
binary!(Mul, mul, "*");
binary!(Div, div, "/");

impl Neg for Wgsl {
    type Output = Wgsl;
    fn neg(self) -> Wgsl {
        Wgsl(intern(Node::Neg(self.0)))
    }
}

impl BitAnd for WgslMask {
    type Output = WgslMask;
    fn bitand(self, rhs: WgslMask) -> WgslMask {
        // `&` rather than `&&`: both sides are evaluated anyway (they are `let`s).
        WgslMask(intern(Node::Bin("&", self.0, rhs.0)))
    }
}

impl BitOr for WgslMask {
    type Output = WgslMask;
    fn bitor(self, rhs: WgslMask) -> WgslMask {
        WgslMask(intern(Node::Bin("|", self.0, rhs.0)))
    }
}

impl Not for WgslMask {
    type Output = WgslMask;
    fn not(self) -> WgslMask {
        WgslMask(intern(Node::Not(self.0)))
    }
}

// `mul_add` and `clamp_to` keep the trait's defaults (`a * b + c`; `max` then `min`): that is
// what the reference engine computes on `f32`/`f64` (two roundings), and WGSL's `fma` is not
// guaranteed to be fused on every device anyway.
impl ModelScalar for Wgsl {
    type Mask = WgslMask;

    /// Rounds `v` to the nearest `f32`; a value that is not a finite `f32` (NaN, infinite, or
    /// beyond `f32::MAX`) marks the recording as failed (WGSL has no such literals).
    fn constant(v: f64) -> Self {
        let f = v as f32;
        if !f.is_finite() {
            fail(format!("the constant {v:e} is not a finite f32"));
        }
        Wgsl(intern(Node::Const(f.to_bits())))
    }
    fn sincos(self) -> (Self, Self) {
        (
            Wgsl(intern(Node::Call1("sin", self.0))),
            Wgsl(intern(Node::Call1("cos", self.0))),
        )
    }
    fn sqrt(self) -> Self {
        Wgsl(intern(Node::Call1("sqrt", self.0)))
    }
    fn abs(self) -> Self {
        Wgsl(intern(Node::Call1("abs", self.0)))
    }
    fn min(self, other: Self) -> Self {
        Wgsl(intern(Node::Call2("min", self.0, other.0)))
    }
    fn max(self, other: Self) -> Self {
        Wgsl(intern(Node::Call2("max", self.0, other.0)))
    }
    fn exp(self) -> Self {
        Wgsl(intern(Node::Call1("exp", self.0)))
    }
    fn atan(self) -> Self {
        Wgsl(intern(Node::Call1("atan", self.0)))
    }
    fn tan(self) -> Self {
        Wgsl(intern(Node::Call1("tan", self.0)))
    }
    fn lt(self, other: Self) -> WgslMask {
        WgslMask(intern(Node::Bin("<", self.0, other.0)))
    }
    fn gt(self, other: Self) -> WgslMask {
        WgslMask(intern(Node::Bin(">", self.0, other.0)))
    }
    fn never() -> WgslMask {
        WgslMask(intern(Node::False))
    }
    fn select(mask: WgslMask, a: Self, b: Self) -> Self {
        Wgsl(intern(Node::Select(mask.0, a.0, b.0)))
    }
    /// A call of the query's WGSL function (which the environment's WGSL defines).
    fn query<E: Query<N>, const N: usize>(_env: &E, args: [Self; N]) -> Self {
        Wgsl(intern(Node::Query(
            E::WGSL_NAME,
            args.map(|a| a.0).to_vec(),
        )))
    }
}

/// `v` as a WGSL `f32` literal that parses back to exactly `v`: Rust's shortest round-trip
/// digits (always with a `.` or an exponent) and the `f` suffix, so the compiler rounds the
/// decimal once, to `f32` (an unsuffixed literal is an abstract float, rounded to `f64`
/// first). Negative values are parenthesised (`a - -1.0` would read as a decrement).
fn literal(v: f32) -> Option<String> {
    if !v.is_finite() {
        return None;
    }
    let mut s = format!("{:?}", v.abs());
    if !s.contains(['.', 'e']) {
        s.push_str(".0");
    }
    Some(if v.is_sign_negative() {
        format!("(-{s}f)")
    } else {
        format!("{s}f")
    })
}

/// Writes the nodes reachable from `outputs` as `let eN = ...;` lines of `body` (constants are
/// written in place) and returns the outputs' WGSL expressions.
fn emit(nodes: &[Node], outputs: &[u32], body: &mut String) -> Result<Vec<String>, String> {
    let range = |id: u32| format!("expression node {id} is out of range (a broken recording)");
    let mut live = vec![false; nodes.len()];
    for &o in outputs {
        *live.get_mut(o as usize).ok_or_else(|| range(o))? = true;
    }
    for id in (0..nodes.len()).rev() {
        if live.get(id).copied().unwrap_or(false) {
            for op in nodes.get(id).map(Node::operands).unwrap_or_default() {
                if op as usize >= id {
                    return Err(range(op));
                }
                if let Some(l) = live.get_mut(op as usize) {
                    *l = true;
                }
            }
        }
    }
    let mut names: Vec<Option<String>> = vec![None; nodes.len()];
    let mut count = 0usize;
    for (id, node) in nodes.iter().enumerate() {
        if !live.get(id).copied().unwrap_or(false) {
            continue;
        }
        let name = |op: &u32| -> Result<&str, String> {
            names
                .get(*op as usize)
                .and_then(|n| n.as_deref())
                .ok_or_else(|| range(*op))
        };
        let expr = match node {
            Node::Const(bits) => {
                let v = f32::from_bits(*bits);
                let lit = literal(v).ok_or_else(|| format!("the constant {v} is not finite"))?;
                if let Some(n) = names.get_mut(id) {
                    *n = Some(lit);
                }
                continue;
            }
            Node::False => {
                if let Some(n) = names.get_mut(id) {
                    *n = Some("false".into());
                }
                continue;
            }
            Node::Input(s) => s.clone(),
            Node::Call1(f, a) => format!("{f}({})", name(a)?),
            Node::Call2(f, a, b) => format!("{f}({}, {})", name(a)?, name(b)?),
            Node::Neg(a) => format!("-{}", name(a)?),
            Node::Bin(op, a, b) => format!("{} {op} {}", name(a)?, name(b)?),
            Node::Not(a) => format!("!{}", name(a)?),
            // WGSL's `select(f, t, cond)`.
            Node::Select(m, a, b) => format!("select({}, {}, {})", name(b)?, name(a)?, name(m)?),
            Node::Query(f, args) => {
                let args: Result<Vec<&str>, String> = args.iter().map(name).collect();
                format!("{f}({})", args?.join(", "))
            }
        };
        let var = format!("e{count}");
        count += 1;
        let _ = writeln!(body, "    let {var} = {expr};");
        if let Some(n) = names.get_mut(id) {
            *n = Some(var);
        }
    }
    outputs
        .iter()
        .map(|&o| {
            names
                .get(o as usize)
                .cloned()
                .flatten()
                .ok_or_else(|| range(o))
        })
        .collect()
}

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
