//! A [`Plant`] on the SIMD CPU engine: [`Lane`], the [`ModelScalar`] of one rollout inside the
//! engine's loop over the lanes, and the [`BatchModel`] of every [`PlantModel`].
//!
//! The engine holds `L` rollouts in structure-of-arrays blocks. A plant is evaluated lane by
//! lane in one `for l in 0..L` loop whose body is the whole step (or cost), the shape of a
//! hand-written batch model, so the compiler vectorises the loop across the lanes. `Lane`'s
//! operations are the branch-free [`lanes`](super::lanes) kernels and selects, and its
//! multiply-add is the engine path's [`Arith`].
//!
//! (Evaluating op by op on whole `[f32; L]` blocks instead keeps every intermediate block in
//! memory and ran the cart-pole 1.6-2x slower.) A cost that looks up its environment is the
//! exception: a lookup would keep the per-lane loop scalar, so such costs run on
//! [`Block`](super::Block)s, and the lookup answers the whole block at once.

use core::marker::PhantomData;
use core::ops::{Add, Div, Mul, Neg, Sub};

use mppi_core::plant::{
    Environment, ModelScalar, Of, Parameters, Plant, PlantCost, PlantModel, PlantParams, Query,
};

use super::BatchModel;
use super::block::Block;
use super::lanes::{self, Arith};

/// One rollout's value in the engine's lane loop, with the path's multiply-add `A`.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
pub struct Lane<A>(pub f32, PhantomData<A>);

impl<A: Arith> Lane<A> {
    /// The value `v`.
    #[inline(always)]
    pub fn new(v: f32) -> Self {
        Self(v, PhantomData)
    }
}

macro_rules! lane_binary {
    ($($tr:ident $f:ident $op:tt),*) => {$(
        impl<A: Arith> $tr for Lane<A> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                Self::new(self.0 $op o.0)
            }
        }
    )*};
}
lane_binary!(Add add +, Sub sub -, Mul mul *, Div div /);

impl<A: Arith> Neg for Lane<A> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self::new(-self.0)
    }
}

/// `atan x`, branch-free: Cephes' `atanf` (reduction to `|x| <= tan(pi/8)` at `tan(pi/8)` and
/// `tan(3 pi/8)`, a degree-9 odd polynomial), within `2e-7` absolute.
#[inline(always)]
pub(super) fn atan<A: Arith>(x: f32) -> f32 {
    const TAN_3PI_8: f32 = 2.414_213_6;
    const TAN_PI_8: f32 = 0.414_213_57;
    let ax = x.abs();
    let big = ax > TAN_3PI_8;
    let mid = ax > TAN_PI_8;
    // The divisions of the branches not taken may give infinities; a select never reads them.
    let base = if big {
        core::f32::consts::FRAC_PI_2
    } else if mid {
        core::f32::consts::FRAC_PI_4
    } else {
        0.0
    };
    let r = if big {
        -1.0 / ax
    } else if mid {
        (ax - 1.0) / (ax + 1.0)
    } else {
        ax
    };
    let z = r * r;
    let mut p = 8.053_744_5e-2_f32;
    p = A::madd(p, z, -1.387_768_5e-1);
    p = A::madd(p, z, 1.997_771_1e-1);
    p = A::madd(p, z, -3.333_295e-1);
    let y = base + A::madd(p * z, r, r);
    if x < 0.0 { -y } else { y }
}

impl<A: Arith> ModelScalar for Lane<A> {
    type Mask = bool;

    #[inline(always)]
    fn constant(v: f64) -> Self {
        Self::new(v as f32)
    }
    #[inline(always)]
    fn sincos(self) -> (Self, Self) {
        let (s, c) = lanes::sin_cos::<A>(self.0);
        (Self::new(s), Self::new(c))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Self::new(self.0.sqrt())
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Self::new(self.0.abs())
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        if other.0 < self.0 { other } else { self }
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        if other.0 > self.0 { other } else { self }
    }
    #[inline(always)]
    fn exp(self) -> Self {
        Self::new(lanes::exp::<A>(self.0))
    }
    #[inline(always)]
    fn atan(self) -> Self {
        Self::new(atan::<A>(self.0))
    }
    /// `sin x / cos x` of the lane kernels (within a few ulp of `tan` away from its poles).
    #[inline(always)]
    fn tan(self) -> Self {
        let (s, c) = lanes::sin_cos::<A>(self.0);
        Self::new(s / c)
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self.0 < other.0
    }
    #[inline(always)]
    fn gt(self, other: Self) -> bool {
        self.0 > other.0
    }
    #[inline(always)]
    fn never() -> bool {
        false
    }
    #[inline(always)]
    fn select(mask: bool, a: Self, b: Self) -> Self {
        if mask { a } else { b }
    }
    /// The environment's Rust lookup for this lane (a gather: it stays scalar in the
    /// vectorised loop).
    #[inline(always)]
    fn query<E: Query<N>, const N: usize>(env: &E, args: [Self; N]) -> Self {
        Self::new(env.query(args.map(|a| a.0)))
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        Self::new(A::madd(self.0, b.0, c.0))
    }
}

