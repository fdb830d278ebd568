//! A model and its cost written once, for every engine.
//!
//! A [`Plant`] is a control problem's dynamics ([`Plant`]), running and terminal cost and
//! crash test ([`PlantCost`]) and constants and data ([`PlantParams`]), written as functions
//! generic over a [`ModelScalar`]. The same source then runs, wrapped in one [`PlantModel`]:
//!
//! - on one scalar (`f32`, `f64`, MPC-DDP's dual numbers): `PlantModel` is a [`Dynamics`] +
//!   [`Cost`], for the reference and threaded engines, the firmware and the simulator;
//! - on structure-of-arrays lanes (`mppi_host_gpu::cpu::Lane`, one rollout in the engine's
//!   vectorised loop): `PlantModel` is a `BatchModel` of the SIMD CPU engine;
//! - on a recording scalar that emits WGSL (`mppi_host_gpu::gpu::Wgsl`): `PlantModel` is a
//!   `GpuModel` of the GPU engine.
//!
//! Why a scalar trait of its own rather than [`Real`]: `Real` is nalgebra's `RealField`, whose
//! comparisons return `bool` and whose hundred-odd methods assume one number. A lane of eight
//! rollouts or a WGSL expression compares to a *mask*, and branches become selects. So
//! `ModelScalar` holds the arithmetic a model needs, comparisons that return
//! [`Mask`](ModelScalar::Mask)s and [`select`](ModelScalar::select); every [`Real`] is one
//! (with `Mask = bool`).
//!
//! A model's constants live in one [`Parameters`] struct, declared with [`parameters!`](crate::parameters!):
//! the one place they are written, read by every engine (lifted to its scalar) and uploaded
//! to the GPU as its parameter block. Data too large for that (a costmap, an obstacle index) is
//! the plant's [`Environment`]: its cost looks it up through [`Query`]s, each written once in
//! Rust and once in WGSL, the only WGSL a model may bring.
//!
//! ```
//! use mppi_core::plant::{ModelScalar, NoEnvironment, Of, Plant, PlantCost, PlantModel, PlantParams};
//! use mppi_core::{Cost, Dynamics};
//!
//! mppi_core::parameters! {
//!     /// A damped pendulum's constants.
//!     pub struct PendulumParams / PendulumParamsOf {
//!         /// Gravity over length [1/s^2].
//!         pub g_over_l = 9.81,
//!         /// Damping [1/s].
//!         pub damping = 0.1,
//!     }
//! }
//!
//! #[derive(Default)]
//! struct Pendulum(PendulumParams);
//!
//! impl PlantParams for Pendulum {
//!     type Params = PendulumParams;
//!     type Env = NoEnvironment;
//!     const NAME: &'static str = "pendulum";
//!     fn params(&self) -> &PendulumParams {
//!         &self.0
//!     }
//!     fn env(&self) -> &NoEnvironment {
//!         &NoEnvironment
//!     }
//! }
//!
//! impl PlantCost<2> for Pendulum {
//!     fn running<S: ModelScalar>(_p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 2], _step: S) -> S {
//!         let up = S::constant(1.0) + x[0].sincos().1;
//!         up * up + S::constant(0.1) * x[1] * x[1]
//!     }
//! }
//!
//! impl Plant<2, 1> for Pendulum {
//!     const ACTUATED_START: usize = 1;
//!     fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2], u: &[S; 1], _t: S) -> [S; 2] {
//!         let (sin, _) = x[0].sincos();
//!         [x[1], u[0] - p.g_over_l * sin - p.damping * x[1]]
//!     }
//! }
//!
//! let model = PlantModel(Pendulum::default());
//! let x = mppi_core::nalgebra::Vector2::new(0.5f64, 0.0);
//! let f = model.drift(&x, 0.0);
//! assert!((f[1] + 9.81 * 0.5f64.sin()).abs() < 1e-12);
//! assert_eq!(model.control_matrix(&x, 0.0)[1], 1.0);
//! assert!(model.running(&x, 0) > 0.0);
//! ```

use core::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

use nalgebra::{ComplexField, RealField, SMatrix, SVector};

use crate::{Cost, Dynamics, Real};

mod shares;
mod team;

pub use shares::{check_team, improve_groups, simulate_shares};
pub use team::{TeamPlant, team_positions, team_state_index, vehicle_state};

