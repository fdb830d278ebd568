//! The cart-pole swing-up cost of Sec. VI.A.

use mppi_core::{Cost, Real};

use crate::models::swing_up::{CartPoleSwingUp, SwingUpParams, SwingUpParamsOf};
use nalgebra::SVector;

/// `q(x) = p^2 + 500 (1 + cos(theta))^2 + theta_dot^2 + p_dot^2` (Sec. VI.A), per unit time.
///
/// With `theta = 0` hanging, the pole term is `500 * 4 = 2000` at the start and zero upright:
/// the "cost around 2000" the paper reports for a controller that never swings up. No terminal
/// cost. Implemented for both cart-pole layouts:
/// [`CartPoleVelocity`](crate::models::cartpole::CartPoleVelocity) `(p, theta, p_dot, theta_dot)`
/// and [`CartPoleForce`](crate::models::cartpole::CartPoleForce)
/// `(x, x_dot, theta, theta_dot, f)` (the motor force is not penalised).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartPoleCost<T> {
    /// Weight on `p^2` (1).
    pub position: T,
    /// Weight on `(1 + cos(theta))^2` (500).
    pub angle: T,
    /// Weight on `p_dot^2` (1).
    pub velocity: T,
    /// Weight on `theta_dot^2` (1).
    pub angular_velocity: T,
}

impl<T: Real> Default for CartPoleCost<T> {
    /// [`SwingUpParams`]'s weights, their one source.
    fn default() -> Self {
        let p = SwingUpParams::default();
        Self {
            position: T::c(p.w_position),
            angle: T::c(p.w_angle),
            velocity: T::c(p.w_velocity),
            angular_velocity: T::c(p.w_angular_velocity),
        }
    }
}

impl<T: Real> CartPoleCost<T> {
    /// `q` from the four physical quantities: the swing-up plant's
    /// ([`CartPoleSwingUp::q`]) with these weights.
    #[inline]
    pub fn q(&self, p: T, theta: T, p_dot: T, theta_dot: T) -> T {
        // In `T` (no `f64` round trip on the firmware); the model constants are not read.
        let w = SwingUpParamsOf {
            velocity_gain: T::zero(),
            pole_length: T::zero(),
            gravity: T::zero(),
            w_position: self.position,
            w_angle: self.angle,
            w_velocity: self.velocity,
            w_angular_velocity: self.angular_velocity,
            w_terminal: T::zero(),
        };
        CartPoleSwingUp::q(&w, &[p, theta, p_dot, theta_dot])
    }
}

impl<T: Real> Cost<T, 4> for CartPoleCost<T> {
    /// State `(p, theta, p_dot, theta_dot)`.
    fn running(&self, x: &SVector<T, 4>, _step: usize) -> T {
        self.q(x.x, x.y, x.z, x.w)
    }
}

impl<T: Real> Cost<T, 5> for CartPoleCost<T> {
    /// State `(x, x_dot, theta, theta_dot, f)`.
    fn running(&self, x: &SVector<T, 5>, _step: usize) -> T {
        self.q(x[0], x[2], x[1], x[3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;
    use nalgebra::{Vector4, Vector5};

    #[test]
    fn hand_computed_values() {
        let c = CartPoleCost::<f64>::default();
        assert!((c.running(&Vector4::new(0.0, 0.0, 0.0, 0.0), 0) - 2000.0).abs() < 1e-12);
        assert!(c.running(&Vector4::new(0.0, PI, 0.0, 0.0), 0).abs() < 1e-12);
        // p = 1, theta = pi/2, p_dot = 2, theta_dot = 3: 1 + 500 + 9 + 4.
        assert!((c.running(&Vector4::new(1.0, PI / 2.0, 2.0, 3.0), 7) - 514.0).abs() < 1e-9);
        // The 5-state layout reorders (x, x_dot, theta, theta_dot, f); f is free.
        assert!((c.running(&Vector5::new(1.0, 2.0, PI / 2.0, 3.0, 40.0), 0) - 514.0).abs() < 1e-9);
        assert_eq!(c.terminal(&Vector4::new(1.0, 0.0, 0.0, 0.0)), 0.0);
        assert!(!Cost::<f64, 4>::terminated(&c, &Vector4::zeros()));
    }
}