/// Every [`PlantModel`] is a [`BatchModel`] of the SIMD CPU engine: the plant's own source,
/// evaluated on [`Lane`]s, one rollout per iteration of the engine's lane loop.
///
/// ```
/// use mppi_core::nalgebra::SVector;
/// use mppi_core::plant::{ModelScalar, NoEnvironment, Of, Plant, PlantCost, PlantModel, PlantParams};
/// use mppi_core::{Mppi, MppiParams};
/// use mppi_host_gpu::cpu::BatchEngine;
///
/// mppi_core::parameters! {
///     /// A double integrator's one constant.
///     pub struct Params / ParamsOf {
///         /// Weight of the velocity.
///         pub w = 0.1,
///     }
/// }
///
/// #[derive(Default)]
/// struct DoubleIntegrator(Params);
/// impl PlantParams for DoubleIntegrator {
///     type Params = Params;
///     type Env = NoEnvironment;
///     const NAME: &'static str = "double integrator";
///     fn params(&self) -> &Params {
///         &self.0
///     }
///     fn env(&self) -> &NoEnvironment {
///         &NoEnvironment
///     }
/// }
/// impl PlantCost<2> for DoubleIntegrator {
///     fn running<S: ModelScalar>(p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 2], _step: S) -> S {
///         x[0] * x[0] + p.w * x[1] * x[1]
///     }
/// }
/// impl Plant<2, 1> for DoubleIntegrator {
///     fn vector_field<S: ModelScalar>(_p: &Of<Self, S>, x: &[S; 2], u: &[S; 1], _t: S) -> [S; 2] {
///         [x[1], u[0]]
///     }
/// }
///
/// let params = MppiParams::<f32, 1>::isotropic(1.0, 10.0, 0.02, 1024, 1.0);
/// let mut mppi = Mppi::<f32, 2, 1, 50>::new(params)?;
/// let mut engine = BatchEngine::<_, 1, 50>::new(PlantModel(DoubleIntegrator::default()));
/// let out = mppi.step(&mut engine, &SVector::<f32, 2>::new(1.0, 0.0), 0.0).unwrap();
/// assert!(out.control[0] < 0.0);
/// # Ok::<(), mppi_core::ParamError>(())
/// ```
impl<P, const NX: usize, const NU: usize, const L: usize> BatchModel<NX, NU, L> for PlantModel<P>
where
    P: Plant<NX, NU> + Sync,
{
    const CAN_TERMINATE: bool = <P as PlantCost<NX>>::CAN_TERMINATE;

    #[inline(always)]
    fn step<A: Arith>(&self, x: &mut [[f32; L]; NX], v: &[[f32; L]; NU], t: f32, dt: f32) {
        let p = lifted::<P, A>(&self.0);
        let (t, dt) = (Lane::new(t), Lane::new(dt));
        for l in 0..L {
            let next = P::step(&p, &column(x, l), &column(v, l), t, dt);
            set_column(x, l, &next);
        }
    }

    #[inline(always)]
    fn running<A: Arith>(&self, x: &[[f32; L]; NX], step: usize) -> [f32; L] {
        let env = self.0.env();
        if <P::Env as Environment>::LOOKS_UP {
            let p = lifted_block::<P, A, L>(&self.0);
            return P::running(&p, env, &block(x), Block::splat(step as f32)).0;
        }
        let p = lifted::<P, A>(&self.0);
        let step = Lane::new(step as f32);
        let mut q = [0.0; L];
        for (l, q) in q.iter_mut().enumerate() {
            *q = P::running(&p, env, &column(x, l), step).0;
        }
        q
    }

    #[inline(always)]
    fn terminal<A: Arith>(&self, x: &[[f32; L]; NX]) -> [f32; L] {
        let env = self.0.env();
        if <P::Env as Environment>::LOOKS_UP {
            let p = lifted_block::<P, A, L>(&self.0);
            return P::terminal(&p, env, &block(x)).0;
        }
        let p = lifted::<P, A>(&self.0);
        let mut q = [0.0; L];
        for (l, q) in q.iter_mut().enumerate() {
            *q = P::terminal(&p, env, &column(x, l)).0;
        }
        q
    }

    #[inline(always)]
    fn terminated<A: Arith>(&self, x: &[[f32; L]; NX]) -> [bool; L] {
        let env = self.0.env();
        if <P::Env as Environment>::LOOKS_UP {
            let p = lifted_block::<P, A, L>(&self.0);
            return P::terminated(&p, env, &block(x), Block::splat(0.0)).0;
        }
        let p = lifted::<P, A>(&self.0);
        let mut done = [false; L];
        for (l, d) in done.iter_mut().enumerate() {
            *d = P::terminated(&p, env, &column(x, l), Lane::new(0.0));
        }
        done
    }

    /// The cost and the step in one loop over the lanes, so work they share at `x` (the
    /// cart-pole's sine and cosine) is computed once. A cost that looks up its environment is
    /// evaluated on [`Block`]s instead, apart from the step: the lookups' gathers stay scalar,
    /// and in the shared loop they would keep the step from being vectorised (1.9-2.7x slower
    /// for the diff-drive on its costmap).
    #[inline(always)]
    fn running_then_step<A: Arith>(
        &self,
        x: &mut [[f32; L]; NX],
        v: &[[f32; L]; NU],
        step: usize,
        t: f32,
        dt: f32,
    ) -> [f32; L] {
        if <P::Env as Environment>::LOOKS_UP {
            let q = BatchModel::<NX, NU, L>::running::<A>(self, x, step);
            BatchModel::<NX, NU, L>::step::<A>(self, x, v, t, dt);
            return q;
        }
        let p = lifted::<P, A>(&self.0);
        let env = self.0.env();
        let (step, t, dt) = (Lane::new(step as f32), Lane::new(t), Lane::new(dt));
        let mut q = [0.0; L];
        for (l, q) in q.iter_mut().enumerate() {
            let xl = column(x, l);
            *q = P::running(&p, env, &xl, step).0;
            let next = P::step(&p, &xl, &column(v, l), t, dt);
            set_column(x, l, &next);
        }
        q
    }

    #[inline(always)]
    fn running_and_terminated<A: Arith>(
        &self,
        x: &[[f32; L]; NX],
        step: usize,
    ) -> ([f32; L], [bool; L]) {
        let env = self.0.env();
        if <P::Env as Environment>::LOOKS_UP {
            let p = lifted_block::<P, A, L>(&self.0);
            let (q, done) =
                P::running_and_terminated(&p, env, &block(x), Block::splat(step as f32));
            return (q.0, done.0);
        }
        let p = lifted::<P, A>(&self.0);
        let step = Lane::new(step as f32);
        let (mut q, mut done) = ([0.0; L], [false; L]);
        for l in 0..L {
            let (ql, dl) = P::running_and_terminated(&p, env, &column(x, l), step);
            (q[l], done[l]) = (ql.0, dl);
        }
        (q, done)
    }
}

