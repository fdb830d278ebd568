//! Rust twins of the GPU models, written from the same equations as the WGSL, generic over the
//! scalar so an `f64` run gives the truth the `f32` runs are measured against.

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics, Real};
use mppi_host_gpu::gpu::models::CartPoleParams;

fn c<T: Real>(v: f32) -> T {
    T::c(f64::from(v))
}

/// The cart-pole of `models::CartPole`.
#[derive(Clone, Copy, Debug)]
pub struct CartPoleRef(pub CartPoleParams);

impl<T: Real> Dynamics<T, 4, 1> for CartPoleRef {
    const ACTUATED_START: usize = 1;
    fn drift(&self, x: &SVector<T, 4>, _t: T) -> SVector<T, 4> {
        let p = &self.0;
        let (pd, th, thd) = (x[1], x[2], x[3]);
        let gain: T = c(p.gain);
        SVector::<T, 4>::new(
            pd,
            -gain * pd,
            thd,
            (gain * pd * th.cos() - c::<T>(p.gravity) * th.sin()) / c(p.length),
        )
    }
    fn control_matrix(&self, x: &SVector<T, 4>, _t: T) -> SMatrix<T, 4, 1> {
        let p = &self.0;
        let gain: T = c(p.gain);
        SMatrix::<T, 4, 1>::new(T::zero(), gain, T::zero(), -gain * x[2].cos() / c(p.length))
    }
}

impl CartPoleRef {
    fn q<T: Real>(&self, x: &SVector<T, 4>) -> T {
        let p = &self.0;
        let up = T::one() + x[2].cos();
        c::<T>(p.w_p) * x[0] * x[0]
            + c::<T>(p.w_theta) * up * up
            + c::<T>(p.w_thetadot) * x[3] * x[3]
            + c::<T>(p.w_pdot) * x[1] * x[1]
    }
}

impl<T: Real> Cost<T, 4> for CartPoleRef {
    fn running(&self, x: &SVector<T, 4>, _step: usize) -> T {
        self.q(x)
    }
    fn terminal(&self, x: &SVector<T, 4>) -> T {
        c::<T>(self.0.w_terminal) * self.q(x)
    }
}
