//! Fixed-step integrators for the *true* system (the controller itself uses the Euler step of
//! Algorithm 1, line 12, through [`Dynamics::step`]).
//!
//! The simulator advances the plant with classical fourth-order Runge-Kutta on the continuous
//! vector field `f(x, t) + G(x, t) u` (Eq. 1 without the noise), holding the control constant over
//! the step (zero-order hold, as the 50 Hz controller of Sec. VI applies it).

use mppi_core::{Dynamics, Real};
use nalgebra::SVector;

/// One classical RK4 step of length `dt` with the control `u` held constant.
#[inline]
pub fn rk4_step<T, const NX: usize, const NU: usize, D>(
    model: &D,
    x: &SVector<T, NX>,
    u: &SVector<T, NU>,
    t: T,
    dt: T,
) -> SVector<T, NX>
where
    T: Real,
    D: Dynamics<T, NX, NU> + ?Sized,
{
    let half = T::c(0.5) * dt;
    let k1 = model.vector_field(x, u, t);
    let k2 = model.vector_field(&(x + k1 * half), u, t + half);
    let k3 = model.vector_field(&(x + k2 * half), u, t + half);
    let k4 = model.vector_field(&(x + k3 * dt), u, t + dt);
    x + (k1 + (k2 + k3) * T::c(2.0) + k4) * (dt / T::c(6.0))
}

/// Advances `x` over `dt` with `substeps` RK4 steps of `dt / substeps` (at least one).
#[inline]
pub fn rk4<T, const NX: usize, const NU: usize, D>(
    model: &D,
    x: &SVector<T, NX>,
    u: &SVector<T, NU>,
    t: T,
    dt: T,
    substeps: usize,
) -> SVector<T, NX>
where
    T: Real,
    D: Dynamics<T, NX, NU> + ?Sized,
{
    let n = substeps.max(1);
    let h = dt / T::of_usize(n);
    let mut state = *x;
    for i in 0..n {
        state = rk4_step(model, &state, u, t + h * T::of_usize(i), h);
    }
    state
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SMatrix;

    /// `dx = -x + u`: the exact solution over `dt` is `u + (x0 - u) e^{-dt}`.
    struct Lag;
    impl Dynamics<f64, 1, 1> for Lag {
        fn drift(&self, x: &SVector<f64, 1>, _t: f64) -> SVector<f64, 1> {
            -x
        }
        fn control_matrix(&self, _x: &SVector<f64, 1>, _t: f64) -> SMatrix<f64, 1, 1> {
            SMatrix::<f64, 1, 1>::new(1.0)
        }
    }

    #[test]
    fn rk4_is_fourth_order_on_a_linear_lag() {
        let x0 = SVector::<f64, 1>::new(2.0);
        let u = SVector::<f64, 1>::new(0.5);
        let exact = 0.5 + 1.5 * (-1.0f64).exp();
        let e1 = (rk4(&Lag, &x0, &u, 0.0, 1.0, 4)[0] - exact).abs();
        let e2 = (rk4(&Lag, &x0, &u, 0.0, 1.0, 8)[0] - exact).abs();
        // Halving the step divides the error by about 2^4 = 16.
        let ratio = e1 / e2;
        assert!((12.0..20.0).contains(&ratio), "ratio {ratio}");
        assert!(e2 < 1e-5);
    }

    #[test]
    fn zero_substeps_means_one() {
        let x0 = SVector::<f64, 1>::new(1.0);
        let u = SVector::<f64, 1>::new(0.0);
        assert_eq!(
            rk4(&Lag, &x0, &u, 0.0, 0.1, 0),
            rk4_step(&Lag, &x0, &u, 0.0, 0.1)
        );
    }
}
