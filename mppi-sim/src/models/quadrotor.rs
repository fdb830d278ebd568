//! The quadrotor of Sec. VI.C and Appendix E (the model of the paper's Ref. 33, Michael et al.,
//! "The GRASP multiple micro-UAV testbed", with Z-X-Y Euler angles).
//!
//! State (16): `x = (r, r_dot, Phi, omega, Omega)`:
//!
//! | indices | symbol | meaning | unit |
//! | --- | --- | --- | --- |
//! | 0..3 | `r = (p_x, p_y, p_z)` | position in the world frame, `z` up | m |
//! | 3..6 | `r_dot` | world-frame velocity | m/s |
//! | 6..9 | `Phi = (phi, theta, psi)` | roll, pitch, yaw (Z-X-Y: `R = R_z(psi) R_x(phi) R_y(theta)`) | rad |
//! | 9..12 | `omega = (p, q, r)` | body angular rates | rad/s |
//! | 12..16 | `Omega = (w_1, .., w_4)` | rotor speeds | rpm |
//!
//! Control (4): desired rotor speeds `Omega_des = u + Omega_0` \[rpm\], where the offset
//! `Omega_0` ([`Quadrotor::control_offset`]) is 0 by default, i.e. the paper's controls. Only the
//! rotors are directly actuated: `Omega_dot = k_m (Omega_des - Omega)`, so `G = [0; k_m I_4]`,
//! `x^(c) = Omega`, [`ACTUATED_START`](Dynamics::ACTUATED_START) `= 12`.
//!
//! The offset exists because MPPI's control cost `u^T R u / 2` (Sec. III.C, `R = lambda
//! Sigma_u^{-1}`) pulls `u` towards zero: with raw rotor speeds (about 3168 rpm at hover) the
//! term `u^T R du` penalises every perturbation that speeds a rotor up. The simulator's
//! quadrotor scenarios and comparisons set `Omega_0 = hover_rpm()`
//! ([`Quadrotor::hover_relative`]), so the penalty is on the deviation from hover; the dynamics
//! are the same (the offset moves `k_m Omega_0` into the drift).
//!
//! ```text
//! Phi_dot   = W(Phi)^{-1} omega,   W = [[c(th), 0, -c(ph) s(th)], [0, 1, s(ph)], [s(th), 0, c(ph) c(th)]]
//! r_ddot    = (0, 0, -g) + R(Phi) (0, 0, sum F_i / m)
//! omega_dot = I^{-1} ( (L (F_2 - F_4), L (F_3 - F_1), M_1 - M_2 + M_3 - M_4) - omega x I omega )
//! F_i = k_F w_i^2,  M_i = k_M w_i^2
//! ```
//!
//! The rotor constants are per rpm^2 (design note, erratum 6): with `m = 0.25 kg` the hover
//! speed is `sqrt(m g / (4 k_F)) = 3168 rpm` ([`Quadrotor::hover_rpm`]). `W` is singular at
//! `phi = +-pi/2`; the inverse divides by `cos(phi)` floored in magnitude at `1e-6`.

use mppi_core::{Dynamics, Real};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::forest_flight::ForestFlightParams;

/// Number of states of one quadrotor.
pub const QUAD_NX: usize = 16;
/// Number of controls of one quadrotor.
pub const QUAD_NU: usize = 4;

/// The Appendix E quadrotor; [`Default`] gives the paper's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quadrotor<T> {
    /// Mass `m` \[kg\] (0.25).
    pub mass: T,
    /// Arm length `L` \[m\] (0.1).
    pub arm_length: T,
    /// Principal moments of inertia `(I_xx, I_yy, I_zz)` \[kg m^2\] (2.5e-4, 2.5e-4, 1.2e-3).
    pub inertia: Vector3<T>,
    /// Motor constant `k_m` \[1/s\] (20).
    pub motor_gain: T,
    /// Thrust constant `k_F` \[N/rpm^2\] (6.11e-8).
    pub thrust_constant: T,
    /// Rotor drag-moment constant `k_M` \[N m/rpm^2\] (1.5e-9).
    pub moment_constant: T,
    /// Gravitational acceleration \[m/s^2\].
    pub gravity: T,
    /// Control offset `Omega_0` \[rpm\]: the commanded speed is `u + Omega_0` (default 0).
    pub control_offset: T,
}

