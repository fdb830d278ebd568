//! [`Block`]: the [`ModelScalar`] of `L` rollouts at once, on which the SIMD CPU engine
//! evaluates the cost of a plant that looks up its environment.
//!
//! A lookup is a gather, which keeps the per-lane loop of [`Lane`](super::Lane) scalar: with a
//! query inside, the whole cost (its `exp` and every product) ran one rollout at a time, 5-16x
//! slower than the hand-written quadrotor. On blocks, every operation is its own loop over the
//! lanes, which the compiler vectorises, and a query gets the whole block's arguments at once
//! ([`Query::query_block`]), which an environment may answer vectorised too. The operations are
//! [`Lane`](super::Lane)'s, lane by lane, so the values are the same as the per-lane loop's.

use core::marker::PhantomData;
use core::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

use mppi_core::plant::{ModelScalar, Query};

use super::lanes::{self, Arith};
use super::plant::atan;

/// `L` rollouts' values, with the path's multiply-add `A`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Block<A, const L: usize>(pub [f32; L], PhantomData<A>);

/// `L` rollouts' comparison results.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockMask<const L: usize>(pub [bool; L]);

impl<A: Arith, const L: usize> Block<A, L> {
    /// The values `v`.
    #[inline(always)]
    pub fn new(v: [f32; L]) -> Self {
        Self(v, PhantomData)
    }

    /// `v` in every lane.
    #[inline(always)]
    pub fn splat(v: f32) -> Self {
        Self::new([v; L])
    }

    #[inline(always)]
    fn map(self, f: impl Fn(f32) -> f32) -> Self {
        let mut out = self.0;
        for o in &mut out {
            *o = f(*o);
        }
        Self::new(out)
    }

    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f32, f32) -> f32) -> Self {
        let mut out = self.0;
        for (a, b) in out.iter_mut().zip(o.0) {
            *a = f(*a, b);
        }
        Self::new(out)
    }

    #[inline(always)]
    fn compare(self, o: Self, f: impl Fn(f32, f32) -> bool) -> BlockMask<L> {
        let mut out = [false; L];
        for ((m, a), b) in out.iter_mut().zip(self.0).zip(o.0) {
            *m = f(a, b);
        }
        BlockMask(out)
    }
}

macro_rules! block_binary {
    ($($tr:ident $f:ident $op:tt),*) => {$(
        impl<A: Arith, const L: usize> $tr for Block<A, L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                self.zip(o, |a, b| a $op b)
            }
        }
    )*};
}
block_binary!(Add add +, Sub sub -, Mul mul *, Div div /);

impl<A: Arith, const L: usize> Neg for Block<A, L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

macro_rules! mask_binary {
    ($($tr:ident $f:ident $op:tt),*) => {$(
        impl<const L: usize> $tr for BlockMask<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let mut out = self.0;
                for (a, b) in out.iter_mut().zip(o.0) {
                    *a $op b;
                }
                Self(out)
            }
        }
    )*};
}
mask_binary!(BitAnd bitand &=, BitOr bitor |=);

impl<const L: usize> Not for BlockMask<L> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        let mut out = self.0;
        for a in &mut out {
            *a = !*a;
        }
        Self(out)
    }
}

impl<A: Arith, const L: usize> ModelScalar for Block<A, L> {
    type Mask = BlockMask<L>;

