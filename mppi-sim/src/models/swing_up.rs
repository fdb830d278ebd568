//! The cart-pole swing-up of Sec. VI.A, written once for every engine: the desired-velocity
//! cart-pole of [`CartPoleVelocity`](super::cartpole::CartPoleVelocity) with the cost of
//! [`CartPoleCost`](crate::costs::cartpole::CartPoleCost), as a [`Plant`].
//!
//! State `x = (p, theta, p_dot, theta_dot)` (`theta = 0` hangs down), control `u` = desired cart
//! velocity:
//!
//! ```text
//! p_ddot     = k_v (u - p_dot)
//! theta_ddot = -(p_ddot cos(theta) + g sin(theta)) / l
//! q(x)       = w_p p^2 + w_theta (1 + cos(theta))^2 + w_thetadot theta_dot^2 + w_pdot p_dot^2
//! phi(x_N)   = w_terminal q(x_N)
//! ```
//!
//! [`PlantModel`](mppi_core::plant::PlantModel) runs it on every engine: on `f32`/`f64` (the
//! expressions in the order of the hand-written model and cost, so the two give the same
//! bits), on the SIMD CPU engine's lanes and as generated WGSL on the GPU.

use mppi_core::plant::{ModelScalar, NoEnvironment, Of, Plant, PlantCost, PlantParams};

use super::GRAVITY;

mppi_core::parameters! {
    /// The swing-up's constants: the model's (Sec. VI.A, Appendix C) and the cost's weights.
    #[cfg_attr(feature = "std", derive(serde::Deserialize, serde::Serialize))]
    #[cfg_attr(feature = "std", serde(deny_unknown_fields, default))]
    pub struct SwingUpParams / SwingUpParamsOf {
        /// Velocity-tracking gain `k_v` \[1/s\] (Sec. VI.A: 10).
        pub velocity_gain = 10.0,
        /// Pole length `l` \[m\] (Appendix C: 0.25).
        pub pole_length = 0.25,
        /// Gravitational acceleration `g` \[m/s^2\].
        pub gravity = GRAVITY,
        /// Weight of `p^2` (1).
        pub w_position = 1.0,
        /// Weight of `(1 + cos theta)^2` (500).
        pub w_angle = 500.0,
        /// Weight of `p_dot^2` (1).
        pub w_velocity = 1.0,
        /// Weight of `theta_dot^2` (1).
        pub w_angular_velocity = 1.0,
        /// Terminal cost `phi = w_terminal q(x_N)` (0 in the paper).
        pub w_terminal = 0.0,
    }
}

/// The swing-up plant: its [`SwingUpParams`] are its only state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CartPoleSwingUp(pub SwingUpParams);

impl CartPoleSwingUp {
    /// `q` from the lifted parameters, at `x = (p, theta, p_dot, theta_dot)`.
    #[inline(always)]
    pub fn q<S: ModelScalar>(p: &SwingUpParamsOf<S>, x: &[S; 4]) -> S {
        let [pos, theta, p_dot, theta_dot] = *x;
        let c = S::constant(1.0) + theta.sincos().1;
        p.w_position * pos * pos
            + p.w_angle * c * c
            + p.w_angular_velocity * theta_dot * theta_dot
            + p.w_velocity * p_dot * p_dot
    }
}

impl PlantParams for CartPoleSwingUp {
    type Params = SwingUpParams;
    type Env = NoEnvironment;
    const NAME: &'static str = "cartpole";
    fn params(&self) -> &SwingUpParams {
        &self.0
    }
    fn env(&self) -> &NoEnvironment {
        &NoEnvironment
    }
}

impl PlantCost<4> for CartPoleSwingUp {
    #[inline(always)]
    fn running<S: ModelScalar>(p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 4], _step: S) -> S {
        Self::q(p, x)
    }

    #[inline(always)]
    fn terminal<S: ModelScalar>(p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 4]) -> S {
        p.w_terminal * Self::q(p, x)
    }
}

impl Plant<4, 1> for CartPoleSwingUp {
    /// Both velocities are directly actuated (Eq. 2).
    const ACTUATED_START: usize = 2;

    #[inline(always)]
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 4], u: &[S; 1], _t: S) -> [S; 4] {
        let [_, theta, p_dot, theta_dot] = *x;
        let (sin, cos) = theta.sincos();
        let p_ddot = p.velocity_gain * (u[0] - p_dot);
        let theta_ddot = -(p_ddot * cos + p.gravity * sin) / p.pole_length;
        [p_dot, theta_dot, p_ddot, theta_ddot]
    }
}