/// The parameters as lane constants (rounded to `f32` once per call, outside the lane loop).
#[inline(always)]
fn lifted<P: PlantParams, A: Arith>(plant: &P) -> Of<P, Lane<A>> {
    plant.params().lift(|_, v| Lane::new(v as f32))
}

/// The parameters as block constants.
#[inline(always)]
pub(crate) fn lifted_block<P: PlantParams, A: Arith, const L: usize>(
    plant: &P,
) -> Of<P, Block<A, L>> {
    plant.params().lift(|_, v| Block::splat(v as f32))
}

/// A structure-of-arrays block as [`Block`]s, one per component.
#[inline(always)]
pub(crate) fn block<A: Arith, const N: usize, const L: usize>(
    x: &[[f32; L]; N],
) -> [Block<A, L>; N] {
    // A loop, not `array::map` (whose closure is not inlined into the engine's instruction-set
    // wrapper).
    let mut out = [Block::splat(0.0); N];
    for (o, r) in out.iter_mut().zip(x) {
        *o = Block::new(*r);
    }
    out
}

/// Lane `l` of a structure-of-arrays block.
#[inline(always)]
fn column<A: Arith, const N: usize, const L: usize>(x: &[[f32; L]; N], l: usize) -> [Lane<A>; N] {
    let mut out = [Lane::new(0.0); N];
    for (o, r) in out.iter_mut().zip(x) {
        *o = Lane::new(r[l]);
    }
    out
}

/// Writes lane `l` of a block.
#[inline(always)]
fn set_column<A: Arith, const N: usize, const L: usize>(
    x: &mut [[f32; L]; N],
    l: usize,
    v: &[Lane<A>; N],
) {
    for (r, v) in x.iter_mut().zip(v) {
        r[l] = v.0;
    }
}

#[cfg(test)]
mod tests;