    #[inline(always)]
    fn constant(v: f64) -> Self {
        Self::splat(v as f32)
    }
    #[inline(always)]
    fn sincos(self) -> (Self, Self) {
        let (mut s, mut c) = ([0.0; L], [0.0; L]);
        for ((s, c), a) in s.iter_mut().zip(&mut c).zip(self.0) {
            (*s, *c) = lanes::sin_cos::<A>(a);
        }
        (Self::new(s), Self::new(c))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f32::sqrt)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f32::abs)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        self.zip(other, |a, b| if b < a { b } else { a })
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        self.zip(other, |a, b| if b > a { b } else { a })
    }
    #[inline(always)]
    fn exp(self) -> Self {
        self.map(lanes::exp::<A>)
    }
    #[inline(always)]
    fn atan(self) -> Self {
        self.map(atan::<A>)
    }
    #[inline(always)]
    fn tan(self) -> Self {
        self.map(|a| {
            let (s, c) = lanes::sin_cos::<A>(a);
            s / c
        })
    }
    #[inline(always)]
    fn lt(self, other: Self) -> BlockMask<L> {
        self.compare(other, |a, b| a < b)
    }
    #[inline(always)]
    fn gt(self, other: Self) -> BlockMask<L> {
        self.compare(other, |a, b| a > b)
    }
    #[inline(always)]
    fn never() -> BlockMask<L> {
        BlockMask([false; L])
    }
    #[inline(always)]
    fn select(mask: BlockMask<L>, a: Self, b: Self) -> Self {
        let mut out = b.0;
        for ((o, m), a) in out.iter_mut().zip(mask.0).zip(a.0) {
            if m {
                *o = a;
            }
        }
        Self::new(out)
    }
    /// The environment's block lookup: all `L` rollouts' arguments at once.
    #[inline(always)]
    fn query<E: Query<N>, const N: usize>(env: &E, args: [Self; N]) -> Self {
        // Loops, not `array::map` (whose closure is not inlined into the engine's
        // instruction-set wrapper).
        let mut raw = [[0.0; L]; N];
        for (r, a) in raw.iter_mut().zip(args) {
            *r = a.0;
        }
        Self::new(env.query_block(&raw))
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        let mut out = self.0;
        for ((o, b), c) in out.iter_mut().zip(b.0).zip(c.0) {
            *o = A::madd(*o, b, c);
        }
        Self::new(out)
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::cpu::Lane;
    use crate::cpu::lanes::{Fused, Unfused};
    use mppi_core::plant::Environment;

    /// A lookup that sums its arguments with a lane-dependent twist.
    /// An environment whose one query is `3 a - b` (the plant tests use it too).
    pub(in crate::cpu) struct Sum;
    impl Environment for Sum {
        const WGSL: &'static str = "";
        fn grid(&self, _push: &mut dyn FnMut(f32)) {}
    }
    impl Query<2> for Sum {
        const WGSL_NAME: &'static str = "";
        fn query(&self, [a, b]: [f32; 2]) -> f32 {
            a * 3.0 - b
        }
    }

    /// Every operation of a block is the lane's, lane by lane, bit for bit.
    fn check<A: Arith>() {
        const L: usize = 8;
        let mut a: [f32; L] = core::array::from_fn(|l| (l as f32 - 3.5) * 0.7);
        let mut b: [f32; L] = core::array::from_fn(|l| ((l * 5) % 8) as f32 * 0.4 - 1.3);
        // A tie and a pair of signed zeros: `lt`/`gt` are strict, and `min`/`max` keep the
        // lane's choice on equal values.
        (a[6], b[6]) = (1.1, 1.1);
        (a[7], b[7]) = (0.0, -0.0);
        let (x, y) = (Block::<A, L>::new(a), Block::<A, L>::new(b));
        let lane = |f: &dyn Fn(Lane<A>, Lane<A>) -> Lane<A>,
                    g: &dyn Fn(Block<A, L>, Block<A, L>) -> Block<A, L>| {
            let got = g(x, y).0;
            for l in 0..L {
                assert_eq!(
                    got[l].to_bits(),
                    f(Lane::new(a[l]), Lane::new(b[l])).0.to_bits(),
                    "lane {l}"
                );
            }
        };
        lane(&|p, q| p + q, &|p, q| p + q);
        lane(&|p, q| p - q, &|p, q| p - q);
        lane(&|p, q| p * q, &|p, q| p * q);
        lane(&|p, q| p / q, &|p, q| p / q);
        lane(&|p, _| -p, &|p, _| -p);
        lane(&|p, _| p.abs().sqrt(), &|p, _| p.abs().sqrt());
        lane(&|p, q| p.min(q), &|p, q| p.min(q));
        lane(&|p, q| p.max(q), &|p, q| p.max(q));
        lane(&|p, _| p.exp(), &|p, _| p.exp());
        lane(&|p, _| p.atan(), &|p, _| p.atan());
        lane(&|p, _| p.tan(), &|p, _| p.tan());
        lane(&|p, _| p.sincos().0, &|p, _| p.sincos().0);
        lane(&|p, _| p.sincos().1, &|p, _| p.sincos().1);
        lane(&|p, q| p.mul_add(q, p), &|p, q| p.mul_add(q, p));
        // The selected values differ where the operands tie, so a comparison's edge shows.
        lane(&|p, q| Lane::select(p.lt(q), p + q, p - q), &|p, q| {
            Block::select(p.lt(q), p + q, p - q)
        });
        lane(&|p, q| Lane::select(p.gt(q), p + q, p - q), &|p, q| {
            Block::select(p.gt(q), p + q, p - q)
        });
        lane(&|p, q| Lane::select(p.gt(q) | !q.lt(p), p, q), &|p, q| {
            Block::select(p.gt(q) | !q.lt(p), p, q)
        });
        lane(
            &|p, q| Lane::select(p.gt(q) & Lane::<A>::never(), p, q),
            &|p, q| Block::select(p.gt(q) & Block::<A, L>::never(), p, q),
        );
        lane(&|p, q| Lane::query(&Sum, [p, q]), &|p, q| {
            Block::query(&Sum, [p, q])
        });
        assert_eq!(Block::<A, L>::constant(0.1).0, [0.1f32; L]);
    }

    #[test]
    fn block_operations_are_the_lane_operations() {
        check::<Fused>();
        check::<Unfused>();
    }
}