/// The arithmetic a [`Plant`] is written in: one number, a lane of numbers, or a WGSL
/// expression.
///
/// Comparisons give a [`Mask`](ModelScalar::Mask) and branches are
/// [`select`](ModelScalar::select)s, so the same code runs on SIMD lanes and on the GPU.
/// The functions are the ones the engines evaluate the same way to within their stated
/// tolerances: the rounding of `sincos` and `exp` differs between `f32` (the core's `fastmath`),
/// the lanes (Cephes) and WGSL (the driver's).
pub trait ModelScalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// The result of a comparison: `bool` for one number, one flag per lane, or a WGSL
    /// `bool` expression.
    type Mask: Copy
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + Not<Output = Self::Mask>;

    /// A constant (rounded to nearest where the scalar is `f32`).
    fn constant(v: f64) -> Self;
    /// `(sin x, cos x)`.
    fn sincos(self) -> (Self, Self);
    /// `sqrt x`.
    fn sqrt(self) -> Self;
    /// `|x|`.
    fn abs(self) -> Self;
    /// The smaller of two.
    fn min(self, other: Self) -> Self;
    /// The larger of two.
    fn max(self, other: Self) -> Self;
    /// `e^x`.
    fn exp(self) -> Self;
    /// `atan x`.
    fn atan(self) -> Self;
    /// `tan x`.
    fn tan(self) -> Self;
    /// `self < other`.
    fn lt(self, other: Self) -> Self::Mask;
    /// `self > other`.
    fn gt(self, other: Self) -> Self::Mask;
    /// A mask that holds nowhere.
    fn never() -> Self::Mask;
    /// `if mask { a } else { b }`, lane by lane.
    fn select(mask: Self::Mask, a: Self, b: Self) -> Self;
    /// `env`'s [`Query`] at `args`: its `f32` value for one number or a lane, a call of its
    /// WGSL function for the GPU. A query is data, not arithmetic: for dual numbers the value
    /// carries no derivative.
    fn query<E: Query<N>, const N: usize>(env: &E, args: [Self; N]) -> Self;
    /// `self * b + c`: fused where the engine fuses (the SIMD lanes with FMA), two roundings
    /// elsewhere.
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        self * b + c
    }
    /// `self` clamped to `[lo, hi]` (`lo <= hi`).
    #[inline(always)]
    fn clamp_to(self, lo: Self, hi: Self) -> Self {
        self.max(lo).min(hi)
    }
}

impl<T: Real> ModelScalar for T {
    type Mask = bool;
    #[inline(always)]
    fn constant(v: f64) -> Self {
        T::c(v)
    }
    #[inline(always)]
    fn sincos(self) -> (Self, Self) {
        self.fast_sin_cos()
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        <T as ComplexField>::sqrt(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        <T as ComplexField>::abs(self)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        <T as RealField>::min(self, other)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        <T as RealField>::max(self, other)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        <T as ComplexField>::exp(self)
    }
    #[inline(always)]
    fn atan(self) -> Self {
        <T as ComplexField>::atan(self)
    }
    #[inline(always)]
    fn tan(self) -> Self {
        <T as ComplexField>::tan(self)
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self < other
    }
    #[inline(always)]
    fn gt(self, other: Self) -> bool {
        self > other
    }
    #[inline(always)]
    fn never() -> bool {
        false
    }
    #[inline(always)]
    fn select(mask: bool, a: Self, b: Self) -> Self {
        if mask { a } else { b }
    }
    #[inline(always)]
    fn query<E: Query<N>, const N: usize>(env: &E, args: [Self; N]) -> Self {
        // `to_f64` is exact and the cast rounds once, so `f32` arguments arrive unchanged.
        T::c(f64::from(env.query(args.map(|a| a.to_f64() as f32))))
    }
}

/// A model's constants: one struct of `f64` values, declared with [`parameters!`](crate::parameters!).
///
/// Every engine reads it [lifted](Parameters::lift) to its own scalar: constants for one
/// number (exact in `f64`, rounded once in `f32`), splats for the lanes, and `params.<name>`
/// reads of the uploaded block for WGSL.
pub trait Parameters: Copy {
    /// The same struct with every field of type `S`.
    type Of<S: ModelScalar>: Copy;
    /// The field names, in declaration order (the WGSL `Params` struct's fields).
    const NAMES: &'static [&'static str];
    /// The struct with field `i` (declaration order) replaced by `f(i, value)`.
    fn lift<S: ModelScalar>(&self, f: impl FnMut(usize, f64) -> S) -> Self::Of<S>;
    /// Field `i`'s value, `None` past the last.
    fn value(&self, i: usize) -> Option<f64>;
}

