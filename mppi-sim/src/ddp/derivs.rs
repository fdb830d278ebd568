//! Exact derivatives of the models and costs by forward-mode dual numbers ([`Ad`]), and the
//! central finite differences the tests check them against.
//!
//! The dynamics are differentiated through [`Dynamics::step`], the same Euler step MPPI's
//! rollouts take, so both controllers plan with the same discrete model. First derivatives of
//! the dynamics suffice for iLQR (its Gauss-Newton backward pass drops the dynamics' second
//! derivatives); the costs get exact gradients and Hessians from second-order duals.

use mppi_core::{Cost, Dynamics, Real};
use nalgebra::{Const, SMatrix, SVector, U1};
use num_dual::{Dual2SVec64, DualSVec64};

use super::Ad;

/// The scalar that carries an `N`-wide gradient.
pub type Grad<const N: usize> = Ad<DualSVec64<N>>;
/// The scalar that carries an `N`-wide gradient and `N x N` Hessian.
pub type Hess<const N: usize> = Ad<Dual2SVec64<N>>;

/// Dynamics evaluated in `f64` with exact step Jacobians.
///
/// Implemented for the paper's models (their parameters are converted to the dual scalar with
/// [`Rescale`]) and, through [`Generic`], for any model written over `T: Real` without
/// scalar-typed fields.
pub trait DiffDynamics<const NX: usize, const NU: usize>: Dynamics<f64, NX, NU> {
    /// `F(x, u)` and its Jacobians, exactly.
    fn linearize(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        t: f64,
        dt: f64,
    ) -> StepJacobian<NX, NU>;
}

/// A state cost evaluated in `f64` with exact gradients and Hessians.
pub trait DiffCost<const NX: usize>: Cost<f64, NX> {
    /// `q(x, step)` with its gradient and Hessian in `x`.
    fn running_quadratic(&self, x: &SVector<f64, NX>, step: usize) -> Quadratic<NX>;
    /// `phi(x)` with its gradient and Hessian.
    fn terminal_quadratic(&self, x: &SVector<f64, NX>) -> Quadratic<NX>;
}

/// A model or cost whose scalar-typed parameters convert to another scalar (for the duals).
pub trait Rescale {
    /// The same object over scalar `S`.
    type As<S: Real>;
    /// Converts every parameter with `S::c`.
    fn rescale<S: Real>(&self) -> Self::As<S>;
}

/// Wraps a model or cost that is generic over `T: Real` with no scalar-typed fields (one value
/// serves every scalar), giving it [`DiffDynamics`] / [`DiffCost`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Generic<M>(pub M);

impl<M: Dynamics<f64, NX, NU>, const NX: usize, const NU: usize> Dynamics<f64, NX, NU>
    for Generic<M>
{
    const ACTUATED_START: usize = M::ACTUATED_START;
    fn drift(&self, x: &SVector<f64, NX>, t: f64) -> SVector<f64, NX> {
        self.0.drift(x, t)
    }
    fn control_matrix(&self, x: &SVector<f64, NX>, t: f64) -> SMatrix<f64, NX, NU> {
        self.0.control_matrix(x, t)
    }
    fn control_effect(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        t: f64,
    ) -> SVector<f64, NX> {
        self.0.control_effect(x, u, t)
    }
    fn step(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        t: f64,
        dt: f64,
    ) -> SVector<f64, NX> {
        self.0.step(x, u, t, dt)
    }
}

impl<M, const NX: usize, const NU: usize> DiffDynamics<NX, NU> for Generic<M>
where
    M: Dynamics<f64, NX, NU> + Dynamics<Grad<NX>, NX, NU> + Dynamics<Grad<NU>, NX, NU>,
{
    fn linearize(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        t: f64,
        dt: f64,
    ) -> StepJacobian<NX, NU> {
        linearize_with(&self.0, &self.0, &self.0, x, u, t, dt)
    }
}

impl<M: Cost<f64, NX>, const NX: usize> Cost<f64, NX> for Generic<M> {
    fn running(&self, x: &SVector<f64, NX>, step: usize) -> f64 {
        self.0.running(x, step)
    }
    fn terminal(&self, x: &SVector<f64, NX>) -> f64 {
        self.0.terminal(x)
    }
    fn terminated(&self, x: &SVector<f64, NX>) -> bool {
        self.0.terminated(x)
    }
    fn terminated_at(&self, x: &SVector<f64, NX>, step: usize) -> bool {
        self.0.terminated_at(x, step)
    }
}

