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

/// Dynamics that can be evaluated in `f64` and differentiated in the state and the control.
///
/// Blanket-implemented for every model written over `T: Real`.
pub trait DiffDynamics<const NX: usize, const NU: usize>:
    Dynamics<f64, NX, NU> + Dynamics<Grad<NX>, NX, NU> + Dynamics<Grad<NU>, NX, NU>
{
}
impl<D, const NX: usize, const NU: usize> DiffDynamics<NX, NU> for D where
    D: Dynamics<f64, NX, NU> + Dynamics<Grad<NX>, NX, NU> + Dynamics<Grad<NU>, NX, NU>
{
}

/// A state cost that can be evaluated in `f64` and twice differentiated in the state.
///
/// Blanket-implemented for every cost written over `T: Real`.
pub trait DiffCost<const NX: usize>: Cost<f64, NX> + Cost<Hess<NX>, NX> {}
impl<C, const NX: usize> DiffCost<NX> for C where C: Cost<f64, NX> + Cost<Hess<NX>, NX> {}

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

/// The exact Jacobians of `model.step(x, u, t, dt)`, one forward-mode pass per argument.
pub fn linearize<D: DiffDynamics<NX, NU> + ?Sized, const NX: usize, const NU: usize>(
    model: &D,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    t: f64,
    dt: f64,
) -> StepJacobian<NX, NU> {
    let next = <D as Dynamics<f64, NX, NU>>::step(model, x, u, t, dt);
    let by_x = <D as Dynamics<Grad<NX>, NX, NU>>::step(
        model,
        &seeded(x),
        &constant(u),
        Grad::<NX>::c(t),
        Grad::<NX>::c(dt),
    );
    let by_u = <D as Dynamics<Grad<NU>, NX, NU>>::step(
        model,
        &constant(x),
        &seeded(u),
        Grad::<NU>::c(t),
        Grad::<NU>::c(dt),
    );
    StepJacobian {
        next,
        a: jacobian(&by_x),
        b: jacobian(&by_u),
    }
}

fn quadratic<const NX: usize>(y: Hess<NX>) -> Quadratic<NX> {
    let grad = y.0.v1.unwrap_generic(U1, Const::<NX>).transpose();
    let h = y.0.v2.unwrap_generic(Const::<NX>, Const::<NX>);
    Quadratic {
        value: y.0.re,
        grad,
        hess: (h + h.transpose()) * 0.5,
    }
}

fn hess_seeded<const NX: usize>(x: &SVector<f64, NX>) -> SVector<Hess<NX>, NX> {
    SVector::from_fn(|i, _| Ad(Dual2SVec64::<NX>::from_re(x[i]).derivative(i)))
}

/// The running cost `q(x, step)` with its exact gradient and Hessian in `x`.
pub fn running_quadratic<C: DiffCost<NX> + ?Sized, const NX: usize>(
    cost: &C,
    x: &SVector<f64, NX>,
    step: usize,
) -> Quadratic<NX> {
    quadratic(<C as Cost<Hess<NX>, NX>>::running(
        cost,
        &hess_seeded(x),
        step,
    ))
}

/// The terminal cost `phi(x)` with its exact gradient and Hessian.
pub fn terminal_quadratic<C: DiffCost<NX> + ?Sized, const NX: usize>(
    cost: &C,
    x: &SVector<f64, NX>,
) -> Quadratic<NX> {
    quadratic(<C as Cost<Hess<NX>, NX>>::terminal(cost, &hess_seeded(x)))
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
        let lin = linearize(&Toy, &x, &u, t, dt);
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
        let q = running_quadratic(&ToyCost, &x, 7);
        let f =
            |x: &SVector<f64, 4>| SVector::<f64, 1>::new(Cost::<f64, 4>::running(&ToyCost, x, 7));
        let fd_g = central_jacobian(f, &x, 1e-6).transpose();
        let grad_of = |x: &SVector<f64, 4>| running_quadratic(&ToyCost, x, 7).grad;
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

        let p = terminal_quadratic(&ToyCost, &x);
        let g = |x: &SVector<f64, 4>| SVector::<f64, 1>::new(Cost::<f64, 4>::terminal(&ToyCost, x));
        assert!(relative_gap(&p.grad, &central_jacobian(g, &x, 1e-6).transpose()) < 1e-8);
        let tg = |x: &SVector<f64, 4>| terminal_quadratic(&ToyCost, x).grad;
        assert!(relative_gap(&p.hess, &central_jacobian(tg, &x, 1e-6)) < 1e-7);
    }
}