impl<T: Real> Default for Quadrotor<T> {
    /// The paper's values, from [`ForestFlightParams`]' defaults.
    fn default() -> Self {
        let p = ForestFlightParams::default();
        Self {
            mass: T::c(p.mass),
            arm_length: T::c(p.arm_length),
            inertia: Vector3::new(T::c(p.ixx), T::c(p.iyy), T::c(p.izz)),
            motor_gain: T::c(p.motor_gain),
            thrust_constant: T::c(p.thrust_constant),
            moment_constant: T::c(p.moment_constant),
            gravity: T::c(p.gravity),
            control_offset: T::c(p.control_offset),
        }
    }
}

/// The body-to-world rotation `R(Phi)` of Appendix E for Z-X-Y Euler angles
/// `Phi = (phi, theta, psi)`: `R = R_z(psi) R_x(phi) R_y(theta)`.
pub fn rotation<T: Real>(phi: T, theta: T, psi: T) -> Matrix3<T> {
    let (sf, cf) = (phi.sin(), phi.cos());
    let (st, ct) = (theta.sin(), theta.cos());
    let (sp, cp) = (psi.sin(), psi.cos());
    Matrix3::new(
        cp * ct - sf * sp * st,
        -cf * sp,
        cp * st + ct * sf * sp,
        ct * sp + cp * sf * st,
        cf * cp,
        sp * st - cp * ct * sf,
        -cf * st,
        sf,
        cf * ct,
    )
}

/// Euler-angle rates `Phi_dot = W(Phi)^{-1} omega` for body rates `omega = (p, q, r)`
/// (Appendix E), in closed form:
/// `phi_dot = c(th) p + s(th) r`, `psi_dot = (c(th) r - s(th) p) / c(ph)`,
/// `theta_dot = q - s(ph) psi_dot`. `cos(phi)` is floored in magnitude at `1e-6`.
pub fn euler_rates<T: Real>(phi: T, theta: T, omega: &Vector3<T>) -> Vector3<T> {
    let (st, ct) = (theta.sin(), theta.cos());
    let floor = T::c(1e-6);
    let cf = phi.cos();
    let cf = if cf.abs() < floor {
        if cf < T::zero() { -floor } else { floor }
    } else {
        cf
    };
    let phi_dot = ct * omega.x + st * omega.z;
    let psi_dot = (ct * omega.z - st * omega.x) / cf;
    let theta_dot = omega.y - phi.sin() * psi_dot;
    Vector3::new(phi_dot, theta_dot, psi_dot)
}

impl<T: Real> Quadrotor<T> {
    /// Rotor speed at which the four rotors together carry the weight, `sqrt(m g / (4 k_F))`
    /// \[rpm\] (about 3168 rpm with the paper's values).
    pub fn hover_rpm(&self) -> T {
        (self.mass * self.gravity / (T::c(4.0) * self.thrust_constant)).sqrt()
    }

    /// The hover state at position `(x, y, z)`: at rest, level, yaw zero, rotors at
    /// [`hover_rpm`](Self::hover_rpm).
    pub fn hover_state(&self, x: T, y: T, z: T) -> SVector<T, QUAD_NX> {
        let mut s = SVector::<T, QUAD_NX>::zeros();
        s[0] = x;
        s[1] = y;
        s[2] = z;
        let w = self.hover_rpm();
        for i in 12..16 {
            s[i] = w;
        }
        s
    }

    /// The same model with controls measured from hover: `control_offset = hover_rpm()`.
    pub fn hover_relative(self) -> Self {
        Self {
            control_offset: self.hover_rpm(),
            ..self
        }
    }

    /// The control that holds the rotors at hover speed, `hover_rpm() - control_offset`.
    pub fn hover_control(&self) -> SVector<T, QUAD_NU> {
        SVector::<T, QUAD_NU>::repeat(self.hover_rpm() - self.control_offset)
    }

    /// Rotational kinetic energy `omega^T I omega / 2` \[J\] of state `x` (conserved when the
    /// rotor moments cancel).
    pub fn rotational_energy(&self, x: &SVector<T, QUAD_NX>) -> T {
        let w = Vector3::new(x[9], x[10], x[11]);
        T::c(0.5) * w.dot(&self.inertia.component_mul(&w))
    }
}