/// `P`'s parameters lifted to `S` (the `NameOf<S>` of [`parameters!`](crate::parameters!)): what a plant's
/// functions read.
pub type Of<P, S> = <<P as PlantParams>::Params as Parameters>::Of<S>;

/// The data a plant's cost looks up (a costmap, an obstacle index), too large for
/// [`Parameters`]: a block of `f32`s and the WGSL that reads it.
///
/// Its lookups are [`Query`]s. Each has one host implementation in Rust and one WGSL function,
/// written beside each other; every engine calls one of the two through
/// [`ModelScalar::query`].
pub trait Environment {
    /// WGSL defining the queries' functions, which read `grid: array<f32>`: the values that
    /// [`grid`](Environment::grid) writes, from index 0. Empty for no queries.
    const WGSL: &'static str;
    /// Whether a cost may look anything up here (`false` only for [`NoEnvironment`]). An engine
    /// may keep the lookups, which are gathers, out of its vectorised loops.
    const LOOKS_UP: bool = true;
    /// Writes the data the WGSL reads, in its layout, one value per call of `push`.
    fn grid(&self, push: &mut dyn FnMut(f32));
}

/// A lookup of `N` arguments in an [`Environment`]: the same function in Rust (the host
/// engines, a lane at a time on the SIMD engine) and in WGSL (the GPU engine).
pub trait Query<const N: usize>: Environment {
    /// The WGSL function, `fn NAME(a0: f32, .., a{N-1}: f32) -> f32`, that [`Environment::WGSL`]
    /// defines.
    const WGSL_NAME: &'static str;
    /// The lookup, as the WGSL function computes it.
    fn query(&self, args: [f32; N]) -> f32;

    /// The lookup at `L` points at once, `args[i][l]` being argument `i` of point `l` (the SIMD
    /// CPU engine asks for a block of rollouts together). Defaults to [`query`](Query::query)
    /// point by point; an implementation may vectorise, and must return the same values.
    #[inline(always)]
    fn query_block<const L: usize>(&self, args: &[[f32; L]; N]) -> [f32; L] {
        // Loops, not `array::from_fn`, whose closures are not inlined into the SIMD engine's
        // instruction-set wrappers (the diff-drive ran 1.5x slower).
        let mut out = [0.0; L];
        for (l, o) in out.iter_mut().enumerate() {
            let mut point = [0.0; N];
            for (p, a) in point.iter_mut().zip(args) {
                *p = a.get(l).copied().unwrap_or(0.0);
            }
            *o = self.query(point);
        }
        out
    }
}

/// The environment of a plant whose cost looks nothing up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NoEnvironment;

impl Environment for NoEnvironment {
    const WGSL: &'static str = "";
    const LOOKS_UP: bool = false;
    fn grid(&self, _push: &mut dyn FnMut(f32)) {}
}

/// A plant's name, parameters and environment, whatever its dimensions.
pub trait PlantParams {
    /// Its [`Parameters`].
    type Params: Parameters;
    /// The data its cost queries ([`NoEnvironment`] for none).
    type Env: Environment;
    /// A short name, for labels and error messages.
    const NAME: &'static str;
    /// The current parameters.
    fn params(&self) -> &Self::Params;
    /// Its environment.
    fn env(&self) -> &Self::Env;
}