impl<M, const NX: usize> DiffCost<NX> for Generic<M>
where
    M: Cost<f64, NX> + Cost<Hess<NX>, NX>,
{
    fn running_quadratic(&self, x: &SVector<f64, NX>, step: usize) -> Quadratic<NX> {
        running_quadratic_of(&self.0, x, step)
    }
    fn terminal_quadratic(&self, x: &SVector<f64, NX>) -> Quadratic<NX> {
        terminal_quadratic_of(&self.0, x)
    }
}

/// Implements [`DiffDynamics`] for `$model<f64>` through [`Rescale`].
macro_rules! rescaled_dynamics {
    ($model:ident, $nx:expr, $nu:expr) => {
        impl $crate::ddp::derivs::DiffDynamics<{ $nx }, { $nu }> for $model<f64> {
            fn linearize(
                &self,
                x: &nalgebra::SVector<f64, { $nx }>,
                u: &nalgebra::SVector<f64, { $nu }>,
                t: f64,
                dt: f64,
            ) -> $crate::ddp::derivs::StepJacobian<{ $nx }, { $nu }> {
                use $crate::ddp::derivs::{Grad, Rescale};
                $crate::ddp::derivs::linearize_with(
                    self,
                    &self.rescale::<Grad<{ $nx }>>(),
                    &self.rescale::<Grad<{ $nu }>>(),
                    x,
                    u,
                    t,
                    dt,
                )
            }
        }
    };
}
pub(crate) use rescaled_dynamics;

/// Implements [`DiffCost`] for `$cost<f64>` through [`Rescale`].
macro_rules! rescaled_cost {
    ($cost:ident, $nx:expr) => {
        impl $crate::ddp::derivs::DiffCost<{ $nx }> for $cost<f64> {
            fn running_quadratic(
                &self,
                x: &nalgebra::SVector<f64, { $nx }>,
                step: usize,
            ) -> $crate::ddp::derivs::Quadratic<{ $nx }> {
                use $crate::ddp::derivs::{Hess, Rescale};
                $crate::ddp::derivs::running_quadratic_of(&self.rescale::<Hess<{ $nx }>>(), x, step)
            }
            fn terminal_quadratic(
                &self,
                x: &nalgebra::SVector<f64, { $nx }>,
            ) -> $crate::ddp::derivs::Quadratic<{ $nx }> {
                use $crate::ddp::derivs::{Hess, Rescale};
                $crate::ddp::derivs::terminal_quadratic_of(&self.rescale::<Hess<{ $nx }>>(), x)
            }
        }
    };
}
pub(crate) use rescaled_cost;

/// One Euler step and its Jacobians: `next = F(x, u)`, `a = dF/dx`, `b = dF/du`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepJacobian<const NX: usize, const NU: usize> {
    /// `F(x, u)`.
    pub next: SVector<f64, NX>,
    /// `dF/dx`.
    pub a: SMatrix<f64, NX, NX>,
    /// `dF/du`.
    pub b: SMatrix<f64, NX, NU>,
}

/// A scalar's value, gradient and Hessian in the state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quadratic<const NX: usize> {
    /// The value.
    pub value: f64,
    /// The gradient.
    pub grad: SVector<f64, NX>,
    /// The (symmetric) Hessian.
    pub hess: SMatrix<f64, NX, NX>,
}

fn seeded<const N: usize>(v: &SVector<f64, N>) -> SVector<Grad<N>, N> {
    SVector::from_fn(|i, _| Ad(DualSVec64::<N>::from_re(v[i]).derivative(i)))
}

fn constant<const N: usize, const M: usize>(v: &SVector<f64, N>) -> SVector<Grad<M>, N> {
    v.map(|e| Ad(DualSVec64::<M>::from_re(e)))
}

fn jacobian<const N: usize, const M: usize>(y: &SVector<Grad<M>, N>) -> SMatrix<f64, N, M> {
    let mut j = SMatrix::<f64, N, M>::zeros();
    for (r, yr) in y.iter().enumerate() {
        if let Some(d) = &yr.0.eps.0 {
            j.row_mut(r).copy_from(&d.transpose());
        }
    }
    j
}