impl<T: Real> Quadrotor<T> {
    /// The vector field with every rotor commanded to stop (`Omega_des = 0`): the rigid body
    /// and the rotors' spin-down `k_m (0 - Omega)`. The commanded speeds enter through
    /// [`control_effect`](Dynamics::control_effect) of `u + Omega_0`.
    fn unforced(&self, x: &SVector<T, QUAD_NX>) -> SVector<T, QUAD_NX> {
        let (phi, theta, psi) = (x[6], x[7], x[8]);
        let omega = Vector3::new(x[9], x[10], x[11]);
        let w = [x[12], x[13], x[14], x[15]];
        let thrust = w.map(|wi| self.thrust_constant * wi * wi);
        let drag = w.map(|wi| self.moment_constant * wi * wi);
        let total = (thrust[0] + thrust[1] + thrust[2] + thrust[3]) / self.mass;

        let rot = rotation(phi, theta, psi);
        let accel = rot.column(2) * total - Vector3::new(T::zero(), T::zero(), self.gravity);
        let euler_dot = euler_rates(phi, theta, &omega);
        let torque = Vector3::new(
            self.arm_length * (thrust[1] - thrust[3]),
            self.arm_length * (thrust[2] - thrust[0]),
            drag[0] - drag[1] + drag[2] - drag[3],
        );
        let i_omega = self.inertia.component_mul(&omega);
        let omega_dot = (torque - omega.cross(&i_omega)).component_div(&self.inertia);

        let mut dx = SVector::<T, QUAD_NX>::zeros();
        dx[0] = x[3];
        dx[1] = x[4];
        dx[2] = x[5];
        dx[3] = accel.x;
        dx[4] = accel.y;
        dx[5] = accel.z;
        dx[6] = euler_dot.x;
        dx[7] = euler_dot.y;
        dx[8] = euler_dot.z;
        dx[9] = omega_dot.x;
        dx[10] = omega_dot.y;
        dx[11] = omega_dot.z;
        for i in 0..4 {
            dx[12 + i] = self.motor_gain * (T::zero() - x[12 + i]);
        }
        dx
    }
}

impl<T: Real> Dynamics<T, QUAD_NX, QUAD_NU> for Quadrotor<T> {
    const ACTUATED_START: usize = 12;

    fn drift(&self, x: &SVector<T, QUAD_NX>, t: T) -> SVector<T, QUAD_NX> {
        self.vector_field(x, &SVector::zeros(), t)
    }

    /// `unforced(x) + G (u + Omega_0)`: the offset is added to the command before it reaches
    /// the rotors, so a model with an offset computes, bit for bit, what the offset-free model
    /// computes at the shifted command.
    fn vector_field(
        &self,
        x: &SVector<T, QUAD_NX>,
        u: &SVector<T, QUAD_NU>,
        t: T,
    ) -> SVector<T, QUAD_NX> {
        self.unforced(x) + self.control_effect(x, &u.add_scalar(self.control_offset), t)
    }

    fn control_matrix(&self, _x: &SVector<T, QUAD_NX>, _t: T) -> SMatrix<T, QUAD_NX, QUAD_NU> {
        let mut g = SMatrix::<T, QUAD_NX, QUAD_NU>::zeros();
        for i in 0..4 {
            g[(12 + i, i)] = self.motor_gain;
        }
        g
    }

