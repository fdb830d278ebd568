//! The velocity-controlled cart-pole of Sec. VI.A, with its swing-up cost.
//!
//! State `x = (p, theta, p_dot, theta_dot)`, `theta = 0` hanging down, `pi` up; the control is
//! the desired cart velocity `u`, tracked as `p_ddot = 10 (u - p_dot)`. The pole (length
//! `l = 0.25 m`, mass negligible against the cart, Appendix C's `m_p = 0.01 kg` vs `m_c = 1 kg`)
//! follows the cart's acceleration: `theta_ddot = -(p_ddot cos theta + g sin theta) / l`.
//! The model is control affine, `G = (0, 0, 10, -10 cos(theta) / l)`: the directly actuated
//! states are the velocities (`ACTUATED_START = 2`).
//!
//! Cost (Sec. VI.A): `q(x) = p^2 + 500 (1 + cos theta)^2 + theta_dot^2 + p_dot^2`.
//!
//! This is a stand-in until `mppi-sim`'s no_std cart-pole lands; the firmware and the host use
//! this one module, so both simulate the same model. Sine and cosine are the `f32`-only ones of
//! [`fastmath`] (`libm`'s cost thousands of instructions on the M4F).

use mppi_core::nalgebra::{SMatrix, SVector};
use mppi_core::{Cost, Dynamics};

use crate::fastmath;

/// Gravitational acceleration (m/s^2).
pub const G: f32 = 9.81;
/// Pole length (m), Appendix C.
pub const POLE_LENGTH: f32 = 0.25;
/// Velocity-tracking gain of the cart (1/s), Sec. VI.A.
pub const VELOCITY_GAIN: f32 = 10.0;

/// The cart-pole dynamics.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CartPole;

/// The swing-up cost of Sec. VI.A.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SwingUpCost;

impl Dynamics<f32, 4, 1> for CartPole {
    const ACTUATED_START: usize = 2;

    #[inline]
    fn drift(&self, x: &SVector<f32, 4>, _t: f32) -> SVector<f32, 4> {
        let (s, c) = fastmath::sincos(x[1]);
        let p_ddot = -VELOCITY_GAIN * x[2];
        SVector::<f32, 4>::new(x[2], x[3], p_ddot, -(p_ddot * c + G * s) / POLE_LENGTH)
    }

    #[inline]
    fn control_matrix(&self, x: &SVector<f32, 4>, _t: f32) -> SMatrix<f32, 4, 1> {
        let c = fastmath::cos(x[1]);
        SMatrix::<f32, 4, 1>::new(0.0, 0.0, VELOCITY_GAIN, -VELOCITY_GAIN * c / POLE_LENGTH)
    }

    #[inline]
    fn step(&self, x: &SVector<f32, 4>, u: &SVector<f32, 1>, _t: f32, dt: f32) -> SVector<f32, 4> {
        // The same vector field as drift + G u, with one sin/cos.
        let (s, c) = fastmath::sincos(x[1]);
        let p_ddot = VELOCITY_GAIN * (u[0] - x[2]);
        let th_ddot = -(p_ddot * c + G * s) / POLE_LENGTH;
        SVector::<f32, 4>::new(
            x[0] + x[2] * dt,
            x[1] + x[3] * dt,
            x[2] + p_ddot * dt,
            x[3] + th_ddot * dt,
        )
    }
}

impl Cost<f32, 4> for SwingUpCost {
    #[inline]
    fn running(&self, x: &SVector<f32, 4>, _step: usize) -> f32 {
        let up = 1.0 + fastmath::cos(x[1]);
        x[0] * x[0] + 500.0 * up * up + x[3] * x[3] + x[2] * x[2]
    }
}

/// How far the pole is from upright, in `[0, pi]`.
pub fn angle_from_upright(theta: f32) -> f32 {
    let two_pi = 2.0 * core::f32::consts::PI;
    let d = libm::fmodf(theta - core::f32::consts::PI, two_pi);
    let d = if d < 0.0 { d + two_pi } else { d };
    if d > core::f32::consts::PI {
        two_pi - d
    } else {
        d
    }
}
