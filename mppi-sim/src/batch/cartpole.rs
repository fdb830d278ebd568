//! The cart-pole of Appendix C (motor-force input) with the swing-up cost of Sec. VI.A, in
//! scalar form and in lanes.
//!
//! State `(x, x_dot, theta, theta_dot, f)`, control `f_des`; `theta = 0` hangs down:
//!
//! ```text
//! x_ddot     = (f + m_p s (l theta_dot^2 + g c)) / (m_c + m_p s^2)
//! theta_ddot = (-f c - m_p l theta_dot^2 c s - (m_c + m_p) g s) / (l (m_c + m_p s^2))
//! f_dot      = 20 (f_des - f)
//! q(x)       = x^2 + 500 (1 + cos theta)^2 + theta_dot^2 + x_dot^2
//! ```
//!
//! The printed Appendix C drops the pole length `l` from the `theta_dot^2` terms; the
//! equations above are the standard cart-pole (Tedrake, *Underactuated Robotics*, ch. 3) that it
//! abbreviates, and reduce to it at `l = 1`.

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics, MppiParams, Real};
use mppi_host_gpu::cpu::{BatchModel, lanes};

/// The cart-pole of Appendix C with the swing-up cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartPole {
    /// Cart mass `m_c` (kg).
    pub cart_mass: f32,
    /// Pole mass `m_p` (kg).
    pub pole_mass: f32,
    /// Pole length `l` (m).
    pub length: f32,
    /// Gravity `g` (m/s^2).
    pub gravity: f32,
    /// Motor bandwidth (1/s) of `f_dot = k (f_des - f)`.
    pub motor_rate: f32,
}

impl Default for CartPole {
    /// Appendix C's constants.
    fn default() -> Self {
        Self {
            cart_mass: 1.0,
            pole_mass: 0.01,
            length: 0.25,
            gravity: 9.81,
            motor_rate: 20.0,
        }
    }
}

impl CartPole {
    /// The benchmark's controller parameters: `dt = 0.02`, the paper's `lambda = 1e-4` and
    /// `1/sqrt(rho) = 0.01` (so `R = 1`), exploration `nu = 1000`, `K` rollouts.
    pub fn benchmark_params(rollouts: usize) -> MppiParams<f32, 1> {
        let mut p = MppiParams::isotropic(1e-4, 1000.0, 0.02, rollouts, 0.01);
        p.seed = 1;
        p
    }
}

impl<T: Real> Dynamics<T, 5, 1> for CartPole {
    const ACTUATED_START: usize = 4;
    fn drift(&self, x: &SVector<T, 5>, _t: T) -> SVector<T, 5> {
        let (mc, mp, l, g) = (
            T::c(self.cart_mass.into()),
            T::c(self.pole_mass.into()),
            T::c(self.length.into()),
            T::c(self.gravity.into()),
        );
        let (s, c) = (x[2].sin(), x[2].cos());
        let (td, f) = (x[3], x[4]);
        let den = mc + mp * s * s;
        let xdd = (f + mp * s * (l * td * td + g * c)) / den;
        let tdd = (-f * c - mp * l * td * td * c * s - (mc + mp) * g * s) / (l * den);
        SVector::<T, 5>::new(x[1], xdd, td, tdd, -T::c(self.motor_rate.into()) * f)
    }
    fn control_matrix(&self, _x: &SVector<T, 5>, _t: T) -> SMatrix<T, 5, 1> {
        let mut g = SMatrix::<T, 5, 1>::zeros();
        g[4] = T::c(self.motor_rate.into());
        g
    }
}

impl<T: Real> Cost<T, 5> for CartPole {
    fn running(&self, x: &SVector<T, 5>, _step: usize) -> T {
        let up = T::one() + x[2].cos();
        x[0] * x[0] + T::c(500.0) * up * up + x[3] * x[3] + x[1] * x[1]
    }
}

impl<const L: usize> BatchModel<5, 1, L> for CartPole {
    #[inline(always)]
    fn step(&self, x: &mut [[f32; L]; 5], v: &[[f32; L]; 1], _t: f32, dt: f32) {
        let (mc, mp, l, g, k) = (
            self.cart_mass,
            self.pole_mass,
            self.length,
            self.gravity,
            self.motor_rate,
        );
        let inv_l = 1.0 / l;
        let [p, pd, th, thd, f] = x;
        for i in 0..L {
            let (s, c) = lanes::sin_cos(th[i]);
            let (td, fi) = (thd[i], f[i]);
            // One division instead of two.
            let inv = 1.0 / (mc + mp * s * s);
            let xdd = (fi + mp * s * (l * td * td + g * c)) * inv;
            let tdd = (-fi * c - mp * l * td * td * c * s - (mc + mp) * g * s) * (inv * inv_l);
            p[i] += pd[i] * dt;
            pd[i] += xdd * dt;
            th[i] += td * dt;
            thd[i] += tdd * dt;
            f[i] += (-k * fi + k * v[0][i]) * dt;
        }
    }

    #[inline(always)]
    fn running(&self, x: &[[f32; L]; 5], _step: usize) -> [f32; L] {
        let mut q = [0.0; L];
        for (i, q) in q.iter_mut().enumerate() {
            let up = 1.0 + lanes::cos(x[2][i]);
            *q = x[0][i] * x[0][i] + 500.0 * up * up + x[3][i] * x[3][i] + x[1][i] * x[1][i];
        }
        q
    }
}