    fn control_effect(
        &self,
        _x: &SVector<T, QUAD_NX>,
        u: &SVector<T, QUAD_NU>,
        _t: T,
    ) -> SVector<T, QUAD_NX> {
        let mut e = SVector::<T, QUAD_NX>::zeros();
        for i in 0..4 {
            e[12 + i] = self.motor_gain * u[i];
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4;
    use crate::models::GRAVITY;

    #[test]
    fn hover_rpm_is_about_3168() {
        let w = Quadrotor::<f64>::default().hover_rpm();
        assert!((w - 3167.8).abs() < 0.5, "hover {w}");
        assert!((4.0 * 6.11e-8 * w * w - 0.25 * GRAVITY).abs() < 1e-12);
    }

    #[test]
    fn hover_is_an_equilibrium_and_stays_put_under_rk4() {
        let q = Quadrotor::<f64>::default();
        let x0 = q.hover_state(1.0, -2.0, 3.0);
        let u = q.hover_control();
        assert!(q.vector_field(&x0, &u, 0.0).norm() < 1e-9);
        let x = rk4(&q, &x0, &u, 0.0, 5.0, 500);
        assert!((x - x0).norm() < 1e-8);
    }

    #[test]
    fn hover_relative_controls_hold_hover_at_zero() {
        let q = Quadrotor::<f64>::default().hover_relative();
        assert_eq!(q.hover_control(), SVector::<f64, 4>::zeros());
        let x = q.hover_state(0.0, 0.0, 2.0);
        assert!(q.vector_field(&x, &SVector::zeros(), 0.0).norm() < 1e-9);
        // The raw model at the shifted control, bit for bit, away from hover too.
        let raw = Quadrotor::<f64>::default();
        let mut x = x;
        x[7] = 0.2;
        x[13] += 40.0;
        let u = SVector::<f64, 4>::new(10.0, -20.0, 30.0, 0.0);
        let shifted = u.add_scalar(q.hover_rpm());
        assert_eq!(
            q.vector_field(&x, &u, 0.0),
            raw.vector_field(&x, &shifted, 0.0)
        );
        assert_eq!(q.step(&x, &u, 0.0, 0.02), raw.step(&x, &shifted, 0.0, 0.02));
        assert_eq!(
            q.drift(&x, 0.0),
            raw.vector_field(&x, &SVector::repeat(q.hover_rpm()), 0.0)
        );
    }

    #[test]
    fn rotor_signs_roll_pitch_yaw() {
        let q = Quadrotor::<f64>::default();
        let h = q.hover_rpm();
        let mut x = q.hover_state(0.0, 0.0, 1.0);
        // w2 > w4: positive roll rate; w3 > w1: positive pitch rate.
        x[13] = h + 50.0;
        x[15] = h - 50.0;
        let dx = q.drift(&x, 0.0);
        assert!(dx[9] > 0.0 && dx[10].abs() < 1e-9);
        let mut x = q.hover_state(0.0, 0.0, 1.0);
        x[14] = h + 50.0;
        x[12] = h - 50.0;
        let dx = q.drift(&x, 0.0);
        assert!(dx[10] > 0.0 && dx[9].abs() < 1e-9);
        // w1, w3 faster than w2, w4 (same total thrust to first order): positive yaw moment.
        let mut x = q.hover_state(0.0, 0.0, 1.0);
        x[12] = h + 50.0;
        x[14] = h + 50.0;
        x[13] = h - 50.0;
        x[15] = h - 50.0;
        let dx = q.drift(&x, 0.0);
        let expected = 1.5e-9 * 2.0 * ((h + 50.0).powi(2) - (h - 50.0).powi(2)) / 1.2e-3;
        assert!((dx[11] - expected).abs() < 1e-9 * expected.abs());
    }

    #[test]
    fn rolled_thrust_pushes_towards_minus_y_and_pitched_towards_plus_x() {
        let q = Quadrotor::<f64>::default();
        let mut x = q.hover_state(0.0, 0.0, 1.0);
        x[6] = 0.1;
        let dx = q.drift(&x, 0.0);
        assert!((dx[4] + GRAVITY * 0.1f64.sin()).abs() < 1e-9);
        let mut x = q.hover_state(0.0, 0.0, 1.0);
        x[7] = 0.1;
        let dx = q.drift(&x, 0.0);
        assert!((dx[3] - GRAVITY * 0.1f64.sin()).abs() < 1e-9);
    }

    #[test]
    fn euler_rates_integrate_to_the_same_rotation_as_body_rates() {
        // Integrate Phi_dot = W^{-1} omega and R_dot = R [omega]_x side by side for constant body
        // rates; R(Phi(t)) must track R(t). This checks W^{-1}, R and the Z-X-Y convention together.
        let omega = Vector3::new(0.3, -0.2, 0.5);
        let mut phi = Vector3::new(0.1, 0.2, 0.3);
        let mut r = rotation(phi.x, phi.y, phi.z);
        let skew = omega.cross_matrix();
        let h = 1e-3;
        for _ in 0..1000 {
            let f = |p: &Vector3<f64>| euler_rates(p.x, p.y, &omega);
            let (k1, k2) = (f(&phi), f(&(phi + f(&phi) * (h / 2.0))));
            let k3 = f(&(phi + k2 * (h / 2.0)));
            let k4 = f(&(phi + k3 * h));
            phi += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
            let g = |m: &Matrix3<f64>| m * skew;
            let (l1, l2) = (g(&r), g(&(r + g(&r) * (h / 2.0))));
            let l3 = g(&(r + l2 * (h / 2.0)));
            let l4 = g(&(r + l3 * h));
            r += (l1 + (l2 + l3) * 2.0 + l4) * (h / 6.0);
        }
        assert!((rotation(phi.x, phi.y, phi.z) - r).norm() < 1e-9);
        let rr = rotation(0.4f64, -0.7, 2.0);
        assert!((rr.transpose() * rr - Matrix3::identity()).norm() < 1e-12);
        assert!((rr.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn torque_free_body_conserves_rotational_energy_and_follows_euler() {
        let q = Quadrotor::<f64>::default();
        let mut x = q.hover_state(0.0, 0.0, 10.0);
        x[9] = 1.0;
        x[10] = 2.0;
        x[11] = 0.5;
        // omega x I omega for I = diag(a, a, c): (q r (c - a), -p r (c - a), 0).
        let dx = q.drift(&x, 0.0);
        let (a, c) = (2.5e-4, 1.2e-3);
        assert!((dx[9] - (-(2.0 * 0.5 * (c - a)) / a)).abs() < 1e-9);
        assert!((dx[10] - (1.0 * 0.5 * (c - a)) / a).abs() < 1e-9);
        let e0 = q.rotational_energy(&x);
        let u = q.hover_control();
        for i in 0..200 {
            x = rk4(&q, &x, &u, f64::from(i) * 0.005, 0.005, 4);
        }
        assert!((q.rotational_energy(&x) - e0).abs() < 1e-8 * e0);
    }

    #[test]
    fn rotors_lag_their_commands_and_step_is_control_affine() {
        let q = Quadrotor::<f64>::default();
        let x = q.hover_state(0.0, 0.0, 1.0);
        let u = SVector::<f64, 4>::new(3000.0, 3100.0, 3200.0, 3300.0);
        let dx = q.vector_field(&x, &u, 0.0);
        for i in 0..4 {
            assert!((dx[12 + i] - 20.0 * (u[i] - q.hover_rpm())).abs() < 1e-9);
        }
        let g = q.control_matrix(&x, 0.0);
        assert!((g * u - q.control_effect(&x, &u, 0.0)).norm() < 1e-9);
        for r in 0..12 {
            assert_eq!(g.row(r).norm(), 0.0);
        }
        let u2 = SVector::<f64, 4>::new(-10.0, 20.0, 5.0, 0.0);
        let z = SVector::<f64, 4>::zeros();
        let lhs = q.step(&x, &(u + u2), 0.0, 0.02);
        let rhs =
            q.step(&x, &u, 0.0, 0.02) + q.step(&x, &u2, 0.0, 0.02) - q.step(&x, &z, 0.0, 0.02);
        assert!((lhs - rhs).norm() < 1e-9);
    }

    #[test]
    fn gimbal_lock_stays_finite() {
        let q = Quadrotor::<f64>::default();
        let mut x = q.hover_state(0.0, 0.0, 1.0);
        x[6] = core::f64::consts::FRAC_PI_2;
        x[11] = 1.0;
        assert!(q.drift(&x, 0.0).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn f32_agrees_with_f64() {
        let q64 = Quadrotor::<f64>::default();
        let mut x64 = q64.hover_state(1.0, 2.0, 3.0);
        for (i, v) in [0.5, -0.3, 0.2, 0.1, -0.2, 0.3, 1.0, -1.0, 0.5]
            .iter()
            .enumerate()
        {
            x64[3 + i] = *v;
        }
        x64[13] += 100.0;
        let x32 = x64.map(|v| v as f32);
        let d64 = q64.drift(&x64, 0.0);
        let d32 = Quadrotor::<f32>::default().drift(&x32, 0.0);
        for i in 0..16 {
            // rpm-scale entries lose about 7 digits in f32.
            assert!(
                (f64::from(d32[i]) - d64[i]).abs() < 2e-4 * d64[i].abs().max(1.0),
                "{i}"
            );
        }
    }
}