mppi_core::parameters! {
    /// The force-driven swing-up's constants (Appendix C) and the cost's weights.
    #[cfg_attr(feature = "std", derive(serde::Deserialize, serde::Serialize))]
    #[cfg_attr(feature = "std", serde(deny_unknown_fields, default))]
    pub struct ForceSwingUpParams / ForceSwingUpParamsOf {
        /// Cart mass `m_c` \[kg\] (1).
        pub cart_mass = 1.0,
        /// Pole (tip) mass `m_p` \[kg\] (0.01).
        pub pole_mass = 0.01,
        /// Pole length `l` \[m\] (0.25).
        pub pole_length = 0.25,
        /// Gravitational acceleration `g` \[m/s^2\].
        pub gravity = GRAVITY,
        /// Motor bandwidth `k_f` \[1/s\] of `f_dot = k_f (f_des - f)` (20).
        pub motor_gain = 20.0,
        /// Weight of `(1 + cos theta)^2` (500; the other terms of Sec. VI.A's `q` weigh 1).
        pub w_angle = 500.0,
    }
}

/// The Appendix C cart-pole with a first-order force motor and the swing-up cost
/// `q = x^2 + w_angle (1 + cos theta)^2 + theta_dot^2 + x_dot^2`, as a [`Plant`]: the physics of
/// [`CartPoleForce`](super::cartpole::CartPoleForce) (state `(x, x_dot, theta, theta_dot, f)`,
/// control `f_des`) with one division a step. The CPU benchmark's cart-pole (`mppi-bench
/// --suite cartpole`): unit weights on the other terms keep its step as short as the
/// hand-written batch model it replaced.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CartPoleForceSwingUp(pub ForceSwingUpParams);

impl CartPoleForceSwingUp {
    /// The benchmark's controller parameters: `dt = 0.02`, the paper's `lambda = 1e-4` and
    /// `1/sqrt(rho) = 0.01` (so `R = 1`), exploration `nu = 1000`, `K` rollouts.
    pub fn benchmark_params(rollouts: usize) -> mppi_core::MppiParams<f32, 1> {
        let mut p = mppi_core::MppiParams::isotropic(1e-4, 1000.0, 0.02, rollouts, 0.01);
        p.seed = 1;
        p
    }
}

impl PlantParams for CartPoleForceSwingUp {
    type Params = ForceSwingUpParams;
    type Env = NoEnvironment;
    const NAME: &'static str = "cartpole (force)";
    fn params(&self) -> &ForceSwingUpParams {
        &self.0
    }
    fn env(&self) -> &NoEnvironment {
        &NoEnvironment
    }
}

impl PlantCost<5> for CartPoleForceSwingUp {
    #[inline(always)]
    fn running<S: ModelScalar>(p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 5], _step: S) -> S {
        let [pos, x_dot, theta, theta_dot, _] = *x;
        let up = S::constant(1.0) + theta.sincos().1;
        let q = (p.w_angle * up).mul_add(up, pos * pos);
        x_dot.mul_add(x_dot, theta_dot.mul_add(theta_dot, q))
    }
}

impl Plant<5, 1> for CartPoleForceSwingUp {
    /// Only the motor force is directly actuated.
    const ACTUATED_START: usize = 4;