/// The exact Jacobians of `model.step(x, u, t, dt)`, one forward-mode pass per argument:
/// `by_x` and `by_u` are the same model over the scalars that carry `NX` and `NU` derivatives.
pub fn linearize_with<const NX: usize, const NU: usize>(
    model: &(impl Dynamics<f64, NX, NU> + ?Sized),
    by_x: &(impl Dynamics<Grad<NX>, NX, NU> + ?Sized),
    by_u: &(impl Dynamics<Grad<NU>, NX, NU> + ?Sized),
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    t: f64,
    dt: f64,
) -> StepJacobian<NX, NU> {
    let next = model.step(x, u, t, dt);
    let dx = by_x.step(
        &seeded(x),
        &constant(u),
        Grad::<NX>::c(t),
        Grad::<NX>::c(dt),
    );
    let du = by_u.step(
        &constant(x),
        &seeded(u),
        Grad::<NU>::c(t),
        Grad::<NU>::c(dt),
    );
    StepJacobian {
        next,
        a: jacobian(&dx),
        b: jacobian(&du),
    }
}

/// Value, gradient and (symmetrised) Hessian carried by a second-order dual.
pub fn quadratic<const NX: usize>(y: Hess<NX>) -> Quadratic<NX> {
    let grad = y.0.v1.unwrap_generic(U1, Const::<NX>).transpose();
    let h = y.0.v2.unwrap_generic(Const::<NX>, Const::<NX>);
    Quadratic {
        value: y.0.re,
        grad,
        hess: (h + h.transpose()) * 0.5,
    }
}

/// `x` as second-order duals, variable `i` seeded in lane `i`.
pub fn hess_seeded<const NX: usize>(x: &SVector<f64, NX>) -> SVector<Hess<NX>, NX> {
    SVector::from_fn(|i, _| Ad(Dual2SVec64::<NX>::from_re(x[i]).derivative(i)))
}

/// The running cost `q(x, step)` of a cost over the Hessian-carrying scalar, with its exact
/// gradient and Hessian in `x`.
pub fn running_quadratic_of<const NX: usize>(
    cost: &(impl Cost<Hess<NX>, NX> + ?Sized),
    x: &SVector<f64, NX>,
    step: usize,
) -> Quadratic<NX> {
    quadratic(cost.running(&hess_seeded(x), step))
}

/// The terminal cost `phi(x)` with its exact gradient and Hessian.
pub fn terminal_quadratic_of<const NX: usize>(
    cost: &(impl Cost<Hess<NX>, NX> + ?Sized),
    x: &SVector<f64, NX>,
) -> Quadratic<NX> {
    quadratic(cost.terminal(&hess_seeded(x)))
}

/// Central finite differences of `f: R^N -> R^M` at `x` with step `h`: the reference the exact
/// derivatives are tested against (truncation error O(h^2)).
pub fn central_jacobian<const N: usize, const M: usize>(
    f: impl Fn(&SVector<f64, N>) -> SVector<f64, M>,
    x: &SVector<f64, N>,
    h: f64,
) -> SMatrix<f64, M, N> {
    let mut j = SMatrix::<f64, M, N>::zeros();
    for c in 0..N {
        let mut xp = *x;
        let mut xm = *x;
        xp[c] += h;
        xm[c] -= h;
        j.set_column(c, &((f(&xp) - f(&xm)) / (2.0 * h)));
    }
    j
}

