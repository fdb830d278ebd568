//! The cart-pole of Sec. VI.A and Appendix C, in the two control variants the paper describes
//! (design note, erratum 5).
//!
//! Both use a point mass `m_p` at the tip of a massless pole of length `l`, with the angle
//! `theta` measured from the hanging position: `theta = 0` hangs straight down, `theta = pi`
//! points straight up. The pole tip is at `(x + l sin(theta), -l cos(theta))`, so a positive
//! `theta` swings the tip towards `+x`.
//!
//! | type | paper | state | control | used by |
//! | --- | --- | --- | --- | --- |
//! | [`CartPoleVelocity`] | Sec. VI.A: `p_ddot = 10 (u - p_dot)` | `(p, theta, p_dot, theta_dot)` | desired cart velocity `u` \[m/s\] | the swing-up of Fig. 2 and `mppi-sim cartpole` |
//! | [`CartPoleForce`] | Appendix C: `f_dot = 20 (f_des - f)` | `(x, x_dot, theta, theta_dot, f)` | desired motor force `f_des` \[N\] | available for experiments; no figure of the paper is tied to it |
//!
//! Appendix C's printed `x_ddot` and `theta_ddot` drop the pole length from the centripetal
//! terms (`m_p sin(theta) theta_dot^2` is a force only when multiplied by `l`, which is `0.25`
//! here, not `1`). [`CartPoleForce`] implements the dimensionally consistent equations of the
//! standard derivation (R. Tedrake, *Underactuated Robotics*, ch. 3), which are the printed ones
//! with `l` restored; the energy and momentum conservation tests below fail for the printed form.
//!
//! Sine and cosine go through [`Real::fast_sin_cos`]: `f32`-only in `f32` (a Cortex-M4F's FPU
//! computes it; `libm`'s `f32` functions evaluate in `f64`, thousands of soft-float instructions
//! a call), nalgebra's `sin_cos` in `f64` and for MPC-DDP's dual numbers.

use mppi_core::plant::{Plant, PlantModel};
use mppi_core::{Dynamics, Real};

use super::swing_up::{
    CartPoleForceSwingUp, CartPoleSwingUp, ForceSwingUpParams, ForceSwingUpParamsOf, SwingUpParams,
    SwingUpParamsOf,
};
use nalgebra::{SMatrix, SVector, Vector4, Vector5};

pub use super::GRAVITY;

/// The Sec. VI.A cart-pole: the cart follows a commanded velocity through the first-order law
/// `p_ddot = k_v (u - p_dot)` with `k_v = 10 1/s`, and the pole is driven by that prescribed cart
/// acceleration.
///
/// State `x = (p, theta, p_dot, theta_dot)` in \[m, rad, m/s, rad/s\]; control `u` = desired cart
/// velocity \[m/s\]. With the cart's acceleration prescribed, the pole's equation of motion (the
/// `m_c -> infinity` limit of Appendix C's `theta_ddot` with `x_ddot = f / m_c`) is
///
/// ```text
/// theta_ddot = -(p_ddot cos(theta) + g sin(theta)) / l
///            = (k_v p_dot cos(theta) - g sin(theta)) / l  -  (k_v cos(theta) / l) u
/// ```
///
/// so `f = (p_dot, theta_dot, -k_v p_dot, (k_v p_dot cos(theta) - g sin(theta)) / l)` and
/// `G = (0, 0, k_v, -k_v cos(theta) / l)^T`. Both velocities are directly actuated:
/// `x^(c) = (p_dot, theta_dot)` (Eq. 2), [`ACTUATED_START`](Dynamics::ACTUATED_START) `= 2`.
/// The pole length and gravity default to Appendix C's `l = 0.25 m`, `g = 9.81 m/s^2` (Sec. VI.A
/// gives none).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartPoleVelocity<T> {
    /// Velocity-tracking gain `k_v` \[1/s\] (Sec. VI.A: 10).
    pub velocity_gain: T,
    /// Pole length `l` \[m\] (Appendix C: 0.25).
    pub pole_length: T,
    /// Gravitational acceleration `g` \[m/s^2\].
    pub gravity: T,
}

