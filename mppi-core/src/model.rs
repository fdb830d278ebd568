//! Fixed-size model traits: control-affine dynamics (Eq. 1-2) and the state cost (Eq. 3).
//!
//! The dynamics are the discrete special case of Sec. III.C used in every experiment:
//!
//! ```text
//! x_{i+1} = x_i + ( f(x_i, t_i) + G(x_i, t_i) (u_i + du_i) ) dt        (Algorithm 1, line 12)
//! ```
//!
//! The state is partitioned as in Eq. (2): the first `NX - NC` entries are the indirectly
//! actuated states `x^(a)` (no noise, no control enters them), the last `NC` are the directly
//! actuated states `x^(c)`. [`Dynamics::ACTUATED_START`] says where `x^(c)` begins, so the
//! general likelihood ratio of Theorem 1 can be evaluated from `f_c` and `G_c`.
//!
//! The running cost scores the state a step produces (`q(x_{i+1})`, Algorithm 1 lines 12-13) and
//! may end a rollout early (the paper's crash indicator, Sec. VI.C): once
//! [`Cost::terminated_at`] says so for the state a step produced, the rollout stops simulating and the state stays frozen for the
//! rest of the horizon while the running cost keeps being charged at the frozen state.

use nalgebra::{SMatrix, SVector};

use crate::Real;

/// Control-affine dynamics `dx = (f(x, t) + G(x, t) u) dt` with `NX` states and `NU` controls.
///
/// Implement [`drift`](Dynamics::drift) and [`control_matrix`](Dynamics::control_matrix);
/// override [`control_effect`](Dynamics::control_effect) or [`step`](Dynamics::step) where the
/// model can do them faster than the generic matrix product (e.g. a sparse `G`).
pub trait Dynamics<T: Real, const NX: usize, const NU: usize> {
    /// Index of the first directly actuated state: `x^(c) = x[ACTUATED_START..NX]` (Eq. 2).
    /// The rows of `G` above it must be zero. Defaults to `0` (every state may be actuated).
    const ACTUATED_START: usize = 0;

    /// The drift `f(x, t)`.
    fn drift(&self, x: &SVector<T, NX>, t: T) -> SVector<T, NX>;

    /// The control transition matrix `G(x, t)`.
    fn control_matrix(&self, x: &SVector<T, NX>, t: T) -> SMatrix<T, NX, NU>;

    /// `G(x, t) u`, without forming `G` where the model knows a cheaper way.
    #[inline]
    fn control_effect(&self, x: &SVector<T, NX>, u: &SVector<T, NU>, t: T) -> SVector<T, NX> {
        self.control_matrix(x, t) * u
    }

    /// The continuous-time vector field `f(x, t) + G(x, t) u` (used by RK4 simulators).
    #[inline]
    fn vector_field(&self, x: &SVector<T, NX>, u: &SVector<T, NU>, t: T) -> SVector<T, NX> {
        self.drift(x, t) + self.control_effect(x, u, t)
    }

    /// One explicit Euler step of length `dt` under the (already perturbed) control `u`
    /// (Algorithm 1, line 12).
    #[inline]
    fn step(&self, x: &SVector<T, NX>, u: &SVector<T, NU>, t: T, dt: T) -> SVector<T, NX> {
        x + self.vector_field(x, u, t) * dt
    }
}

/// The state-dependent cost: running cost `q(x, t)` and terminal cost `phi(x)` (Eq. 3).
///
/// The control cost is not part of this trait: it is fixed by the noise through
/// `R = lambda * Sigma_u^{-1}` and added by the controller (Sec. III.C).
pub trait Cost<T: Real, const NX: usize> {
    /// Running cost `q(x, t)` of the state reached at the end of step `step` (`x = x_{step+1}`),
    /// per unit time: the controller multiplies it by `dt`.
    fn running(&self, x: &SVector<T, NX>, step: usize) -> T;