    #[inline(always)]
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 5], u: &[S; 1], _t: S) -> [S; 5] {
        let [_, x_dot, theta, theta_dot, f] = *x;
        let (s, c) = theta.sincos();
        let (mc, mp, l, g) = (p.cart_mass, p.pole_mass, p.pole_length, p.gravity);
        let inv = S::constant(1.0) / (mp * s).mul_add(s, mc);
        let ltd2 = l * theta_dot * theta_dot;
        let x_ddot = (mp * s).mul_add(g.mul_add(c, ltd2), f) * inv;
        // `1 / l` is the same for every lane: the engines compute it once, outside their loops.
        let theta_ddot =
            (-f).mul_add(c, -(mp * ltd2 * c + (mc + mp) * g) * s) * (inv * (S::constant(1.0) / l));
        [
            x_dot,
            x_ddot,
            theta_dot,
            theta_ddot,
            p.motor_gain * (u[0] - f),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costs::cartpole::CartPoleCost;
    use crate::models::cartpole::CartPoleVelocity;
    use mppi_core::plant::PlantModel;
    use mppi_core::{Cost, Dynamics, Real};
    use nalgebra::{SVector, Vector1, Vector4};

    fn states() -> impl Iterator<Item = (Vector4<f64>, f64)> {
        (0..200).map(|i| {
            let f = i as f64;
            let x = Vector4::new(
                (f * 0.37).sin() * 2.0,
                f * 0.11 - 9.0,
                (f * 0.73).cos() * 5.0,
                (f * 1.3).sin() * 8.0,
            );
            (x, (f * 0.29).sin() * 10.0)
        })
    }

    /// The plant on one scalar against Sec. VI.A's equations written out here in `f64`
    /// (`CartPoleVelocity` and `CartPoleCost` are the plant itself): the step, `f` and `G`, and
    /// the cost, in both precisions.
    fn written_out<T: Real>(tol: f64) {
        let plant = PlantModel(CartPoleSwingUp::default());
        let (k, l, g) = (10.0, 0.25, crate::models::GRAVITY);
        for (x, u) in states() {
            let xt: SVector<T, 4> = x.map(|v| T::c(v));
            let x = xt.map(|v| v.to_f64());
            let ut = Vector1::new(T::c(u));
            let u = ut[0].to_f64();
            let dt = 0.02;
            let (s, c) = x[1].sin_cos();
            let p_ddot = k * (u - x[2]);
            let theta_ddot = -(p_ddot * c + g * s) / l;
            let want = x + Vector4::new(x[2], x[3], p_ddot, theta_ddot) * dt;
            let got = plant
                .step(&xt, &ut, T::zero(), T::c(dt))
                .map(|v| v.to_f64());
            assert!(
                (got - want).amax() <= tol * (1.0 + want.amax()),
                "step at {x:?}"
            );
            let f = plant.drift(&xt, T::zero()).map(|v| v.to_f64());
            let f0 = Vector4::new(x[2], x[3], -k * x[2], (k * x[2] * c - g * s) / l);
            let gm = plant.control_matrix(&xt, T::zero()).map(|v| v.to_f64());
            let g0 = Vector4::new(0.0, 0.0, k, -k * c / l);
            let scale = 1.0 + f0.amax() + g0.amax();
            assert!((f - f0).amax() <= tol * scale, "drift at {x:?}");
            assert!((gm.column(0) - g0).amax() <= tol * scale, "G at {x:?}");
            let q0 = x[0] * x[0] + 500.0 * (1.0 + c).powi(2) + x[3] * x[3] + x[2] * x[2];
            let q = plant.running(&xt, 3).to_f64();
            assert!((q - q0).abs() <= tol * (1.0 + q0), "q at {x:?}");
            assert_eq!(plant.terminal(&xt), T::zero());
        }
        assert_eq!(
            <PlantModel<CartPoleSwingUp> as Dynamics<T, 4, 1>>::ACTUATED_START,
            2
        );
    }

    #[test]
    fn the_plant_is_sec_vi_a_written_out() {
        written_out::<f32>(2e-5);
        written_out::<f64>(1e-12);
    }

    /// `CartPoleVelocity` and `CartPoleCost` are the plant, bit for bit.
    #[test]
    fn the_model_and_cost_types_are_the_plant() {
        let plant = PlantModel(CartPoleSwingUp::default());
        let (model, cost) = (
            CartPoleVelocity::<f64>::default(),
            CartPoleCost::<f64>::default(),
        );
        for (x, u) in states() {
            let u = Vector1::new(u);
            assert_eq!(plant.step(&x, &u, 0.0, 0.02), model.step(&x, &u, 0.0, 0.02));
            assert_eq!(plant.running(&x, 0), cost.running(&x, 0));
        }
    }

    #[test]
    fn the_force_plant_is_appendix_c_written_out_in_f64() {
        let plant = PlantModel(CartPoleForceSwingUp::default());
        let cost = CartPoleCost::<f64>::default();
        let (mc, mp, l, g, k) = (1.0, 0.01, 0.25, crate::models::GRAVITY, 20.0);
        for (i, (x4, u)) in states().enumerate() {
            let x =
                SVector::<f64, 5>::new(x4[0], x4[2], x4[1], x4[3], (i as f64 * 0.7).sin() * 30.0);
            let u = u * 5.0;
            // Appendix C with the pole length restored (models::cartpole's module docs).
            let (theta_dot, f) = (x[3], x[4]);
            let (sin, cos) = x[2].sin_cos();
            let d = mc + mp * sin * sin;
            let x_ddot = (f + mp * sin * (l * theta_dot * theta_dot + g * cos)) / d;
            let theta_ddot =
                (-f * cos - mp * l * theta_dot * theta_dot * cos * sin - (mc + mp) * g * sin)
                    / (l * d);
            let field = SVector::<f64, 5>::new(x[1], x_ddot, theta_dot, theta_ddot, k * (u - f));
            let want = x + field * 0.02;
            let got = plant.step(&x, &Vector1::new(u), 0.0, 0.02);
            assert!(
                (got - want).amax() <= 1e-12 * (1.0 + want.amax()),
                "{got} vs {want}"
            );
            let (q, q0) = (plant.running(&x, 0), cost.running(&x, 0));
            assert!((q - q0).abs() <= 1e-12 * q0, "{q} vs {q0}");
            let gm = plant.control_matrix(&x, 0.0);
            let g0 = SVector::<f64, 5>::new(0.0, 0.0, 0.0, 0.0, k);
            assert!((gm.column(0) - g0).amax() <= 1e-12 * (1.0 + k * f.abs()));
        }
    }

    #[test]
    fn the_terminal_weight_scales_q() {
        let plant = PlantModel(CartPoleSwingUp(SwingUpParams {
            w_terminal: 2.5,
            ..SwingUpParams::default()
        }));
        let x = Vector4::new(1.0, 0.5, -2.0, 3.0);
        assert_eq!(plant.terminal(&x), 2.5 * plant.running(&x, 0));
    }
}