impl<T: Real> Default for CartPoleVelocity<T> {
    /// [`SwingUpParams`]'s defaults, their one source.
    fn default() -> Self {
        let p = SwingUpParams::default();
        Self {
            velocity_gain: T::c(p.velocity_gain),
            pole_length: T::c(p.pole_length),
            gravity: T::c(p.gravity),
        }
    }
}

impl<T: Real> CartPoleVelocity<T> {
    /// The swing-up's initial state: cart at the origin, pole hanging at rest (Appendix C).
    pub fn hanging() -> Vector4<T> {
        Vector4::zeros()
    }

    /// Specific mechanical energy of the pole in a frame moving with the cart,
    /// `E = l^2 theta_dot^2 / 2 - g l cos(theta)` \[J/kg\]. Conserved while the cart moves at a
    /// constant velocity (`u = p_dot`, so `p_ddot = 0` and the cart frame is inertial).
    pub fn pole_energy(&self, x: &Vector4<T>) -> T {
        let l = self.pole_length;
        T::c(0.5) * l * l * x.w * x.w - self.gravity * l * x.y.fast_sin_cos().1
    }
}

impl<T: Real> CartPoleVelocity<T> {
    /// The swing-up plant's parameters with this model's constants, in `T` (no `f64` round
    /// trip: the firmware's `f32` has no double-precision hardware). The cost weights are zero:
    /// the dynamics do not read them.
    #[inline(always)]
    fn lifted(&self) -> SwingUpParamsOf<T> {
        SwingUpParamsOf {
            velocity_gain: self.velocity_gain,
            pole_length: self.pole_length,
            gravity: self.gravity,
            w_position: T::zero(),
            w_angle: T::zero(),
            w_velocity: T::zero(),
            w_angular_velocity: T::zero(),
            w_terminal: T::zero(),
        }
    }
}

#[inline(always)]
fn column<T: Real>(x: &SVector<T, 4>) -> [T; 4] {
    let [c] = x.data.0;
    c
}

/// The swing-up plant's dynamics ([`CartPoleSwingUp`]), evaluated on `T`.
impl<T: Real> Dynamics<T, 4, 1> for CartPoleVelocity<T> {
    const ACTUATED_START: usize = 2;

    fn drift(&self, x: &SVector<T, 4>, t: T) -> SVector<T, 4> {
        let f = CartPoleSwingUp::vector_field(&self.lifted(), &column(x), &[T::zero()], t);
        SVector::from(f)
    }

    /// `PlantModel`'s `G` (the field's response to a unit control). Not on the rollout's path,
    /// so the parameters may go through the plant's `f64` struct.
    fn control_matrix(&self, x: &SVector<T, 4>, t: T) -> SMatrix<T, 4, 1> {
        let plant = PlantModel(CartPoleSwingUp(SwingUpParams {
            velocity_gain: self.velocity_gain.to_f64(),
            pole_length: self.pole_length.to_f64(),
            gravity: self.gravity.to_f64(),
            ..SwingUpParams::default()
        }));
        plant.control_matrix(x, t)
    }

    #[inline]
    fn vector_field(&self, x: &SVector<T, 4>, u: &SVector<T, 1>, t: T) -> SVector<T, 4> {
        let [u] = u.data.0;
        SVector::from(CartPoleSwingUp::vector_field(
            &self.lifted(),
            &column(x),
            &u,
            t,
        ))
    }

    /// The Euler step with one sine and cosine: the rollout's inner loop.
    #[inline]
    fn step(&self, x: &SVector<T, 4>, u: &SVector<T, 1>, t: T, dt: T) -> SVector<T, 4> {
        let [u] = u.data.0;
        SVector::from(CartPoleSwingUp::step(&self.lifted(), &column(x), &u, t, dt))
    }
}