    /// Terminal cost `phi(x_N)`. Defaults to zero.
    #[inline]
    fn terminal(&self, x: &SVector<T, NX>) -> T {
        let _ = x;
        T::zero()
    }

    /// Whether the rollout ends at `x` (a crash): the state is then frozen for the rest of the
    /// horizon and [`running`](Cost::running) keeps being charged at the frozen state.
    /// Defaults to `false`.
    #[inline]
    fn terminated(&self, x: &SVector<T, NX>) -> bool {
        let _ = x;
        false
    }

    /// Whether the rollout ends at `x`, the state reached at the end of step `step` (so a
    /// time-varying scene, such as moving obstacles, can be checked at that step's time). The
    /// rollouts call this one. Defaults to [`terminated`](Cost::terminated).
    #[inline]
    fn terminated_at(&self, x: &SVector<T, NX>, step: usize) -> bool {
        let _ = step;
        self.terminated(x)
    }
}

impl<T: Real, const NX: usize, const NU: usize, D: Dynamics<T, NX, NU> + ?Sized> Dynamics<T, NX, NU>
    for &D
{
    const ACTUATED_START: usize = D::ACTUATED_START;
    #[inline]
    fn drift(&self, x: &SVector<T, NX>, t: T) -> SVector<T, NX> {
        (**self).drift(x, t)
    }
    #[inline]
    fn control_matrix(&self, x: &SVector<T, NX>, t: T) -> SMatrix<T, NX, NU> {
        (**self).control_matrix(x, t)
    }
    #[inline]
    fn control_effect(&self, x: &SVector<T, NX>, u: &SVector<T, NU>, t: T) -> SVector<T, NX> {
        (**self).control_effect(x, u, t)
    }
    #[inline]
    fn step(&self, x: &SVector<T, NX>, u: &SVector<T, NU>, t: T, dt: T) -> SVector<T, NX> {
        (**self).step(x, u, t, dt)
    }
}

impl<T: Real, const NX: usize, C: Cost<T, NX> + ?Sized> Cost<T, NX> for &C {
    #[inline]
    fn running(&self, x: &SVector<T, NX>, step: usize) -> T {
        (**self).running(x, step)
    }
    #[inline]
    fn terminal(&self, x: &SVector<T, NX>) -> T {
        (**self).terminal(x)
    }
    #[inline]
    fn terminated(&self, x: &SVector<T, NX>) -> bool {
        (**self).terminated(x)
    }
    #[inline]
    fn terminated_at(&self, x: &SVector<T, NX>, step: usize) -> bool {
        (**self).terminated_at(x, step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A double integrator: x = (p, v), u = acceleration.
    struct DoubleIntegrator;
    impl Dynamics<f64, 2, 1> for DoubleIntegrator {
        const ACTUATED_START: usize = 1;
        fn drift(&self, x: &SVector<f64, 2>, _t: f64) -> SVector<f64, 2> {
            SVector::<f64, 2>::new(x[1], 0.0)
        }
        fn control_matrix(&self, _x: &SVector<f64, 2>, _t: f64) -> SMatrix<f64, 2, 1> {
            SMatrix::<f64, 2, 1>::new(0.0, 1.0)
        }
    }

    #[test]
    fn euler_step_is_x_plus_f_plus_gu_dt() {
        let x = SVector::<f64, 2>::new(1.0, 2.0);
        let u = SVector::<f64, 1>::new(3.0);
        let next = DoubleIntegrator.step(&x, &u, 0.0, 0.1);
        assert!((next[0] - 1.2).abs() < 1e-15);
        assert!((next[1] - 2.3).abs() < 1e-15);
        // Through a reference the same methods are used.
        let by_ref = Dynamics::<f64, 2, 1>::step(&&DoubleIntegrator, &x, &u, 0.0, 0.1);
        assert_eq!(next, by_ref);
        assert_eq!(
            <&DoubleIntegrator as Dynamics<f64, 2, 1>>::ACTUATED_START,
            1
        );
    }
}
