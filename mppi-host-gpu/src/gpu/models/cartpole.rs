//! The cart-pole of Sec. VI.A (desired-velocity control).

use crate::gpu::GpuModel;

/// Parameters of the cart-pole and its swing-up cost (Sec. VI.A, Appendix C).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CartPoleParams {
    /// Gravity `g` (m/s^2), 9.81.
    pub gravity: f32,
    /// Pole length `l` (m), 0.25 (Appendix C).
    pub length: f32,
    /// Velocity-loop gain: `p_ddot = gain (u - p_dot)`, 10.
    pub gain: f32,
    /// Weight of `p^2`, 1.
    pub w_p: f32,
    /// Weight of `(1 + cos theta)^2`, 500.
    pub w_theta: f32,
    /// Weight of `theta_dot^2`, 1.
    pub w_thetadot: f32,
    /// Weight of `p_dot^2`, 1.
    pub w_pdot: f32,
    /// Terminal cost `phi = w_terminal * q(x_N)`, 0 in the paper.
    pub w_terminal: f32,
}

impl Default for CartPoleParams {
    fn default() -> Self {
        Self {
            gravity: 9.81,
            length: 0.25,
            gain: 10.0,
            w_p: 1.0,
            w_theta: 500.0,
            w_thetadot: 1.0,
            w_pdot: 1.0,
            w_terminal: 0.0,
        }
    }
}

/// The cart-pole on the GPU, mppi-sim's `CartPoleVelocity` layout:
/// `x = (p, theta, p_dot, theta_dot)`, `u = desired velocity`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CartPole {
    /// Its parameters.
    pub params: CartPoleParams,
}

impl GpuModel<4, 1> for CartPole {
    type Params = CartPoleParams;
    fn name(&self) -> &str {
        "cartpole"
    }
    fn wgsl(&self) -> String {
        include_str!("cartpole.wgsl").into()
    }
    fn params(&self) -> CartPoleParams {
        self.params
    }
}

/// Parameters of the force-controlled cart-pole (Appendix C) and its swing-up cost.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CartPoleForceParams {
    /// Cart mass `m_c` \[kg\] (1).
    pub cart_mass: f32,
    /// Pole mass `m_p` \[kg\] (0.01).
    pub pole_mass: f32,
    /// Pole length `l` \[m\] (0.25).
    pub length: f32,
    /// `g` \[m/s^2\] (9.81).
    pub gravity: f32,
    /// Motor lag `f_dot = k (f_des - f)`, `k` = 20.
    pub motor_gain: f32,
    /// Weight of `x^2` (1).
    pub w_p: f32,
    /// Weight of `(1 + cos theta)^2` (500).
    pub w_theta: f32,
    /// Weight of `x_dot^2` (1).
    pub w_pdot: f32,
    /// Weight of `theta_dot^2` (1).
    pub w_thetadot: f32,
    /// Padding.
    pub pad: [f32; 3],
}

impl Default for CartPoleForceParams {
    fn default() -> Self {
        Self {
            cart_mass: 1.0,
            pole_mass: 0.01,
            length: 0.25,
            gravity: 9.81,
            motor_gain: 20.0,
            w_p: 1.0,
            w_theta: 500.0,
            w_pdot: 1.0,
            w_thetadot: 1.0,
            pad: [0.0; 3],
        }
    }
}

/// The force-controlled cart-pole on the GPU, mppi-sim's `CartPoleForce` layout:
/// `x = (x, x_dot, theta, theta_dot, f)`, `u = f_des`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CartPoleForce {
    /// Its parameters.
    pub params: CartPoleForceParams,
}

impl GpuModel<5, 1> for CartPoleForce {
    type Params = CartPoleForceParams;
    fn name(&self) -> &str {
        "cartpole (force)"
    }
    fn wgsl(&self) -> String {
        include_str!("cartpole_force.wgsl").into()
    }
    fn params(&self) -> CartPoleForceParams {
        self.params
    }
}