/// Declares a model's [`Parameters`]: the struct of `f64` values, each field with its
/// default, and its twin lifted to any [`ModelScalar`].
///
/// `pub struct Name / NameOf { ... }` defines `Name` (the fields as `f64`; `Clone`, `Copy`,
/// `Debug`, `PartialEq`, `Default` with the values given, and [`Parameters`]) and
/// `NameOf<S>` (the same fields of type `S`, what the plant's functions read). Attributes
/// before `pub struct` (docs, `serde` derives) go to `Name`; field docs go to both.
#[macro_export]
macro_rules! parameters {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident / $lifted:ident {
            $( $(#[$fmeta:meta])* $fvis:vis $field:ident = $default:expr ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq)]
        $vis struct $name {
            $( $(#[$fmeta])* $fvis $field: f64, )+
        }

        #[doc = concat!("[`", stringify!($name), "`] lifted to the scalar `S` a plant is evaluated on.")]
        #[derive(Clone, Copy, Debug, PartialEq)]
        $vis struct $lifted<S> {
            $( $(#[$fmeta])* $fvis $field: S, )+
        }

        impl ::core::default::Default for $name {
            fn default() -> Self {
                Self { $( $field: $default, )+ }
            }
        }

        impl $crate::plant::Parameters for $name {
            type Of<S: $crate::plant::ModelScalar> = $lifted<S>;
            const NAMES: &'static [&'static str] = &[$(stringify!($field)),+];
            #[allow(unused_assignments)]
            #[inline(always)]
            fn lift<S: $crate::plant::ModelScalar>(
                &self,
                mut f: impl FnMut(usize, f64) -> S,
            ) -> $lifted<S> {
                let mut i = 0usize;
                $lifted {
                    $( $field: {
                        let v = f(i, self.$field);
                        i += 1;
                        v
                    }, )+
                }
            }
            fn value(&self, i: usize) -> ::core::option::Option<f64> {
                let values = [$(self.$field),+];
                values.get(i).copied()
            }
        }
    };
}

/// A plant's cost and crash test on `NX` states, generic over the scalar (the cost half of a
/// [`Plant`]; apart from the dynamics because the core's [`Cost`] has no control dimension).
pub trait PlantCost<const NX: usize>: PlantParams {
    /// Whether [`terminated`](PlantCost::terminated) can ever hold.
    const CAN_TERMINATE: bool = false;

    /// Running cost `q(x)` per unit time of the state reached at the end of step `step`.
    fn running<S: ModelScalar>(p: &Of<Self, S>, env: &Self::Env, x: &[S; NX], step: S) -> S;

    /// Terminal cost `phi(x_N)`. Defaults to zero.
    #[inline(always)]
    fn terminal<S: ModelScalar>(p: &Of<Self, S>, env: &Self::Env, x: &[S; NX]) -> S {
        let _ = (p, env, x);
        S::constant(0.0)
    }

    /// Whether a rollout ends at `x`, the state reached after `steps` steps (0: the initial
    /// state), so a scene that moves can be checked at that state's time (a crash; the engines
    /// then freeze the state). Defaults to never.
    #[inline(always)]
    fn terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        env: &Self::Env,
        x: &[S; NX],
        steps: S,
    ) -> S::Mask {
        let _ = (p, env, x, steps);
        S::never()
    }

    /// [`running`](PlantCost::running) at the end of step `step` and
    /// [`terminated`](PlantCost::terminated) there (after `step + 1` steps), for a cost whose
    /// two halves share work (a lookup both ask); the SIMD CPU engine calls this after every
    /// step of a plant that can terminate. Defaults to the two calls; an override must return
    /// the same values.
    #[inline(always)]
    fn running_and_terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        env: &Self::Env,
        x: &[S; NX],
        step: S,
    ) -> (S, S::Mask) {
        let done = Self::terminated(p, env, x, step + S::constant(1.0));
        (Self::running(p, env, x, step), done)
    }
}

/// A control problem written once: its dynamics on `NX` states and `NU` controls, with the
/// cost of [`PlantCost`], generic over the scalar.
///
/// The functions are associated functions that read only the lifted [`Parameters`] and their
/// arguments, so an engine can evaluate them on any [`ModelScalar`] (see the
/// [module docs](self) for an example and the engines that run it).
pub trait Plant<const NX: usize, const NU: usize>: PlantCost<NX> {
    /// Where the directly actuated states begin (Eq. 2, [`Dynamics::ACTUATED_START`]).
    const ACTUATED_START: usize = 0;

    /// `dx/dt = f(x, t) + G(x, t) u`. Written control-affine, as the paper's models are:
    /// [`PlantModel`] reads `f` at `u = 0` and `G`'s columns as the differences at the unit
    /// controls.
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; NX], u: &[S; NU], t: S) -> [S; NX];

    /// One step of length `dt` (Algorithm 1, line 12). Defaults to explicit Euler on
    /// [`vector_field`](Plant::vector_field).
    #[inline(always)]
    fn step<S: ModelScalar>(p: &Of<Self, S>, x: &[S; NX], u: &[S; NU], t: S, dt: S) -> [S; NX] {
        let f = Self::vector_field(p, x, u, t);
        let mut next = *x;
        for (n, d) in next.iter_mut().zip(f) {
            *n = d.mul_add(dt, *n);
        }
        next
    }
}

/// A [`Plant`] as the model of every engine: [`Dynamics`] + [`Cost`] for every [`Real`]
/// (`f32`, `f64`, dual numbers) here, `BatchModel` (SIMD lanes) and `GpuModel` (generated
/// WGSL) in `mppi-host-gpu`.
///
/// Each call lifts the `f64` parameters to `T`: one conversion instruction a parameter on a
/// host, but a soft-float call on a Cortex-M4F, whose FPU is single precision. There, keep the
/// parameters as `f32` fields of a model type and build the lifted struct from them directly
/// (`mppi_sim::models::cartpole::CartPoleVelocity` does, at no cost against the hand-written
/// model).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlantModel<P>(pub P);

impl<P: PlantParams> PlantModel<P> {
    /// The parameters as `T` constants.
    #[inline(always)]
    fn lifted<T: Real>(&self, params: &P::Params) -> Of<P, T> {
        params.lift(|_, v| T::c(v))
    }
}

#[inline(always)]
fn column<T: Real, const N: usize>(v: &SVector<T, N>) -> [T; N] {
    let [col] = v.data.0;
    col
}

impl<T: Real, const NX: usize, const NU: usize, P: Plant<NX, NU>> Dynamics<T, NX, NU>
    for PlantModel<P>
{
    const ACTUATED_START: usize = P::ACTUATED_START;

    fn drift(&self, x: &SVector<T, NX>, t: T) -> SVector<T, NX> {
        let p = self.lifted::<T>(self.0.params());
        SVector::from(P::vector_field(&p, &column(x), &[T::zero(); NU], t))
    }

    fn control_matrix(&self, x: &SVector<T, NX>, t: T) -> SMatrix<T, NX, NU> {
        let p = self.lifted::<T>(self.0.params());
        let xa = column(x);
        let f = P::vector_field(&p, &xa, &[T::zero(); NU], t);
        let mut g = SMatrix::<T, NX, NU>::from_fn(|_, _| T::zero());
        for (j, mut col) in g.column_iter_mut().enumerate() {
            let mut e = [T::zero(); NU];
            if let Some(ej) = e.get_mut(j) {
                *ej = T::one();
            }
            let fe = P::vector_field(&p, &xa, &e, t);
            for ((c, a), b) in col.iter_mut().zip(fe).zip(f) {
                *c = a - b;
            }
        }
        g
    }

    #[inline]
    fn vector_field(&self, x: &SVector<T, NX>, u: &SVector<T, NU>, t: T) -> SVector<T, NX> {
        let p = self.lifted::<T>(self.0.params());
        SVector::from(P::vector_field(&p, &column(x), &column(u), t))
    }

    #[inline]
    fn step(&self, x: &SVector<T, NX>, u: &SVector<T, NU>, t: T, dt: T) -> SVector<T, NX> {
        let p = self.lifted::<T>(self.0.params());
        SVector::from(P::step(&p, &column(x), &column(u), t, dt))
    }
}

impl<T: Real, const NX: usize, P: PlantCost<NX>> Cost<T, NX> for PlantModel<P> {
    #[inline]
    fn running(&self, x: &SVector<T, NX>, step: usize) -> T {
        let p = self.lifted::<T>(self.0.params());
        P::running(&p, self.0.env(), &column(x), T::of_usize(step))
    }

    #[inline]
    fn terminal(&self, x: &SVector<T, NX>) -> T {
        let p = self.lifted::<T>(self.0.params());
        P::terminal(&p, self.0.env(), &column(x))
    }

    #[inline]
    fn terminated(&self, x: &SVector<T, NX>) -> bool {
        P::CAN_TERMINATE && {
            let p = self.lifted::<T>(self.0.params());
            P::terminated::<T>(&p, self.0.env(), &column(x), T::zero())
        }
    }

    #[inline]
    fn terminated_at(&self, x: &SVector<T, NX>, step: usize) -> bool {
        P::CAN_TERMINATE && {
            let p = self.lifted::<T>(self.0.params());
            let steps = T::of_usize(step) + T::one();
            P::terminated::<T>(&p, self.0.env(), &column(x), steps)
        }
    }
}