/// The Appendix C cart-pole with a first-order force motor.
///
/// State `x = (x, x_dot, theta, theta_dot, f)` in \[m, m/s, rad, rad/s, N\]; control
/// `f_des` = desired motor force \[N\]. With `D = m_c + m_p sin^2(theta)`:
///
/// ```text
/// x_ddot     = ( f + m_p sin(theta) (l theta_dot^2 + g cos(theta)) ) / D
/// theta_ddot = ( -f cos(theta) - m_p l theta_dot^2 cos(theta) sin(theta)
///                - (m_c + m_p) g sin(theta) ) / (l D)
/// f_dot      = k_f (f_des - f),   k_f = 20 1/s
/// ```
///
/// (the printed equations with the pole length restored in the centripetal terms, see the
/// module docs). Only the motor force is directly actuated: `G = (0, 0, 0, 0, k_f)^T`,
/// `x^(c) = (f)`, [`ACTUATED_START`](Dynamics::ACTUATED_START) `= 4`. Defaults are Appendix C's
/// `m_c = 1 kg`, `m_p = 0.01 kg`, `l = 0.25 m`, `g = 9.81 m/s^2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartPoleForce<T> {
    /// Cart mass `m_c` \[kg\].
    pub cart_mass: T,
    /// Pole (tip) mass `m_p` \[kg\].
    pub pole_mass: T,
    /// Pole length `l` \[m\].
    pub pole_length: T,
    /// Gravitational acceleration `g` \[m/s^2\].
    pub gravity: T,
    /// Motor bandwidth `k_f` \[1/s\] (Appendix C: 20).
    pub motor_gain: T,
}

impl<T: Real> Default for CartPoleForce<T> {
    /// [`ForceSwingUpParams`]'s defaults, their one source.
    fn default() -> Self {
        let p = ForceSwingUpParams::default();
        Self {
            cart_mass: T::c(p.cart_mass),
            pole_mass: T::c(p.pole_mass),
            pole_length: T::c(p.pole_length),
            gravity: T::c(p.gravity),
            motor_gain: T::c(p.motor_gain),
        }
    }
}

impl<T: Real> CartPoleForce<T> {
    /// Total mechanical energy of cart and pole \[J\] (zero of potential at the pivot):
    /// `(m_c + m_p) x_dot^2 / 2 + m_p l x_dot theta_dot cos(theta) + m_p l^2 theta_dot^2 / 2
    ///  - m_p g l cos(theta)`. Conserved when the motor force is zero.
    pub fn energy(&self, s: &Vector5<T>) -> T {
        let (x_dot, theta, theta_dot) = (s[1], s[2], s[3]);
        let (mc, mp, l) = (self.cart_mass, self.pole_mass, self.pole_length);
        let half = T::c(0.5);
        half * (mc + mp) * x_dot * x_dot
            + mp * l * x_dot * theta_dot * theta.fast_sin_cos().1
            + half * mp * l * l * theta_dot * theta_dot
            - mp * self.gravity * l * theta.fast_sin_cos().1
    }

    /// Horizontal momentum of cart and pole \[kg m/s\]:
    /// `(m_c + m_p) x_dot + m_p l theta_dot cos(theta)`. Conserved when the motor force is zero.
    pub fn momentum(&self, s: &Vector5<T>) -> T {
        (self.cart_mass + self.pole_mass) * s[1]
            + self.pole_mass * self.pole_length * s[3] * s[2].fast_sin_cos().1
    }
}

impl<T: Real> Dynamics<T, 5, 1> for CartPoleForce<T> {
    const ACTUATED_START: usize = 4;

    /// The force swing-up plant's field ([`CartPoleForceSwingUp`]) at `f_des = 0`.
    fn drift(&self, s: &SVector<T, 5>, t: T) -> SVector<T, 5> {
        let p = ForceSwingUpParamsOf {
            cart_mass: self.cart_mass,
            pole_mass: self.pole_mass,
            pole_length: self.pole_length,
            gravity: self.gravity,
            motor_gain: self.motor_gain,
            w_angle: T::zero(),
        };
        let [x] = s.data.0;
        SVector::from(CartPoleForceSwingUp::vector_field(&p, &x, &[T::zero()], t))
    }