/// Largest absolute entry difference between two matrices, relative to `1 + max |reference|`.
pub fn relative_gap<const R: usize, const C: usize>(
    got: &SMatrix<f64, R, C>,
    reference: &SMatrix<f64, R, C>,
) -> f64 {
    let scale = 1.0 + reference.amax();
    (got - reference).amax() / scale
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A damped pendulum on a cart with trigonometry and a product of states: enough nonlinear
    /// structure to catch a wrong derivative in any entry.
    pub(crate) struct Toy;
    impl<T: Real> Dynamics<T, 4, 2> for Toy {
        fn drift(&self, x: &SVector<T, 4>, _t: T) -> SVector<T, 4> {
            let th = x[1];
            SVector::<T, 4>::new(
                x[2],
                x[3],
                -T::c(0.3) * x[2] + x[3] * x[3] * th.sin() * T::c(0.1),
                -T::c(9.81) * th.sin() - T::c(0.2) * x[3] * th.cos() * x[2],
            )
        }
        fn control_matrix(&self, x: &SVector<T, 4>, _t: T) -> SMatrix<T, 4, 2> {
            let mut g = SMatrix::<T, 4, 2>::zeros();
            g[(2, 0)] = T::one();
            g[(3, 0)] = -x[1].cos();
            g[(3, 1)] = T::c(0.5) * (T::one() + x[0] * x[0]).sqrt();
            g
        }
    }

    /// A non-quadratic cost: exponential bump, squared track error, cosine.
    pub(crate) struct ToyCost;
    impl<T: Real> Cost<T, 4> for ToyCost {
        fn running(&self, x: &SVector<T, 4>, step: usize) -> T {
            let d = (x[0] / T::c(1.3)).powi(2) + (x[2] / T::c(0.6)).powi(2) - T::one();
            T::c(100.0) * d * d
                + (x[3] - T::c(0.7)).powi(2)
                + T::c(20.0) * (-(x[0] - x[1]).powi(2) / T::c(2.0)).exp()
                + T::c(5.0) * (T::one() + x[1].cos())
                + T::of_usize(step) * T::c(0.01) * x[0]
        }
        fn terminal(&self, x: &SVector<T, 4>) -> T {
            x.norm_squared() * T::c(3.0) + x[0].atan2(T::c(1.0) + x[1] * x[1])
        }
    }

    #[test]
    fn step_jacobians_match_central_differences() {
        let x = SVector::<f64, 4>::new(0.4, 2.1, -0.7, 1.3);
        let u = SVector::<f64, 2>::new(0.8, -1.1);
        let (t, dt) = (0.3, 0.02);
        let lin = Generic(Toy).linearize(&x, &u, t, dt);
        let fd_a = central_jacobian(
            |x| Dynamics::<f64, 4, 2>::step(&Toy, x, &u, t, dt),
            &x,
            1e-6,
        );
        let fd_b = central_jacobian(
            |u| Dynamics::<f64, 4, 2>::step(&Toy, &x, u, t, dt),
            &u,
            1e-6,
        );
        assert_eq!(lin.next, Dynamics::<f64, 4, 2>::step(&Toy, &x, &u, t, dt));
        assert!(
            relative_gap(&lin.a, &fd_a) < 1e-8,
            "{}",
            relative_gap(&lin.a, &fd_a)
        );
        assert!(
            relative_gap(&lin.b, &fd_b) < 1e-8,
            "{}",
            relative_gap(&lin.b, &fd_b)
        );
        // Not vacuous: every Jacobian has entries away from the identity / zero.
        assert!((lin.a - SMatrix::<f64, 4, 4>::identity()).amax() > 1e-3);
        assert!(lin.b.amax() > 1e-3);
    }

    #[test]
    fn cost_gradients_and_hessians_match_central_differences() {
        let x = SVector::<f64, 4>::new(0.9, 0.3, -0.4, 1.1);
        let q = Generic(ToyCost).running_quadratic(&x, 7);
        let f =
            |x: &SVector<f64, 4>| SVector::<f64, 1>::new(Cost::<f64, 4>::running(&ToyCost, x, 7));
        let fd_g = central_jacobian(f, &x, 1e-6).transpose();
        let grad_of = |x: &SVector<f64, 4>| Generic(ToyCost).running_quadratic(x, 7).grad;
        let fd_h = central_jacobian(grad_of, &x, 1e-6);
        assert!((q.value - f(&x)[0]).abs() < 1e-12);
        assert!(
            relative_gap(&q.grad, &fd_g) < 1e-8,
            "{}",
            relative_gap(&q.grad, &fd_g)
        );
        assert!(
            relative_gap(&q.hess, &fd_h) < 1e-7,
            "{}",
            relative_gap(&q.hess, &fd_h)
        );
        // Second differences of the f64 cost, independent of the dual gradient.
        let mut fd2 = SMatrix::<f64, 4, 4>::zeros();
        let h = 1e-4;
        for r in 0..4 {
            for c in 0..4 {
                let e = |i: usize| SVector::<f64, 4>::from_fn(|k, _| if k == i { h } else { 0.0 });
                let v = |d: SVector<f64, 4>| f(&(x + d))[0];
                fd2[(r, c)] = (v(e(r) + e(c)) - v(e(r) - e(c)) - v(e(c) - e(r)) + v(-e(r) - e(c)))
                    / (4.0 * h * h);
            }
        }
        assert!(
            relative_gap(&q.hess, &fd2) < 1e-5,
            "{}",
            relative_gap(&q.hess, &fd2)
        );

        let p = Generic(ToyCost).terminal_quadratic(&x);
        let g = |x: &SVector<f64, 4>| SVector::<f64, 1>::new(Cost::<f64, 4>::terminal(&ToyCost, x));
        assert!(relative_gap(&p.grad, &central_jacobian(g, &x, 1e-6).transpose()) < 1e-8);
        let tg = |x: &SVector<f64, 4>| Generic(ToyCost).terminal_quadratic(x).grad;
        assert!(relative_gap(&p.hess, &central_jacobian(tg, &x, 1e-6)) < 1e-7);
    }
}