    /// The motor lag `f_dot = k_f (f_des - f)`: `G = k_f e_5`.
    fn control_matrix(&self, _s: &SVector<T, 5>, _t: T) -> SMatrix<T, 5, 1> {
        SMatrix::<T, 5, 1>::new(T::zero(), T::zero(), T::zero(), T::zero(), self.motor_gain)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4;
    use core::f64::consts::PI;

    #[test]
    fn velocity_variant_hanging_and_inverted_are_equilibria() {
        let m = CartPoleVelocity::<f64>::default();
        for theta in [0.0, PI] {
            let x = Vector4::new(0.7, theta, 0.0, 0.0);
            let dx = m.vector_field(&x, &SVector::<f64, 1>::new(0.0), 0.0);
            assert!(dx.norm() < 1e-12, "theta {theta}: {dx}");
        }
    }

    #[test]
    fn velocity_variant_cart_tracks_the_commanded_velocity() {
        let m = CartPoleVelocity::<f64>::default();
        let x = rk4(
            &m,
            &Vector4::zeros(),
            &SVector::<f64, 1>::new(1.0),
            0.0,
            1.0,
            100,
        );
        // p_dot = 1 - e^{-10 t}.
        assert!((x.z - (1.0 - (-10.0f64).exp())).abs() < 1e-8);
        assert!((x.x - (1.0 - (1.0 - (-10.0f64).exp()) / 10.0)).abs() < 1e-8);
    }

    #[test]
    fn velocity_variant_accelerating_right_swings_the_hanging_pole_left() {
        let m = CartPoleVelocity::<f64>::default();
        let dx = m.vector_field(&Vector4::zeros(), &SVector::<f64, 1>::new(1.0), 0.0);
        // p_ddot = 10, theta_ddot = -p_ddot / l = -40.
        assert!((dx.z - 10.0).abs() < 1e-12);
        assert!((dx.w + 40.0).abs() < 1e-12);
    }

    #[test]
    fn velocity_variant_conserves_pole_energy_at_constant_cart_velocity() {
        let m = CartPoleVelocity::<f64>::default();
        let x0 = Vector4::new(0.0, 2.0, 1.5, 3.0);
        let u = SVector::<f64, 1>::new(1.5);
        let e0 = m.pole_energy(&x0);
        let mut x = x0;
        for i in 0..500 {
            x = rk4(&m, &x, &u, f64::from(i) * 0.01, 0.01, 4);
        }
        assert!((m.pole_energy(&x) - e0).abs() < 1e-7 * e0.abs().max(1.0));
        assert!((x.z - 1.5).abs() < 1e-12);
        // The pole did move: this is not a trivial equilibrium.
        assert!((x.y - x0.y).abs() > 0.1);
    }

    #[test]
    fn velocity_variant_small_oscillation_period_is_2pi_sqrt_l_over_g() {
        let m = CartPoleVelocity::<f64>::default();
        let u = SVector::<f64, 1>::new(0.0);
        let period = 2.0 * PI * (0.25f64 / GRAVITY).sqrt();
        let steps = 1000;
        let mut x = Vector4::new(0.0, 1e-3, 0.0, 0.0);
        for i in 0..steps {
            let dt = period / f64::from(steps);
            x = rk4(&m, &x, &u, f64::from(i) * dt, dt, 1);
        }
        assert!((x.y - 1e-3).abs() < 1e-8, "theta after one period {}", x.y);
    }

    #[test]
    fn force_variant_hanging_and_inverted_are_equilibria() {
        let m = CartPoleForce::<f64>::default();
        for theta in [0.0, PI] {
            let s = Vector5::new(-0.3, 0.0, theta, 0.0, 0.0);
            let dx = m.vector_field(&s, &SVector::<f64, 1>::new(0.0), 0.0);
            assert!(dx.norm() < 1e-12, "theta {theta}: {dx}");
        }
    }

    #[test]
    fn force_variant_conserves_energy_and_momentum_without_force() {
        let m = CartPoleForce::<f64>::default();
        let s0 = Vector5::new(0.0, 0.4, 2.5, -6.0, 0.0);
        let u = SVector::<f64, 1>::new(0.0);
        let (e0, p0) = (m.energy(&s0), m.momentum(&s0));
        let mut s = s0;
        for i in 0..1000 {
            s = rk4(&m, &s, &u, f64::from(i) * 0.002, 0.002, 2);
        }
        assert!(
            (m.energy(&s) - e0).abs() < 1e-9,
            "energy drift {}",
            m.energy(&s) - e0
        );
        assert!((m.momentum(&s) - p0).abs() < 1e-9);
        assert!((s[2] - s0[2]).abs() > 0.1);
    }

    #[test]
    fn force_variant_heavy_cart_matches_the_velocity_variant_pole_law() {
        // With m_p -> 0 the cart acceleration is f / m_c and theta_ddot = -(x_ddot cos + g sin)/l,
        // the law the Sec. VI.A variant uses.
        let m = CartPoleForce::<f64> {
            pole_mass: 1e-9,
            ..CartPoleForce::default()
        };
        let s = Vector5::new(0.0, 0.0, 0.8, 0.0, 2.0);
        let dx = m.drift(&s, 0.0);
        let expected = -(dx[1] * 0.8f64.cos() + GRAVITY * 0.8f64.sin()) / 0.25;
        assert!((dx[1] - 2.0).abs() < 1e-6);
        assert!((dx[3] - expected).abs() < 1e-6);
    }

    #[test]
    fn force_variant_motor_is_a_first_order_lag() {
        let m = CartPoleForce::<f64>::default();
        let s = Vector5::new(0.0, 0.0, 0.0, 0.0, 1.0);
        let dx = m.vector_field(&s, &SVector::<f64, 1>::new(3.0), 0.0);
        assert!((dx[4] - 20.0 * (3.0 - 1.0)).abs() < 1e-12);
    }

    #[test]
    fn g_rows_above_actuated_start_are_zero() {
        let v = CartPoleVelocity::<f64>::default();
        let g = v.control_matrix(&Vector4::new(0.1, 0.2, 0.3, 0.4), 0.0);
        for r in 0..<CartPoleVelocity<f64> as Dynamics<f64, 4, 1>>::ACTUATED_START {
            assert_eq!(g[r], 0.0);
        }
        let f = CartPoleForce::<f64>::default();
        let g = f.control_matrix(&Vector5::zeros(), 0.0);
        for r in 0..<CartPoleForce<f64> as Dynamics<f64, 5, 1>>::ACTUATED_START {
            assert_eq!(g[r], 0.0);
        }
        assert!(g[4] != 0.0);
    }

    #[test]
    fn euler_step_is_affine_in_the_control() {
        let v = CartPoleVelocity::<f64>::default();
        let x = Vector4::new(0.1, 2.0, -0.3, 1.0);
        let (u1, u2) = (SVector::<f64, 1>::new(0.7), SVector::<f64, 1>::new(-1.9));
        let z = SVector::<f64, 1>::zeros();
        let lhs = v.step(&x, &(u1 + u2), 0.0, 0.02);
        let rhs =
            v.step(&x, &u1, 0.0, 0.02) + v.step(&x, &u2, 0.0, 0.02) - v.step(&x, &z, 0.0, 0.02);
        assert!((lhs - rhs).norm() < 1e-12);
    }

    #[test]
    fn direct_step_and_field_equal_the_generic_f_plus_g_u() {
        let v = CartPoleVelocity::<f64>::default();
        for (x, u) in [
            (Vector4::new(0.1, 2.0, -0.3, 1.0), 0.7),
            (Vector4::new(-1.0, -7.5, 4.0, -20.0), -9.0),
        ] {
            let u = SVector::<f64, 1>::new(u);
            let generic = v.drift(&x, 0.0) + v.control_matrix(&x, 0.0) * u;
            assert!((v.vector_field(&x, &u, 0.0) - generic).norm() < 1e-12 * generic.norm());
            let euler = x + generic * 0.02;
            assert!((v.step(&x, &u, 0.0, 0.02) - euler).norm() < 1e-12 * euler.norm());
        }
    }

    #[test]
    fn f32_agrees_with_f64() {
        let x64 = Vector4::new(0.1, 2.0, -0.3, 1.0);
        let x32 = x64.map(|v| v as f32);
        let d64 = CartPoleVelocity::<f64>::default().vector_field(
            &x64,
            &SVector::<f64, 1>::new(0.5),
            0.0,
        );
        let d32 = CartPoleVelocity::<f32>::default().vector_field(
            &x32,
            &SVector::<f32, 1>::new(0.5),
            0.0,
        );
        for i in 0..4 {
            assert!((f64::from(d32[i]) - d64[i]).abs() < 1e-5 * d64[i].abs().max(1.0));
        }
        let s64 = Vector5::new(0.1, -0.2, 2.0, 1.0, 0.4);
        let s32 = s64.map(|v| v as f32);
        let e64 = CartPoleForce::<f64>::default().drift(&s64, 0.0);
        let e32 = CartPoleForce::<f32>::default().drift(&s32, 0.0);
        for i in 0..5 {
            assert!((f64::from(e32[i]) - e64[i]).abs() < 1e-5 * e64[i].abs().max(1.0));
        }
    }
}
